#include "engine/eval/metrics.h"

#include <gtest/gtest.h>

#include "engine/motion/bvh_reader.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

GlobalPositions Constant(int frames, int points, const Eigen::Vector3d& p) {
  GlobalPositions g;
  g.num_frames = frames;
  g.points_per_frame = points;
  g.xyz.assign(static_cast<std::size_t>(frames) * points, p);
  return g;
}

TEST(MetricsTest, AdeAndMpjpeOnKnownOffsets) {
  const GlobalPositions truth = Constant(10, 4, Eigen::Vector3d::Zero());
  // Every joint off by a 3-4-5 triangle: MPJPE 5, ADE 5 * sqrt(4) = 10.
  const GlobalPositions recon = Constant(10, 4, Eigen::Vector3d(3, 4, 0));
  EXPECT_DOUBLE_EQ(MeanPerJointPositionError(truth, recon, 4), 5.0);
  EXPECT_DOUBLE_EQ(AverageDisplacementError(truth, recon, 4), 10.0);
  // One joint off by 8 in half the frames: MPJPE = 8 * 5 / 40, ADE = 8 * 5
  // / 10.
  GlobalPositions partial = truth;
  for (int f = 0; f < 5; ++f) partial.xyz[f * 4 + 2] = Eigen::Vector3d(0, 0, 8);
  EXPECT_DOUBLE_EQ(MeanPerJointPositionError(truth, partial, 4), 1.0);
  EXPECT_DOUBLE_EQ(AverageDisplacementError(truth, partial, 4), 4.0);
  EXPECT_DOUBLE_EQ(MeanPerJointPositionError(truth, truth, 4), 0.0);
}

TEST(MetricsTest, KlOfIdenticalHistogramsIsZeroAndOfKnownOnesMatches) {
  const std::vector<double> v = {0.1, 0.2, 0.2, 0.7, 0.9, 0.95};
  const Histogram h = MakeHistogram(v, 0, 1, 200);
  EXPECT_NEAR(KlDivergence(h, h), 0.0, 1e-15);
  // Two bins: P = (3/4, 1/4), Q = (1/4, 3/4) -> KL = 0.5 * ln 3.
  const Histogram p = MakeHistogram({0.1, 0.2, 0.3, 0.8}, 0, 1, 2);
  const Histogram q = MakeHistogram({0.1, 0.6, 0.7, 0.8}, 0, 1, 2);
  EXPECT_NEAR(KlDivergence(p, q, 0.0), 0.5 * std::log(3.0), 1e-12);
  EXPECT_GT(KlDivergence(p, q), 0.0);
  // Empty bins in Q stay finite thanks to the smoothing.
  const Histogram empty_q = MakeHistogram({0.9, 0.9}, 0, 1, 2);
  EXPECT_TRUE(std::isfinite(KlDivergence(p, empty_q)));
}

TEST(MetricsTest, HistogramClampsOutOfRangeValues) {
  const Histogram h = MakeHistogram({-5, 0.5, 1.0, 7}, 0, 1, 4);
  EXPECT_EQ(h.counts, (std::vector<double>{1, 0, 1, 2}));
}

TEST(MetricsTest, SpeedsOfUniformMotion) {
  GlobalPositions g = Constant(5, 1, Eigen::Vector3d::Zero());
  for (int f = 0; f < 5; ++f)
    g.xyz[f] = Eigen::Vector3d(2.0 * f, 0, 0);  // 2 units/frame
  const auto speeds = JointSpeeds(g, {0}, 30);
  ASSERT_EQ(speeds.size(), 4u);
  for (double s : speeds) EXPECT_DOUBLE_EQ(s, 60.0);
  std::vector<Eigen::Quaterniond> rot;
  for (int f = 0; f < 4; ++f) rot.push_back(AxisQuaternion(1, 0.1 * f));
  for (double s : AngularSpeeds(rot, 1, {0}, 30)) EXPECT_NEAR(s, 3.0, 1e-9);
}

TEST(MetricsTest, SpacingStatsQuartiles) {
  const SpacingStats s = ComputeSpacingStats({4, 1, 3, 2, 5});
  EXPECT_EQ(s.count, 5u);
  EXPECT_DOUBLE_EQ(s.min, 1);
  EXPECT_DOUBLE_EQ(s.q1, 2);
  EXPECT_DOUBLE_EQ(s.median, 3);
  EXPECT_DOUBLE_EQ(s.q3, 4);
  EXPECT_DOUBLE_EQ(s.max, 5);
  const float times[] = {0.0f, 0.25f, 0.5f, 1.0f};
  const auto gaps = KeyframeGapsInFrames(times, 4, 121);
  EXPECT_EQ(gaps, (std::vector<double>{30, 30, 60}));
}

TEST(MetricsTest, ExtremityJointsByNameOnBothSkeletons) {
  auto names = [](const std::string& path) {
    Result<Motion> m = ReadBvhFile(path);
    EXPECT_TRUE(m.ok());
    std::vector<std::string> out;
    for (int j : FindExtremityJoints(m->skeleton))
      out.push_back(m->skeleton.joints[j].name);
    return out;
  };
  EXPECT_EQ(names(::mocapdb::testing::BandaiFiles().at(0)),
            (std::vector<std::string>{"LowerArm_L", "Hand_L", "LowerArm_R",
                                      "Hand_R", "LowerLeg_L", "Foot_L",
                                      "LowerLeg_R", "Foot_R"}));
  EXPECT_EQ(names(::mocapdb::testing::CmuFiles().at(0)),
            (std::vector<std::string>{"LeftKnee", "LeftAnkle", "RightKnee",
                                      "RightAnkle", "LeftElbow", "lhand",
                                      "RightElbow", "rhand"}));
}

}  // namespace
}  // namespace mocapdb
