#include "tests/indexer/library_fixtures.h"

#include <sqlite3.h>

#include <random>

#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "indexer/encode.h"

namespace mocapdb::testing_support {

void PrepareLibrary(const std::string& db, const std::string& /*data*/,
                    bool with_model) {
  for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(db + s);
  auto lib = LibraryAt(db);
  ASSERT_TRUE(lib);
  if (!with_model) return;
  static const std::string bytes = [] {
    FeatureStats stats;
    stats.mean.assign(kFeatureDim, 0.0f);
    stats.std.assign(kFeatureDim, 1.0f);
    auto model = KeyframeModel::Create(ModelConfig(), stats, 7);
    EXPECT_TRUE(model.ok()) << model.status().message();
    return model.ok() ? (*model)->ToBytes() : std::string();
  }();
  auto model = KeyframeModel::FromBytes(bytes, "test model");
  ASSERT_TRUE(model.ok());
  auto id = RegisterModel(lib.get(), **model, "random");
  ASSERT_TRUE(id.ok()) << id.status().message();
  ASSERT_TRUE(lib->SetActiveModel(*id).ok());
}

}  // namespace mocapdb::testing_support

namespace mocapdb {
using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

// kill -9 at random moments: the library stays consistent, no take is
// partial, and a re-run ends with exactly the expected counts.
void KillTrials(const std::string& name, int trials, bool with_model) {
  const int kTakes = 150;
  const std::string data = SynthDir(name, kTakes, 11, 2, 5);
  const std::string dir = FreshDir(name + "_db");
  std::mt19937_64 rng(123);
  // Time the process start-up (LibTorch loads first) and a whole run, to aim
  // the kills at the ingest itself.
  auto seconds_since = [](std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t)
        .count();
  };
  auto t_start = std::chrono::steady_clock::now();
  ASSERT_EQ(RunBinary({"--version"}).exit_code, 0);
  const double startup_s = seconds_since(t_start);
  const std::string probe = dir + "/probe.db";
  testing_support::PrepareLibrary(probe, data, with_model);
  const auto t0 = std::chrono::steady_clock::now();
  auto full =
      RunBinary({"ingest", "--db", probe, "--session", "s", "--quiet", data});
  const double full_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  ASSERT_EQ(full.exit_code, 0) << full.output;
  std::printf("kill trials: start-up %.3f s, whole ingest %.3f s\n", startup_s,
              full_s);
  const std::int64_t expected_windows =
      LibraryAt(probe)->Stats()->per_model.empty()
          ? 0
          : LibraryAt(probe)->Stats()->per_model[0].windows;
  int partial = 0;
  for (int trial = 0; trial < trials; ++trial) {
    const std::string db = dir + "/t" + std::to_string(trial) + ".db";
    testing_support::PrepareLibrary(db, data, with_model);
    // Most kills land inside the ingest: once a reader sees a random number
    // of takes committed, after a random 0-20 ms more (so at any point of
    // the next transactions). Every fifth is timed from the spawn instead
    // (start-up, opening, the first takes).
    const bool from_spawn = trial % 5 == 4;
    std::uniform_int_distribution<int> after_takes(1, kTakes - 10);
    const int target = after_takes(rng);
    std::uniform_real_distribution<double> when(0, from_spawn ? full_s : 0.02);
    const int killed_after_ms = static_cast<int>(1000 * when(rng));
    sqlite3* reader = nullptr;
    ASSERT_EQ(
        sqlite3_open_v2(db.c_str(), &reader, SQLITE_OPEN_READONLY, nullptr),
        SQLITE_OK);
    testing_support::RunAndKill(
        {"ingest", "--db", db, "--session", "s", "--quiet", data},
        killed_after_ms, [&] {
          if (from_spawn) return true;
          sqlite3_stmt* q = nullptr;
          int n = 0;
          if (sqlite3_prepare_v2(reader, "SELECT count(*) FROM takes", -1, &q,
                                 nullptr) == SQLITE_OK &&
              sqlite3_step(q) == SQLITE_ROW) {
            n = sqlite3_column_int(q, 0);
          }
          sqlite3_finalize(q);
          return n >= target;
        });
    sqlite3_close(reader);
    {
      auto lib = LibraryAt(db, LibraryMode::kReadOnly);
      auto problems = lib->CheckConsistency();
      ASSERT_TRUE(problems.ok()) << problems.status().message();
      EXPECT_TRUE(problems->empty())
          << "trial " << trial << ": " << (*problems)[0];
      const std::int64_t n = lib->Stats()->takes;
      if (n > 0 && n < kTakes) ++partial;
      auto listed = lib->ListTakes();
      ASSERT_TRUE(listed.ok());
      for (const TakeInfo& t : *listed) {
        ASSERT_TRUE(lib->LoadMotion(t.id).ok()) << "trial " << trial;
        if (with_model) {
          EXPECT_EQ(t.encoded_by.size(), 1u) << "take without its windows";
        }
      }
    }
    auto rerun =
        RunBinary({"ingest", "--db", db, "--session", "s", "--quiet", data});
    ASSERT_EQ(rerun.exit_code, 0) << rerun.output;
    auto lib = LibraryAt(db, LibraryMode::kReadOnly);
    auto st = lib->Stats();
    EXPECT_EQ(st->takes, kTakes) << "trial " << trial;
    EXPECT_EQ(st->sessions, 1);
    if (with_model) {
      ASSERT_EQ(st->per_model.size(), 1u);
      EXPECT_EQ(st->per_model[0].windows, expected_windows);
      EXPECT_EQ(st->per_model[0].encoded_takes, kTakes);
    }
    EXPECT_TRUE(lib->CheckConsistency()->empty());
  }
  std::printf("kill trials: %d of %d left a partial library\n", partial,
              trials);
  // The kills must have landed mid-ingest often enough to mean something.
  EXPECT_GE(partial, trials / 4) << "kills rarely hit a running ingest";
}

}  // namespace mocapdb
