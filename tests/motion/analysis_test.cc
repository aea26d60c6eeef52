#include "engine/motion/analysis.h"

#include <gtest/gtest.h>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

Motion Scaled(Motion m, double factor) {
  for (Joint& j : m.skeleton.joints) j.offset *= factor;
  for (EndSite& e : m.skeleton.end_sites) e.offset *= factor;
  for (auto& t : m.translations) t *= factor;
  return m;
}

TEST(AnalysisTest, SharedFilesAreYUpWithKnownUnits) {
  for (const std::string& path : ::mocapdb::testing::AllSharedBvhFiles()) {
    Result<Motion> m = ReadBvhFile(path);
    ASSERT_TRUE(m.ok()) << m.status().message();
    const UpAxis up = DetectUpAxis(*m);
    EXPECT_EQ(up.axis, 1) << path;
    EXPECT_EQ(up.sign, 1) << path;
    EXPECT_GT(up.confidence, 0.5) << path;
    const UnitsGuess units = GuessUnits(*m, up);
    const bool bandai = path.find("bandai1") != std::string::npos;
    EXPECT_EQ(units.unit, bandai ? "cm" : "cmu")
        << path << " " << units.stature;
    EXPECT_EQ(m->skeleton.joints[FindReferenceJoint(m->skeleton)].name, "Hips");
  }
}

TEST(AnalysisTest, DetectsZUpAndRescaledUnits) {
  Result<Motion> m = ReadBvhFile(::mocapdb::testing::BandaiFiles().at(10));
  ASSERT_TRUE(m.ok());
  // Rotating +90 deg about X takes +Y to +Z.
  const Motion z_up =
      TransformWorld(*m, AxisQuaternion(0, kPi / 2), Eigen::Vector3d::Zero());
  const UpAxis up = DetectUpAxis(z_up);
  EXPECT_EQ(up.axis, 2);
  EXPECT_EQ(up.sign, 1);
  const Motion upside_down =
      TransformWorld(*m, AxisQuaternion(0, kPi), Eigen::Vector3d::Zero());
  EXPECT_EQ(DetectUpAxis(upside_down).sign, -1);
  EXPECT_EQ(GuessUnits(Scaled(*m, 0.01), DetectUpAxis(*m)).unit, "m");
  EXPECT_EQ(GuessUnits(Scaled(*m, 10), DetectUpAxis(*m)).unit, "mm");
  EXPECT_EQ(GuessUnits(Scaled(*m, 1 / 2.54), DetectUpAxis(*m)).unit, "in");
  EXPECT_EQ(GuessUnits(Scaled(*m, 1e-5), DetectUpAxis(*m)).unit, "unknown");
}

TEST(AnalysisTest, BoundingBoxContainsTheBody) {
  Result<Motion> m = ReadBvhFile(::mocapdb::testing::BandaiFiles().at(0));
  ASSERT_TRUE(m.ok());
  const BoundingBox box = ComputeBoundingBox(*m);
  const Eigen::Vector3d size = box.max - box.min;
  // A person about 1.4-1.9 m tall, in cm, standing on y = 0.
  EXPECT_GT(size.y(), 130);
  EXPECT_LT(size.y(), 200);
  EXPECT_NEAR(box.min.y(), 0, 5);
}

}  // namespace
}  // namespace mocapdb
