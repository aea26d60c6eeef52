// mocapdb's own glTF reader (engine/io/motion_file.h) reads mocapdb's .glb
// exports back: the same joint names, frame count and duration, and every
// joint's world position at every frame within 1 mm of the exported
// motion's (glTF metres, Y up). Key-frame exports are read at the rate
// their keys imply and must match glTF's LINEAR interpolation of the keys.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "engine/io/gltf_writer.h"
#include "engine/io/motion_file.h"
#include "engine/model/canonical_motion.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map.h"
#include "tests/io/glb_pose.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::BandaiFiles;
using ::mocapdb::testing::CmuFiles;
using ::mocapdb::testing::GlbTake;
using ::mocapdb::testing::LoadGlb;

Motion ReadBvhOrDie(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion{};
}

std::string TempDir() {
  const std::string d =
      ::testing::TempDir() + "/gltf_roundtrip_" + std::to_string(getpid());
  std::filesystem::create_directories(d);
  return d;
}

// Writes `m`, reads it back with ReadMotionFile, and returns the largest
// world position error (metres) against `expect(frame time)`.
template <typename Expect>
double ReadBack(const std::string& name, const Motion& m,
                const GltfWriteOptions& o, int want_frames, Expect expect) {
  const std::string path = TempDir() + "/" + name + ".glb";
  Status st = WriteGlbFile(m, path, o);
  EXPECT_TRUE(st.ok()) << st.message();
  Result<MotionFile> file = ReadMotionFile(path);
  EXPECT_TRUE(file.ok()) << file.status().message();
  if (!file.ok()) return 1e9;
  EXPECT_EQ(file->format, MotionFormat::kGltf);
  EXPECT_EQ(file->clips.size(), 1u);
  if (file->clips.empty()) return 1e9;
  const Motion& back = file->clips[0].motion;
  EXPECT_EQ(back.num_joints(), m.num_joints()) << name;
  for (int j = 0; j < std::min(back.num_joints(), m.num_joints()); ++j)
    EXPECT_EQ(back.skeleton.joints[j].name, m.skeleton.joints[j].name) << name;
  EXPECT_EQ(back.num_frames, want_frames) << name;
  const double duration =
      o.frame_times_s.empty() ? m.duration_s() : o.frame_times_s.back();
  EXPECT_NEAR(back.duration_s(), duration, 1e-4) << name;
  // The reader states its unit; glTF's is the metre.
  const double mpu = file->meters_per_unit > 0 ? file->meters_per_unit : 1.0;
  const GlobalPositions gp = ComputeGlobalPositions(back);
  double worst = 0;
  for (int f = 0; f < back.num_frames; ++f) {
    const std::vector<Eigen::Vector3d> want = expect(f / back.fps);
    for (int j = 0; j < std::min(back.num_joints(), m.num_joints()); ++j)
      worst = std::max(worst, (mpu * gp.at(f, j) - want[j]).norm());
  }
  std::printf("%s: %d joints, %d frames at %g fps, worst %.3g m\n",
              name.c_str(), back.num_joints(), back.num_frames, back.fps,
              worst);
  EXPECT_LE(worst, 1e-3) << name;
  return worst;
}

// Every frame of a uniformly sampled export: mocapdb's FK, converted.
double ReadBackUniform(const std::string& name, const Motion& m,
                       const GltfWriteOptions& o) {
  const GlobalPositions gp = ComputeGlobalPositions(m);
  const Eigen::Matrix3d r = GltfUpRotation(o.up_axis, o.up_sign);
  return ReadBack(name, m, o, m.num_frames, [&](double t) {
    const int f = std::clamp(static_cast<int>(std::lround(t * m.fps)), 0,
                             m.num_frames - 1);
    std::vector<Eigen::Vector3d> out(m.num_joints());
    for (int j = 0; j < m.num_joints(); ++j)
      out[j] = o.meters_per_unit * (r * gp.at(f, j));
    return out;
  });
}

TEST(GltfRoundTripTest, SharedTakesReadBackOnTheirSkeletons) {
  for (const std::string& path : {CmuFiles().at(0), BandaiFiles().at(0)}) {
    const Motion m = ReadBvhOrDie(path);
    Result<SkeletonMapping> map = MapSkeleton(m);
    ASSERT_TRUE(map.ok()) << map.status().message();
    ReadBackUniform(std::filesystem::path(path).stem().string(), m,
                    GltfOptionsForMotion(m, &*map));
  }
}

TEST(GltfRoundTripTest, CanonicalBodyAndZUpReadBack) {
  const Motion bandai = ReadBvhOrDie(BandaiFiles().at(0));
  Result<SkeletonMapping> map = MapSkeleton(bandai);
  ASSERT_TRUE(map.ok()) << map.status().message();
  Result<Motion> canon = CanonicalMotion(bandai, *map);
  ASSERT_TRUE(canon.ok()) << canon.status().message();
  ReadBackUniform("canonical", *canon, GltfOptionsForCanonicalBody());
  Motion z = ReadBvhOrDie(CmuFiles().at(1));
  const Eigen::Matrix3d back = GltfUpRotation(2, 1).transpose();
  z.skeleton.joints[0].offset = back * z.skeleton.joints[0].offset;
  for (int f = 0; f < z.num_frames; ++f) {
    z.translation(f, 0) = back * z.translation(f, 0);
    z.rotation(f, 0) = Eigen::Quaterniond(back) * z.rotation(f, 0);
  }
  ReadBackUniform("zup", z, GltfOptionsForMotion(z, nullptr));
}

// Key poses at uneven times (multiples of 1/30 s): read back at the rate
// they imply, every frame is glTF's interpolation of the keys (what
// tinygltf's parse, posed by glTF's rules, gives).
TEST(GltfRoundTripTest, KeyframeExportReadsBackAsItsInterpolation) {
  const Motion bandai = ReadBvhOrDie(BandaiFiles().at(0));
  Result<SkeletonMapping> map = MapSkeleton(bandai);
  ASSERT_TRUE(map.ok());
  GltfWriteOptions o = GltfOptionsForMotion(bandai, &*map);
  const std::vector<int> frames = {0, 7, 19, 20, 41, 60, 97};
  Motion keys = bandai;
  keys.Resize(static_cast<int>(frames.size()));
  for (std::size_t i = 0; i < frames.size(); ++i) {
    for (int j = 0; j < keys.num_joints(); ++j) {
      keys.rotation(static_cast<int>(i), j) = bandai.rotation(frames[i], j);
      keys.translation(static_cast<int>(i), j) =
          bandai.translation(frames[i], j);
    }
    o.frame_times_s.push_back(frames[i] / bandai.fps);
  }
  Result<std::string> bytes = WriteGlb(keys, o);
  ASSERT_TRUE(bytes.ok());
  GlbTake g;
  std::string why;
  ASSERT_TRUE(LoadGlb(*bytes, &g, &why)) << why;
  ReadBack("keyframes", keys, o, frames.back() + 1,
           [&](double t) { return g.PoseAtTime(t); });
}

}  // namespace
}  // namespace mocapdb
