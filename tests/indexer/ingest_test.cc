// Ingest: idempotence, bad files among good ones, labels, change policy,
// kill -9 at random moments, and a reader during an ingest.
#include "indexer/ingest.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "indexer/synth.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/test_backends.h"
#include "tests/test_data.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

IngestOptions Options(const std::string& session,
                      std::vector<std::string> paths) {
  IngestOptions o;
  o.session.name = session;
  o.paths = std::move(paths);
  o.progress = false;
  return o;
}

TEST(Ingest, SameFolderTwiceAddsNothing) {
  const std::string data = SynthDir("twice", 12, 5);
  auto lib = LibraryAt(FreshDir("twice_db") + "/lib.db");
  auto first = Ingest(lib.get(), Options("s", {data}));
  ASSERT_TRUE(first.ok()) << first.status().message();
  EXPECT_EQ(first->ingested, 12);
  EXPECT_EQ(first->failed, 0);
  auto second = Ingest(lib.get(), Options("s", {data}));
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(second->ingested, 0);
  EXPECT_EQ(second->duplicates, 12);
  // Same bytes under another path and session: still a duplicate.
  const std::string copy = FreshDir("twice_copy");
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  fs::copy_file(takes->at(0).source_path, copy + "/renamed.bvh");
  auto third = Ingest(lib.get(), Options("other", {copy}));
  ASSERT_TRUE(third.ok());
  EXPECT_EQ(third->duplicates, 1);
  EXPECT_EQ(third->ingested, 0);
  EXPECT_EQ(lib->Stats()->takes, 12);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Ingest, BadFilesAreReportedWithLineAndGoodOnesGoIn) {
  const std::string data = SynthDir("mixed", 6, 7);
  std::ofstream(data + "/broken_header.bvh")
      << "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n";
  std::ofstream(data + "/bad_number.BVH")
      << "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation "
         "Xrotation Yrotation\n  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\n"
         "MOTION\nFrames: 2\nFrame Time: 0.0333333\n1 2 3\n4 oops 6\n";
  std::ofstream(data + "/empty.bvh") << "";
  auto lib = LibraryAt(FreshDir("mixed_db") + "/lib.db");
  auto r = Ingest(lib.get(), Options("s", {data, data + "/no_such.bvh"}));
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->ingested, 6);
  EXPECT_EQ(r->failed, 4);
  bool saw_line = false, saw_missing = false;
  for (const auto& f : r->failures) {
    if (f.message.find("bad_number.BVH:15:3: invalid number 'oops'") !=
        std::string::npos) {
      saw_line = true;
    }
    if (f.message.find("no_such.bvh: no such file") != std::string::npos)
      saw_missing = true;
  }
  EXPECT_TRUE(saw_line);
  EXPECT_TRUE(saw_missing);
  EXPECT_EQ(lib->Stats()->takes, 6);
}

// A take with no frames and values no capture holds (engine/motion/
// value_bounds.h) are refused with file:line:column; the rest go in, and
// the CLI reports them with exit code 1.
TEST(Ingest, EmptyTakesAndOutOfBoundValuesAreReportedAndSkipped) {
  const std::string data = SynthDir("bounds", 5, 11);
  const std::string header =
      "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition "
      "Yposition Zposition Zrotation Xrotation Yrotation\n  End Site\n  {\n"
      "    OFFSET 0 1 0\n  }\n}\nMOTION\n";
  std::ofstream(data + "/no_frames.bvh")
      << header << "Frames: 0\nFrame Time: 0.0333333\n";
  std::ofstream(data + "/huge_angle.bvh")
      << header << "Frames: 2\nFrame Time: 0.0333333\n0 90 0 0 0 0\n"
      << "0 90 0 1e308 0 0\n";
  std::ofstream(data + "/far_away.bvh")
      << header << "Frames: 1\nFrame Time: 0.0333333\n0 -3e9 0 0 0 0\n";
  const std::string db = FreshDir("bounds_db") + "/lib.db";
  {
    auto lib = LibraryAt(db);
    IngestOptions o = Options("s", {data});
    o.encode = false;
    auto r = Ingest(lib.get(), o);
    ASSERT_TRUE(r.ok()) << r.status().message();
    EXPECT_EQ(r->ingested, 5);
    EXPECT_EQ(r->failed, 3);
    std::set<std::string> messages;
    for (const auto& f : r->failures)
      messages.insert(f.message.substr(f.message.rfind('/') + 1));
    EXPECT_EQ(messages,
              (std::set<std::string>{
                  "far_away.bvh:14:3: position '-3e9' in frame 1 (Yposition "
                  "of joint 'Hips') is past the bound of 1e7 units (no "
                  "capture produces it)",
                  "huge_angle.bvh:15:8: rotation '1e308' in frame 2 "
                  "(Zrotation of joint 'Hips') is past the bound of 1e5 "
                  "degrees (no capture produces it)",
                  "no_frames.bvh:12:9: 'Frames: 0': the take has no motion (a "
                  "take needs at least one frame)"}));
    EXPECT_EQ(lib->Stats()->takes, 5);
    EXPECT_TRUE(lib->CheckConsistency()->empty());
  }
  auto cli = RunBinary(
      {"ingest", "--db", db, "--session", "s", "--quiet", "--no-encode", data});
  EXPECT_EQ(cli.exit_code, 1) << cli.output;
  EXPECT_NE(cli.output.find("no_frames.bvh:12:9: 'Frames: 0'"),
            std::string::npos)
      << cli.output;
  EXPECT_NE(cli.output.find("5 already present"), std::string::npos)
      << cli.output;
}

TEST(Ingest, CliExitCodesAndSummary) {
  const std::string data = SynthDir("cli", 4, 9);
  const std::string db = FreshDir("cli_db") + "/lib.db";
  auto ok =
      RunBinary({"ingest", "--db", db, "--session", "s", "--quiet", data});
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("4 ingested"), std::string::npos) << ok.output;
  std::ofstream(data + "/bad.bvh") << "HIERARCHY\nROOT x\n";
  auto bad =
      RunBinary({"ingest", "--db", db, "--session", "s", "--quiet", data});
  EXPECT_EQ(bad.exit_code, 1) << bad.output;
  EXPECT_NE(bad.output.find("bad.bvh:"), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("4 already present"), std::string::npos);
  auto usage = RunBinary({"ingest", "--db", db, data});
  EXPECT_EQ(usage.exit_code, 2);
  auto json = RunBinary({"stats", "--db", db, "--json"});
  EXPECT_EQ(json.exit_code, 0);
  for (const char* key : {"\"sessions\"", "\"takes\"", "\"frames\"",
                          "\"hours\"", "\"db_bytes\"", "\"windows\""}) {
    EXPECT_NE(json.output.find(key), std::string::npos) << key;
  }
}

TEST(Ingest, LabelsFromSidecarsCfgFilesAndNames) {
  // Bandai: integer sidecars resolved through cfg/*_label.txt.
  const std::string bandai = testing::SharedDataDir() + "/bandai1/data";
  auto lib = LibraryAt(FreshDir("labels_db") + "/lib.db");
  IngestOptions o =
      Options("bandai", {bandai + "/dataset-1_walk*_normal_*.bvh",
                         bandai + "/dataset-1_bow_happy_001.bvh"});
  o.label_from_name = "motion,mood=^dataset-1_([a-z-]+)_([a-z-]+)_";
  auto r = Ingest(lib.get(), o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_GE(r->ingested, 5);
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  for (const TakeInfo& t : *takes) {
    std::map<std::string, std::string> l;
    for (const Label& x : t.labels) l[x.key] = x.value;
    // The file name and the sidecar agree on every Bandai take.
    EXPECT_EQ(l["content"], l["motion"]) << t.name;
    EXPECT_EQ(l["style"], l["mood"]) << t.name;
    if (t.name == "dataset-1_bow_happy_001") {
      EXPECT_EQ(l["content"], "bow");
      EXPECT_EQ(l["style"], "happy");
    }
  }
  TakeFilter f;
  f.label = "content=walk";
  EXPECT_EQ(lib->ListTakes(f)->size(), 2u);  // walk_normal_001 and _002
  EXPECT_FALSE(NameLabeler::Create("([unclosed").ok());
}

TEST(Ingest, ChangedFileFollowsTheOnChangePolicy) {
  const std::string dir = FreshDir("changed");
  const std::string path = dir + "/take.bvh";
  auto write = [&](std::uint64_t seed) {
    auto m = SynthesizeTake("walk", "normal", 5, 30, seed);
    ASSERT_TRUE(m.ok());
    std::ofstream(path) << WriteBvh(*m);
  };
  write(1);
  auto lib = LibraryAt(dir + "/lib.db");
  ASSERT_EQ(Ingest(lib.get(), Options("s", {path}))->ingested, 1);
  const std::string hash1 = lib->ListTakes()->at(0).content_hash;
  write(2);
  IngestOptions skip = Options("s", {path});
  skip.on_change = OnChange::kSkip;
  auto r = Ingest(lib.get(), skip);
  EXPECT_EQ(r->changed_kept, 1);
  EXPECT_EQ(lib->ListTakes()->at(0).content_hash, hash1);
  r = Ingest(lib.get(), Options("s", {path}));  // default: replace
  EXPECT_EQ(r->replaced, 1);
  auto takes = lib->ListTakes();
  ASSERT_EQ(takes->size(), 1u);
  EXPECT_NE(takes->at(0).content_hash, hash1);
  EXPECT_EQ(takes->at(0).name, "take");
  write(3);
  IngestOptions both = Options("s", {path});
  both.on_change = OnChange::kKeepBoth;
  r = Ingest(lib.get(), both);
  EXPECT_EQ(r->ingested, 1);
  EXPECT_EQ(lib->ListTakes()->size(), 2u);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Ingest, ReplacingATakeOfAnotherSessionKeepsNamesUnique) {
  const std::string dir = FreshDir("changed_across");
  std::filesystem::create_directories(dir + "/a");
  std::filesystem::create_directories(dir + "/b");
  auto write = [&](const std::string& path, std::uint64_t seed) {
    auto m = SynthesizeTake("run", "normal", 5, 30, seed);
    ASSERT_TRUE(m.ok());
    std::ofstream(path) << WriteBvh(*m);
  };
  write(dir + "/a/take.bvh", 1);
  write(dir + "/b/take.bvh", 2);
  auto lib = LibraryAt(dir + "/lib.db");
  ASSERT_EQ(Ingest(lib.get(), Options("A", {dir + "/a"}))->ingested, 1);
  ASSERT_EQ(Ingest(lib.get(), Options("B", {dir + "/b"}))->ingested, 1);
  write(dir + "/a/take.bvh", 3);
  // The changed file replaces A's take but lands in B, which already has a
  // take of that name.
  auto r = Ingest(lib.get(), Options("B", {dir + "/a"}));
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->replaced, 1);
  TakeFilter b;
  b.session = "B";
  auto in_b = lib->ListTakes(b);
  ASSERT_EQ(in_b->size(), 2u);
  EXPECT_NE(in_b->at(0).name, in_b->at(1).name);
  EXPECT_EQ(lib->Stats()->takes, 2);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Synth, CoversEveryContentAndIsDeterministic) {
  const std::string a = FreshDir("synth_a"), b = FreshDir("synth_b");
  SynthOptions o;
  o.takes = 10;
  o.seed = 5;
  auto ra = WriteSynthTakes(a, o);
  auto rb = WriteSynthTakes(b, o);
  ASSERT_TRUE(ra.ok() && rb.ok());
  ASSERT_EQ(ra->files.size(), 10u);
  std::set<std::string> contents;
  for (std::size_t i = 0; i < ra->files.size(); ++i) {
    auto ta = ReadFileToString(ra->files[i]);
    auto tb = ReadFileToString(rb->files[i]);
    EXPECT_EQ(*ta, *tb);
    auto m = ParseBvh(*ta, ra->files[i]);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_GE(m->duration_s(), 4 - 1e-9);
    EXPECT_LE(m->duration_s(), 10 + 1e-9);
    std::vector<std::string> warnings;
    for (const Label& l : SidecarLabels(ra->files[i], &warnings))
      if (l.key == "content") contents.insert(l.value);
  }
  EXPECT_EQ(contents.size(), SynthContents().size());
}

TEST(Synth, ContentsMoveDifferently) {
  // Root speed separates locomotion from in-place motion; the jump leaves
  // the ground; the wave raises the right hand above the head.
  auto speed = [](const Motion& m) {
    const Eigen::Vector3d d =
        m.translation(m.num_frames - 1, 0) - m.translation(0, 0);
    return Eigen::Vector2d(d.x(), d.z()).norm() / m.duration_s();
  };
  auto walk = SynthesizeTake("walk", "normal", 6, 30, 1);
  auto run = SynthesizeTake("run", "normal", 6, 30, 1);
  auto jump = SynthesizeTake("jump", "normal", 6, 30, 1);
  auto wave = SynthesizeTake("wave", "normal", 6, 30, 1);
  ASSERT_TRUE(walk.ok() && run.ok() && jump.ok() && wave.ok());
  EXPECT_GT(speed(*walk), 80);
  EXPECT_GT(speed(*run), 2 * speed(*walk));
  EXPECT_LT(speed(*wave), 5);
  double top = 0;
  for (int f = 0; f < jump->num_frames; ++f)
    top = std::max(top, jump->translation(f, 0).y());
  EXPECT_GT(top, 110);
  EXPECT_FALSE(SynthesizeTake("swim", "normal", 6, 30, 1).ok());
}

// 20 kills in the release build; 6 under ASan + UBSan, where one ingest
// runs 4x slower (the 20 took 320 s there, half the sanitizer run).
#ifdef MOCAPDB_SANITIZED
constexpr int kPlainKillTrials = 6;
#else
constexpr int kPlainKillTrials = 20;
#endif
TEST(IngestKill, NoModelRandomKills) {
  KillTrials("kill_plain", kPlainKillTrials, false);
}

// Two writers whose views of the library are stale: A pauses after its
// first take; B starts (knowing only that one), stores its first take and
// pauses until A has finished; then B writes the takes A stored meanwhile.
// Each reports the other's takes as already present (not an SQL constraint
// error), and every take is stored once.
TEST(Ingest, TwoWritersAtOnceStoreEveryTakeOnce) {
  const std::string data = SynthDir("two_writers", 12, 21, 2, 4);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(data)) {
    if (e.path().extension() == ".bvh") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), 12u);
  // A: files 0-7, B: files 4-11; 4-7 overlap.
  const std::vector<std::string> a_files(files.begin(), files.begin() + 8);
  const std::vector<std::string> b_files(files.begin() + 4, files.end());
  const std::string db = FreshDir("two_writers_db") + "/lib.db";
  auto a_lib = LibraryAt(db);
  auto b_lib = LibraryAt(db);
  ASSERT_TRUE(a_lib && b_lib);
  std::mutex mu;
  std::condition_variable cv;
  bool a_paused = false, b_started = false, a_done = false;
  IngestOptions a = Options("a", a_files);
  a.threads = 1;
  a.after_commit = [&](int file, std::int64_t) {
    if (file != 0) return;
    std::unique_lock<std::mutex> lock(mu);
    a_paused = true;
    cv.notify_all();
    cv.wait(lock, [&] { return b_started; });
  };
  IngestOptions b = Options("b", b_files);
  b.threads = 1;
  b.after_commit = [&](int file, std::int64_t) {
    if (file != 0) return;
    std::unique_lock<std::mutex> lock(mu);
    b_started = true;
    cv.notify_all();
    cv.wait(lock, [&] { return a_done; });
  };
  Result<IngestReport> a_report = IngestReport{};  // replaced by the thread
  std::thread a_thread([&] {
    a_report = Ingest(a_lib.get(), a);
    std::lock_guard<std::mutex> lock(mu);
    a_done = true;
    cv.notify_all();
  });
  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return a_paused; });
  }
  Result<IngestReport> b_report = Ingest(b_lib.get(), b);
  a_thread.join();
  ASSERT_TRUE(a_report.ok()) << a_report.status().message();
  ASSERT_TRUE(b_report.ok()) << b_report.status().message();
  // B stored file 4 first (its first file) while A was paused, so A finds it
  // present; A stored 5-7 before B reached them.
  EXPECT_EQ(a_report->ingested, 7);
  EXPECT_EQ(a_report->duplicates, 1);
  EXPECT_EQ(b_report->ingested, 5);
  EXPECT_EQ(b_report->duplicates, 3);
  EXPECT_EQ(a_report->failed + b_report->failed, 0);
  for (const IngestReport* r : {&*a_report, &*b_report}) {
    for (const auto& d : r->duplicates_of) {
      EXPECT_NE(d.message.find("already in the library (stored by another "
                               "writer during this run)"),
                std::string::npos)
          << d.message;
    }
  }
  auto check = LibraryAt(db, LibraryMode::kReadOnly);
  auto takes = check->ListTakes();
  ASSERT_TRUE(takes.ok());
  EXPECT_EQ(takes->size(), 12u);
  std::set<std::string> hashes;
  for (const TakeInfo& t : *takes) hashes.insert(t.content_hash);
  EXPECT_EQ(hashes.size(), 12u);
  EXPECT_TRUE(check->CheckConsistency()->empty());
}

// The same through the CLI: two processes started together on overlapping
// folders into two sessions. Whatever the interleaving, both exit 0 and
// every take is stored once.
TEST(IngestCli, TwoProcessesOnOverlappingFoldersBothSucceed) {
  const std::string data = SynthDir("two_procs", 30, 23, 2, 4);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(data)) {
    if (e.path().extension() == ".bvh") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  const std::string x = FreshDir("two_procs_x"), y = FreshDir("two_procs_y");
  for (std::size_t i = 0; i < files.size(); ++i) {
    const fs::path f = files[i];
    // x: 0-19, y: 10-29, as links to the same bytes.
    if (i < 20) fs::create_symlink(f, fs::path(x) / f.filename());
    if (i >= 10) fs::create_symlink(f, fs::path(y) / f.filename());
  }
  const std::string db = FreshDir("two_procs_db") + "/lib.db";
  testing_support::RunResult rx, ry;
  std::thread tx([&] {
    rx = RunBinary({"ingest", "--db", db, "--session", "x", "--quiet", x});
  });
  std::thread ty([&] {
    ry = RunBinary({"ingest", "--db", db, "--session", "y", "--quiet", y});
  });
  tx.join();
  ty.join();
  EXPECT_EQ(rx.exit_code, 0) << rx.output;
  EXPECT_EQ(ry.exit_code, 0) << ry.output;
  EXPECT_EQ(rx.output.find("UNIQUE"), std::string::npos) << rx.output;
  EXPECT_EQ(ry.output.find("UNIQUE"), std::string::npos) << ry.output;
  auto lib = LibraryAt(db, LibraryMode::kReadOnly);
  auto stats = lib->Stats();
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->takes, 30);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Ingest, ReaderDuringIngestSeesConsistentData) {
  // A reader on its own connection polls the library while an ingest writes.
  // After its 10th take the writer waits until the reader has seen that
  // half-done state, so the test does not depend on timing; the reader keeps
  // polling, overlapping the writer's transactions, until the ingest ends.
  const int kTakes = 40, kPauseAfter = 10;
  const std::string data = SynthDir("reader", kTakes, 13, 2, 5);
  const std::string db = FreshDir("reader_db") + "/lib.db";
  auto writer_lib = LibraryAt(db);
  std::mutex mu;
  std::condition_variable cv;
  bool paused = false, seen_paused = false, done = false;
  int reads = 0, mid = 0;
  std::string reader_error;
  std::thread reader([&] {
    auto lib = Library::Open(db, LibraryMode::kReadOnly);
    if (!lib.ok()) {
      std::lock_guard<std::mutex> lock(mu);
      reader_error = lib.status().message();
      seen_paused = true;
      cv.notify_all();
      return;
    }
    std::int64_t last = 0;
    while (true) {
      bool was_paused, finished;
      {
        std::lock_guard<std::mutex> lock(mu);
        was_paused = paused;
        finished = done;
      }
      auto takes = (*lib)->ListTakes();
      std::string error;
      const std::int64_t n =
          takes.ok() ? static_cast<std::int64_t>(takes->size()) : -1;
      if (!takes.ok()) error = takes.status().message();
      if (n >= 0 && n < last)
        error = "takes went from " + std::to_string(last) + " to " +
                std::to_string(n);
      if (takes.ok()) {
        last = n;
        for (const TakeInfo& t : *takes) {
          auto m = (*lib)->LoadMotion(t.id);
          if (!m.ok())
            error = t.name + ": " + m.status().message();
          else if (m->num_frames != t.num_frames)
            error = t.name + ": motion has " + std::to_string(m->num_frames) +
                    " frames, the row says " + std::to_string(t.num_frames);
        }
      }
      std::lock_guard<std::mutex> lock(mu);
      ++reads;
      if (n > 0 && n < kTakes) ++mid;
      if (!error.empty() && reader_error.empty()) reader_error = error;
      if (was_paused && n == kPauseAfter + 1) seen_paused = true;
      cv.notify_all();
      if (!reader_error.empty() || finished) return;
    }
  });
  IngestOptions o = Options("s", {data});
  o.threads = 1;
  o.after_commit = [&](int file_index, std::int64_t) {
    if (file_index != kPauseAfter) return;
    std::unique_lock<std::mutex> lock(mu);
    paused = true;
    cv.wait(lock, [&] { return seen_paused; });
    paused = false;
  };
  auto r = Ingest(writer_lib.get(), o);
  {
    std::lock_guard<std::mutex> lock(mu);
    done = true;
  }
  reader.join();
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->ingested, kTakes);
  EXPECT_EQ(reader_error, "");
  EXPECT_TRUE(seen_paused);
  EXPECT_GT(mid, 0);
  EXPECT_GT(reads, 1);
  EXPECT_EQ(LibraryAt(db)->Stats()->takes, kTakes);
}

// ---- PostgreSQL: many writers on one shared library -----------------------

// Four ingest processes (the mocapdb binary, as on four capture machines)
// on overlapping folders into one PostgreSQL library: every one exits 0,
// and each take is stored once.
TEST(IngestPostgres, FourProcessesOnOverlappingFoldersStoreEachTakeOnce) {
  const int kTakes = 40;
  const std::string data = SynthDir("pg_four", kTakes, 29, 1, 3);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(data)) {
    if (e.path().extension() == ".bvh") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), static_cast<std::size_t>(kTakes));
  // Folder k: takes 10k .. 10k+19 (mod 40): each take in two folders.
  std::vector<std::string> folders;
  for (int k = 0; k < 4; ++k) {
    folders.push_back(FreshDir("pg_four_" + std::to_string(k)));
    for (int i = 0; i < 20; ++i) {
      const fs::path f = files[(10 * k + i) % kTakes];
      fs::create_symlink(f, fs::path(folders.back()) / f.filename());
    }
  }
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "ingest_pg_four");
  ASSERT_FALSE(url.empty());
  std::vector<testing_support::RunResult> runs(4);
  std::vector<std::thread> procs;
  for (int k = 0; k < 4; ++k) {
    procs.emplace_back([&, k] {
      runs[k] = RunBinary(
          {"ingest", "--db", url, "--session", "stage", "--quiet", folders[k]});
    });
  }
  for (std::thread& t : procs) t.join();
  for (const auto& r : runs) EXPECT_EQ(r.exit_code, 0) << r.output;
  auto lib = LibraryAt(url, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib);
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  EXPECT_EQ(takes->size(), static_cast<std::size_t>(kTakes));
  std::set<std::string> hashes, names;
  for (const TakeInfo& t : *takes) {
    hashes.insert(t.content_hash);
    names.insert(t.name);
    EXPECT_TRUE(lib->LoadMotion(t.id).ok()) << t.name;
  }
  EXPECT_EQ(hashes.size(), static_cast<std::size_t>(kTakes));
  EXPECT_EQ(names.size(), static_cast<std::size_t>(kTakes));
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

// kill -9 of an ingest into PostgreSQL while it writes: the server rolls
// the open transaction back, so no take is partial; a re-run completes it.
TEST(IngestPostgres, KilledIngestLeavesNoHalfTakeAndARerunCompletesIt) {
  const int kTakes = 60, kTrials = 3;
  const std::string data = SynthDir("pg_kill", kTakes, 31, 2, 4);
  std::mt19937_64 rng(7);
  int partial = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const std::string url = testing::FreshLibrary(
        testing::Backend::kPostgres, "ingest_pg_kill_" + std::to_string(trial));
    ASSERT_FALSE(url.empty());
    { ASSERT_TRUE(LibraryAt(url)); }  // made before the ingest starts
    auto reader = LibraryAt(url, LibraryMode::kReadOnly);
    ASSERT_TRUE(reader);
    std::uniform_int_distribution<int> after(1, kTakes / 2);
    const int target = after(rng);
    testing_support::RunAndKill(
        {"ingest", "--db", url, "--session", "s", "--quiet", data},
        std::uniform_int_distribution<int>(0, 20)(rng), [&] {
          auto st = reader->Stats();
          return st.ok() && st->takes >= target;
        });
    auto problems = reader->CheckConsistency();
    ASSERT_TRUE(problems.ok()) << problems.status().message();
    EXPECT_TRUE(problems->empty()) << (*problems)[0];
    const std::int64_t n = reader->Stats()->takes;
    if (n > 0 && n < kTakes) ++partial;
    const auto listed = reader->ListTakes();
    for (const TakeInfo& t : *listed)
      ASSERT_TRUE(reader->LoadMotion(t.id).ok()) << t.name;
    auto rerun =
        RunBinary({"ingest", "--db", url, "--session", "s", "--quiet", data});
    ASSERT_EQ(rerun.exit_code, 0) << rerun.output;
    auto st = reader->Stats();
    EXPECT_EQ(st->takes, kTakes);
    EXPECT_EQ(st->sessions, 1);
    EXPECT_TRUE(reader->CheckConsistency()->empty());
  }
  // The kills must land mid-ingest to mean something (a reader counts the
  // committed takes, so a kill comes after `target` of 60).
  EXPECT_GE(partial, 2);
}

// A library with takes, a model and windows of two lengths (made up: no
// network runs here), at `db`.
void MakeEncodedLibrary(const std::string& db, const std::string& data) {
  auto lib = LibraryAt(db);
  ASSERT_TRUE(lib);
  auto r = Ingest(lib.get(), Options("day", {data}));
  ASSERT_TRUE(r.ok()) << r.status().message();
  NewModel nm;
  nm.name = "made-up";
  nm.variant = "vq";
  nm.spacing = "learned";
  nm.fps = 30;
  nm.window_frames = 30;
  nm.keyframes = 3;
  nm.channels = 4;
  nm.config_json = "{}";
  nm.bytes = std::string("\0\1model", 7);
  auto model = lib->AddModel(nm);
  ASSERT_TRUE(model.ok());
  ASSERT_TRUE(lib->SetActiveModel(*model).ok());
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-3, 3);
  const auto listed = lib->ListTakes();
  ASSERT_TRUE(listed.ok());
  for (const TakeInfo& t : *listed) {
    TakeEncoding e;
    e.channels = 4;
    for (int frames : {30, 15}) {
      WindowClassEncoding w;
      w.frames = frames;
      w.stride_frames = frames / 3;
      w.keyframes = 3;
      for (int s = 0; s + frames <= t.num_frames; s += w.stride_frames) {
        w.start_frames.push_back(s);
        for (int k = 0; k < 3; ++k) {
          w.times.push_back(k / 2.0f);
          w.codes.push_back(static_cast<std::uint16_t>(rng() % 1024));
          for (int c = 0; c < 4; ++c) w.latents.push_back(u(rng));
        }
      }
      e.classes.push_back(std::move(w));
    }
    ASSERT_TRUE(lib->StoreEncoding(*model, t.id, e).ok());
  }
}

// Every take of a and b the same, byte for byte: rows, motion, windows.
void ExpectSameLibraries(const std::string& a, const std::string& b) {
  auto x = LibraryAt(a, LibraryMode::kReadOnly);
  auto y = LibraryAt(b, LibraryMode::kReadOnly);
  ASSERT_TRUE(x && y);
  auto xt = x->ListTakes();
  auto yt = y->ListTakes();
  ASSERT_TRUE(xt.ok() && yt.ok());
  ASSERT_EQ(xt->size(), yt->size());
  std::int64_t windows = 0;
  for (std::size_t i = 0; i < xt->size(); ++i) {
    const TakeInfo &p = (*xt)[i], &q = (*yt)[i];
    ASSERT_EQ(p.id, q.id);
    EXPECT_EQ(p.content_hash, q.content_hash);
    EXPECT_EQ(p.encoded_by, q.encoded_by);
    auto sp = x->ReadStoredTake(p.id);
    auto sq = y->ReadStoredTake(q.id);
    ASSERT_TRUE(sp.ok() && sq.ok());
    EXPECT_EQ(sp->motion, sq->motion) << p.name;
    EXPECT_EQ(sp->ingested_at, sq->ingested_at);
    EXPECT_EQ(sp->labels, sq->labels);
    EXPECT_EQ(sp->hierarchy, sq->hierarchy);
    EXPECT_EQ(sp->source_format, sq->source_format) << p.name;
    EXPECT_EQ(sp->source_detail, sq->source_detail) << p.name;
    EXPECT_EQ(sp->clip_name, sq->clip_name) << p.name;
    EXPECT_EQ(sp->source_hash, sq->source_hash) << p.name;
    EXPECT_EQ(sp->sampled_fps, sq->sampled_fps) << p.name;
    EXPECT_EQ(sp->motion_hash, sq->motion_hash) << p.name;
    EXPECT_TRUE(sp->motion_hash.has_value()) << p.name;
    ASSERT_EQ(sp->mapping.has_value(), sq->mapping.has_value());
    if (sp->mapping) {
      EXPECT_EQ(sp->mapping->record, sq->mapping->record);
    }
    for (std::int64_t m : p.encoded_by) {
      auto ep = x->ReadStoredEncoding(m, p.id);
      auto eq = y->ReadStoredEncoding(m, q.id);
      ASSERT_TRUE(ep.ok() && eq.ok());
      EXPECT_EQ(ep->stride_frames, eq->stride_frames);
      ASSERT_EQ(ep->windows.size(), eq->windows.size());
      for (std::size_t w = 0; w < ep->windows.size(); ++w) {
        EXPECT_EQ(ep->windows[w].id, eq->windows[w].id);
        EXPECT_EQ(ep->windows[w].latents, eq->windows[w].latents);
        EXPECT_EQ(ep->windows[w].codes, eq->windows[w].codes);
        EXPECT_EQ(ep->windows[w].times, eq->windows[w].times);
      }
      windows += static_cast<std::int64_t>(ep->windows.size());
    }
  }
  EXPECT_GT(windows, 0);
  auto mx = x->ListModels();
  auto my = y->ListModels();
  ASSERT_EQ(mx->size(), my->size());
  for (std::size_t i = 0; i < mx->size(); ++i) {
    EXPECT_EQ(*x->ModelBytes((*mx)[i].id), *y->ModelBytes((*my)[i].id));
    EXPECT_EQ((*mx)[i].active, (*my)[i].active);
    EXPECT_EQ((*mx)[i].created_at, (*my)[i].created_at);
  }
  EXPECT_TRUE(y->CheckConsistency()->empty());
  // And what every listing prints.
  for (const char* cmd : {"takes", "sessions", "models"}) {
    auto la = RunBinary({cmd, "--db", a, "--json"});
    auto lb = RunBinary({cmd, "--db", b, "--json"});
    EXPECT_EQ(la.exit_code, 0) << la.output;
    EXPECT_EQ(la.output, lb.output) << cmd;
  }
}

// mocapdb copy SQLite -> PostgreSQL -> SQLite: each take identical (hash,
// motion bytes, windows, ids), and the listings too. The first copy is
// killed half-way and run again: it completes what is missing.
TEST(CopyCli, SqliteToPostgresAndBackIsIdenticalAndResumes) {
  const int kTakes = 30;
  const std::string data = SynthDir("copy_data", kTakes, 37, 2, 4);
  const std::string first = FreshDir("copy_db") + "/first.db";
  MakeEncodedLibrary(first, data);
  // And clip takes of FBX and glTF files (schema 003's source columns),
  // read in place from the shared data.
  const std::string interchange = testing::SharedDataDir() + "/interchange";
  auto clips = RunBinary(
      {"ingest", "--db", first, "--session", "clips", "--quiet", "--no-encode",
       interchange + "/cmu/cmu_131_01.fbx", interchange + "/cmu/cmu_131_02.glb",
       interchange + "/open/RobotExpressive.glb"});
  ASSERT_EQ(clips.exit_code, 0) << clips.output;
  {
    auto lib = LibraryAt(first, LibraryMode::kReadOnly);
    ASSERT_TRUE(lib);
    std::set<std::string> formats;
    int clip_takes = 0;
    const auto listed = lib->ListTakes();
    ASSERT_TRUE(listed.ok());
    for (const TakeInfo& t : *listed) {
      formats.insert(t.source_format);
      if (!t.clip_name.empty()) ++clip_takes;
    }
    EXPECT_EQ(formats, (std::set<std::string>{"bvh", "fbx", "gltf"}));
    EXPECT_GE(clip_takes, 3);
  }
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "copy_pg");
  ASSERT_FALSE(url.empty());
  { ASSERT_TRUE(LibraryAt(url)); }
  auto watcher = LibraryAt(url, LibraryMode::kReadOnly);
  testing_support::RunAndKill({"copy", "--from", first, "--to", url, "--quiet"},
                              0, [&] {
                                auto st = watcher->Stats();
                                return st.ok() && st->takes >= 5;
                              });
  const std::int64_t after_kill = watcher->Stats()->takes;
  EXPECT_LT(after_kill, kTakes) << "the kill came after the copy finished";
  EXPECT_TRUE(watcher->CheckConsistency()->empty());
  auto resumed = RunBinary({"copy", "--from", first, "--to", url, "--json"});
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  auto report = nlohmann::json::parse(resumed.output, nullptr, false);
  ASSERT_FALSE(report.is_discarded()) << resumed.output;
  const std::int64_t all_takes =
      LibraryAt(first, LibraryMode::kReadOnly)->Stats()->takes;
  EXPECT_EQ(report["takes_present"], after_kill);
  EXPECT_EQ(report["takes_copied"], all_takes - after_kill);
  ExpectSameLibraries(first, url);
  const std::string back = FreshDir("copy_back") + "/back.db";
  auto again = RunBinary({"copy", "--from", url, "--to", back, "--quiet"});
  ASSERT_EQ(again.exit_code, 0) << again.output;
  ExpectSameLibraries(first, back);
  // A target holding another library is refused, untouched.
  const std::string other = FreshDir("copy_other") + "/other.db";
  MakeEncodedLibrary(other, SynthDir("copy_other_data", 3, 41, 2, 3));
  auto refused = RunBinary({"copy", "--from", first, "--to", other});
  EXPECT_NE(refused.exit_code, 0);
  EXPECT_NE(refused.output.find("is not empty and not a copy of"),
            std::string::npos)
      << refused.output;
}

}  // namespace
}  // namespace mocapdb
