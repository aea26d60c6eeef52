#include "engine/model/features.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <array>
#include <cstdio>
#include <random>

#include "engine/eval/metrics.h"
#include "engine/model/interpolation.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "indexer/synth.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

PreparedTake Prepare(const std::string& path) {
  Result<Motion> raw = ReadBvhFile(path);
  EXPECT_TRUE(raw.ok()) << raw.status().message();
  Result<PreparedTake> p = PrepareMotion(*raw, 30);
  EXPECT_TRUE(p.ok()) << p.status().message();
  return p.ok() ? std::move(*p) : PreparedTake();
}

double MaxError(const std::vector<Eigen::Vector3d>& a,
                const std::vector<Eigen::Vector3d>& b) {
  double worst = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    worst = std::max(worst, (a[i] - b[i]).norm());
  return worst;
}

TEST(WindowSpecTest, ClassesKeyframesAndFits) {
  WindowSpec w;  // 4 s at 30 fps, 4 kf/s, shortest 0.5 s
  EXPECT_EQ(w.frames(), 120);
  EXPECT_EQ(w.keyframes(), 16);
  EXPECT_EQ(w.min_frames(), 15);
  EXPECT_EQ(w.ClassFrames(), (std::vector<int>{120, 60, 30, 15}));
  EXPECT_EQ(w.KeyframesFor(120), 16);
  EXPECT_EQ(w.KeyframesFor(60), 8);
  EXPECT_EQ(w.KeyframesFor(30), 4);
  EXPECT_EQ(w.KeyframesFor(15), 2);
  EXPECT_EQ(w.KeyframesFor(3), 2);
  EXPECT_EQ(w.ClassFor(119), 60);
  EXPECT_EQ(w.ClassFor(240), 120);
  EXPECT_EQ(w.ClassFor(20), 15);
  EXPECT_EQ(w.ClassFor(14), 0);
}

// Window rows hold what the header says: unit bone directions, a height,
// and a trajectory from the window's start; they rebuild the true part
// positions.
TEST(FeaturesTest, WindowRowsRebuildTheTake) {
  for (const std::string& path : {::mocapdb::testing::BandaiFiles().at(100),
                                  ::mocapdb::testing::CmuFiles().at(0)}) {
    const PreparedTake take = Prepare(path);
    ASSERT_GT(take.num_frames, 120) << path;
    const int t = 120;
    std::vector<float> rows(t * kFeatureDim);
    for (int start : WindowStarts(take.num_frames, t, 37)) {
      ExtractWindow(take, start, t, rows.data());
      EXPECT_EQ(rows[kFeatureGround], 0.0f);
      EXPECT_EQ(rows[kFeatureGround + 1], 0.0f);
      EXPECT_EQ(rows[kFeatureHeading], 0.0f);
      for (int f = 0; f < t; f += 13) {
        for (int b = 0; b < kNumBones; ++b) {
          const float* d =
              rows.data() + f * kFeatureDim + kFeatureBones + 3 * b;
          ASSERT_NEAR(Eigen::Vector3f(d[0], d[1], d[2]).norm(), 1.0f, 1e-5f);
        }
      }
      std::vector<Eigen::Vector3d> rebuilt(t * kNumBodyParts);
      PositionsFromFeatures(rows.data(), t, take.fps, take.bone_lengths,
                            rebuilt.data());
      const std::vector<Eigen::Vector3d> truth = WindowTruth(take, start, t);
      // The pelvis is exact (float rows: 1e-5 leg lengths); other parts
      // differ by how much their segment's length varies over the take
      // (the hips-to-shoulders line stretches as the spine bends: measured
      // 0.045 leg lengths at most on CMU 131_01, 0.004 on Bandai).
      for (int f = 0; f < t; ++f) {
        ASSERT_LT(
            (rebuilt[f * kNumBodyParts] - truth[f * kNumBodyParts]).norm(),
            1e-4)
            << path << " frame " << start + f;
      }
      EXPECT_LT(MaxError(rebuilt, truth), 0.07) << path << " " << start;
    }
  }
}

// Nothing in a window depends on where in the world the take is: turning
// and moving the whole take leaves every window row as it was.
TEST(FeaturesTest, WindowsIgnoreWorldHeadingAndPosition) {
  const std::string path = ::mocapdb::testing::BandaiFiles().at(3);
  Result<Motion> raw = ReadBvhFile(path);
  ASSERT_TRUE(raw.ok());
  const Motion moved = TransformWorld(
      *raw,
      Eigen::Quaterniond(Eigen::AngleAxisd(2.1, Eigen::Vector3d::UnitY())),
      Eigen::Vector3d(350, 0, -120));
  Result<SkeletonMapping> mapping = MapSkeleton(*raw);
  ASSERT_TRUE(mapping.ok());
  Result<PreparedTake> a = PrepareMotion(*raw, 30, &*mapping);
  Result<PreparedTake> b = PrepareMotion(moved, 30, &*mapping);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->num_frames, b->num_frames);
  const int t = std::min(60, a->num_frames);
  std::vector<float> wa(t * kFeatureDim), wb(t * kFeatureDim);
  for (int start : WindowStarts(a->num_frames, t, 11)) {
    ExtractWindow(*a, start, t, wa.data());
    ExtractWindow(*b, start, t, wb.data());
    for (std::size_t i = 0; i < wa.size(); ++i)
      ASSERT_NEAR(wa[i], wb[i], 2e-4) << "channel " << i % kFeatureDim;
  }
}

// Mirroring a prepared take (rows and heading track) and then cutting a
// window gives the mirrored window: the query's --mirror relies on it.
TEST(FeaturesTest, MirroringATakeCommutesWithCuttingAWindow) {
  const PreparedTake take = Prepare(::mocapdb::testing::BandaiFiles().at(5));
  PreparedTake mirrored = take;
  MirrorPreparedTake(&mirrored);
  std::vector<float> cut_then_mirror(60 * kFeatureDim),
      mirror_then_cut(60 * kFeatureDim);
  ExtractWindow(take, 20, 60, cut_then_mirror.data());
  MirrorFeatureRows(cut_then_mirror.data(), 60);
  ExtractWindow(mirrored, 20, 60, mirror_then_cut.data());
  for (std::size_t i = 0; i < cut_then_mirror.size(); ++i)
    ASSERT_NEAR(mirror_then_cut[i], cut_then_mirror[i], 1e-4) << i;
}

// Mirroring rows twice is the identity; once, it swaps the sides.
TEST(FeaturesTest, MirrorSwapsSidesAndIsAnInvolution) {
  const PreparedTake take = Prepare(::mocapdb::testing::BandaiFiles().at(5));
  std::vector<float> rows(30 * kFeatureDim);
  ExtractWindow(take, 10, 30, rows.data());
  std::vector<float> once = rows;
  MirrorFeatureRows(once.data(), 30);
  std::vector<float> twice = once;
  MirrorFeatureRows(twice.data(), 30);
  EXPECT_EQ(twice, rows);
  const int hand_l = PartIndex(BodyPart::kHandL) - 1;
  const int hand_r = PartIndex(BodyPart::kHandR) - 1;
  for (int k = 0; k < 3; ++k) {
    const float sign = k == 0 ? -1.0f : 1.0f;
    EXPECT_FLOAT_EQ(once[kFeatureBones + 3 * hand_l + k],
                    sign * rows[kFeatureBones + 3 * hand_r + k]);
  }
  const int f = 29 * kFeatureDim;  // the last frame has moved and turned
  EXPECT_FLOAT_EQ(once[f + kFeatureHeading], -rows[f + kFeatureHeading]);
  EXPECT_FLOAT_EQ(once[f + kFeatureGround], -rows[f + kFeatureGround]);
  EXPECT_FLOAT_EQ(once[f + kFeatureGround + 1], rows[f + kFeatureGround + 1]);
}

// The Eigen interpolator returns the key rows at the key times and unit
// directions between them.
TEST(InterpolationTest, KeysAreHitExactlyAndDirectionsStayUnit) {
  const PreparedTake take = Prepare(::mocapdb::testing::BandaiFiles().at(9));
  const int t = 60, kf = 5;
  const std::vector<int> at = {0, 10, 31, 40, 59};
  std::vector<float> window(t * kFeatureDim);
  ExtractWindow(take, 0, t, window.data());
  std::vector<float> keys(kf * kFeatureDim), times(kf), out(t * kFeatureDim);
  for (int i = 0; i < kf; ++i) {
    std::copy_n(window.data() + at[i] * kFeatureDim, kFeatureDim,
                keys.data() + i * kFeatureDim);
    times[i] = static_cast<float>(at[i]) / (t - 1);
  }
  InterpolateKeyframes(keys.data(), times.data(), kf, t, out.data());
  for (int i = 0; i < kf; ++i) {
    for (int c = 0; c < kFeatureDim; ++c)
      ASSERT_NEAR(out[at[i] * kFeatureDim + c], keys[i * kFeatureDim + c],
                  1e-5);
  }
  for (int f = 0; f < t; ++f) {
    for (int b = 0; b < kNumBones; ++b) {
      const float* d = out.data() + f * kFeatureDim + kFeatureBones + 3 * b;
      ASSERT_NEAR(Eigen::Vector3f(d[0], d[1], d[2]).norm(), 1.0f, 1e-5f);
    }
  }
}

// The same synth motion on every convention, mapped and prepared, gives the
// same window rows: bone directions within a few degrees, the trajectory
// within a few hundredths of a leg length. Measured (seed 11, 4 s walk, the
// largest mean over frames of any convention against the default; printed
// below): limbs 0.46 deg, spine 0.21 deg, neck and head 0.21 deg, pelvis
// height 0.045 leg lengths, ground position 0.021, heading 0.009 rad.
// Bounds: about 2x those, the height's 0.06 (the synth takes stand on their
// soles: a foot whose ankle stands higher above its sole lifts the hips, by
// up to 4 cm here; before, the generator scaled ankles and let soles sink or
// float, and the height matched to 0.0001).
TEST(FeaturesTest, EveryConventionGivesTheSameFeatures) {
  const std::vector<std::string> conventions = {
      "bandai", "cmu",     "lafan1", "pfnn",   "mixamo",    "smpl",
      "unreal", "humanik", "max",    "rokoko", "optitrack", "xsens"};
  const auto window = [](const std::string& convention) {
    Result<Motion> m = SynthesizeTake("walk", "normal", 4, 30, 11, convention);
    EXPECT_TRUE(m.ok()) << convention << ": " << m.status().message();
    Result<PreparedTake> p = PrepareMotion(*m, 30);
    EXPECT_TRUE(p.ok()) << convention << ": " << p.status().message();
    std::vector<float> rows(static_cast<std::size_t>(p->num_frames) *
                            kFeatureDim);
    ExtractWindow(*p, 0, p->num_frames, rows.data());
    return rows;
  };
  const std::vector<float> base = window("default");
  const int n = static_cast<int>(base.size() / kFeatureDim);
  double worst_limb = 0, worst_spine = 0, worst_head = 0;
  std::array<double, kFeatureBones> worst_channel{};
  for (const std::string& c : conventions) {
    const std::vector<float> other = window(c);
    ASSERT_EQ(other.size(), base.size()) << c;
    for (int b = 0; b < kNumBones; ++b) {
      double mean_deg = 0;
      for (int f = 0; f < n; ++f) {
        const float* x = &base[f * kFeatureDim + kFeatureBones + 3 * b];
        const float* y = &other[f * kFeatureDim + kFeatureBones + 3 * b];
        const double dot = std::clamp(
            static_cast<double>(x[0] * y[0] + x[1] * y[1] + x[2] * y[2]), -1.0,
            1.0);
        mean_deg += std::acos(dot) * 180 / M_PI / n;
      }
      const BodyPart part = PartAt(BoneChildPart(b));
      const bool head = part == BodyPart::kNeck || part == BodyPart::kHead;
      const bool spine = part == BodyPart::kSpineLower ||
                         part == BodyPart::kSpineMid ||
                         part == BodyPart::kSpineUpper;
      double& worst = head ? worst_head : spine ? worst_spine : worst_limb;
      worst = std::max(worst, mean_deg);
      EXPECT_LT(mean_deg, head || spine ? 3.0 : 1.0)
          << c << " " << BodyPartName(part);
    }
    for (int ch = 0; ch < kFeatureBones; ++ch) {
      double mean = 0;
      for (int f = 0; f < n; ++f)
        mean +=
            std::abs(base[f * kFeatureDim + ch] - other[f * kFeatureDim + ch]) /
            n;
      worst_channel[ch] = std::max(worst_channel[ch], mean);
      EXPECT_LT(mean, ch == kFeatureHeading  ? 0.02
                      : ch == kFeatureHeight ? 0.06
                                             : 0.05)
          << c << " trajectory channel " << ch;
    }
  }
  std::printf(
      "worst mean over frames: limbs %.2f deg, spine %.2f, neck/head %.2f; "
      "height %.4f, ground %.4f %.4f, heading %.4f\n",
      worst_limb, worst_spine, worst_head, worst_channel[kFeatureHeight],
      worst_channel[kFeatureGround], worst_channel[kFeatureGround + 1],
      worst_channel[kFeatureHeading]);
}

TEST(FeaturesTest, AnUnmappableSkeletonIsAClearError) {
  Motion m;
  m.skeleton.joints.resize(3);
  m.skeleton.joints[0].name = "a";
  m.skeleton.joints[1] = {"b", 0, Eigen::Vector3d(0, 10, 0), {}, {}};
  m.skeleton.joints[2] = {"c", 1, Eigen::Vector3d(0, 10, 0), {}, {}};
  m.Resize(40);
  Result<PreparedTake> p = PrepareMotion(m, 30);
  ASSERT_FALSE(p.ok());
  EXPECT_NE(p.status().message().find("pelvis"), std::string::npos)
      << p.status().message();
}

TEST(FeaturesTest, StatsFloorNearlyConstantChannels) {
  std::vector<float> rows(10 * kFeatureDim, 0.5f);
  for (int r = 0; r < 10; ++r) rows[r * kFeatureDim] = static_cast<float>(r);
  const FeatureStats s = ComputeFeatureStats(rows.data(), 10, kFeatureDim);
  EXPECT_NEAR(s.mean[0], 4.5f, 1e-6f);
  EXPECT_NEAR(s.std[0], std::sqrt(8.25f), 1e-5f);
  EXPECT_FLOAT_EQ(s.std[1], kStdFloor);
}

}  // namespace
}  // namespace mocapdb
