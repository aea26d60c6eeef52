#include "engine/eval/references.h"

#include <gtest/gtest.h>

#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

// The DP searches every placement on whole frames, uniform included, so it
// can never be worse; and with as many key-frames as frames it is exact.
TEST(ReferencesTest, OptimalPlacementIsNeverWorseThanUniform) {
  const auto files = ::mocapdb::testing::BandaiFiles();
  int windows = 0;
  for (std::size_t i = 0; i < files.size() && windows < 4; i += 40) {
    Result<Motion> m = ReadBvhFile(files[i]);
    ASSERT_TRUE(m.ok());
    FeatureLayout l;
    l.num_joints = m->num_joints();
    l.reference_joint = FindReferenceJoint(m->skeleton);
    l.up = DetectUpAxis(*m).up;
    const PreparedTake take = PrepareTake(*m, l);
    const int t = 40, kf = 6;  // 1.3 s at 30 fps keeps the O(T^3) DP quick
    std::vector<float> w(static_cast<std::size_t>(t) * l.dim());
    ExtractWindow(take, 0, t, w.data());
    const KeyframePlacement uniform =
        UniformPlacement(m->skeleton, l, w.data(), t, kf);
    const KeyframePlacement best =
        OptimalPlacement(m->skeleton, l, w.data(), t, kf);
    ASSERT_EQ(best.frames.size(), static_cast<std::size_t>(kf));
    EXPECT_EQ(best.frames.front(), 0);
    EXPECT_EQ(best.frames.back(), t - 1);
    EXPECT_TRUE(std::is_sorted(best.frames.begin(), best.frames.end()));
    EXPECT_LE(best.mpjpe, uniform.mpjpe + 1e-9) << files[i];
    EXPECT_GT(uniform.mpjpe, 0.0);
    std::printf("%s: uniform %.3f cm, DP %.3f cm\n", files[i].c_str(),
                uniform.mpjpe, best.mpjpe);
    const KeyframePlacement all =
        OptimalPlacement(m->skeleton, l, w.data(), t, t);
    EXPECT_EQ(all.mpjpe, 0.0);
    ++windows;
  }
  EXPECT_EQ(windows, 4);
}

}  // namespace
}  // namespace mocapdb
