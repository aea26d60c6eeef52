// `mocapdb query` from the command line on a synthetic library with a
// random model: the JSON contract, times, short and malformed clips, a
// skeleton the model does not know, --export, --batch, and ingest keeping
// the index files current.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/canonical_body.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/space_index.h"
#include "indexer/synth.h"
#include "query/search_query.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/io/glb_pose.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

class QueryCli : public testing_support::SharedLibraryTest<QueryCli> {
 public:
  static bool MakeShared() {
    // Per process: ctest runs shards of the cases in parallel processes.
    const std::string tag = "query_cli_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, 12, 5, 5, 9));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/true);
    auto r = RunBinary({"ingest", "--db", *db_, "--session", "synth", "--quiet",
                        "--json", *data_});
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return r.exit_code == 0;
  }

 protected:
  static void TearDownTestSuite() {
    if (!Made()) return;
    std::filesystem::remove_all(*data_);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete db_;
  }
  static json Query(const std::vector<std::string>& args, int want_exit = 0) {
    std::vector<std::string> all = {"query", "--db", *db_, "--json"};
    all.insert(all.end(), args.begin(), args.end());
    auto r = RunBinary(all);
    EXPECT_EQ(r.exit_code, want_exit) << r.output;
    const std::size_t brace = r.output.find('{');
    if (want_exit != 0 || brace == std::string::npos) return json();
    return json::parse(r.output.substr(brace), nullptr, false);
  }
  static std::string FirstTake() {
    auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
    if (!lib) return "";
    auto takes = lib->ListTakes();
    return takes.ok() && !takes->empty() ? takes->front().name : "";
  }
  static std::string* data_;
  static std::string* db_;
};
std::string* QueryCli::data_ = nullptr;
std::string* QueryCli::db_ = nullptr;

TEST_F(QueryCli, IngestWithAModelBuildsTheIndexFile) {
  EXPECT_TRUE(std::filesystem::exists(search::IndexFile(
      search::IndexDir(*db_), 1, search::Space::kLatent, 120)));
}

TEST_F(QueryCli, JsonHasTheDocumentedKeys) {
  const json j = Query({"--take", FirstTake(), "--start", "15f", "--end", "4.5",
                        "-k", "3", "--space", "both"});
  ASSERT_TRUE(j.is_object());
  ASSERT_TRUE(j.contains("hits"));
  ASSERT_GE(j["hits"].size(), 1u);
  ASSERT_LE(j["hits"].size(), 3u);
  for (const char* key :
       {"rank", "session", "take", "start_s", "end_s", "start_frame",
        "end_frame", "match", "match_by", "distance", "score", "space"}) {
    EXPECT_TRUE(j["hits"][0].contains(key)) << key;
  }
  for (const char* key : {"far", "far_threshold"})
    EXPECT_TRUE(j.contains(key)) << key;
  for (const char* key :
       {"load", "encode", "search", "vote", "align", "refine", "total"}) {
    EXPECT_TRUE(j["timings_ms"].contains(key)) << key;
  }
  for (const char* key :
       {"window_s", "query_windows", "candidates", "placed"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["hits"][0]["rank"], 1);
  // Under half a second of motion is refused.
  EXPECT_TRUE(Query({"--take", FirstTake(), "--end", "0.4"}, 2).is_null());
}

TEST_F(QueryCli, TheTakeItselfComesFirstUnlessExcluded) {
  const std::string take = FirstTake();
  json j = Query({"--take", take, "--start", "1", "--end", "5"});
  ASSERT_FALSE(j["hits"].empty());
  EXPECT_EQ(j["hits"][0]["take"], take);
  EXPECT_NEAR(j["hits"][0]["start_s"].get<double>(), 1.0, 0.25);
  EXPECT_NEAR(j["hits"][0]["end_s"].get<double>(), 5.0, 0.25);
  j = Query({"--take", take, "--start", "1", "--end", "5", "--exclude-take"});
  for (const auto& h : j["hits"]) EXPECT_NE(h["take"], take);
}

// A clip shorter than the longest windows is read with the longest that
// fit in it, from its own frames: 1.5 s with 1 s windows, 0.6 s with 0.5 s.
TEST_F(QueryCli, ShortClipsAreReadWithShorterWindows) {
  for (const auto& [end, window] : std::vector<std::pair<std::string, double>>{
           {"2.5", 1.0}, {"1.6", 0.5}}) {
    const json j = Query({"--take", FirstTake(), "--start", "1", "--end", end});
    ASSERT_FALSE(j["hits"].empty()) << end;
    EXPECT_DOUBLE_EQ(j["window_s"].get<double>(), window) << end;
    EXPECT_EQ(j["hits"][0]["take"], FirstTake()) << end;
    EXPECT_NEAR(j["hits"][0]["start_s"].get<double>(), 1.0, 0.1) << end;
    EXPECT_EQ(j["notes"].dump().find("padded"), std::string::npos);
  }
}

// Every hit carries the figure it was ranked by, in the JSON and the text
// table, never rising down the list; the result says whether the best hit
// is far, with the threshold it was judged by.
TEST_F(QueryCli, EachHitShowsTheMatchItIsRankedBy) {
  const std::string take = FirstTake();
  const std::vector<std::vector<std::string>> queries = {
      {"--take", take, "--start", "1", "--end", "2"},
      {"--take", take, "--start", "0.5", "--end", "5", "--space", "both"},
      {"--take", take, "--match", "whole", "--no-refine"},
      {"--take", take, "--match", "whole", "--space", "codes"},
      {"--take", take, "--match", "whole", "--exclude-take"}};
  for (std::vector<std::string> q : queries) {
    q.insert(q.end(), {"-k", "12"});
    const std::string what = json(q).dump();
    const json j = Query(q);
    ASSERT_FALSE(j["hits"].empty()) << what;
    double last = -1;
    for (const json& h : j["hits"]) {
      const double m = h["match"].get<double>();
      EXPECT_GE(m, last) << what << " " << h.dump();
      last = m;
      const std::string by = h["match_by"];
      EXPECT_TRUE(by == "placed" || by == "aligned" || by == "aligned x frames")
          << by;
      if (by == "placed") {
        EXPECT_EQ(m, h["motion_distance"].get<double>());
      }
    }
    // 12 synthetic takes of 5-9 s: each of these kinds has the 8 clips a
    // threshold needs (not so 3-window cuts of 4 s windows, 5.5 s long).
    ASSERT_TRUE(j["far"].is_boolean()) << what << " " << j["far"].dump();
    const json& t = j["far_threshold"];
    EXPECT_EQ(t["percentile"], kFarPercentile);
    EXPECT_GE(t["samples"].get<int>(), kFarMinSamples);
    EXPECT_EQ(j["far"].get<bool>(),
              j["hits"][0]["match"].get<double>() > t["value"].get<double>());
    std::vector<std::string> args = {"query", "--db", *db_};
    args.insert(args.end(), q.begin(), q.end());
    const auto text = RunBinary(args);
    ASSERT_EQ(text.exit_code, 0) << text.output;
    EXPECT_NE(text.output.find("  match by "), std::string::npos)
        << text.output;
    char first[32];
    std::snprintf(first, sizeof first, " %.4f ",
                  j["hits"][0]["match"].get<double>());
    EXPECT_NE(text.output.find(first), std::string::npos)
        << first << " not in\n"
        << text.output;
    EXPECT_EQ(text.output.find("far: nothing") != std::string::npos,
              j["far"].get<bool>())
        << text.output;
  }
}

// A query past the threshold is told so, in the JSON and the text: here
// the cached threshold of whole takes is set below any other take's match
// (the file is read by the next engine, so by the next command).
TEST_F(QueryCli, AFarQueryGetsTheNote) {
  const std::vector<std::string> q = {"--take", FirstTake(), "--match", "whole",
                                      "--exclude-take"};
  const json before = Query(q);
  ASSERT_EQ(before["far"], false) << before.dump();
  const std::string file =
      search::IndexDir(*db_) + "/model-1-far.json";  // FarThresholdFile
  const json saved = json::parse(std::ifstream(file), nullptr, false);
  ASSERT_TRUE(saved.is_object()) << file;
  json edited = saved;
  int set = 0;
  for (auto& [key, t] : edited["thresholds"].items()) {
    if (key.rfind("whole/", 0) == 0) t["value"] = 1e-6, ++set;
  }
  ASSERT_GT(set, 0) << saved.dump();
  std::ofstream(file) << edited.dump();
  const json j = Query(q);
  std::vector<std::string> args = {"query", "--db", *db_};
  args.insert(args.end(), q.begin(), q.end());
  const auto text = RunBinary(args);
  std::ofstream(file) << saved.dump();
  ASSERT_EQ(j["far"], true) << j.dump();
  EXPECT_EQ(j["far_threshold"]["value"], 1e-6);
  EXPECT_NE(
      j["far_threshold"]["calibration"].get<std::string>().find("whole takes"),
      std::string::npos);
  ASSERT_EQ(text.exit_code, 0) << text.output;
  EXPECT_NE(text.output.find("far: nothing in the library is close"),
            std::string::npos)
      << text.output;
}

// A clip of one or two windows is ranked by its placed distance: refined
// hits first, in that order, and the text table shows it beside the
// alignment's distance.
TEST_F(QueryCli, ShortClipsRankByThePlacedDistanceTheTableShows) {
  const std::vector<std::string> clip = {"--take", FirstTake(), "--start", "1",
                                         "--end",  "2",         "-k",      "8"};
  const json j = Query(clip);
  ASSERT_LE(j["query_windows"].get<int>(), 2);
  ASSERT_GE(j["hits"].size(), 2u);
  double last = -1;
  bool unrefined_seen = false;
  for (const auto& h : j["hits"]) {
    if (!h.contains("motion_distance")) {
      unrefined_seen = true;
      continue;
    }
    EXPECT_FALSE(unrefined_seen) << "a refined hit after an unrefined one";
    const double d = h["motion_distance"].get<double>();
    EXPECT_GE(d, last) << h.dump();
    last = d;
  }
  std::vector<std::string> args = {"query", "--db", *db_};
  args.insert(args.end(), clip.begin(), clip.end());
  const auto text = RunBinary(args);
  ASSERT_EQ(text.exit_code, 0) << text.output;
  EXPECT_NE(text.output.find(" placed "), std::string::npos) << text.output;
  // The header counts in the right number ("1 window of 1 s").
  const int windows = j["query_windows"].get<int>();
  const std::string count =
      std::to_string(windows) + (windows == 1 ? " window of " : " windows of ");
  EXPECT_NE(text.output.find(count), std::string::npos) << text.output;
  char first[32];
  std::snprintf(first, sizeof first, " %.4f ",
                j["hits"][0]["motion_distance"].get<double>());
  EXPECT_NE(text.output.find(first), std::string::npos) << first << " not in\n"
                                                        << text.output;
}

// LibTorch (libmocapdb_torch.so) is loaded only by what needs a model: with
// the backend pointed at a missing file, listings work and a query fails
// with a message that names the file and the variable.
TEST_F(QueryCli, OnlyCommandsThatNeedTheModelLoadItsBackend) {
  const std::string take = FirstTake();
  const std::string missing = "/nonexistent/libmocapdb_torch.so";
  setenv("MOCAPDB_MODEL_BACKEND", missing.c_str(), 1);
  const auto takes = RunBinary({"takes", "--db", *db_, "--json"});
  const auto stats = RunBinary({"stats", "--db", *db_});
  const auto query =
      RunBinary({"query", "--db", *db_, "--take", take, "--end", "2"});
  unsetenv("MOCAPDB_MODEL_BACKEND");
  EXPECT_EQ(takes.exit_code, 0) << takes.output;
  EXPECT_NE(takes.output.find(take), std::string::npos) << takes.output;
  EXPECT_EQ(stats.exit_code, 0) << stats.output;
  EXPECT_EQ(query.exit_code, 1) << query.output;
  EXPECT_NE(query.output.find("cannot load the model backend"),
            std::string::npos)
      << query.output;
  EXPECT_NE(query.output.find(missing + ": no such file"), std::string::npos)
      << query.output;
  EXPECT_NE(query.output.find("MOCAPDB_MODEL_BACKEND"), std::string::npos);
}

TEST_F(QueryCli, BadTimesAndMissingClipsAreUsageErrors) {
  auto r = RunBinary(
      {"query", "--db", *db_, "--take", FirstTake(), "--start", "abc"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("'abc' is not a time"), std::string::npos)
      << r.output;
  r = RunBinary({"query", "--db", *db_});
  EXPECT_EQ(r.exit_code, 2);
  r = RunBinary({"query", "--db", *db_, "--take", FirstTake(), "--start", "50",
                 "--end", "60"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("do not lie within the clip"), std::string::npos)
      << r.output;
  r = RunBinary({"query", "--db", *db_, "/nonexistent/clip.bvh"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/nonexistent/clip.bvh"), std::string::npos);
}

// A skeleton that cannot be mapped onto the canonical body is refused with
// the parts it lacks.
TEST_F(QueryCli, AnUnmappableClipIsAClearError) {
  const std::string clip =
      FreshDir("query_cli_chain" + std::to_string(getpid())) + "/chain.bvh";
  Motion m;
  m.fps = 30;
  m.skeleton.joints.push_back({"a", -1, Eigen::Vector3d::Zero(), {}, {}});
  m.skeleton.joints[0].channels = {
      ChannelType::kXposition, ChannelType::kYposition,
      ChannelType::kZposition, ChannelType::kZrotation,
      ChannelType::kXrotation, ChannelType::kYrotation};
  for (int j = 1; j < 4; ++j) {
    Joint c;
    c.name = "j" + std::to_string(j);
    c.parent = j - 1;
    c.offset = Eigen::Vector3d(0, 10, 0);
    c.channels = {ChannelType::kZrotation, ChannelType::kXrotation,
                  ChannelType::kYrotation};
    m.skeleton.joints.push_back(c);
  }
  m.skeleton.end_sites.push_back({3, Eigen::Vector3d(0, 5, 0)});
  m.Resize(60);
  ASSERT_TRUE(WriteBvhFile(m, clip).ok());
  auto r = RunBinary({"query", "--db", *db_, clip});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("cannot be mapped onto the canonical body"),
            std::string::npos)
      << r.output;
}

// The same motion on another convention's skeleton (mocapdb synth writes
// each take on any of them) finds its library take first: the features are
// the canonical body's, so even this fixture's untrained model sees two
// near-identical clips.
TEST_F(QueryCli, ASkeletonOfAnotherConventionFindsTheSameMotion) {
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  const TakeInfo take = lib->ListTakes()->front();
  const std::string dir =
      FreshDir("query_cli_convention" + std::to_string(getpid()));
  // The fixture's takes are synth takes 0..11 of seed 5; the same seed and
  // index on another skeleton is the same motion.
  auto r =
      RunBinary({"synth", dir, "--takes", "12", "--seed", "5", "--min-seconds",
                 "5", "--max-seconds", "9", "--skeleton", "mixamo"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::string clip;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.path().stem().string() == take.name && e.path().extension() == ".bvh")
      clip = e.path().string();
  }
  ASSERT_FALSE(clip.empty()) << "no " << take.name << " in " << dir;
  const json j = Query({clip, "--start", "1", "--end", "4", "-k", "3"});
  ASSERT_FALSE(j["hits"].empty());
  EXPECT_EQ(j["hits"][0]["take"], take.name);
  EXPECT_NEAR(j["hits"][0]["start_s"].get<double>(), 1.0, 0.1);
  EXPECT_NE(j["notes"].dump().find("read as mixamo"), std::string::npos)
      << j["notes"].dump();
}

TEST_F(QueryCli, ExportWritesEachHitAsABvhOfItsSegment) {
  const std::string dir =
      FreshDir("query_cli_export" + std::to_string(getpid()));
  const json j = Query({"--take", FirstTake(), "--start", "1", "--end", "5",
                        "-k", "3", "--export", dir});
  ASSERT_FALSE(j["hits"].empty());
  for (const auto& h : j["hits"]) {
    const std::string file = h["exported"];
    auto m = ReadBvhFile(file);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->num_frames,
              h["end_frame"].get<int>() - h["start_frame"].get<int>());
  }
}

// --format glb: the same hits as .glb files, posed (tinygltf and glTF's
// rules) where the BVH export of the same query puts every joint, cm -> m.
TEST_F(QueryCli, ExportGlbWritesTheHitsAsGltf) {
  const std::string dir = FreshDir("query_cli_glb" + std::to_string(getpid()));
  const std::vector<std::string> q = {"--take", FirstTake(), "--start", "1",
                                      "--end",  "5",         "-k",      "3"};
  std::vector<std::string> args = q;
  for (const char* a : {"--export", "", "--format", "glb"}) args.push_back(a);
  args[q.size() + 1] = dir + "/glb";
  const json j = Query(args);
  args = q;
  args.push_back("--export");
  args.push_back(dir + "/bvh");
  const json b = Query(args);
  ASSERT_FALSE(j["hits"].empty());
  ASSERT_EQ(j["hits"].size(), b["hits"].size());
  for (std::size_t i = 0; i < j["hits"].size(); ++i) {
    const std::string file = j["hits"][i]["exported"];
    EXPECT_EQ(std::filesystem::path(file).extension(), ".glb");
    std::ifstream in(file, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), {});
    testing::GlbTake g;
    std::string why;
    ASSERT_TRUE(testing::LoadGlb(bytes, &g, &why)) << file << ": " << why;
    auto m = ReadBvhFile(b["hits"][i]["exported"].get<std::string>());
    ASSERT_TRUE(m.ok()) << m.status().message();
    ASSERT_EQ(g.num_keys(), m->num_frames);
    ASSERT_EQ(static_cast<int>(g.names.size()), m->num_joints());
    EXPECT_EQ(g.names[0], m->skeleton.joints[0].name);
    const GlobalPositions gp = ComputeGlobalPositions(*m);
    double worst = 0;
    for (int f = 0; f < m->num_frames; ++f) {
      const auto p = g.PoseAtKey(f);
      for (int jt = 0; jt < m->num_joints(); ++jt)
        worst = std::max(worst, (p[jt] - 0.01 * gp.at(f, jt)).norm());
    }
    EXPECT_LE(worst, 1e-3) << file;
  }
  auto r = RunBinary({"query", "--db", *db_, "--take", FirstTake(), "--export",
                      dir, "--format", "fbx"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--format must be bvh or glb"), std::string::npos)
      << r.output;
  r = RunBinary(
      {"query", "--db", *db_, "--take", FirstTake(), "--format", "glb"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--format applies to --export"), std::string::npos)
      << r.output;
}

TEST_F(QueryCli, ExportCanonicalWritesTheHitsOnTheCanonicalBody) {
  const std::string dir =
      FreshDir("query_cli_export_canonical" + std::to_string(getpid()));
  const json j = Query({"--take", FirstTake(), "--start", "1", "--end", "5",
                        "-k", "3", "--export", dir, "--canonical"});
  ASSERT_FALSE(j["hits"].empty());
  for (const auto& h : j["hits"]) {
    auto m = ReadBvhFile(h["exported"].get<std::string>());
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->num_frames,
              h["end_frame"].get<int>() - h["start_frame"].get<int>());
    ASSERT_EQ(m->num_joints(), kNumBodyParts);
    EXPECT_EQ(m->skeleton.joints[0].name, "pelvis");
    EXPECT_EQ(m->skeleton.joints[kNumBodyParts - 1].name, "toe_r");
  }
  auto r =
      RunBinary({"query", "--db", *db_, "--take", FirstTake(), "--canonical"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--canonical applies to --export"), std::string::npos)
      << r.output;
}

// --export --onto: each hit on a character's skeleton (the UE mannequin,
// a BVH file), its segment's frame count kept.
TEST_F(QueryCli, ExportOntoWritesTheHitsOnTheCharacter) {
  const std::string dir =
      FreshDir("query_cli_export_onto" + std::to_string(getpid()));
  Result<Motion> ue = SynthesizeTake("walk", "normal", 1, 30, 2, "unreal");
  ASSERT_TRUE(ue.ok());
  const std::string character = dir + "/ue.bvh";
  ASSERT_TRUE(WriteBvhFile(*ue, character).ok());
  const json j =
      Query({"--take", FirstTake(), "--start", "1", "--end", "5", "-k", "2",
             "--export", dir + "/hits", "--onto", character});
  ASSERT_FALSE(j["hits"].empty());
  for (const auto& h : j["hits"]) {
    auto m = ReadBvhFile(h["exported"].get<std::string>());
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->num_frames,
              h["end_frame"].get<int>() - h["start_frame"].get<int>());
    ASSERT_EQ(m->num_joints(), ue->num_joints());
    EXPECT_EQ(m->skeleton.joints[1].name, "pelvis");
  }
  auto r = RunBinary(
      {"query", "--db", *db_, "--take", FirstTake(), "--onto", character});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--onto applies to --export"), std::string::npos)
      << r.output;
}

TEST_F(QueryCli, BatchAnswersEveryLineAndNamesTheBadOne) {
  const std::string file =
      FreshDir("query_cli_batch" + std::to_string(getpid())) + "/queries.txt";
  {
    std::ofstream out(file);
    out << "# one query per line\n"
        << "--take " << FirstTake() << " --end 4 -k 2\n"
        << "\n"
        << "--take no-such-take\n"
        << "--take " << FirstTake() << " --start 1 --end 4.5 --space codes\n";
  }
  auto r = RunBinary({"query", "--db", *db_, "--batch", file, "--json"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find(file + ":4:"), std::string::npos) << r.output;
  int objects = 0;
  std::istringstream lines(r.output);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] != '{') continue;
    const json j = json::parse(line);
    EXPECT_FALSE(j["hits"].empty());
    ++objects;
  }
  EXPECT_EQ(objects, 2);
}

TEST_F(QueryCli, IngestAppendsNewWindowsToTheIndex) {
  const std::string more =
      SynthDir("query_cli_more" + std::to_string(getpid()), 3, 77, 5, 6);
  auto r = RunBinary(
      {"ingest", "--db", *db_, "--session", "more", "--json", "--quiet", more});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json j = json::parse(r.output.substr(r.output.find('{')));
  EXPECT_GT(j["windows"].get<int>(), 0);
  // Appended to the existing file: nothing was rebuilt.
  for (const auto& n : j["index_notes"]) {
    EXPECT_EQ(n.get<std::string>().find("rebuilding"), std::string::npos) << n;
  }
  // The new takes are found.
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  TakeFilter f;
  f.session = "more";
  const TakeInfo t = lib->ListTakes(f)->front();
  const json q =
      Query({"--take", "more/" + t.name, "--start", "0.5", "--end", "4.5"});
  ASSERT_FALSE(q["hits"].empty());
  EXPECT_EQ(q["hits"][0]["take"], t.name);
  EXPECT_EQ(q["hits"][0]["session"], "more");
}

}  // namespace
}  // namespace mocapdb
