#include "engine/motion/canonical_body.h"

#include <gtest/gtest.h>

#include <set>
#include <string>

namespace mocapdb {
namespace {

// The order is the model's feature layout: it must not change silently.
TEST(CanonicalBodyTest, PartsInTheirFixedOrderWithTheirNames) {
  const char* kNames[kNumBodyParts] = {
      "pelvis",     "spine_lower", "spine_mid",   "spine_upper", "neck",
      "head",       "clavicle_l",  "upper_arm_l", "forearm_l",   "hand_l",
      "clavicle_r", "upper_arm_r", "forearm_r",   "hand_r",      "thigh_l",
      "shin_l",     "foot_l",      "toe_l",       "thigh_r",     "shin_r",
      "foot_r",     "toe_r"};
  for (int i = 0; i < kNumBodyParts; ++i) {
    EXPECT_EQ(BodyPartName(PartAt(i)), kNames[i]);
    EXPECT_EQ(ParseBodyPart(kNames[i]), PartAt(i));
    EXPECT_EQ(AllBodyParts()[i], PartAt(i));
  }
  EXPECT_FALSE(ParseBodyPart("Pelvis").has_value());
  EXPECT_FALSE(ParseBodyPart("tail").has_value());
}

TEST(CanonicalBodyTest, TreeMirrorAndSides) {
  EXPECT_FALSE(BodyPartParent(BodyPart::kPelvis).has_value());
  EXPECT_EQ(BodyPartParent(BodyPart::kClavicleL), BodyPart::kSpineUpper);
  EXPECT_EQ(BodyPartParent(BodyPart::kThighR), BodyPart::kPelvis);
  EXPECT_EQ(BodyPartParent(BodyPart::kHead), BodyPart::kNeck);
  EXPECT_EQ(BodyPartParent(BodyPart::kToeL), BodyPart::kFootL);
  for (BodyPart p : AllBodyParts()) {
    EXPECT_EQ(MirrorPart(MirrorPart(p)), p);
    const Eigen::Vector3d a = CanonicalRestPosition(p);
    const Eigen::Vector3d b = CanonicalRestPosition(MirrorPart(p));
    // Mirror images through the x = 0 plane; left at +X.
    EXPECT_NEAR(a.x(), -b.x(), 1e-12) << BodyPartName(p);
    EXPECT_NEAR(a.y(), b.y(), 1e-12);
    if (BodyPartSide(p) == BodySide::kLeft) {
      EXPECT_GT(a.x(), 0);
    }
    if (BodyPartSide(p) == BodySide::kCentre) {
      EXPECT_EQ(MirrorPart(p), p);
    }
    // Every parent appears earlier in the order.
    if (auto parent = BodyPartParent(p)) {
      EXPECT_LT(PartIndex(*parent), PartIndex(p));
    }
  }
  EXPECT_EQ(MirrorPart(BodyPart::kHandL), BodyPart::kHandR);
  EXPECT_EQ(MirrorPart(BodyPart::kToeR), BodyPart::kToeL);
}

TEST(CanonicalBodyTest, RestPoseIsAnAdultTPoseFacingPlusZ) {
  using P = BodyPart;
  const auto at = [](P p) { return CanonicalRestPosition(p); };
  EXPECT_EQ(at(P::kPelvis), Eigen::Vector3d::Zero());
  // Leg length: thigh -> shin -> foot -> ground.
  const double leg = (at(P::kShinL) - at(P::kThighL)).norm() +
                     (at(P::kFootL) - at(P::kShinL)).norm() +
                     (at(P::kFootL).y() - kCanonicalGroundY);
  EXPECT_NEAR(leg, kCanonicalLegLengthM, 1e-12);
  // T-pose: arms level and straight out; toes forward (+Z).
  EXPECT_NEAR(at(P::kHandL).y(), at(P::kUpperArmL).y(), 1e-12);
  EXPECT_GT(at(P::kHandL).x(), at(P::kForearmL).x());
  EXPECT_GT(at(P::kToeL).z(), at(P::kFootL).z());
  EXPECT_GT(at(P::kHead).y(), at(P::kNeck).y());
  // A plausible adult: the head joint about 1.5-1.6 m above the ground.
  EXPECT_NEAR(at(P::kHead).y() - kCanonicalGroundY, 1.56, 0.05);
}

TEST(CanonicalBodyTest, InterpolationFractionsLieBetweenNeighbours) {
  using P = BodyPart;
  for (P p : AllBodyParts()) {
    EXPECT_EQ(MayBeInterpolated(p), p == P::kSpineLower || p == P::kSpineMid ||
                                        p == P::kNeck || p == P::kClavicleL ||
                                        p == P::kClavicleR);
  }
  const double mid =
      RestFractionBetween(P::kSpineMid, P::kSpineLower, P::kSpineUpper);
  EXPECT_GT(mid, 0.3);
  EXPECT_LT(mid, 0.7);
  const double neck = RestFractionBetween(P::kNeck, P::kSpineUpper, P::kHead);
  EXPECT_GT(neck, 0.3);
  EXPECT_LT(neck, 0.9);
  const double clav =
      RestFractionBetween(P::kClavicleL, P::kSpineUpper, P::kUpperArmL);
  EXPECT_GT(clav, 0.2);
  EXPECT_LT(clav, 0.7);
}

}  // namespace
}  // namespace mocapdb
