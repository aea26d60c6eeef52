#include "engine/motion/retarget.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/retarget_math.h"
#include "indexer/synth.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

struct Take {
  Motion motion;
  RetargetRig rig;
};

Take Synth(const std::string& convention, const std::string& content = "walk",
           std::uint64_t seed = 7) {
  Take t;
  Result<Motion> m = SynthesizeTake(content, "normal", 4, 30, seed, convention);
  EXPECT_TRUE(m.ok()) << m.status().message();
  if (!m.ok()) return t;
  t.motion = std::move(*m);
  Result<RetargetRig> rig = MakeRetargetRig(t.motion, convention);
  EXPECT_TRUE(rig.ok()) << rig.status().message();
  if (rig.ok()) t.rig = std::move(*rig);
  return t;
}

TEST(RetargetMathTest, TwoBoneIkReachesATargetInReach) {
  const Eigen::Vector3d a(0, 1, 0), b(0, 0.5, 0.05), c(0, 0, 0);
  const Eigen::Vector3d target(0.1, 0.2, 0.2);
  const TwoBoneTurns t =
      SolveTwoBoneIk(a, b, c, target, Eigen::Vector3d::UnitX());
  const Eigen::Vector3d b2 = a + t.upper * (b - a);
  const Eigen::Vector3d c2 = b2 + t.upper * t.lower * (c - b);
  EXPECT_NEAR((c2 - target).norm(), 0, 1e-9);
  EXPECT_NEAR((b2 - a).norm(), (b - a).norm(), 1e-12);  // lengths kept
  EXPECT_NEAR((c2 - b2).norm(), (c - b).norm(), 1e-12);
}

TEST(RetargetMathTest, FrameToCanonicalTurnsUpAndLeft) {
  // A Z-up rig facing -Y: left is -X.
  const Eigen::Quaterniond q =
      FrameToCanonical(Eigen::Vector3d(0, 0, 2), Eigen::Vector3d(-1, 0, 0.3));
  EXPECT_NEAR((q * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitY()).norm(),
              0, 1e-12);
  EXPECT_NEAR((q * -Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitX()).norm(),
              0, 1e-12);
}

TEST(RetargetMathTest, AlignTwoDirectionsKeepsTheAimAndThePlane) {
  using V = Eigen::Vector3d;
  const V aim(1, 0, 0), side(0.5, 2, 0), to_aim(0, -1, 1), to_side(3, 0, 0);
  const Eigen::Quaterniond q = AlignTwoDirections(aim, side, to_aim, to_side);
  EXPECT_NEAR((q * aim - to_aim.normalized()).norm(), 0, 1e-12);
  // The side's part off the aim lands on the target side's, same hand.
  const V off = q * V(0, 1, 0);
  EXPECT_NEAR((off - V(1, 0, 0)).norm(), 0, 1e-12);
  // A side along its aim leaves the smallest swing.
  const Eigen::Quaterniond s = AlignTwoDirections(aim, 2 * aim, to_aim, side);
  EXPECT_NEAR(s.angularDistance(SwingBetween(aim, to_aim)), 0, 1e-12);
}

TEST(RetargetMathTest, ContactSlideCountsOnlyContactFrames) {
  std::vector<Eigen::Vector3d> p = {{0, 0, 0}, {0.1, 0, 0}, {0.2, 0.5, 0}};
  EXPECT_NEAR(ContactSlide(p, {true, true, false}, 30), 0.1 * 30, 1e-12);
  EXPECT_EQ(ContactSlide(p, {false, false, false}, 30), 0);
}

// Onto its own skeleton the retarget is the identity: measured 0.00016 mm
// at most over the 13 conventions (retarget_bench), against the issue's
// 0.1 mm.
TEST(RetargetTest, OntoItsOwnSkeletonIsTheIdentity) {
  for (const char* name : {"default", "cmu", "unreal", "bandai", "xsens"}) {
    const Take t = Synth(name);
    Result<Motion> out = Retarget(t.motion, t.rig, t.rig);
    ASSERT_TRUE(out.ok()) << out.status().message();
    const double mm = MeanPartDistance(*out, t.motion, t.rig) *
                      t.rig.leg_units * t.rig.mapping.units_to_m * 1000;
    EXPECT_LE(mm, 0.1) << name;
  }
}

// A -> B -> A: measured 0.000-0.02 % for these pairs (bench: worst 0.034 %
// over all 169, see EveryPairWithinTheIssuesBounds); bound 1 %.
TEST(RetargetTest, RoundTripComesBack) {
  const std::pair<const char*, const char*> pairs[] = {{"default", "unreal"},
                                                       {"bandai", "lafan1"},
                                                       {"smpl", "xsens"},
                                                       {"mixamo", "cmu"}};
  for (const auto& [a, b] : pairs) {
    const Take ta = Synth(a), tb = Synth(b);
    Result<Motion> there = Retarget(ta.motion, ta.rig, tb.rig);
    ASSERT_TRUE(there.ok());
    Result<Motion> back = Retarget(*there, tb.rig, ta.rig);
    ASSERT_TRUE(back.ok());
    EXPECT_LE(100 * MeanPartDistance(*back, ta.motion, ta.rig), 1.0)
        << a << " -> " << b << " -> " << a;
  }
}

// Every ordered pair of the 13 conventions (a 4 s walk, the default options)
// against the issue's bounds: A -> B within 3 % of B's leg of the walk
// generated on B, A -> B -> A within 1 % of A's, A -> A within 0.1 mm.
// Measured: worst pair 1.279 % (pfnn -> mixamo: its tipless toe's T-pose
// pitch; margin 1.7 points; bandai -> mixamo was 3.002 % until the feet's
// twist came from the ankle's plane), worst round trip 0.0026 %, identity
// 0.000000 mm; 0.5 s. retarget_bench has the tables over five contents.
TEST(RetargetTest, EveryPairWithinTheIssuesBounds) {
  std::vector<std::pair<std::string, Take>> takes;
  for (const SynthSkeletonInfo& info : SynthSkeletons())
    takes.push_back({info.name, Synth(info.name)});
  double worst_pair = 0, worst_trip = 0, worst_mm = 0;
  std::string worst_name;
  for (const auto& [a, ta] : takes) {
    for (const auto& [b, tb] : takes) {
      Result<Motion> there = Retarget(ta.motion, ta.rig, tb.rig);
      ASSERT_TRUE(there.ok()) << there.status().message();
      Result<Motion> back = Retarget(*there, tb.rig, ta.rig);
      ASSERT_TRUE(back.ok()) << back.status().message();
      const double pair = 100 * MeanPartDistance(*there, tb.motion, tb.rig);
      const double trip = 100 * MeanPartDistance(*back, ta.motion, ta.rig);
      EXPECT_LE(pair, 3.0) << a << " -> " << b;
      EXPECT_LE(trip, 1.0) << a << " -> " << b << " -> " << a;
      if (pair > worst_pair) worst_name = a + " -> " + b;
      worst_pair = std::max(worst_pair, pair);
      worst_trip = std::max(worst_trip, trip);
      if (a == b) {
        const double mm =
            pair / 100 * tb.rig.leg_units * tb.rig.mapping.units_to_m * 1000;
        EXPECT_LE(mm, 0.1) << a;
        worst_mm = std::max(worst_mm, mm);
      }
    }
  }
  std::printf("worst pair %.3f %% (%s), round trip %.4f %%, identity %.6f mm\n",
              worst_pair, worst_name.c_str(), worst_trip, worst_mm);
}

// Fingers, twist bones and IK helpers of the UE mannequin keep their rest
// (identity) rotation; the output keeps the target's names and channels.
TEST(RetargetTest, UnmappedTargetJointsKeepTheirRestRotation) {
  const Take a = Synth("default"), b = Synth("unreal");
  RetargetReport report;
  Result<Motion> out = Retarget(a.motion, a.rig, b.rig, {}, &report);
  ASSERT_TRUE(out.ok());
  int checked = 0;
  for (const std::string& name : report.kept_at_rest) {
    const int j = out->skeleton.FindJoint(name);
    ASSERT_GE(j, 0);
    if (j == 0) continue;
    for (int f = 0; f < out->num_frames; f += 17) {
      EXPECT_NEAR(
          out->rotation(f, j).angularDistance(Eigen::Quaterniond::Identity()),
          0, 1e-9)
          << name;
    }
    ++checked;
  }
  EXPECT_GE(checked, 30);  // 15 finger joints a hand, twist bones, ik_*
  EXPECT_EQ(out->skeleton.num_channels(), b.motion.skeleton.num_channels());
  EXPECT_EQ(out->skeleton.joints[5].name, b.motion.skeleton.joints[5].name);
}

TEST(RetargetTest, AnUnmappableTargetNamesTheMissingParts) {
  const Take a = Synth("default");
  Result<Motion> arm = ParseBvh(
      "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition "
      "Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Spine\n {\n"
      "  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End "
      "Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame "
      "Time: 0.033333\n0 90 0 0 0 0 0 0 0\n",
      "tiny.bvh");
  ASSERT_TRUE(arm.ok()) << arm.status().message();
  Result<RetargetRig> rig = MakeRetargetRig(*arm, "target");
  ASSERT_FALSE(rig.ok());
  EXPECT_NE(rig.status().message().find("target skeleton"), std::string::npos);
  EXPECT_NE(rig.status().message().find("thigh_l"), std::string::npos)
      << rig.status().message();
}

// A real capture (the first CMU take of the shared data, 120 fps) onto the
// Bandai, default and UE rigs and back: measured 1.31 %, 1.27 %, 1.27 % of
// the leg (CMU's hip and collar helpers move in the capture; the targets
// have none, so that turn is lost); bound 2 %. Feet: 784 frames in contact;
// the ankles slide 0.1421 leg/s on the source and 0.1417-0.1422 on the
// outputs; the bound allows 0.005 leg/s more (0.5 cm/s on a 93 cm leg).
TEST(RetargetTest, SharedCmuTakeOntoOtherRigsAndBack) {
  const std::vector<std::string> files = testing::CmuFiles();
  if (files.empty()) GTEST_SKIP() << "no shared data";
  Result<Motion> src = ReadBvhFile(files[0]);
  ASSERT_TRUE(src.ok()) << src.status().message();
  Result<RetargetRig> from = MakeRetargetRig(*src, "source");
  ASSERT_TRUE(from.ok()) << from.status().message();
  for (const char* name : {"bandai", "default", "unreal"}) {
    const Take b = Synth(name);
    RetargetReport report;
    Result<Motion> out = Retarget(*src, *from, b.rig, {}, &report);
    ASSERT_TRUE(out.ok());
    Result<Motion> back = Retarget(*out, b.rig, *from);
    ASSERT_TRUE(back.ok());
    const double trip = 100 * MeanPartDistance(*back, *src, *from);
    std::printf("%s: round trip %.2f %% of the leg, slide %.4f -> %.4f leg/s\n",
                name, trip, report.source.slide, report.output.slide);
    EXPECT_LE(trip, 2.0) << name;
    EXPECT_GT(report.contact_frames, 100);
    EXPECT_LE(report.output.slide, report.source.slide + 0.005) << name;
    EXPECT_NEAR(report.output.height, report.source.height, 0.005) << name;
  }
}

// How far a Mixamo motion's toe tips leave the plane of knee, ankle and
// toe: the mean |sine| of the angle, both feet, every frame.
double ToeTipsOffTheAnklePlane(const Motion& m) {
  const Skeleton& s = m.skeleton;
  const auto joint = [&](const std::string& name) {
    for (int j = 0; j < s.num_joints(); ++j) {
      if (s.joints[j].name == "mixamorig:" + name) return j;
    }
    ADD_FAILURE() << "no joint " << name;
    return 0;
  };
  const int knee[2] = {joint("LeftLeg"), joint("RightLeg")};
  const int ankle[2] = {joint("LeftFoot"), joint("RightFoot")};
  const int toe[2] = {joint("LeftToeBase"), joint("RightToeBase")};
  const int tip[2] = {joint("LeftToe_End"), joint("RightToe_End")};
  std::vector<Eigen::Vector3d> pts(s.num_joints());
  std::vector<Eigen::Quaterniond> world(s.num_joints());
  double off = 0;
  for (int f = 0; f < m.num_frames; ++f) {
    ForwardKinematicsFrame(s, &m.rotations[m.index(f, 0)],
                           &m.translations[m.index(f, 0)], pts.data(),
                           world.data());
    for (int side = 0; side < 2; ++side) {
      const Eigen::Vector3d& a = pts[ankle[side]];
      const Eigen::Vector3d n =
          (pts[toe[side]] - a).cross(pts[knee[side]] - a).normalized();
      const Eigen::Vector3d d = (pts[tip[side]] - pts[toe[side]]).normalized();
      off += std::abs(d.dot(n)) / (2.0 * m.num_frames);
    }
  }
  return off;
}

// A Bandai source (bones along local X: its rest pose lines the shin and
// the foot up, and its toes have no tip) onto Mixamo: the target's toe tips
// stay in the ankle's plane. The foot's twist comes from that plane (the
// motion's, as the rest has none); the smallest swing from the leg above
// (a 180 degree turn at the hip, any axis) turned the synth Bandai's toes
// about the foot by 90 degrees and suited the real file's axes by chance.
// Measured (mean |sine|): synth 0.00000 (0.42 before), real 0.015 (0.005).
TEST(RetargetTest, ToesOfABoneLocalSourceStayInTheAnklesPlane) {
  const Take b = Synth("mixamo");
  const Take synth = Synth("bandai");
  Result<Motion> out = Retarget(synth.motion, synth.rig, b.rig);
  ASSERT_TRUE(out.ok()) << out.status().message();
  const double synth_off = ToeTipsOffTheAnklePlane(*out);
  std::printf("toe tips off the ankle's plane: synth %.5f\n", synth_off);
  EXPECT_LE(synth_off, 0.05);
  const std::vector<std::string> files = testing::BandaiFiles();
  if (files.empty()) GTEST_SKIP() << "no shared data";
  Result<Motion> src = ReadBvhFile(files[0]);
  ASSERT_TRUE(src.ok()) << src.status().message();
  Result<RetargetRig> from = MakeRetargetRig(*src, "source");
  ASSERT_TRUE(from.ok()) << from.status().message();
  out = Retarget(*src, *from, b.rig);
  ASSERT_TRUE(out.ok()) << out.status().message();
  const double real_off = ToeTipsOffTheAnklePlane(*out);
  std::printf("toe tips off the ankle's plane: real %.5f\n", real_off);
  EXPECT_LE(real_off, 0.05);
}

}  // namespace
}  // namespace mocapdb
