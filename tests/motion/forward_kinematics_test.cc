#include "engine/motion/forward_kinematics.h"

#include <gtest/gtest.h>

#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

TEST(ForwardKinematicsTest, HandComputedChain) {
  // Root at (1, 2, 3) turned 90 deg about Z; child 10 units along X; its
  // child 5 units along X with the elbow turned 90 deg about Z.
  constexpr const char* kChain =
      "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition "
      "Zposition Zrotation Xrotation Yrotation\nJOINT b\n{\nOFFSET 10 0 0\n"
      "CHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 5 0 0\n}"
      "\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3 90 0 0 90 0 0\n";
  Result<Motion> m = ParseBvh(kChain, "chain.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  std::vector<Eigen::Quaterniond> rotations;
  const GlobalPositions gp = ComputeGlobalPositions(*m, true, &rotations);
  ASSERT_EQ(gp.points_per_frame, 3);
  EXPECT_LT((gp.at(0, 0) - Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);
  // a's X axis points along world +Y, so b is 10 up in Y.
  EXPECT_LT((gp.at(0, 1) - Eigen::Vector3d(1, 12, 3)).norm(), 1e-12);
  // b is turned another 90: its X axis points along world -X.
  EXPECT_LT((gp.at(0, 2) - Eigen::Vector3d(-4, 12, 3)).norm(), 1e-12);
  EXPECT_LT(QuaternionAngleBetween(rotations[1], AxisQuaternion(2, kPi)),
            1e-12);
}

// |P_child - P_parent| must equal the offset length on every frame. Joints
// whose translation is animated world motion (the root, and the hips under a
// dummy root as in Bandai) have no fixed bone length and are skipped.
TEST(ForwardKinematicsTest, BoneLengthsEqualOffsetsOnEveryFrame) {
  long long checked = 0;
  for (const std::string& path : ::mocapdb::testing::AllSharedBvhFiles()) {
    Result<Motion> m = ReadBvhFile(path);
    ASSERT_TRUE(m.ok()) << m.status().message();
    const Skeleton& s = m->skeleton;
    const int ref = FindReferenceJoint(s);
    const GlobalPositions gp = ComputeGlobalPositions(*m, true);
    double worst = 0;
    std::string worst_joint;
    for (int f = 0; f < m->num_frames; ++f) {
      for (int j = 1; j < s.num_joints(); ++j) {
        if (j == ref && s.joints[j].num_position_channels() > 0) continue;
        const double want = s.joints[j].offset.norm();
        const double got = (gp.at(f, j) - gp.at(f, s.joints[j].parent)).norm();
        const double rel = std::abs(got - want) / std::max(want, 1e-3);
        if (rel > worst) {
          worst = rel;
          worst_joint = s.joints[j].name;
        }
        ++checked;
      }
      for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
        const EndSite& site = s.end_sites[e];
        const double got = (gp.at(f, s.num_joints() + static_cast<int>(e)) -
                            gp.at(f, site.parent))
                               .norm();
        ASSERT_NEAR(got, site.offset.norm(), 1e-9 + 1e-9 * got);
      }
    }
    EXPECT_LE(worst, 1e-3) << path << ": joint " << worst_joint;
  }
  EXPECT_GT(checked, 600000);
}

}  // namespace
}  // namespace mocapdb
