// The .glb writer, checked through a parser that is not mocapdb's: the GLB
// is loaded by tinygltf (the library Debian ships) and posed from its nodes
// and animation here, frame by frame; the world joint positions must match
// mocapdb's forward kinematics after the stated unit and axis conversion.
#include "engine/io/gltf_writer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>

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

constexpr double kMm = 1e-3;  // the tolerance, metres

Motion ReadOrDie(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion{};
}

// Writes `motion`, loads it with tinygltf, and checks names, frame count,
// duration and every joint's world position (glTF metres against
// meters_per_unit * to_gltf * mocapdb FK) at every frame within 1 mm.
// Returns the largest position error in metres.
double ExpectRoundTrip(const Motion& motion, const GltfWriteOptions& options,
                       const Eigen::Matrix3d& to_gltf) {
  Result<std::string> glb = WriteGlb(motion, options);
  EXPECT_TRUE(glb.ok()) << glb.status().message();
  if (!glb.ok()) return 1e9;
  GlbTake g;
  std::string why;
  EXPECT_TRUE(LoadGlb(*glb, &g, &why)) << why;
  const int nj = motion.num_joints();
  EXPECT_EQ(static_cast<int>(g.names.size()), nj);
  for (int j = 0; j < nj && j < static_cast<int>(g.names.size()); ++j) {
    EXPECT_EQ(g.names[j], motion.skeleton.joints[j].name);
  }
  EXPECT_EQ(g.skin_joints, nj);
  EXPECT_EQ(g.num_keys(), motion.num_frames);
  const double duration = options.frame_times_s.empty()
                              ? motion.duration_s()
                              : options.frame_times_s.back();
  EXPECT_NEAR(g.duration(), duration, 1e-5);
  const GlobalPositions gp = ComputeGlobalPositions(motion);
  double worst = 0;
  for (int f = 0; f < motion.num_frames && f < g.num_keys(); ++f) {
    const std::vector<Eigen::Vector3d> posed = g.PoseAtKey(f);
    for (int j = 0; j < nj; ++j) {
      const Eigen::Vector3d want =
          options.meters_per_unit * (to_gltf * gp.at(f, j));
      worst = std::max(worst, (posed[j] - want).norm());
    }
  }
  EXPECT_LE(worst, kMm);
  return worst;
}

TEST(GltfWriterTest, SharedTakesKeepEveryJointWithinAMillimetre) {
  // CMU (120 fps, 31 joints, the CMU length unit) and a Bandai take (cm, six
  // channels on every joint, a dummy root).
  for (const std::string& path : {CmuFiles().at(0), BandaiFiles().at(0)}) {
    const Motion m = ReadOrDie(path);
    Result<SkeletonMapping> map = MapSkeleton(m);
    ASSERT_TRUE(map.ok()) << map.status().message();
    const GltfWriteOptions o = GltfOptionsForMotion(m, &*map);
    EXPECT_EQ(o.up_axis, 1) << path;
    EXPECT_GT(o.meters_per_unit, 0) << path;
    // Measured: 1.2e-7 m (CMU), 1.0e-7 m (Bandai): float32 rounding.
    const double worst = ExpectRoundTrip(m, o, Eigen::Matrix3d::Identity());
    std::printf("%s: worst %.3g m\n", path.c_str(), worst);
  }
}

TEST(GltfWriterTest, UnitsComeFromTheLegLength) {
  const Motion bandai = ReadOrDie(BandaiFiles().at(0));
  Result<SkeletonMapping> map = MapSkeleton(bandai);
  ASSERT_TRUE(map.ok());
  EXPECT_DOUBLE_EQ(GltfOptionsForMotion(bandai, &*map).meters_per_unit, 0.01);
  EXPECT_DOUBLE_EQ(GltfOptionsForMotion(bandai, nullptr).meters_per_unit, 0.01);
  const Motion cmu = ReadOrDie(CmuFiles().at(0));
  Result<SkeletonMapping> cmu_map = MapSkeleton(cmu);
  ASSERT_TRUE(cmu_map.ok());
  EXPECT_NEAR(GltfOptionsForMotion(cmu, &*cmu_map).meters_per_unit,
              0.0254 / 0.45, 1e-12);
}

// A Z-up take comes out Y-up the way Blender's exporter turns one:
// (x, y, z) -> (x, z, -y), so the body stands and faces +Z if it faced -Y.
TEST(GltfWriterTest, ZUpTakeIsTurnedToYUp) {
  const Motion yup = ReadOrDie(CmuFiles().at(1));
  Eigen::Matrix3d to_gltf;
  to_gltf << 1, 0, 0, 0, 0, 1, 0, -1, 0;
  // The same motion in a Z-up world: turn the root by to_gltf's inverse.
  Motion zup = yup;
  const Eigen::Matrix3d back = to_gltf.transpose();
  const Eigen::Quaterniond qb(back);
  zup.skeleton.joints[0].offset = back * yup.skeleton.joints[0].offset;
  for (int f = 0; f < zup.num_frames; ++f) {
    zup.translation(f, 0) = back * yup.translation(f, 0);
    zup.rotation(f, 0) = qb * yup.rotation(f, 0);
  }
  const GltfWriteOptions o = GltfOptionsForMotion(zup, nullptr);
  EXPECT_EQ(o.up_axis, 2);
  EXPECT_EQ(o.up_sign, 1);
  ExpectRoundTrip(zup, o, to_gltf);
  // ... and lands where the Y-up original does.
  const GltfWriteOptions oy = GltfOptionsForMotion(yup, nullptr);
  EXPECT_DOUBLE_EQ(o.meters_per_unit, oy.meters_per_unit);
}

TEST(GltfWriterTest, EveryUpAxisBecomesPlusY) {
  Motion m = ReadOrDie(CmuFiles().at(2));
  m.Resize(40);
  for (int axis = 0; axis < 3; ++axis) {
    for (int sign : {1, -1}) {
      GltfWriteOptions o;
      o.meters_per_unit = 0.05;
      o.up_axis = axis;
      o.up_sign = sign;
      Result<std::string> glb = WriteGlb(m, o);
      ASSERT_TRUE(glb.ok()) << glb.status().message();
      GlbTake g;
      std::string why;
      ASSERT_TRUE(LoadGlb(*glb, &g, &why)) << why;
      const std::vector<Eigen::Vector3d> pose0 = g.PoseAtKey(0);
      const GlobalPositions gp = ComputeGlobalPositions(m);
      // The take's up direction (pelvis -> head in the rest of frame 0)
      // must point along +Y afterwards, and lengths are kept.
      const int head = m.skeleton.FindJoint("Head");
      ASSERT_GE(head, 0);
      const Eigen::Vector3d up_in = gp.at(0, head) - gp.at(0, 0);
      const Eigen::Vector3d up_out = pose0[head] - pose0[0];
      EXPECT_NEAR(up_out.norm(), 0.05 * up_in.norm(), kMm);
      EXPECT_NEAR(up_out.y(), 0.05 * sign * up_in[axis], kMm)
          << "axis " << axis << " sign " << sign;
    }
  }
}

TEST(GltfWriterTest, KeyframesAreWrittenAtTheirTimes) {
  Motion m = ReadOrDie(CmuFiles().at(0));
  m.Resize(5);  // five key poses
  GltfWriteOptions o;
  o.meters_per_unit = 0.0254 / 0.45;
  o.frame_times_s = {0.0, 0.3, 0.45, 1.2, 2.0};
  ExpectRoundTrip(m, o, Eigen::Matrix3d::Identity());
  GlbTake g;
  std::string why;
  ASSERT_TRUE(LoadGlb(WriteGlb(m, o).value(), &g, &why)) << why;
  const tinygltf::Accessor& input =
      g.model.accessors.at(g.model.animations[0].samplers[0].input);
  ASSERT_EQ(input.minValues.size(), 1u);
  EXPECT_DOUBLE_EQ(input.minValues[0], 0.0);
  EXPECT_DOUBLE_EQ(input.maxValues[0], 2.0);
  const std::vector<float>& times = g.times;
  ASSERT_EQ(times.size(), 5u);
  for (std::size_t i = 0; i < times.size(); ++i)
    EXPECT_FLOAT_EQ(times[i], static_cast<float>(o.frame_times_s[i]));
}

// Random trees (chains up to 60 deep, wide fans), random poses, every up
// axis, and names JSON must escape: each loads in tinygltf with the names
// intact and every joint within 1 mm. Fixed seed: the same 40 motions on
// every machine.
TEST(GltfWriterTest, RandomSkeletonsRoundTrip) {
  std::mt19937 rng(20261222);
  std::uniform_real_distribution<double> u(-1, 1);
  const char* kNames[] = {"Hips",        "joint with spaces", "quote\"d",
                          "back\\slash", "mixamorig:LeftArm", "Überarm",
                          "足"};
  for (int trial = 0; trial < 40; ++trial) {
    Motion m;
    const int nj = 1 + static_cast<int>(rng() % 60);
    for (int j = 0; j < nj; ++j) {
      Joint joint;
      joint.name = std::string(kNames[j % 7]) + "_" + std::to_string(j);
      joint.parent = j == 0      ? -1
                     : trial % 2 ? j - 1  // a chain
                                 : static_cast<int>(rng() % j);
      joint.offset = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 20;
      if (j == 0 || rng() % 4 == 0)
        joint.channels = {ChannelType::kXposition, ChannelType::kYposition,
                          ChannelType::kZposition};
      m.skeleton.joints.push_back(joint);
    }
    m.fps = 24 + static_cast<int>(rng() % 100);
    m.Resize(2 + static_cast<int>(rng() % 20));
    for (int f = 0; f < m.num_frames; ++f) {
      for (int j = 0; j < nj; ++j) {
        m.rotation(f, j) =
            Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized();
        if (!m.skeleton.joints[j].channels.empty())
          m.translation(f, j) = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 300;
      }
    }
    GltfWriteOptions o;
    o.meters_per_unit = trial % 3 == 0 ? 1.0 : 0.01;
    o.up_axis = trial % 3;
    o.up_sign = trial % 5 < 2 ? -1 : 1;
    SCOPED_TRACE("trial " + std::to_string(trial));
    ExpectRoundTrip(m, o, GltfUpRotation(o.up_axis, o.up_sign));
  }
}

TEST(GltfWriterTest, ContainerIsAlignedAndSized) {
  Motion m = ReadOrDie(BandaiFiles().at(1));
  Result<std::string> glb =
      WriteGlb(m, GltfOptionsForMotion(m, /*mapping=*/nullptr));
  ASSERT_TRUE(glb.ok()) << glb.status().message();
  const std::string& b = *glb;
  auto u32 = [&](std::size_t at) {
    std::uint32_t v;
    std::memcpy(&v, b.data() + at, 4);
    return v;
  };
  ASSERT_GE(b.size(), 28u);
  EXPECT_EQ(b.substr(0, 4), "glTF");
  EXPECT_EQ(u32(4), 2u);
  EXPECT_EQ(u32(8), b.size());
  const std::uint32_t json_len = u32(12);
  EXPECT_EQ(json_len % 4, 0u);
  EXPECT_EQ(b.substr(16, 4), "JSON");
  const std::size_t bin = 20 + json_len;
  EXPECT_EQ(u32(bin) % 4, 0u);
  EXPECT_EQ(b.substr(bin + 4, 4), std::string("BIN\0", 4));
  EXPECT_EQ(bin + 8 + u32(bin), b.size());
  // The conversion is stated in the file.
  const std::string json = b.substr(20, json_len);
  EXPECT_NE(json.find("\"source_meters_per_unit\":0.01"), std::string::npos)
      << json.substr(0, 400);
  EXPECT_NE(json.find("\"source_up_axis\":\"+Y\""), std::string::npos);
}

TEST(GltfWriterTest, BadValuesAreRefusedNamingJointAndFrame) {
  const Motion good = ReadOrDie(CmuFiles().at(0));
  GltfWriteOptions o;
  o.meters_per_unit = 0.01;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  {
    Motion m = good;
    m.rotation(7, 3).coeffs() << nan, 0, 0, 1;
    Result<std::string> r = WriteGlb(m, o);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("'" + m.skeleton.joints[3].name +
                                        "' at frame 7"),
              std::string::npos)
        << r.status().message();
  }
  {
    Motion m = good;
    m.translation(2, 0).x() = std::numeric_limits<double>::infinity();
    Result<std::string> r = WriteGlb(m, o);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("at frame 2"), std::string::npos);
  }
  {
    Motion m = good;
    m.translation(0, 1).y() = 1e9;
    EXPECT_FALSE(WriteGlb(m, o).ok());
  }
  {
    Motion m = good;
    m.Resize(3);
    GltfWriteOptions k = o;
    k.frame_times_s = {0, 0.5, 0.5};
    Result<std::string> r = WriteGlb(m, k);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("frame time 2"), std::string::npos)
        << r.status().message();
    k.frame_times_s = {0, 0.5};
    EXPECT_FALSE(WriteGlb(m, k).ok());
  }
  {
    Motion m = good;
    m.Resize(0);
    EXPECT_FALSE(WriteGlb(m, o).ok());
    GltfWriteOptions bad = o;
    bad.meters_per_unit = 0;
    EXPECT_FALSE(WriteGlb(good, bad).ok());
  }
}

TEST(GltfWriterTest, FileWriteNamesThePath) {
  const Motion m = ReadOrDie(CmuFiles().at(0));
  GltfWriteOptions o;
  o.meters_per_unit = 0.01;
  const std::string dir = ::testing::TempDir() + "/gltf_writer_test";
  EXPECT_TRUE(WriteGlbFile(m, dir + "/sub/a.glb", o).ok());
  Status st = WriteGlbFile(m, "/proc/no/such/a.glb", o);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("/proc/no/such"), std::string::npos);
}

}  // namespace
}  // namespace mocapdb
