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
