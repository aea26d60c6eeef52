// The README's quickstart flow (scripts/quickstart-run.sh) at a small size on
// synthetic takes: it must finish, and its outputs must hold what it says —
// the library's counts, query hits, the contact sheet and the exports.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/store/library.h"

namespace mocapdb {
namespace {

using nlohmann::json;

std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

std::uint32_t BigEndian32(const std::string& s, std::size_t at) {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i)
    v = (v << 8) | static_cast<unsigned char>(s[at + i]);
  return v;
}

TEST(Quickstart, SmallRunAnswersQueriesAndDrawsTheSheet) {
  const std::filesystem::path out =
      std::filesystem::path(::testing::TempDir()) /
      ("mocapdb_quickstart_" + std::to_string(getpid()));
  std::filesystem::remove_all(out);
  const std::string cmd = "cd '" MOCAPDB_SOURCE_DIR "' && BIN='" MOCAPDB_BINARY
                          "' OUT='" +
                          out.string() +
                          "' TAKES=8 "
                          "bash scripts/quickstart-run.sh 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string log;
  char buf[4096];
  while (std::size_t n = fread(buf, 1, sizeof buf, pipe)) log.append(buf, n);
  const int status = pclose(pipe);
  ASSERT_EQ(WEXITSTATUS(status), 0) << log;
  EXPECT_NE(log.find("Where everything is"), std::string::npos) << log;

  // The library: 8 takes, all encoded by the active model, consistent.
  auto lib =
      Library::Open((out / "library.db").string(), LibraryMode::kReadOnly);
  ASSERT_TRUE(lib.ok()) << lib.status().message();
  auto stats = (*lib)->Stats();
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->takes, 8);
  EXPECT_EQ(stats->sessions, 1);
  ASSERT_EQ(stats->per_model.size(), 1u);
  EXPECT_GT(stats->per_model[0].windows, 8);
  auto problems = (*lib)->CheckConsistency();
  ASSERT_TRUE(problems.ok());
  EXPECT_TRUE(problems->empty());
  // Encoded with the shipped model, no training needed.
  auto active = (*lib)->ActiveModel();
  ASSERT_TRUE(active.ok() && active->has_value());
  auto models = (*lib)->ListModels();
  ASSERT_TRUE(models.ok());
  ASSERT_EQ(models->size(), 1u);
  EXPECT_EQ(models->at(0).name, "default (shipped)");
  EXPECT_NE(log.find("registered the shipped default model"),
            std::string::npos)
      << log;
  EXPECT_TRUE(std::filesystem::exists(out / "library.db.index"));

  // Query 1 excludes its own take; query 2 (the file, mirrored) exported
  // each hit.
  const json q1 =
      json::parse(Slurp((out / "query1.json").string()), nullptr, false);
  ASSERT_TRUE(q1.is_object()) << Slurp((out / "query1.json").string());
  ASSERT_GE(q1["hits"].size(), 1u);
  EXPECT_LE(q1["hits"].size(), 5u);
  int rank = 0;
  for (const json& h : q1["hits"]) {
    EXPECT_EQ(h["rank"], ++rank);
    EXPECT_EQ(h["session"], "synth");
    EXPECT_LT(h["start_s"].get<double>(), h["end_s"].get<double>());
  }
  const json q2 =
      json::parse(Slurp((out / "query2.json").string()), nullptr, false);
  ASSERT_TRUE(q2.is_object());
  ASSERT_GE(q2["hits"].size(), 1u);
  int exported = 0;
  for (const auto& e : std::filesystem::directory_iterator(out / "hits"))
    exported += e.path().extension() == ".bvh";
  EXPECT_GE(exported, 1);

  // The contact sheet is a PNG 1,600 px wide with rows of poses under it.
  const std::string png = Slurp((out / "contact-sheet.png").string());
  ASSERT_GT(png.size(), 24u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_EQ(BigEndian32(png, 16), 1600u);
  EXPECT_GE(BigEndian32(png, 20), 700u);
  EXPECT_GT(png.size(), 30000u);
  for (const char* f :
       {"take.html", "keyframes/take.bvh", "keyframes/take.keyframes.json",
        "reconstruction.bvh", "library.json"})
    EXPECT_TRUE(std::filesystem::exists(out / f)) << f;
  std::filesystem::remove_all(out);
}

}  // namespace
}  // namespace mocapdb
