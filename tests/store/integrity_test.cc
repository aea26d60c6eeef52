// Backups and integrity: `mocapdb backup` while another process ingests, and
// `stats --check` on a healthy library, a damaged motion BLOB and a damaged
// model file, each with its exact message.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "indexer/default_model.h"
#include "indexer/ingest.h"
#include "indexer/library_check.h"
#include "tests/indexer/library_fixtures.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::Spawn;
using testing_support::SynthDir;

// A library of `takes` synth takes (not encoded) and the shipped model's
// file registered as model 1, at FreshDir(name)/lib.db.
std::string MakeLibrary(const std::string& name, int takes) {
  const std::string data = SynthDir(name, takes, 21, 2, 4);
  const std::string db = FreshDir(name + "_db") + "/lib.db";
  auto lib = LibraryAt(db);
  IngestOptions o;
  o.session.name = "s";
  o.paths = {data};
  o.progress = false;
  o.encode = false;
  o.use_default_model = false;
  auto r = Ingest(lib.get(), o);
  EXPECT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r.ok() ? r->ingested : 0, takes);
  EXPECT_FALSE(DefaultModelBytes().empty()) << "the build ships no model";
  NewModel m;
  m.name = "shipped copy";
  m.variant = "vq";
  m.spacing = "learned";
  m.fps = 30;
  m.window_frames = 120;
  m.keyframes = 16;
  m.channels = 32;
  m.skeleton_signature = "canonical";
  m.config_json = "{}";
  m.bytes = std::string(DefaultModelBytes());
  auto id = lib->AddModel(m);
  EXPECT_TRUE(id.ok()) << id.status().message();
  EXPECT_EQ(id.ok() ? *id : 0, 1);
  return db;
}

// One byte of a BLOB changed in place, as a failing disk or a stray write
// would: byte `at` (1-based) of `column` in the row.
void FlipByte(const std::string& db, const std::string& table,
              const std::string& column, const std::string& where, int at) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  const std::string pos = std::to_string(at);
  const std::string sql =
      "UPDATE " + table + " SET " + column + " = substr(" + column + ", 1, " +
      std::to_string(at - 1) + ") || CASE WHEN substr(" + column + ", " + pos +
      ", 1) = x'00' THEN x'01' ELSE x'00' END || substr(" + column + ", " +
      std::to_string(at + 1) + ") WHERE " + where;
  char* err = nullptr;
  EXPECT_EQ(sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK)
      << (err ? err : "");
  sqlite3_free(err);
  EXPECT_EQ(sqlite3_changes(h), 1);
  sqlite3_close(h);
}

TEST(Integrity, AHealthyLibraryPassesTheCheck) {
  const std::string db = MakeLibrary("healthy", 4);
  {
    auto lib = LibraryAt(db, LibraryMode::kReadOnly);
    ASSERT_TRUE(lib);
    EXPECT_EQ(lib->schema_version(), 4);
    auto problems = CheckLibrary(*lib);
    ASSERT_TRUE(problems.ok()) << problems.status().message();
    EXPECT_EQ(*problems, std::vector<std::string>{});
  }
  auto cli = RunBinary({"stats", "--db", db, "--check"});
  EXPECT_EQ(cli.exit_code, 0) << cli.output;
  EXPECT_NE(cli.output.find("\ncheck       ok\n"), std::string::npos)
      << cli.output;
}

TEST(Integrity, ADamagedMotionBlobIsNamedByTake) {
  const std::string db = MakeLibrary("bad_motion", 4);
  std::string name;
  {
    auto lib = LibraryAt(db, LibraryMode::kReadOnly);
    ASSERT_TRUE(lib);
    auto take = lib->FindTake("2");
    ASSERT_TRUE(take.ok()) << take.status().message();
    name = take->name;
  }
  // Inside the per-frame data, past the header: still a well-formed BLOB of
  // the right size, so only the hash tells.
  FlipByte(db, "take_motion", "data", "take_id = 2", 200);
  const std::string expected = "take 2 's/" + name +
                               "': its stored motion does not match its hash "
                               "(the BLOB was changed after it was written)";
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib);
  auto problems = CheckLibrary(*lib);
  ASSERT_TRUE(problems.ok()) << problems.status().message();
  EXPECT_EQ(*problems, std::vector<std::string>{expected});
  auto cli = RunBinary({"stats", "--db", db, "--check"});
  EXPECT_EQ(cli.exit_code, 1) << cli.output;
  EXPECT_NE(cli.output.find("\nproblem     " + expected + "\n"),
            std::string::npos)
      << cli.output;
  auto json = RunBinary({"stats", "--db", db, "--check", "--json"});
  EXPECT_EQ(json.exit_code, 1);
  EXPECT_NE(json.output.find("\"problems\": [\n    \"" + expected + "\""),
            std::string::npos)
      << json.output;
}

TEST(Integrity, ADamagedModelFileIsNamedByModel) {
  const std::string db = MakeLibrary("bad_model", 3);
  FlipByte(db, "models", "data", "id = 1", 5000);
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib);
  auto problems = CheckLibrary(*lib);
  ASSERT_TRUE(problems.ok()) << problems.status().message();
  EXPECT_EQ(*problems,
            std::vector<std::string>{
                "model 1 'shipped copy': fails its checksum (the model file "
                "is truncated or damaged)"});
  auto cli = RunBinary({"stats", "--db", db, "--check"});
  EXPECT_EQ(cli.exit_code, 1) << cli.output;
}

// Copies taken while `mocapdb ingest` runs in another process: each opens,
// passes the whole check, and holds the first N takes of the finished
// library, whole (motion and row agree), for some N.
TEST(Integrity, ABackupDuringAnIngestHoldsAPrefixOfWholeTakes) {
  const int kTakes = 120;
  const std::string data = SynthDir("backup", kTakes, 23, 2, 4);
  const std::string dir = FreshDir("backup_db");
  const std::string db = dir + "/lib.db";
  auto first = RunBinary({"ingest", "--db", db, "--session", "warm", "--quiet",
                          "--no-encode", SynthDir("warm", 2, 3)});
  ASSERT_EQ(first.exit_code, 0) << first.output;
  auto source = LibraryAt(db, LibraryMode::kReadOnly);
  ASSERT_TRUE(source);
  const pid_t ingest = Spawn({"ingest", "--db", db, "--session", "s", "--quiet",
                              "--no-encode", "--threads", "1", data});
  std::vector<std::string> copies;
  int status = 0;
  for (int i = 0; waitpid(ingest, &status, WNOHANG) == 0 && i < 400; ++i) {
    const std::string out = dir + "/copy" + std::to_string(i) + ".db";
    auto r = source->Backup(out);
    ASSERT_TRUE(r.ok()) << r.status().message();
    copies.push_back(out);
  }
  if (waitpid(ingest, &status, WNOHANG) == 0) waitpid(ingest, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0);
  auto done = LibraryAt(db, LibraryMode::kReadOnly);
  ASSERT_TRUE(done);
  // In id order: commit order, which is what a prefix is made of.
  const auto by_id = [](std::vector<TakeInfo>* t) {
    std::sort(t->begin(), t->end(),
              [](const TakeInfo& a, const TakeInfo& b) { return a.id < b.id; });
  };
  auto all = done->ListTakes();
  ASSERT_TRUE(all.ok());
  by_id(&*all);
  ASSERT_EQ(all->size(), static_cast<std::size_t>(kTakes + 2));
  int mid = 0;
  for (const std::string& path : copies) {
    auto copy = LibraryAt(path, LibraryMode::kReadOnly);
    ASSERT_TRUE(copy) << path;
    auto problems = CheckLibrary(*copy);
    ASSERT_TRUE(problems.ok()) << problems.status().message();
    EXPECT_EQ(*problems, std::vector<std::string>{}) << path;
    auto takes = copy->ListTakes();
    ASSERT_TRUE(takes.ok());
    by_id(&*takes);
    ASSERT_LE(takes->size(), all->size());
    mid += takes->size() > 2 && takes->size() < all->size();
    for (std::size_t i = 0; i < takes->size(); ++i) {
      EXPECT_EQ((*takes)[i].id, (*all)[i].id) << path;
      EXPECT_EQ((*takes)[i].name, (*all)[i].name) << path;
      auto m = copy->LoadMotion((*takes)[i].id);
      ASSERT_TRUE(m.ok()) << m.status().message();
      EXPECT_EQ(m->num_frames, (*takes)[i].num_frames);
    }
  }
  std::printf("%zu copies during the ingest, %d of them part-way\n",
              copies.size(), mid);
  EXPECT_GT(mid, 0);
  // The CLI: a copy, then a refusal to overwrite it.
  const std::string out = dir + "/cli.db";
  auto cli = RunBinary({"backup", "--db", db, out});
  EXPECT_EQ(cli.exit_code, 0) << cli.output;
  EXPECT_EQ(cli.output.rfind("backed up " + db + " to " + out + ": " +
                                 std::to_string(kTakes + 2) +
                                 " takes, 0 "
                                 "models, ",
                             0),
            0u)
      << cli.output;
  auto again = RunBinary({"backup", "--db", db, out});
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_EQ(again.output,
            "mocapdb backup: " + out + ": exists; back up to a new file\n");
}

}  // namespace
}  // namespace mocapdb
