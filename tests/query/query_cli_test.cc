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
#include "engine/motion/motion_ops.h"
#include "engine/search/space_index.h"
#include "query/search_query.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

class QueryCli : public ::testing::Test {
 protected:
  // Made by the first case to run, not in SetUpTestSuite: a failure there
  // makes gtest report every case as skipped, which ctest counts as passed.
  static void MakeShared() {
    // Per process: ctest runs each case in its own process, two at a time.
    const std::string tag = "query_cli_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, 12, 5, 5, 9));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/true);
    auto r = RunBinary({"ingest", "--db", *db_, "--session", "synth", "--quiet",
                        "--json", *data_});
    EXPECT_EQ(r.exit_code, 0) << r.output;
    suite_ok_ = r.exit_code == 0 && !HasFailure();
  }
  void SetUp() override {
    if (!made_) {
      made_ = true;
      MakeShared();
    }
    ASSERT_TRUE(suite_ok_) << "the fixture's library could not be made";
  }
  static inline bool made_ = false;
  static inline bool suite_ok_ = false;
  static void TearDownTestSuite() {
    if (!made_) return;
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
  EXPECT_TRUE(std::filesystem::exists(
      search::IndexFile(search::IndexDir(*db_), 1, search::Space::kLatent)));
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
        "end_frame", "distance", "score", "space"}) {
    EXPECT_TRUE(j["hits"][0].contains(key)) << key;
  }
  for (const char* key : {"load", "encode", "search", "vote", "total"}) {
    EXPECT_TRUE(j["timings_ms"].contains(key)) << key;
  }
  EXPECT_EQ(j["hits"][0]["rank"], 1);
  // Under 1 s of motion is refused.
  EXPECT_TRUE(Query({"--take", FirstTake(), "--end", "0.9"}, 2).is_null());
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

TEST_F(QueryCli, AShortClipIsAnsweredWithANote) {
  const json j = Query({"--take", FirstTake(), "--start", "1", "--end", "2.5"});
  ASSERT_FALSE(j["hits"].empty());
  ASSERT_FALSE(j["notes"].empty());
  EXPECT_NE(j["notes"][0].get<std::string>().find("padded"), std::string::npos);
  EXPECT_EQ(j["hits"][0]["take"], FirstTake());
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

TEST_F(QueryCli, AnotherSkeletonIsAClearError) {
  const std::string cmu = testing::CmuFiles().front();
  auto r = RunBinary({"query", "--db", *db_, cmu, "--end", "4"});
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("skeleton does not match the model"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("mapping by joint names failed"), std::string::npos)
      << r.output;
}

TEST_F(QueryCli, JointsAreMappedByName) {
  // The library's skeleton with an extra leaf joint: the model does not know
  // it, but every joint it needs is there under its name.
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  const TakeInfo take = lib->ListTakes()->front();
  Motion m = *lib->LoadMotion(take.id);
  Motion extra = m;
  Joint prop;
  prop.name = "Prop";
  prop.parent = 0;
  prop.offset = Eigen::Vector3d(0, 10, 0);
  prop.channels = m.skeleton.joints[1].channels;
  extra.skeleton.joints.push_back(prop);
  extra.rotations.clear();
  extra.translations.clear();
  for (int f = 0; f < m.num_frames; ++f) {
    for (int j = 0; j < m.num_joints(); ++j) {
      extra.rotations.push_back(m.rotation(f, j));
      extra.translations.push_back(m.translations[m.index(f, j)]);
    }
    extra.rotations.push_back(Eigen::Quaterniond::Identity());
    extra.translations.push_back(prop.offset);
  }
  auto mapped = MapByJointNames(extra, m.skeleton);
  ASSERT_TRUE(mapped.ok()) << mapped.status().message();
  ASSERT_EQ(mapped->num_joints(), m.num_joints());
  for (std::size_t i = 0; i < m.rotations.size(); ++i) {
    ASSERT_TRUE(mapped->rotations[i].isApprox(m.rotations[i]));
  }
  Skeleton missing = m.skeleton;
  missing.joints.back().name = "NoSuchJoint";
  auto bad = MapByJointNames(m, missing);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("NoSuchJoint"), std::string::npos);

  const std::string clip =
      FreshDir("query_cli_mapped" + std::to_string(getpid())) + "/extra.bvh";
  ASSERT_TRUE(WriteBvhFile(extra, clip).ok());
  const json j = Query({clip, "--start", "1", "--end", "5"});
  ASSERT_FALSE(j["hits"].empty());
  EXPECT_EQ(j["hits"][0]["take"], take.name);
  EXPECT_NE(j["notes"].dump().find("mapped by name"), std::string::npos);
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
