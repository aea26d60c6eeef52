#include "engine/model/features.h"

#include <gtest/gtest.h>

#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

FeatureLayout LayoutFor(const Motion& m) {
  FeatureLayout l;
  l.num_joints = m.num_joints();
  l.reference_joint = FindReferenceJoint(m.skeleton);
  l.up = DetectUpAxis(m).up;
  return l;
}

// The fast path (prepared take + per-window canonical frame) must equal
// canonicalising the window as a Motion and reading its 6D rotations.
TEST(FeaturesTest, ExtractWindowEqualsCanonicalizedMotion) {
  for (const std::string& path : {::mocapdb::testing::BandaiFiles().at(7),
                                  ::mocapdb::testing::CmuFiles().at(0)}) {
    Result<Motion> raw = ReadBvhFile(path);
    ASSERT_TRUE(raw.ok());
    Result<Motion> m = Resample(*raw, 30);
    ASSERT_TRUE(m.ok());
    const FeatureLayout layout = LayoutFor(*m);
    const PreparedTake take = PrepareTake(*m, layout);
    const int t = 60;
    for (int start : WindowStarts(m->num_frames, t, 17)) {
      std::vector<float> fast(static_cast<std::size_t>(t) * layout.dim());
      ExtractWindow(take, start, t, fast.data());
      const Motion window = Canonicalize(*TrimFrames(*m, start, start + t),
                                         layout.up, layout.reference_joint);
      const GlobalPositions gp = ComputeGlobalPositions(window);
      for (int f = 0; f < t; ++f) {
        const float* row = &fast[static_cast<std::size_t>(f) * layout.dim()];
        for (int j = 0; j < layout.num_joints; ++j) {
          const Eigen::Matrix3d r = window.rotation(f, j).toRotationMatrix();
          for (int k = 0; k < 3; ++k) {
            ASSERT_NEAR(row[6 * j + k], r(k, 0), 1e-5) << path << " " << start;
            ASSERT_NEAR(row[6 * j + 3 + k], r(k, 1), 1e-5);
          }
        }
        const Eigen::Vector3d p = gp.at(f, layout.reference_joint);
        for (int k = 0; k < 3; ++k) {
          ASSERT_NEAR(row[layout.position_offset() + k], p[k],
                      1e-4 * (1 + std::abs(p[k])));
        }
      }
    }
  }
}

// Features invert back to the same joint positions (float precision).
TEST(FeaturesTest, MotionFromFeaturesReproducesPositions) {
  for (const std::string& path : {::mocapdb::testing::BandaiFiles().at(33),
                                  ::mocapdb::testing::CmuFiles().at(1)}) {
    Result<Motion> raw = ReadBvhFile(path);
    ASSERT_TRUE(raw.ok());
    const Motion m = *Resample(*raw, 30);
    const FeatureLayout layout = LayoutFor(m);
    const PreparedTake take = PrepareTake(m, layout);
    const int t = 90;
    std::vector<float> feats(static_cast<std::size_t>(t) * layout.dim());
    ExtractWindow(take, 10, t, feats.data());
    const Motion back =
        MotionFromFeatures(m.skeleton, layout, m.fps, feats.data(), t);
    const Motion want = Canonicalize(*TrimFrames(m, 10, 10 + t), layout.up,
                                     layout.reference_joint);
    const GlobalPositions a = ComputeGlobalPositions(want);
    const GlobalPositions b = ComputeGlobalPositions(back);
    double worst = 0;
    for (int f = 0; f < t; ++f) {
      // A dummy root above the reference joint (Bandai) is placed at the
      // origin by design; every joint that moves the body must match.
      for (int j = layout.reference_joint == 0 ? 0 : 1; j < layout.num_joints;
           ++j) {
        worst = std::max(worst, (a.at(f, j) - b.at(f, j)).norm());
      }
    }
    // Float features; Bandai's per-frame joint translations (~1e-5 from the
    // offsets) are replaced by the offsets.
    EXPECT_LT(worst, 2e-3) << path;
    EXPECT_GT(m.num_joints(), 20);
  }
}

TEST(FeaturesTest, WindowStartsCoverTheTake) {
  EXPECT_EQ(WindowStarts(100, 120, 15), std::vector<int>{});
  EXPECT_EQ(WindowStarts(120, 120, 15), std::vector<int>{0});
  EXPECT_EQ(WindowStarts(150, 120, 15), (std::vector<int>{0, 15, 30}));
  EXPECT_EQ(WindowStarts(151, 120, 15), (std::vector<int>{0, 15, 30, 31}));
}

TEST(FeaturesTest, SkeletonSignatureTellsSkeletonsApart) {
  Result<Motion> a = ReadBvhFile(::mocapdb::testing::BandaiFiles().at(0));
  Result<Motion> b = ReadBvhFile(::mocapdb::testing::BandaiFiles().at(1));
  Result<Motion> c = ReadBvhFile(::mocapdb::testing::CmuFiles().at(0));
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_EQ(SkeletonSignature(a->skeleton), SkeletonSignature(b->skeleton));
  EXPECT_NE(SkeletonSignature(a->skeleton), SkeletonSignature(c->skeleton));
  EXPECT_EQ(SkeletonSignature(a->skeleton).rfind("J:22:", 0), 0u);
}

TEST(FeaturesTest, StatsFloorConstantChannels) {
  const std::vector<float> x = {1, 5, 3, 5, 5, 5};  // 3 rows x 2 channels
  const FeatureStats s = ComputeFeatureStats(x.data(), 3, 2);
  EXPECT_NEAR(s.mean[0], 3.0, 1e-6);
  EXPECT_NEAR(s.std[0], std::sqrt(8.0 / 3.0), 1e-5);
  EXPECT_EQ(s.mean[1], 5.0f);
  EXPECT_EQ(s.std[1], 1e-3f);
}

}  // namespace
}  // namespace mocapdb
