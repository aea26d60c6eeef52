#include "engine/eval/references.h"

#include <gtest/gtest.h>

#include "engine/motion/bvh_reader.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

// The DP searches every placement on whole frames, uniform included, so it
// can never be worse; with as many key-frames as frames it is exact.
TEST(ReferencesTest, OptimalPlacementIsNeverWorseThanUniform) {
  const auto files = ::mocapdb::testing::BandaiFiles();
  int windows = 0;
  for (std::size_t i = 0; i < files.size() && windows < 4; i += 40) {
    Result<Motion> raw = ReadBvhFile(files[i]);
    ASSERT_TRUE(raw.ok());
    Result<PreparedTake> take = PrepareMotion(*raw, 30);
    ASSERT_TRUE(take.ok()) << take.status().message();
    const int t = 40, kf = 6;  // 1.3 s at 30 fps keeps the DP quick
    const std::vector<Eigen::Vector3d> truth = WindowTruth(*take, 0, t);
    std::vector<float> rows(t * kFeatureDim);
    ExtractWindow(*take, 0, t, rows.data());
    const TrueWindow w{rows.data(), t, 30, take->bone_lengths, truth.data()};
    const KeyframePlacement uniform = UniformPlacement(w, kf);
    const KeyframePlacement best = OptimalPlacement(w, kf);
    ASSERT_EQ(best.frames.size(), static_cast<std::size_t>(kf));
    EXPECT_EQ(best.frames.front(), 0);
    EXPECT_EQ(best.frames.back(), t - 1);
    EXPECT_TRUE(std::is_sorted(best.frames.begin(), best.frames.end()));
    EXPECT_LE(best.objective, uniform.objective + 1e-9) << files[i];
    EXPECT_LE(best.mpjpe, uniform.mpjpe + 1e-9) << files[i];
    EXPECT_GT(uniform.mpjpe, 0.0);
    std::printf("%s: uniform %.4f, DP %.4f leg lengths\n", files[i].c_str(),
                uniform.mpjpe, best.mpjpe);
    const KeyframePlacement all = OptimalPlacement(w, t);
    EXPECT_EQ(all.objective, 0.0);
    // Every frame a key: only the bone-length spread is left (Bandai:
    // position channels on every joint; measured under 0.004).
    EXPECT_LT(all.mpjpe, 0.01);
    ++windows;
  }
  EXPECT_EQ(windows, 4);
}

}  // namespace
}  // namespace mocapdb
