#include "engine/motion/bvh_writer.h"

#include <gtest/gtest.h>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "tests/motion/motion_compare.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::AllSharedBvhFiles;
using ::mocapdb::testing::CompareMotions;
using ::mocapdb::testing::ExpectSameSkeleton;

TEST(BvhWriterTest, EverySharedFileRoundTrips) {
  for (const std::string& path : AllSharedBvhFiles()) {
    Result<Motion> m = ReadBvhFile(path);
    ASSERT_TRUE(m.ok()) << m.status().message();
    const std::string text = WriteBvh(*m);
    Result<Motion> back = ParseBvh(text, path + " (rewritten)");
    ASSERT_TRUE(back.ok()) << back.status().message();
    ExpectSameSkeleton(m->skeleton, back->skeleton, 1e-5);
    for (int j = 0; j < m->num_joints(); ++j) {
      ASSERT_EQ(m->skeleton.joints[j].channels,
                back->skeleton.joints[j].channels)
          << path << " joint " << j;
    }
    EXPECT_EQ(back->num_frames, m->num_frames) << path;
    EXPECT_EQ(back->fps, m->fps) << path;
    const auto diff = CompareMotions(*m, *back);
    EXPECT_LE(diff.max_angle_deg, 1e-4) << path;
    EXPECT_LE(diff.max_translation, 1e-5) << path;
  }
}

TEST(BvhWriterTest, ForcedEulerOrderRoundTrips) {
  const std::string path = ::mocapdb::testing::CmuFiles().at(1);
  Result<Motion> m = ReadBvhFile(path);
  ASSERT_TRUE(m.ok()) << m.status().message();
  for (EulerOrder order : kAllEulerOrders) {
    BvhWriteOptions opts;
    opts.euler_order = order;
    Result<Motion> back = ParseBvh(WriteBvh(*m, opts), "forced.bvh");
    ASSERT_TRUE(back.ok()) << back.status().message();
    for (const Joint& j : back->skeleton.joints) {
      ASSERT_EQ(j.rotation_order, order);
      ASSERT_EQ(j.num_rotation_channels(), 3);
    }
    const auto diff = CompareMotions(*m, *back);
    EXPECT_LE(diff.max_angle_deg, 1e-4) << EulerOrderName(order);
    EXPECT_LE(diff.max_translation, 1e-5);
  }
}

constexpr const char* kHinge =
    "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation Yrotation "
    "Zrotation\n  JOINT Knee\n  {\n    OFFSET 0 -4.5 0\n    CHANNELS 1 "
    "Zrotation\n    End Site\n    {\n      OFFSET 0 -1 0\n    }\n  }\n}\n"
    "MOTION\nFrames: 2\nFrame Time: 0.04\n0 0 0 -0.0000001 \n10 20 30 45.5\n";

TEST(BvhWriterTest, WritesCompactExactText) {
  Result<Motion> m = ParseBvh(kHinge, "hinge.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(WriteBvh(*m),
            "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Xrotation "
            "Yrotation Zrotation\n\tJOINT Knee\n\t{\n\t\tOFFSET 0 -4.5 0\n"
            "\t\tCHANNELS 1 Zrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 -1 "
            "0\n\t\t}\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n"
            "0 0 0 0\n10 20 30 45.5\n");
}

TEST(BvhWriterTest, AddsChannelsForMotionTheLayoutCannotHold) {
  Result<Motion> m = ParseBvh(kHinge, "hinge.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  // Moving the root and bending the hinge about X need channels it lacks.
  Motion moved =
      TransformWorld(*m, AxisQuaternion(1, 0.3), Eigen::Vector3d(100, 0, -50));
  moved.rotation(1, 1) = AxisQuaternion(0, 0.2) * moved.rotation(1, 1);
  Result<Motion> back = ParseBvh(WriteBvh(moved), "moved.bvh");
  ASSERT_TRUE(back.ok()) << back.status().message();
  EXPECT_EQ(back->skeleton.joints[0].num_position_channels(), 3);
  EXPECT_EQ(back->skeleton.joints[1].num_rotation_channels(), 3);
  const auto diff = ::mocapdb::testing::CompareMotions(moved, *back);
  EXPECT_LE(diff.max_angle_deg, 1e-4);
  EXPECT_LE(diff.max_translation, 1e-5);
}

// Found by the fuzzer: huge values overflowed the number buffer. Values
// past value_bounds.h are written whole, and refused when read back.
TEST(BvhWriterTest, HugeAndTinyValuesAreWrittenWhole) {
  std::string text = kHinge;
  text.replace(text.find("10 20 30 45.5"), 13, "1e5 -1e-300 -9e4 45.5");
  Result<Motion> m = ParseBvh(text, "huge.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  m->translation(1, 0) = Eigen::Vector3d(1e300, -1e-300, 1.7e308);
  const std::string written = WriteBvh(*m);
  EXPECT_EQ(written.find('\0'), std::string::npos);
  // Fixed notation: 1.7e308 is written as its 309 digits.
  EXPECT_NE(written.find(" 1699999999999999938830795788659981743"),
            std::string::npos)
      << written;
  Result<Motion> back = ParseBvh(written, "rewritten.bvh");
  ASSERT_FALSE(back.ok());
  EXPECT_NE(back.status().message().find(
                "in frame 2 (Xposition of joint 'Hips') is past the bound of "
                "1e7 units"),
            std::string::npos)
      << back.status().message();
  m->translation(1, 0) = Eigen::Vector3d(9.5e6, -1e-300, -1e7);
  back = ParseBvh(WriteBvh(*m), "rewritten.bvh");
  ASSERT_TRUE(back.ok()) << back.status().message();
  EXPECT_EQ(back->translation(1, 0).x(), 9.5e6);
  EXPECT_NEAR(back->translation(1, 0).y(), 0, 1e-12);  // fixed notation
  EXPECT_EQ(back->translation(1, 0).z(), -1e7);
}

TEST(BvhWriterTest, WriteFileReportsUnwritablePath) {
  Result<Motion> m = ParseBvh(kHinge, "hinge.bvh");
  ASSERT_TRUE(m.ok());
  const Status s = WriteBvhFile(*m, "/nonexistent/dir/out.bvh");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kIoError);
  EXPECT_NE(s.message().find("/nonexistent/dir/out.bvh: cannot write"),
            std::string::npos);
}

}  // namespace
}  // namespace mocapdb
