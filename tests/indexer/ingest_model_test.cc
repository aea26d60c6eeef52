// Ingest and reindex with a model (LibTorch): windows go in with their take,
// kill -9 keeps them whole, reindex resumes, train --db registers a model.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "indexer/default_model.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/test_backends.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

TEST(IngestKill, WithModelTenTrials) { KillTrials("kill_model", 10, true); }

TEST(IngestWithModel, EncodesNewTakesWithAllTheirWindows) {
  const std::string data = SynthDir("enc", 10, 21, 3, 9);
  const std::string db = FreshDir("enc_db") + "/lib.db";
  testing_support::PrepareLibrary(db, data, true);
  auto lib = LibraryAt(db);
  IngestOptions o;
  o.session.name = "s";
  o.paths = {data};
  o.progress = false;
  auto r = Ingest(lib.get(), o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->ingested, 10);
  EXPECT_EQ(r->encoded, 10);
  // Per window length (4, 2, 1, 0.5 s at strides of 0.5, 0.5, 0.25 and
  // 0.125 s), windows every stride plus one flush with the end; a take
  // shorter than a length has none of it.
  std::int64_t expected = 0;
  auto listed = lib->ListTakes();
  ASSERT_TRUE(listed.ok());
  const std::pair<int, int> lengths[] = {{120, 15}, {60, 15}, {30, 8}, {15, 4}};
  for (const TakeInfo& t : *listed) {
    const int frames = t.num_frames;
    auto e = lib->LoadEncoding(**lib->ActiveModel(), t.id);
    ASSERT_TRUE(e.ok());
    for (const auto& [window, stride] : lengths) {
      const WindowClassEncoding* c = e->Class(window);
      if (frames < window) {
        EXPECT_EQ(c, nullptr) << t.name << " " << window;
        continue;
      }
      const int regular = (frames - window) / stride + 1;
      const int n = regular + ((frames - window) % stride != 0 ? 1 : 0);
      expected += n;
      ASSERT_NE(c, nullptr) << t.name << " " << window;
      EXPECT_EQ(c->num_windows(), n);
      EXPECT_EQ(c->start_frames.back(), frames - window);
      EXPECT_EQ(c->keyframes, window / 30 > 0 ? 4 * window / 30 : 2);
      for (float x : c->times) {
        EXPECT_GE(x, 0.0f);
        EXPECT_LE(x, 1.0f);
      }
    }
  }
  EXPECT_EQ(r->windows, expected);
  EXPECT_EQ(r->too_short, 0);  // every take holds a 0.5 s window
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Reindex, EncodesWhatIsMissingAndResumes) {
  const std::string data = SynthDir("reindex", 12, 31);
  const std::string db = FreshDir("reindex_db") + "/lib.db";
  testing_support::PrepareLibrary(db, data, false);
  auto plain = RunBinary(
      {"ingest", "--db", db, "--session", "s", "--quiet", "--no-encode", data});
  ASSERT_EQ(plain.exit_code, 0) << plain.output;
  // A library without any model is encoded with the shipped one, and the
  // user is told so.
  ASSERT_FALSE(DefaultModelBytes().empty()) << "models/default.mkf missing";
  {
    const std::string bare = FreshDir("reindex_bare") + "/lib.db";
    testing_support::PrepareLibrary(bare, data, false);
    ASSERT_EQ(RunBinary({"ingest", "--db", bare, "--session", "s", "--quiet",
                         "--no-encode", data})
                  .exit_code,
              0);
    auto shipped = RunBinary({"reindex", "--db", bare});
    ASSERT_EQ(shipped.exit_code, 0) << shipped.output;
    EXPECT_NE(shipped.output.find("note: the library had no model: "
                                  "registered the shipped default model"),
              std::string::npos)
        << shipped.output;
    EXPECT_NE(shipped.output.find("encoded 12 takes"), std::string::npos)
        << shipped.output;
    auto lib = LibraryAt(bare, LibraryMode::kReadOnly);
    auto models = lib->ListModels();
    ASSERT_EQ(models->size(), 1u);
    EXPECT_EQ(models->at(0).name, kDefaultModelName);
    EXPECT_TRUE(models->at(0).active);
  }
  // Register a model, then interrupt a reindex and finish it.
  const std::string with_model = FreshDir("reindex_model") + "/m.db";
  testing_support::PrepareLibrary(with_model, data, true);
  std::int64_t model_id = 0;
  {
    auto src = LibraryAt(with_model);
    model_id = **src->ActiveModel();
    auto bytes = src->ModelBytes(model_id);
    auto lib = LibraryAt(db);
    auto model = KeyframeModel::FromBytes(*bytes, "m");
    auto id = RegisterModel(lib.get(), **model, "random");
    ASSERT_TRUE(id.ok());
    ASSERT_TRUE(lib->SetActiveModel(*id).ok());
    model_id = *id;
    // Encode part of the library, as an interrupted run would leave it.
    auto todo = lib->TakesNotEncodedBy(model_id);
    ASSERT_EQ(todo->size(), 12u);
    for (int i = 0; i < 5; ++i) {
      auto m = lib->LoadMotion((*todo)[i]);
      auto mapping = lib->TakeMapping((*todo)[i], *m);
      ASSERT_TRUE(mapping.ok()) << mapping.status().message();
      auto e = EncodeTake(**model, *m, *mapping, kDefaultLibraryStrideS);
      ASSERT_TRUE(e.ok());
      ASSERT_TRUE(lib->StoreEncoding(model_id, (*todo)[i], *e).ok());
    }
  }
  auto rest = RunBinary({"reindex", "--db", db, "--quiet", "--json"});
  ASSERT_EQ(rest.exit_code, 0) << rest.output;
  EXPECT_NE(rest.output.find("\"encoded\": 7"), std::string::npos)
      << rest.output;
  EXPECT_NE(rest.output.find("\"already_encoded\": 5"), std::string::npos);
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  EXPECT_TRUE(lib->TakesNotEncodedBy(model_id)->empty());
  EXPECT_TRUE(lib->CheckConsistency()->empty());
  auto again = RunBinary({"reindex", "--db", db, "--quiet", "--json"});
  EXPECT_NE(again.output.find("\"encoded\": 0"), std::string::npos);
}

// A new library is encoded at once with the shipped model, and says so.
TEST(Ingest, ANewLibraryIsEncodedWithTheShippedModel) {
  const std::string data = SynthDir("ingest_shipped", 4, 33);
  const std::string db = FreshDir("ingest_shipped_db") + "/lib.db";
  auto r = RunBinary({"ingest", "--db", db, "--session", "s", data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("registered the shipped default model"),
            std::string::npos)
      << r.output;
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  auto models = lib->ListModels();
  ASSERT_EQ(models->size(), 1u);
  EXPECT_EQ(models->at(0).name, kDefaultModelName);
  EXPECT_TRUE(lib->TakesNotEncodedBy(models->at(0).id)->empty());
  EXPECT_EQ(lib->Stats()->per_model.at(0).encoded_takes, 4);
  // A second ingest into the same library does not register it again.
  const std::string more = SynthDir("ingest_shipped_more", 2, 34);
  auto again = RunBinary({"ingest", "--db", db, "--session", "t", more});
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(again.output.find("shipped default model"), std::string::npos)
      << again.output;
  EXPECT_EQ(LibraryAt(db, LibraryMode::kReadOnly)->ListModels()->size(), 1u);
}

// One library of Bandai, CMU (120 fps) and five other conventions: every
// take ingests and is encoded, `takes` names each convention, a model
// trains on all of them, reindex encodes all of them with it, and a CMU
// clip queries the whole library.
TEST(MixedLibrary, IngestsTrainsReindexesAndAnswers) {
  const std::string shared = ::mocapdb::testing::SharedDataDir();
  const std::string db = FreshDir("mixed_conventions_db") + "/lib.db";
  for (const auto& [session, dir] :
       std::vector<std::pair<std::string, std::string>>{
           {"bandai", shared + "/bandai1/data"},
           {"cmu", shared + "/cmu131"},
           {"other", shared + "/skeletons"}}) {
    auto r =
        RunBinary({"ingest", "--db", db, "--session", session, "--quiet", dir});
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  auto listed = RunBinary({"takes", "--db", db, "--json"});
  ASSERT_EQ(listed.exit_code, 0) << listed.output;
  const nlohmann::json takes =
      nlohmann::json::parse(listed.output.substr(listed.output.find('[')));
  ASSERT_EQ(takes.size(), 174u + 3u + 5u);
  std::set<std::string> conventions;
  for (const nlohmann::json& t : takes) {
    EXPECT_TRUE(t["encodable"].get<bool>()) << t["name"];
    EXPECT_EQ(t["encoded_by"].size(), 1u) << t["name"];
    EXPECT_GT(t["mapping_confidence"].get<double>(), 0.9) << t["name"];
    conventions.insert(t["convention"].get<std::string>());
  }
  for (const char* c : {"bandai", "cmu", "lafan1", "pfnn"})
    EXPECT_EQ(conventions.count(c), 1u) << c;

  auto train = RunBinary({"train", "--db", db, "--activate", "--epochs", "1",
                          "--quiet", "--stride", "1"});
  ASSERT_EQ(train.exit_code, 0) << train.output;
  auto reindex = RunBinary({"reindex", "--db", db, "--json", "--quiet"});
  ASSERT_EQ(reindex.exit_code, 0) << reindex.output;
  EXPECT_NE(reindex.output.find("\"encoded\": 182"), std::string::npos)
      << reindex.output;
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  const std::int64_t trained = **lib->ActiveModel();
  EXPECT_TRUE(lib->TakesNotEncodedBy(trained)->empty());

  auto q = RunBinary({"query", "--db", db, shared + "/cmu131/131_01.bvh",
                      "--end", "4", "-k", "5", "--json"});
  ASSERT_EQ(q.exit_code, 0) << q.output;
  const nlohmann::json hits =
      nlohmann::json::parse(q.output.substr(q.output.find('{')))["hits"];
  ASSERT_EQ(hits.size(), 5u);
  // The clip is in the library: its own take at its place comes first.
  EXPECT_EQ(hits[0]["take"], "131_01");
  EXPECT_NEAR(hits[0]["start_s"].get<double>(), 0.0, 0.1);
}

TEST(Reindex, KilledRunsResumeToTheSameWindows) {
  const std::string data = SynthDir("reindex_kill", 60, 51, 4, 8);
  const std::string dir = FreshDir("reindex_kill_db");
  // The reference: one uninterrupted reindex.
  auto prepare = [&](const std::string& db) {
    testing_support::PrepareLibrary(db, data, true);
    auto r = RunBinary({"ingest", "--db", db, "--session", "s", "--quiet",
                        "--no-encode", data});
    ASSERT_EQ(r.exit_code, 0) << r.output;
  };
  const std::string ref = dir + "/ref.db";
  prepare(ref);
  ASSERT_EQ(RunBinary({"reindex", "--db", ref, "--quiet"}).exit_code, 0);
  const std::int64_t expected =
      LibraryAt(ref, LibraryMode::kReadOnly)->Stats()->per_model.at(0).windows;
  ASSERT_GT(expected, 0);
  int partial = 0;
  for (int trial = 0; trial < 4; ++trial) {
    const std::string db = dir + "/t" + std::to_string(trial) + ".db";
    prepare(db);
    const std::string wal = db + "-wal";
    testing_support::RunAndKill(
        {"reindex", "--db", db, "--quiet"}, 40 + 60 * trial, [&] {
          std::error_code ec;
          const auto n = std::filesystem::file_size(wal, ec);
          return !ec && n > 0;
        });
    {
      auto lib = LibraryAt(db, LibraryMode::kReadOnly);
      EXPECT_TRUE(lib->CheckConsistency()->empty()) << "trial " << trial;
      const auto done = lib->Stats()->per_model.at(0).encoded_takes;
      if (done > 0 && done < 60) ++partial;
    }
    ASSERT_EQ(RunBinary({"reindex", "--db", db, "--quiet"}).exit_code, 0);
    auto lib = LibraryAt(db, LibraryMode::kReadOnly);
    EXPECT_EQ(lib->Stats()->per_model.at(0).windows, expected);
    EXPECT_EQ(lib->Stats()->per_model.at(0).encoded_takes, 60);
    EXPECT_TRUE(lib->CheckConsistency()->empty());
  }
  std::printf("reindex kill trials: %d of 4 left a partial encoding\n",
              partial);
  EXPECT_GE(partial, 1);
}

// The epoch lines and the summary name codes for the VQ only: an AE has no
// codebook, and its lines say so rather than "codes used 0/0".
TEST(TrainCli, OnlyVqLinesSpeakOfCodes) {
  const std::string data = SynthDir("train_lines", 4, 43, 5, 6);
  const std::string dir = FreshDir("train_lines_out");
  for (const std::string variant : {"ae", "vq"}) {
    auto r = RunBinary({"train", "--data", data, "--out", dir + "/m.mkf",
                        "--variant", variant, "--epochs", "1", "--batch", "16",
                        "--stride", "0.5", "--threads", "1"});
    ASSERT_EQ(r.exit_code, 0) << r.output;
    ASSERT_NE(r.output.find("epoch 1: "), std::string::npos) << r.output;
    if (variant == "ae") {
      EXPECT_NE(r.output.find("| no codebook |"), std::string::npos)
          << r.output;
      EXPECT_EQ(r.output.find("codes used"), std::string::npos) << r.output;
    } else {
      EXPECT_NE(r.output.find("/1024, perplexity "), std::string::npos)
          << r.output;
      EXPECT_NE(r.output.find(" restarted | "), std::string::npos) << r.output;
      EXPECT_NE(r.output.find("(perplexity "), std::string::npos) << r.output;
    }
  }
  std::filesystem::remove_all(data);
  std::filesystem::remove_all(dir);
}

TEST(TrainFromLibrary, RegistersAndActivatesTheModel) {
  const std::string data = SynthDir("train_db", 10, 41, 5, 8);
  const std::string db = FreshDir("train_db_lib") + "/lib.db";
  ASSERT_EQ(RunBinary({"ingest", "--db", db, "--session", "s", "--quiet",
                       "--no-encode", data})
                .exit_code,
            0);
  auto r = RunBinary({"train", "--db", db, "--activate", "--epochs", "1",
                      "--quiet", "--batch", "16", "--stride", "0.5"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("registered as model 1"), std::string::npos)
      << r.output;
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  auto models = lib->ListModels();
  ASSERT_EQ(models->size(), 1u);
  EXPECT_TRUE(models->at(0).active);
  EXPECT_EQ(models->at(0).keyframes, 16);
  EXPECT_NE(models->at(0).training_stats_json.find("\"epochs\":1"),
            std::string::npos);
  auto list = RunBinary({"models", "--db", db, "--json"});
  EXPECT_NE(list.output.find("\"active\": true"), std::string::npos);
  // A new ingest now encodes.
  const std::string more = SynthDir("train_db_more", 3, 42, 5, 6);
  auto ing =
      RunBinary({"ingest", "--db", db, "--session", "s2", "--quiet", more});
  EXPECT_NE(ing.output.find("encoded 3 takes with model 1"), std::string::npos)
      << ing.output;
  // The way back to the shipped model (after an upgrade refuses model 1).
  auto both =
      RunBinary({"models", "--db", db, "--add", "x.mkf", "--add-shipped"});
  EXPECT_EQ(both.exit_code, 2) << both.output;
  auto shipped =
      RunBinary({"models", "--db", db, "--add-shipped", "--activate"});
  ASSERT_EQ(shipped.exit_code, 0) << shipped.output;
  EXPECT_NE(shipped.output.find("registered the shipped model as model 2"),
            std::string::npos)
      << shipped.output;
  // Again: the copy it holds is kept, not registered twice.
  auto again = RunBinary({"models", "--db", db, "--add-shipped"});
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(again.output.find("the shipped model is already model 2"),
            std::string::npos)
      << again.output;
  models = LibraryAt(db, LibraryMode::kReadOnly)->ListModels();
  ASSERT_EQ(models->size(), 2u);
  EXPECT_FALSE(models->at(0).active);
  EXPECT_TRUE(models->at(1).active);
  EXPECT_EQ(models->at(1).name, kDefaultModelName);
}

// On PostgreSQL, reindex and train --db --activate while other processes
// ingest: every process exits 0, every take is stored once and encoded by
// the first model with exactly the windows an undisturbed run gives
// (reindex and ingest meet on takes neither has finished), and the trained
// model is registered and active.
TEST(IngestModelPostgres, ReindexAndTrainActivateDuringIngests) {
  const std::string first = SynthDir("pg_enc_first", 20, 61, 3, 6);
  const std::string second = SynthDir("pg_enc_second", 20, 62, 3, 6);
  auto prepare = [&](const std::string& db) {
    testing_support::PrepareLibrary(db, first, true);
    auto r = RunBinary({"ingest", "--db", db, "--session", "a", "--quiet",
                        "--no-encode", first});
    ASSERT_EQ(r.exit_code, 0) << r.output;
  };
  // The reference: the same, one step after the other, in SQLite.
  const std::string ref = FreshDir("pg_enc_ref") + "/ref.db";
  prepare(ref);
  ASSERT_EQ(RunBinary({"reindex", "--db", ref, "--quiet"}).exit_code, 0);
  ASSERT_EQ(
      RunBinary({"ingest", "--db", ref, "--session", "b", "--quiet", second})
          .exit_code,
      0);
  const std::int64_t expected =
      LibraryAt(ref, LibraryMode::kReadOnly)->Stats()->per_model.at(0).windows;
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "ingest_pg_encode");
  ASSERT_FALSE(url.empty());
  prepare(url);
  testing_support::RunResult ingest, reindex, train;
  std::thread a([&] {
    ingest =
        RunBinary({"ingest", "--db", url, "--session", "b", "--quiet", second});
  });
  std::thread b([&] {
    reindex = RunBinary({"reindex", "--db", url, "--quiet"});
  });
  std::thread c([&] {
    train = RunBinary({"train", "--db", url, "--activate", "--epochs", "1",
                       "--quiet", "--batch", "16", "--stride", "0.5"});
  });
  a.join();
  b.join();
  c.join();
  EXPECT_EQ(ingest.exit_code, 0) << ingest.output;
  EXPECT_EQ(reindex.exit_code, 0) << reindex.output;
  EXPECT_EQ(train.exit_code, 0) << train.output;
  // Takes ingested after train activated its model are not encoded by
  // model 1: encode what is missing, as a user would.
  ASSERT_EQ(
      RunBinary({"reindex", "--db", url, "--model", "1", "--quiet"}).exit_code,
      0);
  auto lib = LibraryAt(url, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib);
  auto st = lib->Stats();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->takes, 40);
  ASSERT_EQ(st->per_model.size(), 2u);
  EXPECT_EQ(st->per_model[0].encoded_takes, 40);
  EXPECT_EQ(st->per_model[0].windows, expected);
  EXPECT_EQ(st->active_model, st->per_model[1].model_id);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

}  // namespace
}  // namespace mocapdb
