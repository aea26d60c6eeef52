#include "engine/model/canonical_motion.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const double c = std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0);
  return std::acos(c) * 180 / M_PI;
}

std::vector<std::string> Files() {
  std::vector<std::string> out = {testing::BandaiFiles().front(),
                                  testing::CmuFiles().front()};
  for (const auto& e : std::filesystem::directory_iterator(
           testing::SharedDataDir() + "/skeletons")) {
    if (e.path().extension() == ".bvh") out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

struct Retargeted {
  BodyTrack track;
  Motion canonical;
};

Retargeted Retarget(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << path << ": " << m.status().message();
  Result<SkeletonMapping> map = MapSkeleton(*m);
  EXPECT_TRUE(map.ok()) << path << ": " << map.status().message();
  Result<BodyTrack> track = MakeBodyTrack(*m, *map);
  EXPECT_TRUE(track.ok()) << path;
  Result<Motion> c = CanonicalMotion(*m, *map);
  EXPECT_TRUE(c.ok()) << path << ": " << c.status().message();
  return {std::move(*track), std::move(*c)};
}

TEST(CanonicalMotionTest, TheSkeletonIsTheCanonicalBody) {
  const Skeleton s = CanonicalSkeleton();
  ASSERT_EQ(s.num_joints(), kNumBodyParts);
  EXPECT_EQ(s.joints[0].num_position_channels(), 3);
  for (int p = 0; p < kNumBodyParts; ++p) {
    EXPECT_EQ(s.joints[p].name, BodyPartName(PartAt(p)));
    EXPECT_EQ(s.joints[p].num_rotation_channels(), 3);
  }
  // The mapper reads the canonical names back onto their own parts.
  Motion rest;
  rest.skeleton = s;
  rest.Resize(2);
  Result<SkeletonMapping> map = MapSkeleton(rest);
  ASSERT_TRUE(map.ok()) << map.status().message();
  for (int p = 0; p < kNumBodyParts; ++p)
    EXPECT_EQ(map->parts[p].joint, p) << BodyPartName(PartAt(p));
  // Leg from the hips' middle to the ground: the canonical 93 cm.
  EXPECT_NEAR(map->leg_length, 93.0, 1.0);
}

// Every bone of the export points where the take's bone points: exactly
// for the bones a part turns alone; within a few degrees for those leaving
// the pelvis and spine_upper, whose three bones share one rotation.
// Measured on the shared files (mean over frames): single bones below
// 5e-7 deg (float rounding); pelvis and shoulder bones up to 6.0 deg.
TEST(CanonicalMotionTest, BonesFollowTheTakeOnEveryConvention) {
  for (const std::string& path : Files()) {
    SCOPED_TRACE(path);
    const Retargeted r = Retarget(path);
    const Motion& c = r.canonical;
    ASSERT_EQ(c.num_frames, r.track.num_frames);
    EXPECT_EQ(c.fps, r.track.fps);
    std::vector<Eigen::Vector3d> pos(kNumBodyParts);
    std::array<double, kNumBodyParts> mean_deg{};
    for (int f = 0; f < c.num_frames; ++f) {
      ForwardKinematicsFrame(c.skeleton, &c.rotations[c.index(f, 0)],
                             &c.translations[c.index(f, 0)], pos.data(),
                             nullptr);
      EXPECT_LT((pos[0] / 93.0 - r.track.at(f, 0)).norm(), 1e-9);
      for (int p = 1; p < kNumBodyParts; ++p) {
        const int q = PartIndex(*BodyPartParent(PartAt(p)));
        mean_deg[p] +=
            AngleDeg(pos[p] - pos[q], r.track.at(f, p) - r.track.at(f, q)) /
            c.num_frames;
      }
    }
    for (int p = 1; p < kNumBodyParts; ++p) {
      const BodyPart parent = *BodyPartParent(PartAt(p));
      const bool shared =
          parent == BodyPart::kPelvis || parent == BodyPart::kSpineUpper;
      EXPECT_LT(mean_deg[p], shared ? 10.0 : 1e-3) << BodyPartName(PartAt(p));
    }
  }
}

// Written as BVH and read back, the export maps completely with full
// confidence, and the features the model reads from it match the take's:
// measured, mean over frames and bones, worst shared file: 1.01 deg; pelvis
// height within 0.02 leg lengths once the toe tips stand on the ground.
TEST(CanonicalMotionTest, TheExportRoundTripsAndGivesTheSameFeatures) {
  for (const std::string& path : Files()) {
    SCOPED_TRACE(path);
    const Retargeted r = Retarget(path);
    const std::string out =
        testing::WriteTempFile("canonical.bvh", WriteBvh(r.canonical));
    Result<Motion> back = ReadBvhFile(out);
    ASSERT_TRUE(back.ok()) << back.status().message();
    Result<SkeletonMapping> map = MapSkeleton(*back);
    ASSERT_TRUE(map.ok()) << map.status().message();
    EXPECT_GE(map->confidence, 0.95);
    EXPECT_NEAR(map->units_to_m, 0.01, 1e-9);  // centimetres
    Result<PreparedTake> a = PrepareMotion(r.canonical, 30);
    Result<Motion> original = ReadBvhFile(path);
    ASSERT_TRUE(original.ok());
    Result<PreparedTake> b = PrepareMotion(*original, 30);
    Result<PreparedTake> c = PrepareMotion(*back, 30);
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    ASSERT_EQ(a->num_frames, b->num_frames);
    ASSERT_EQ(c->num_frames, b->num_frames);
    double mean_deg = 0, height = 0;
    for (int f = 0; f < b->num_frames; ++f) {
      for (int bone = 0; bone < kNumBones; ++bone) {
        const float* x = b->row(f) + kFeatureBones + 3 * bone;
        const float* y = c->row(f) + kFeatureBones + 3 * bone;
        mean_deg += AngleDeg({x[0], x[1], x[2]}, {y[0], y[1], y[2]}) /
                    (b->num_frames * kNumBones);
      }
      height +=
          std::abs(b->row(f)[kFeatureHeight] - c->row(f)[kFeatureHeight]) /
          b->num_frames;
    }
    EXPECT_LT(mean_deg, 2.5);
    EXPECT_LT(height, 0.02);  // leg lengths
  }
}

}  // namespace
}  // namespace mocapdb
