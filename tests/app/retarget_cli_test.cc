// mocapdb retarget end to end: a file onto a file, a library take onto a
// file and onto another take, and the errors a user meets.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>

#include "engine/io/motion_file.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/retarget.h"
#include "indexer/synth.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/test_data.h"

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

// Characters from FBX and glTF files (read by ReadMotionFile, their first
// clip giving the mapper its geometry): a synth take onto the first of the
// game characters that map (a synth wave: its feet stand; the Kenney FBX, the
// mannequin glTF; the mapper is being taught more game rigs on another branch)
// and onto the CMU take's .glb, and `mocapdb retarget --out OUT.glb` on the
// character. Measured: both game rigs map; round trips 0.26 % (Kenney), 0.002 %
// (mannequin), 0.44 % (CMU) of the leg, bound 2 %; in 91 contact frames the
// ankles slide 0.0478 leg/s on the source and 0.0476-0.0478 on the characters.
TEST(RetargetCli, OntoFbxAndGltfCharacters) {
  const std::string data = testing::SharedDataDir() + "/interchange";
  const std::string dir = FreshDir("retarget_cli_chars");
  Result<Motion> src = SynthesizeTake("wave", "normal", 3, 30, 9, "mixamo");
  ASSERT_TRUE(src.ok());
  ASSERT_TRUE(WriteBvhFile(*src, dir + "/walk.bvh").ok());
  Result<RetargetRig> from = MakeRetargetRig(*src, "source");
  ASSERT_TRUE(from.ok());
  MotionReadOptions in_process;
  in_process.isolate = false;
  std::vector<std::string> mapped;
  for (const std::string& file :
       {data + "/open/kenney_character_7700_binary.fbx",
        data + "/open/mannequiny.glb", data + "/cmu/cmu_131_01.glb"}) {
    Result<MotionFile> f = ReadMotionFile(file, in_process);
    ASSERT_TRUE(f.ok()) << file << ": " << f.status().message();
    ASSERT_FALSE(f->clips.empty()) << file;
    const Motion& character = f->clips[0].motion;
    Result<RetargetRig> onto = MakeRetargetRig(character, "target");
    const bool cmu = file.find("cmu_131_01") != std::string::npos;
    if (!onto.ok()) {
      // Only the game rigs may fail to map, and then with the parts named.
      ASSERT_FALSE(cmu) << onto.status().message();
      EXPECT_NE(onto.status().message().find("missing parts"),
                std::string::npos)
          << onto.status().message();
      continue;
    }
    mapped.push_back(file);
    RetargetReport report;
    Result<Motion> out = Retarget(*src, *from, *onto, {}, &report);
    ASSERT_TRUE(out.ok()) << file << ": " << out.status().message();
    ASSERT_EQ(out->num_joints(), character.num_joints()) << file;
    for (int j = 0; j < character.num_joints(); ++j)
      EXPECT_EQ(out->skeleton.joints[j].name,
                character.skeleton.joints[j].name);
    EXPECT_EQ(out->num_frames, src->num_frames);
    // The character walks as the source: back onto the source's skeleton
    // within 2 % of its leg; feet slide no more than the source's.
    Result<Motion> back = Retarget(*out, *onto, *from);
    ASSERT_TRUE(back.ok());
    const double trip = 100 * MeanPartDistance(*back, *src, *from);
    EXPECT_LE(trip, 2.0) << file;
    EXPECT_LE(report.output.slide, report.source.slide + 0.005) << file;
    EXPECT_GT(report.contact_frames, 10) << file;
    std::printf(
        "%s: round trip %.3f %% of the leg, %d frames in contact, slide "
        "%.4f -> %.4f leg/s\n",
        file.c_str(), trip, report.contact_frames, report.source.slide,
        report.output.slide);
    // The command line writes the character as .glb, read back on its joints.
    const std::string glb =
        dir + "/out" + std::to_string(mapped.size()) + ".glb";
    const std::string onto_arg =
        f->clips.size() > 1 ? file + "#" + f->clips[0].name : file;
    auto r = RunBinary({"retarget", dir + "/walk.bvh", "--onto", onto_arg,
                        "--out", glb, "--json"});
    ASSERT_EQ(r.exit_code, 0) << r.output;
    Result<MotionFile> written = ReadMotionFile(glb, in_process);
    ASSERT_TRUE(written.ok()) << written.status().message();
    ASSERT_EQ(written->clips.size(), 1u);
    const Motion& w = written->clips[0].motion;
    EXPECT_EQ(w.num_frames, src->num_frames) << file;
    ASSERT_EQ(w.num_joints(), character.num_joints()) << file;
    for (int j = 0; j < w.num_joints(); ++j)
      EXPECT_EQ(w.skeleton.joints[j].name, character.skeleton.joints[j].name);
  }
  // The CMU glb, and at least one game character.
  EXPECT_GE(mapped.size(), 2u);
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
