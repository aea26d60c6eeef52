// mocapdb's .glb exports imported by two importers that are not mocapdb's:
// Debian's Blender (3.4) glTF importer, headless, and three.js's GLTFLoader
// (pinned npm package) in Node. The bones, key count, duration and every
// joint's world position at every key must be what mocapdb computes, within
// 1 mm (tests/blender/check_glb_import.py and
// tests/three/check_glb_import.mjs do the importers' side). A missing
// Blender or three.js fails the test with the command that installs it.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/io/gltf_writer.h"
#include "engine/model/canonical_motion.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::BandaiFiles;
using ::mocapdb::testing::CmuFiles;
using nlohmann::json;

struct Case {
  std::string name;
  Motion motion;
  GltfWriteOptions options;
};

// One manifest entry: the file written, and the positions mocapdb expects
// in glTF's frame (metres, Y up) at each key.
json WriteCase(const Case& c, const std::string& dir) {
  const std::string path = dir + "/" + c.name + ".glb";
  Status st = WriteGlbFile(c.motion, path, c.options);
  EXPECT_TRUE(st.ok()) << st.message();
  const Eigen::Matrix3d r =
      GltfUpRotation(c.options.up_axis, c.options.up_sign);
  const GlobalPositions gp = ComputeGlobalPositions(c.motion);
  json joints = json::array(), times = json::array(), keys = json::array();
  for (const Joint& j : c.motion.skeleton.joints) joints.push_back(j.name);
  for (int f = 0; f < c.motion.num_frames; ++f) {
    times.push_back(c.options.frame_times_s.empty()
                        ? f / c.motion.fps
                        : c.options.frame_times_s[f]);
    json frame = json::array();
    for (int j = 0; j < c.motion.num_joints(); ++j) {
      const Eigen::Vector3d p = c.options.meters_per_unit * (r * gp.at(f, j));
      frame.push_back({p.x(), p.y(), p.z()});
    }
    keys.push_back(std::move(frame));
  }
  return {{"name", c.name},   {"glb", path},      {"fps", c.motion.fps},
          {"joints", joints}, {"times_s", times}, {"positions", keys}};
}

Motion Read(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion{};
}

std::vector<Case> Cases() {
  std::vector<Case> cases;
  // A CMU take on its own skeleton: 120 fps, the CMU length unit.
  {
    Motion m = Read(CmuFiles().at(0));
    Result<SkeletonMapping> map = MapSkeleton(m);
    EXPECT_TRUE(map.ok());
    if (map.ok())
      cases.push_back({"cmu_own", m, GltfOptionsForMotion(m, &*map)});
  }
  // A Bandai take (cm, position channels on every joint), on its skeleton,
  // as key-frames at uneven times, and on the canonical body.
  const Motion bandai = Read(BandaiFiles().at(0));
  Result<SkeletonMapping> map = MapSkeleton(bandai);
  EXPECT_TRUE(map.ok()) << map.status().message();
  if (!map.ok()) return cases;
  cases.push_back({"bandai_own", bandai, GltfOptionsForMotion(bandai, &*map)});
  {
    Case k{"bandai_keyframes", bandai, GltfOptionsForMotion(bandai, &*map)};
    const std::vector<int> frames = {0, 7, 19, 20, 41, 60, 97};
    Motion& kp = k.motion;
    kp.Resize(static_cast<int>(frames.size()));
    for (std::size_t i = 0; i < frames.size(); ++i) {
      for (int j = 0; j < kp.num_joints(); ++j) {
        kp.rotation(static_cast<int>(i), j) = bandai.rotation(frames[i], j);
        kp.translation(static_cast<int>(i), j) =
            bandai.translation(frames[i], j);
      }
      k.options.frame_times_s.push_back(frames[i] / bandai.fps);
    }
    cases.push_back(std::move(k));
  }
  {
    Result<Motion> canon = CanonicalMotion(bandai, *map);
    EXPECT_TRUE(canon.ok()) << canon.status().message();
    if (canon.ok())
      cases.push_back(
          {"bandai_canonical", *canon, GltfOptionsForCanonicalBody()});
  }
  // A Z-up take (the CMU take turned onto its back), to check the axes.
  {
    Motion z = Read(CmuFiles().at(1));
    const Eigen::Matrix3d back = GltfUpRotation(2, 1).transpose();
    z.skeleton.joints[0].offset = back * z.skeleton.joints[0].offset;
    for (int f = 0; f < z.num_frames; ++f) {
      z.translation(f, 0) = back * z.translation(f, 0);
      z.rotation(f, 0) = Eigen::Quaterniond(back) * z.rotation(f, 0);
    }
    GltfWriteOptions o = GltfOptionsForMotion(z, nullptr);
    EXPECT_EQ(o.up_axis, 2);
    cases.push_back({"cmu_zup", z, o});
  }
  return cases;
}

// The five cases' files and the manifest both checkers read; its path.
std::string WriteManifest(const std::string& tag) {
  const std::string dir =
      ::testing::TempDir() + "/gltf_" + tag + "_" + std::to_string(getpid());
  std::filesystem::create_directories(dir);
  json cases = json::array();
  for (const Case& c : Cases()) cases.push_back(WriteCase(c, dir));
  EXPECT_EQ(cases.size(), 5u);
  const std::string manifest = dir + "/manifest.json";
  std::ofstream(manifest) << json({{"tolerance_m", 1e-3}, {"cases", cases}});
  return manifest;
}

// Runs `cmd` (its output into a log beside the manifest); prints the
// checker's own lines (those starting with `prefix`); the whole log on
// failure.
void RunChecker(const std::string& cmd, const std::string& manifest,
                const std::string& prefix) {
  const std::string log = manifest + ".log";
  const int rc = std::system((cmd + " > '" + log + "' 2>&1").c_str());
  std::ifstream in(log);
  std::stringstream text;
  text << in.rdbuf();
  std::string lines;
  std::istringstream all(text.str());
  for (std::string line; std::getline(all, line);) {
    if (line.rfind(prefix, 0) == 0) lines += line + "\n";
  }
  std::printf("%s", lines.c_str());
  EXPECT_EQ(rc, 0) << cmd << "\n" << text.str();
  EXPECT_NE(lines.find("all 5 cases agree"), std::string::npos) << text.str();
}

bool Installed(const std::string& program) {
  return !program.empty() && program.find("NOTFOUND") == std::string::npos &&
         std::filesystem::exists(program);
}

TEST(GltfImportTest, BlenderImportsEveryExportWithinAMillimetre) {
  const std::string blender = MOCAPDB_BLENDER;
  ASSERT_TRUE(Installed(blender))
      << "Blender is not installed (looked for '" << blender
      << "'): install it with `sudo apt-get install -y blender python3-numpy` "
         "(as scripts/install-deps.sh does), then re-run cmake";
  const std::string manifest = WriteManifest("blender");
  RunChecker("timeout 600 '" + blender +
                 "' -b --factory-startup --python-exit-code 1 --python '" +
                 MOCAPDB_SOURCE_DIR "/tests/blender/check_glb_import.py' -- '" +
                 manifest + "'",
             manifest, "[blender]");
}

TEST(GltfImportTest, ThreeJsLoadsEveryExportWithinAMillimetre) {
  const std::string node = MOCAPDB_NODE;
  ASSERT_TRUE(Installed(node))
      << "Node is not installed (looked for '" << node
      << "'): install it with `sudo apt-get install -y nodejs` (as "
         "scripts/install-deps.sh does), then re-run cmake";
  const std::string three =
      MOCAPDB_SOURCE_DIR "/tests/three/node_modules/three/package.json";
  ASSERT_TRUE(std::filesystem::exists(three))
      << "three.js is not installed (no " << three
      << "): run `bash scripts/install-three.sh` (npm ci of the pinned "
         "version in tests/three/package-lock.json)";
  const std::string manifest = WriteManifest("three");
  RunChecker("timeout 600 '" + node +
                 "' '" MOCAPDB_SOURCE_DIR
                 "/tests/three/check_glb_import.mjs' '" +
                 manifest + "'",
             manifest, "[three]");
}

}  // namespace
}  // namespace mocapdb
