// `mocapdb inspect` end to end: the real binary on shared and malformed files.
#include "query/inspect.h"

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/test_data.h"

namespace mocapdb {
namespace {

struct RunResult {
  int exit_code;
  std::string out;  // stdout, then stderr when merged
};

RunResult RunCli(const std::string& args, bool merge_stderr = false) {
  const std::string cmd = std::string(MOCAPDB_BINARY) + " " + args +
                          (merge_stderr ? " 2>&1" : " 2>/dev/null");
  RunResult r{-1, ""};
  FILE* pipe = popen(cmd.c_str(), "r");
  if (pipe == nullptr) return r;
  std::array<char, 4096> buf;
  std::size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0)
    r.out.append(buf.data(), n);
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

TEST(InspectCliTest, TextReportOnCmu) {
  const std::string path = ::mocapdb::testing::CmuFiles().at(0);
  const RunResult r = RunCli("inspect " + path);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("frames      994 at 120 fps"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("31 joints, 7 end sites, 96 channels"),
            std::string::npos);
  EXPECT_NE(r.out.find("up axis     +Y"), std::string::npos);
  EXPECT_NE(r.out.find("probably cmu"), std::string::npos);
  EXPECT_NE(r.out.find("Hips: Xposition Yposition Zposition Zrotation "
                       "Yrotation Xrotation [ZYX]"),
            std::string::npos);
  // The mapping onto the canonical body, one line per part.
  EXPECT_NE(r.out.find("mapping     convention cmu, confidence 0.9"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("  upper_arm_l  LeftShoulder (name)\n"),
            std::string::npos);
  EXPECT_NE(
      r.out.find("  spine_mid    0.52 Chest + 0.48 Chest2 (interpolated)\n"),
      std::string::npos);
  EXPECT_NE(r.out.find("  skipped: LHipJoint (zero offset)"),
            std::string::npos);
}

// Every shared take, the five other conventions included: a complete
// mapping with high confidence, in the JSON's "mapping".
TEST(InspectCliTest, EverySharedTakeHasACompleteConfidentMapping) {
  std::vector<std::string> files = ::mocapdb::testing::AllSharedBvhFiles();
  for (const char* f :
       {"lafan1_aiming1_subject1_0.bvh", "pfnn_LocomotionFlat01_000_3.bvh",
        "accad_Female1_A05_PickUpBox_0.bvh", "sfu_0005_JumpRope001_0.bvh",
        "totalcapture_acting1_5.bvh"}) {
    files.push_back(::mocapdb::testing::SharedDataDir() + "/skeletons/" + f);
  }
  std::string args = "inspect --json";
  for (const auto& f : files) args += " " + f;
  const RunResult r = RunCli(args);
  ASSERT_EQ(r.exit_code, 0);
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j.size(), files.size());
  for (const auto& o : j) {
    SCOPED_TRACE(o["file"].get<std::string>());
    const auto& m = o["mapping"];
    ASSERT_TRUE(m["ok"].get<bool>()) << m.dump();
    EXPECT_TRUE(m["complete"].get<bool>());
    EXPECT_GE(m["confidence"].get<double>(), 0.95);
    EXPECT_NE(m["convention"], "unknown");
    EXPECT_EQ(m["canonical_body_version"], 1);
    EXPECT_EQ(m["up_axis"], "+Y");
    ASSERT_EQ(m["parts"].size(), 22u);
    EXPECT_EQ(m["parts"][0]["part"], "pelvis");
    EXPECT_EQ(m["parts"][21]["part"], "toe_r");
    for (const auto& p : m["parts"]) {
      EXPECT_TRUE(p["joint"].is_string()) << p.dump();
      EXPECT_EQ(p.contains("blend_joint"), p["method"] == "interpolated")
          << p.dump();
    }
    EXPECT_TRUE(m["skipped"].is_array());
    EXPECT_TRUE(m["warnings"].empty()) << m["warnings"].dump();
    EXPECT_GT(m["leg_length"].get<double>() * m["units_to_m"].get<double>(),
              0.7);
  }
}

TEST(InspectCliTest, SkeletonMapOverridesAndUnmappableSkeletons) {
  const std::string cmu = ::mocapdb::testing::CmuFiles().at(0);
  const std::string map = ::mocapdb::testing::WriteTempFile(
      "inspect_map.json", R"({"hand_l": "lhand"})");
  const RunResult r =
      RunCli("inspect --json --skeleton-map " + map + " " + cmu);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto parts = nlohmann::json::parse(r.out)["mapping"]["parts"];
  EXPECT_EQ(parts[9]["part"], "hand_l");
  EXPECT_EQ(parts[9]["joint"], "lhand");
  EXPECT_EQ(parts[9]["method"], "override");
  // A broken map file is the user's data error: exit 1, the file and key.
  const std::string bad = ::mocapdb::testing::WriteTempFile(
      "inspect_bad_map.json", R"({"hand": "lhand"})");
  const RunResult b = RunCli("inspect --skeleton-map " + bad + " " + cmu, true);
  EXPECT_EQ(b.exit_code, 1);
  EXPECT_NE(b.out.find(bad + ": unknown part 'hand'"), std::string::npos)
      << b.out;
  // A joint the file's skeleton lacks: the file is still described, the
  // mapping says why it failed.
  const std::string nojoint = ::mocapdb::testing::WriteTempFile(
      "inspect_nojoint.json", R"({"hand_l": "Nope"})");
  const RunResult n = RunCli("inspect " + cmu + " --skeleton-map " + nojoint);
  EXPECT_EQ(n.exit_code, 0);
  EXPECT_NE(n.out.find("mapping     none: " + nojoint +
                       ": part 'hand_l' names joint 'Nope'"),
            std::string::npos)
      << n.out;
  // Not a humanoid: a single chain. Described, with the reason.
  const std::string chain = ::mocapdb::testing::WriteTempFile(
      "chain.bvh",
      "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation "
      "Yrotation\nJOINT b\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation "
      "Yrotation\nEnd Site\n{\nOFFSET 0 10 0\n}\n}\n}\nMOTION\nFrames: 1\n"
      "Frame Time: 0.1\n0 0 0 0 0 0\n");
  const RunResult c = RunCli("inspect --json " + chain);
  EXPECT_EQ(c.exit_code, 0);
  const auto cm = nlohmann::json::parse(c.out)["mapping"];
  EXPECT_FALSE(cm["ok"].get<bool>());
  EXPECT_NE(cm["error"].get<std::string>().find("missing parts pelvis"),
            std::string::npos)
      << cm.dump();
}

TEST(InspectCliTest, JsonOnEverySharedFile) {
  const auto files = ::mocapdb::testing::AllSharedBvhFiles();
  std::string args = "inspect --json";
  for (const auto& f : files) args += " " + f;
  const RunResult r = RunCli(args);
  ASSERT_EQ(r.exit_code, 0);
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j.is_array());
  ASSERT_EQ(j.size(), files.size());
  for (const auto& o : j) {
    const bool bandai =
        o["file"].get<std::string>().find("bandai1") != std::string::npos;
    EXPECT_EQ(o["num_joints"], bandai ? 22 : 31);
    EXPECT_EQ(o["fps"], bandai ? 30.0 : 120.0);
    EXPECT_EQ(o["up_axis"]["axis"], "+Y");
    EXPECT_EQ(o["units"]["guess"], bandai ? "cm" : "cmu");
    EXPECT_EQ(o["joints"].size(), o["num_joints"].get<std::size_t>());
    EXPECT_GT(o["duration_s"].get<double>(), 0.5);
    EXPECT_EQ(o["bounding_box"]["size"].size(), 3u);
    for (const auto& key : {"frames", "frame_time_s", "bytes", "end_sites",
                            "num_channels", "mirror", "reference_joint"}) {
      EXPECT_TRUE(o.contains(key)) << key;
    }
  }
  // One file gives one object.
  const RunResult one = RunCli("inspect --json " + files.front());
  ASSERT_EQ(one.exit_code, 0);
  const auto obj = nlohmann::json::parse(one.out);
  ASSERT_TRUE(obj.is_object());
  EXPECT_EQ(obj["joints"][0]["name"], "joint_Root");
  EXPECT_EQ(obj["joints"][1]["parent"], "joint_Root");
  EXPECT_EQ(obj["joints"][0]["rotation_order"], "ZXY");
}

TEST(InspectCliTest, MalformedFileExitsOneWithFileLineReason) {
  const std::string bad = ::mocapdb::testing::WriteTempFile(
      "bad.bvh",
      "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation "
      "Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2 oops\n");
  const RunResult r = RunCli("inspect " + bad, true);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find(bad + ":10:5: invalid number 'oops' in frame 1 "
                             "(Zrotation of joint 'Hips')"),
            std::string::npos)
      << r.out;
  // A batch keeps going past the bad file and still fails overall.
  const std::string good = ::mocapdb::testing::CmuFiles().at(0);
  const RunResult batch = RunCli("inspect --json " + bad + " " + good);
  EXPECT_EQ(batch.exit_code, 1);
  const auto j = nlohmann::json::parse(batch.out);
  ASSERT_EQ(j.size(), 1u);
  EXPECT_EQ(j[0]["file"], good);
}

// A hierarchy alone (`Frames: 0`, which ingest refuses) is still a
// skeleton to inspect: exit 0, its joints and no frames.
TEST(InspectCliTest, AHierarchyWithoutFramesIsInspected) {
  const std::string rest = ::mocapdb::testing::WriteTempFile(
      "rest_pose.bvh",
      "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation "
      "Yrotation Zrotation\n  End Site\n  {\n    OFFSET 0 10 0\n  }\n}\n"
      "MOTION\nFrames: 0\nFrame Time: 0.0333333\n");
  const RunResult r = RunCli("inspect --json " + rest, true);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out, nullptr, false);
  ASSERT_TRUE(j.is_object()) << r.out;  // one file: one object
  EXPECT_EQ(j["frames"], 0) << r.out;
  EXPECT_EQ(j["duration_s"], 0.0) << r.out;
}

TEST(InspectCliTest, UsageErrorsExitTwo) {
  EXPECT_EQ(RunCli("inspect").exit_code, 2);
  EXPECT_EQ(RunCli("inspect --bogus x.bvh").exit_code, 2);
  EXPECT_EQ(RunCli("frobnicate").exit_code, 2);
  const RunResult missing = RunCli("inspect /nonexistent.bvh", true);
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_NE(missing.out.find("/nonexistent.bvh: cannot open"),
            std::string::npos);
  const RunResult help = RunCli("--help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("inspect"), std::string::npos);
  EXPECT_EQ(RunCli("--version").exit_code, 0);
}

TEST(InspectLibraryTest, ReportMatchesMotion) {
  Result<InspectReport> r =
      InspectBvhFile(::mocapdb::testing::BandaiFiles().at(0));
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->motion.skeleton.joints[r->reference_joint].name, "Hips");
  EXPECT_EQ(r->mirror.num_pairs, 8);
  EXPECT_GT(r->file_bytes, 100000u);
}

}  // namespace
}  // namespace mocapdb
