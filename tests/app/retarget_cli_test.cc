// mocapdb retarget end to end: a file onto a file, a library take onto a
// file and onto another take, and the errors a user meets.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/retarget.h"
#include "indexer/synth.h"
#include "tests/indexer/library_fixtures.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::FreshDir;
using testing_support::RunBinary;

TEST(RetargetCli, AFileOntoACharacterKeepsItsSkeletonAndFeet) {
  const std::string dir = FreshDir("retarget_cli");
  Result<Motion> src = SynthesizeTake("walk", "normal", 3, 30, 5, "cmu");
  Result<Motion> ue = SynthesizeTake("run", "normal", 1, 30, 6, "unreal");
  ASSERT_TRUE(src.ok() && ue.ok());
  ASSERT_TRUE(WriteBvhFile(*src, dir + "/walk_cmu.bvh").ok());
  ASSERT_TRUE(WriteBvhFile(*ue, dir + "/ue.bvh").ok());
  auto r = RunBinary({"retarget", dir + "/walk_cmu.bvh", "--onto",
                      dir + "/ue.bvh", "--out", dir + "/out.bvh", "--start",
                      "0.5", "--end", "2.5", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json j = json::parse(r.output);
  EXPECT_EQ(j["frames"], 60);
  EXPECT_EQ(j["joints"], ue->num_joints());
  // Feet: the output slides no more than the source (0.005 leg/s margin;
  // measured equal to 4 decimals).
  EXPECT_LE(j["feet"]["output"]["slide_leg_per_s"].get<double>(),
            j["feet"]["source"]["slide_leg_per_s"].get<double>() + 0.005);
  Result<Motion> out = ReadBvhFile(dir + "/out.bvh");
  ASSERT_TRUE(out.ok()) << out.status().message();
  EXPECT_EQ(out->num_frames, 60);
  ASSERT_EQ(out->num_joints(), ue->num_joints());
  for (int i = 0; i < ue->num_joints(); ++i) {
    EXPECT_EQ(out->skeleton.joints[i].name, ue->skeleton.joints[i].name);
    EXPECT_EQ(out->skeleton.joints[i].channels,
              ue->skeleton.joints[i].channels);
  }
  // The same range retargeted in-process: the file holds it (BVH keeps 6
  // decimals, so within 0.01 % of the leg).
  Result<RetargetRig> from = MakeRetargetRig(*src, "source");
  Result<RetargetRig> onto = MakeRetargetRig(*ue, "target");
  ASSERT_TRUE(from.ok() && onto.ok());
  Result<Motion> seg = TrimSeconds(*src, 0.5, 2.5);
  ASSERT_TRUE(seg.ok());
  Result<Motion> want = Retarget(*seg, *from, *onto);
  ASSERT_TRUE(want.ok());
  EXPECT_LE(MeanPartDistance(*out, *want, *onto), 1e-4);

  // .glb: glTF 2.0 binary on the character's joints. Errors: an unmappable
  // character names its missing parts; .fbx is not written; a range outside
  // the take.
  const std::string tiny = dir + "/tiny.bvh";
  {
    std::FILE* f = std::fopen(tiny.c_str(), "w");
    std::fputs(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition "
        "Yposition Zposition Zrotation Xrotation Yrotation\n End Site\n {\n  "
        "OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0 "
        "0 0 0\n",
        f);
    std::fclose(f);
  }
  r = RunBinary({"retarget", dir + "/walk_cmu.bvh", "--onto", tiny, "--out",
                 dir + "/x.bvh"});
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("target skeleton"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("missing parts"), std::string::npos) << r.output;
  r = RunBinary({"retarget", dir + "/walk_cmu.bvh", "--onto", dir + "/ue.bvh",
                 "--out", dir + "/x.glb"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  {
    std::ifstream in(dir + "/x.glb", std::ios::binary);
    const std::string glb((std::istreambuf_iterator<char>(in)),
                          std::istreambuf_iterator<char>());
    ASSERT_GT(glb.size(), 20u);
    EXPECT_EQ(glb.substr(0, 4), "glTF");
    for (const Joint& j : ue->skeleton.joints)
      EXPECT_NE(glb.find("\"" + j.name + "\""), std::string::npos) << j.name;
  }
  r = RunBinary({"retarget", dir + "/walk_cmu.bvh", "--onto", dir + "/ue.bvh",
                 "--out", dir + "/x.fbx"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  r = RunBinary({"retarget", dir + "/walk_cmu.bvh", "--onto", dir + "/ue.bvh",
                 "--out", dir + "/x.bvh", "--start", "2", "--end", "9"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("not within"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.bvh"));
}

TEST(RetargetCli, ALibraryTakeOntoAnotherTake) {
  const std::string data = testing_support::SynthDir("retarget_cli_lib", 3, 4);
  const std::string db = FreshDir("retarget_cli_db") + "/lib.db";
  auto r = RunBinary(
      {"ingest", "--db", db, "--session", "s", "--quiet", "--no-encode", data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunBinary({"retarget", "1", "--db", db, "--onto", "2", "--out",
                 FreshDir("retarget_cli_out") + "/o.bvh", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json j = json::parse(r.output);
  EXPECT_EQ(j["joints"], 22);
  r = RunBinary({"retarget", "no_such_take", "--db", db, "--onto", "2", "--out",
                 "/tmp/never.bvh"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("neither a motion file nor a library take"),
            std::string::npos)
      << r.output;
}

}  // namespace
}  // namespace mocapdb
