// The .glb writer, checked through a parser that is not mocapdb's: the GLB
// is loaded by tinygltf (the library Debian ships) and posed from its nodes
// and animation here, frame by frame; the world joint positions must match
// mocapdb's forward kinematics after the stated unit and axis conversion.
#include "engine/io/gltf_writer.h"

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::BandaiFiles;
using ::mocapdb::testing::CmuFiles;

constexpr double kMm = 1e-3;  // the tolerance, metres

Motion ReadOrDie(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion{};
}

bool LoadGlb(const std::string& bytes, tinygltf::Model* model,
             std::string* why) {
  tinygltf::TinyGLTF loader;
  std::string warn;
  const bool ok = loader.LoadBinaryFromMemory(
      model, why, &warn, reinterpret_cast<const unsigned char*>(bytes.data()),
      static_cast<unsigned int>(bytes.size()));
  return ok;
}

std::vector<float> Floats(const tinygltf::Model& m, int accessor) {
  const tinygltf::Accessor& a = m.accessors.at(accessor);
  const tinygltf::BufferView& v = m.bufferViews.at(a.bufferView);
  const tinygltf::Buffer& b = m.buffers.at(v.buffer);
  EXPECT_EQ(a.componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
  const std::size_t n =
      a.count * tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
  std::vector<float> out(n);
  const std::size_t at = v.byteOffset + a.byteOffset;
  EXPECT_LE(at + n * 4, b.data.size());
  std::memcpy(out.data(), b.data.data() + at, n * 4);
  return out;
}

// World positions of every node at each key of the file's one animation,
// [key][node], from the nodes' rest TRS with the animated values applied.
std::vector<std::vector<Eigen::Vector3d>> PoseFromGlb(
    const tinygltf::Model& m, std::vector<float>* times) {
  const int nn = static_cast<int>(m.nodes.size());
  std::vector<int> parent(nn, -1);
  for (int i = 0; i < nn; ++i)
    for (int c : m.nodes[i].children) parent.at(c) = i;
  const tinygltf::Animation& anim = m.animations.at(0);
  *times = Floats(m, anim.samplers.at(0).input);
  const std::size_t keys = times->size();
  std::vector<std::vector<float>> tr(nn), ro(nn);
  for (const tinygltf::AnimationChannel& c : anim.channels) {
    const tinygltf::AnimationSampler& s = anim.samplers.at(c.sampler);
    EXPECT_EQ(s.interpolation, "LINEAR");
    EXPECT_EQ(Floats(m, s.input), *times);
    (c.target_path == "rotation" ? ro : tr).at(c.target_node) =
        Floats(m, s.output);
  }
  std::vector<std::vector<Eigen::Vector3d>> out(keys);
  for (std::size_t k = 0; k < keys; ++k) {
    std::vector<Eigen::Vector3d> pos(nn);
    std::vector<Eigen::Quaterniond> rot(nn);
    // Parents precede children in mocapdb's files; checked by the caller.
    for (int i = 0; i < nn; ++i) {
      const tinygltf::Node& node = m.nodes[i];
      Eigen::Vector3d t = Eigen::Vector3d::Zero();
      if (!node.translation.empty())
        t = {node.translation[0], node.translation[1], node.translation[2]};
      Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
      if (!node.rotation.empty())
        q = Eigen::Quaterniond(node.rotation[3], node.rotation[0],
                               node.rotation[1], node.rotation[2]);
      if (!tr[i].empty())
        t = {tr[i][3 * k], tr[i][3 * k + 1], tr[i][3 * k + 2]};
      if (!ro[i].empty())
        q = Eigen::Quaterniond(ro[i][4 * k + 3], ro[i][4 * k], ro[i][4 * k + 1],
                               ro[i][4 * k + 2])
                .normalized();
      if (parent[i] < 0) {
        pos[i] = t;
        rot[i] = q;
      } else {
        pos[i] = pos[parent[i]] + rot[parent[i]] * t;
        rot[i] = rot[parent[i]] * q;
      }
    }
    out[k] = std::move(pos);
  }
  return out;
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
  tinygltf::Model model;
  std::string why;
  EXPECT_TRUE(LoadGlb(*glb, &model, &why)) << why;
  const int nj = motion.num_joints();
  EXPECT_EQ(static_cast<int>(model.nodes.size()), nj);
  for (int j = 0; j < nj && j < static_cast<int>(model.nodes.size()); ++j) {
    EXPECT_EQ(model.nodes[j].name, motion.skeleton.joints[j].name);
  }
  EXPECT_EQ(model.skins.size(), 1u);
  EXPECT_EQ(static_cast<int>(model.skins.at(0).joints.size()), nj);
  EXPECT_EQ(model.animations.size(), 1u);
  std::vector<float> times;
  const auto posed = PoseFromGlb(model, &times);
  EXPECT_EQ(static_cast<int>(times.size()), motion.num_frames);
  const double duration = options.frame_times_s.empty()
                              ? motion.duration_s()
                              : options.frame_times_s.back();
  EXPECT_NEAR(times.back(), duration, 1e-5);
  const GlobalPositions gp = ComputeGlobalPositions(motion);
  double worst = 0;
  for (int f = 0; f < motion.num_frames && f < static_cast<int>(posed.size());
       ++f) {
    for (int j = 0; j < nj; ++j) {
      const Eigen::Vector3d want =
          options.meters_per_unit * (to_gltf * gp.at(f, j));
      worst = std::max(worst, (posed[f][j] - want).norm());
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
      tinygltf::Model model;
      std::string why;
      ASSERT_TRUE(LoadGlb(*glb, &model, &why)) << why;
      std::vector<float> times;
      const auto posed = PoseFromGlb(model, &times);
      const GlobalPositions gp = ComputeGlobalPositions(m);
      // The take's up direction (pelvis -> head in the rest of frame 0)
      // must point along +Y afterwards, and lengths are kept.
      const int head = m.skeleton.FindJoint("Head");
      ASSERT_GE(head, 0);
      const Eigen::Vector3d up_in = gp.at(0, head) - gp.at(0, 0);
      const Eigen::Vector3d up_out = posed[0][head] - posed[0][0];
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
  tinygltf::Model model;
  std::string why;
  ASSERT_TRUE(LoadGlb(WriteGlb(m, o).value(), &model, &why)) << why;
  const tinygltf::Accessor& input =
      model.accessors.at(model.animations[0].samplers[0].input);
  ASSERT_EQ(input.minValues.size(), 1u);
  EXPECT_DOUBLE_EQ(input.minValues[0], 0.0);
  EXPECT_DOUBLE_EQ(input.maxValues[0], 2.0);
  const std::vector<float> times =
      Floats(model, model.animations[0].samplers[0].input);
  ASSERT_EQ(times.size(), 5u);
  for (std::size_t i = 0; i < times.size(); ++i)
    EXPECT_FLOAT_EQ(times[i], static_cast<float>(o.frame_times_s[i]));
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
