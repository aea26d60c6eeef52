#include "engine/store/library.h"

#include <gtest/gtest.h>
#include <libpq-fe.h>
#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "engine/store/motion_blob.h"
#include "indexer/synth.h"
#include "tests/test_backends.h"
#include "tests/test_data.h"

namespace fs = std::filesystem;

// GCC 12 at -O3 reports a false -Wrestrict inside std::string's operator+
// once the library's calls are virtual (GCC bug 105329).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wrestrict"
#endif

namespace mocapdb {
namespace {

std::string FreshPath(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / "mocapdb_store_tests";
  fs::create_directories(dir);
  const std::string p = (dir / name).string();
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(p + s);
  return p;
}

const float* latents_of_v1() {
  static const float l[8] = {1, 2, 3, 4, 5, 6, 7, 8};
  return l;
}

std::unique_ptr<Library> OpenRw(const std::string& path) {
  auto lib = Library::Open(path, LibraryMode::kReadWrite);
  EXPECT_TRUE(lib.ok()) << lib.status().message();
  return lib.ok() ? std::move(lib).value() : nullptr;
}

// The same cases on each backend.
class LibraryOn : public ::testing::TestWithParam<testing::Backend> {
 protected:
  std::string Fresh(const std::string& name) {
    const std::string where =
        testing::FreshLibrary(GetParam(), std::string("store_") + name + "_" +
                                              testing::BackendName(GetParam()));
    EXPECT_FALSE(where.empty());
    return where;
  }
};
INSTANTIATE_TEST_SUITE_P(
    Backends, LibraryOn,
    ::testing::Values(testing::Backend::kSqlite, testing::Backend::kPostgres),
    [](const ::testing::TestParamInfo<testing::Backend>& i) {
      return std::string(testing::BackendName(i.param));
    });

Motion SynthMotion(const std::string& content, std::uint64_t seed,
                   double seconds = 5) {
  auto m = SynthesizeTake(content, "normal", seconds, 30, seed);
  EXPECT_TRUE(m.ok());
  return *m;
}

// A writer that finds the file locked waits for the other writer, says so
// after a few seconds, and then does its work.
TEST(Library, ASecondWriterWaitsForTheFirstAndSaysSo) {
  const std::string path = FreshPath("busy.db");
  auto lib = OpenRw(path);
  ASSERT_TRUE(lib);
  sqlite3* other = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &other), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(other, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr),
            SQLITE_OK);
  const double hold_s = kBusyMessageSeconds + 1;
  std::thread holder([&] {
    std::this_thread::sleep_for(std::chrono::duration<double>(hold_s));
    sqlite3_exec(other, "COMMIT", nullptr, nullptr, nullptr);
  });
  ::testing::internal::CaptureStderr();
  const auto t0 = std::chrono::steady_clock::now();
  auto s = lib->EnsureSession({"waited", "", "", ""});
  const double waited =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  const std::string said = ::testing::internal::GetCapturedStderr();
  holder.join();
  sqlite3_close(other);
  ASSERT_TRUE(s.ok()) << s.status().message();
  EXPECT_GE(waited, hold_s - 0.5);  // it did wait for the lock
  EXPECT_NE(said.find("busy: another process is writing to it; waiting"),
            std::string::npos)
      << said;
}

TEST(MotionBlob, RoundTripsBandaiAndCmuWithinFloatPrecision) {
  for (const std::string& path :
       {testing::BandaiFiles()[0], testing::CmuFiles()[0]}) {
    auto m = ReadBvhFile(path);
    ASSERT_TRUE(m.ok());
    const std::string blob = EncodeMotionBlob(*m);
    auto back = DecodeMotionBlob(blob, m->skeleton, m->fps);
    ASSERT_TRUE(back.ok()) << back.status().message();
    ASSERT_EQ(back->num_frames, m->num_frames);
    double max_angle = 0, max_dist = 0;
    for (std::size_t i = 0; i < m->rotations.size(); ++i) {
      max_angle = std::max(max_angle,
                           m->rotations[i].angularDistance(back->rotations[i]));
      max_dist = std::max(max_dist,
                          (m->translations[i] - back->translations[i]).norm());
    }
    EXPECT_LT(max_angle, 1e-5) << path;  // radians
    EXPECT_LT(max_dist, 1e-3) << path;   // dataset units, float32 of ~1e3
  }
}

TEST(MotionBlob, StoresConstantTranslationsOnce) {
  auto m = ReadBvhFile(testing::BandaiFiles()[0]);
  ASSERT_TRUE(m.ok());
  // Bandai: 22 joints, all with position channels, only the root moving.
  const std::size_t per_frame_if_all = (4 * 22 + 3 * 22) * 4;
  EXPECT_LT(EncodeMotionBlob(*m).size(),
            0.65 * per_frame_if_all * m->num_frames);
}

TEST(MotionBlob, CorruptBlobsAreRefused) {
  const Motion m = SynthMotion("walk", 3);
  std::string blob = EncodeMotionBlob(m);
  std::string flipped = blob;
  flipped[flipped.size() / 2] ^= 0x5a;
  auto r = DecodeMotionBlob(flipped, m.skeleton, m.fps);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kCorrupt);
  EXPECT_NE(r.status().message().find("checksum"), std::string::npos);
  EXPECT_FALSE(DecodeMotionBlob(blob.substr(0, 30), m.skeleton, m.fps).ok());
  EXPECT_FALSE(DecodeMotionBlob("", m.skeleton, m.fps).ok());
  Skeleton other = m.skeleton;
  other.joints.pop_back();
  EXPECT_FALSE(DecodeMotionBlob(blob, other, m.fps).ok());
}

TEST_P(LibraryOn, CreatesSchemaAndReopens) {
  const std::string path = Fresh("create");
  {
    auto lib = OpenRw(path);
    ASSERT_TRUE(lib);
    EXPECT_EQ(lib->schema_version(), 4);
  }
  auto ro = Library::Open(path, LibraryMode::kReadOnly);
  ASSERT_TRUE(ro.ok()) << ro.status().message();
  auto st = (*ro)->Stats();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->takes, 0);
  EXPECT_GT(st->db_bytes, 0);
}

// A library made before version 2 (schema 001, one window length per model)
// is migrated on the first writing open: its takes, motion and windows are
// kept (windows get their model's length) and its takes map on demand.
TEST(Library, Version1LibrariesAreMigrated) {
  const std::string path = FreshPath("v1.db");
  const Motion m = SynthMotion("walk", 9);
  const StorableMotion stored = MakeStorable(m);
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    std::ifstream in(std::string(MOCAPDB_SOURCE_DIR) + "/schema/001_init.sql");
    const std::string v1((std::istreambuf_iterator<char>(in)),
                         std::istreambuf_iterator<char>());
    ASSERT_FALSE(v1.empty());
    ASSERT_EQ(sqlite3_exec(db, v1.c_str(), nullptr, nullptr, nullptr),
              SQLITE_OK);
    const std::string rows =
        "PRAGMA user_version = 1; PRAGMA application_id = " +
        std::to_string(kLibraryApplicationId) +
        "; INSERT INTO sessions(name) VALUES ('old'); INSERT INTO "
        "models(name, variant, spacing, fps, window_frames, keyframes, "
        "channels, skeleton_signature, config, data) VALUES ('m', 'vq', "
        "'learned', 30, 120, 4, 2, 'J', '{}', x'00')";
    ASSERT_EQ(sqlite3_exec(db, rows.c_str(), nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_stmt* st = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO skeletons(hash, signature, "
                                 "num_joints, hierarchy) VALUES (?1, 'J', ?2, "
                                 "?3)",
                                 -1, &st, nullptr),
              SQLITE_OK);
    sqlite3_bind_text(st, 1, stored.hierarchy_hash.c_str(), -1,
                      SQLITE_TRANSIENT);
    sqlite3_bind_int(st, 2, m.num_joints());
    sqlite3_bind_text(st, 3, stored.hierarchy.c_str(), -1, SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
    sqlite3_finalize(st);
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO takes(session_id, name, "
                                 "source_path, content_hash, source_bytes, "
                                 "skeleton_id, fps, num_frames) VALUES (1, "
                                 "'w', '/w.bvh', 'h', 1, 1, 30, ?1)",
                                 -1, &st, nullptr),
              SQLITE_OK);
    sqlite3_bind_int(st, 1, m.num_frames);
    ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
    sqlite3_finalize(st);
    ASSERT_EQ(sqlite3_prepare_v2(
                  db, "INSERT INTO take_motion(take_id, data) VALUES (1, ?1)",
                  -1, &st, nullptr),
              SQLITE_OK);
    sqlite3_bind_blob(st, 1, stored.motion_blob.data(),
                      static_cast<int>(stored.motion_blob.size()),
                      SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
    sqlite3_finalize(st);
    const float times[4] = {0, 0.3f, 0.6f, 1},
                latents[8] = {1, 2, 3, 4, 5, 6, 7, 8};
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO windows(model_id, take_id, "
                                 "start_frame, times, latents) VALUES (1, 1, "
                                 "0, ?1, ?2)",
                                 -1, &st, nullptr),
              SQLITE_OK);
    sqlite3_bind_blob(st, 1, times, sizeof times, SQLITE_TRANSIENT);
    sqlite3_bind_blob(st, 2, latents, sizeof latents, SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(st), SQLITE_DONE);
    sqlite3_finalize(st);
    ASSERT_EQ(sqlite3_exec(db, "INSERT INTO encoded_takes VALUES (1, 1, 15, 1)",
                           nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
  }
  // Read-only, an old library says how to upgrade it.
  auto ro = Library::Open(path, LibraryMode::kReadOnly);
  ASSERT_FALSE(ro.ok());
  EXPECT_NE(ro.status().message().find("needs upgrading"), std::string::npos);
  auto lib = OpenRw(path);
  ASSERT_TRUE(lib);
  EXPECT_EQ(lib->schema_version(), 4);
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  ASSERT_EQ(takes->size(), 1u);
  EXPECT_FALSE(takes->front().mapped);
  // Schema 003: an old take is a BVH whose file hash is its content hash,
  // sampled at its own rate.
  EXPECT_EQ(takes->front().source_format, "bvh");
  EXPECT_EQ(takes->front().clip_name, "");
  EXPECT_EQ(takes->front().source_hash, "h");
  EXPECT_DOUBLE_EQ(takes->front().sampled_fps, 30);
  auto motion = lib->LoadMotion(1);
  ASSERT_TRUE(motion.ok()) << motion.status().message();
  EXPECT_TRUE(lib->TakeMapping(1, *motion).ok());
  EXPECT_EQ(*lib->WindowLengths(1), (std::vector<int>{120}));
  auto w = lib->LoadModelWindows(1, 120);
  ASSERT_TRUE(w.ok()) << w.status().message();
  ASSERT_EQ(w->size(), 1u);
  EXPECT_EQ(w->latents,
            std::vector<float>(latents_of_v1(), latents_of_v1() + 8));
  // Schema 4 hashed the motion stored before it: the check finds it whole.
  EXPECT_EQ(*lib->CheckConsistency(), std::vector<std::string>{});
}

TEST_P(LibraryOn, ReadOnlyOpenOfMissingFileSaysHowToCreateOne) {
  auto r = Library::Open(Fresh("missing"), LibraryMode::kReadOnly);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("mocapdb ingest"), std::string::npos);
}

TEST(Library, RefusesNonSqliteFileAndLeavesItUntouched) {
  const std::string path = FreshPath("not_sqlite.db");
  const std::string text(8192, 'x');
  std::ofstream(path, std::ios::binary) << text;
  auto r = Library::Open(path, LibraryMode::kReadWrite);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kCorrupt);
  EXPECT_NE(r.status().message().find("not a mocapdb library"),
            std::string::npos)
      << r.status().message();
  EXPECT_EQ(fs::file_size(path), text.size());
}

TEST_P(LibraryOn, RefusesAnotherApplicationsDatabase) {
  const std::string path = Fresh("foreign");
  ASSERT_TRUE(testing::ExecSql(path, "CREATE TABLE people(name TEXT)"));
  auto r = Library::Open(path, LibraryMode::kReadWrite);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kCorrupt);
  EXPECT_NE(r.status().message().find(
                GetParam() == testing::Backend::kSqlite
                    ? "an SQLite database, but not a mocapdb library"
                    : "a PostgreSQL database with 1 tables, but not a mocapdb "
                      "library"),
            std::string::npos)
      << r.status().message();
}

TEST_P(LibraryOn, RefusesLibraryFromNewerVersion) {
  const std::string path = Fresh("newer");
  { ASSERT_TRUE(OpenRw(path)); }
  ASSERT_TRUE(testing::ExecSql(
      path, GetParam() == testing::Backend::kSqlite
                ? "PRAGMA user_version = 99"
                : "UPDATE mocapdb_library SET schema_version = 99"));
  for (LibraryMode mode : {LibraryMode::kReadWrite, LibraryMode::kReadOnly}) {
    auto r = Library::Open(path, mode);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kUnsupported);
    EXPECT_NE(r.status().message().find("newer mocapdb"), std::string::npos);
  }
}

TEST(Library, DamagedFileIsAnErrorNotACrash) {
  const std::string path = FreshPath("damaged.db");
  {
    auto lib = OpenRw(path);
    ASSERT_TRUE(lib);
    auto s = lib->EnsureSession({"s", "", "", ""});
    ASSERT_TRUE(s.ok());
    for (int i = 0; i < 20; ++i) {
      const Motion m = SynthMotion("walk", i, 8);
      NewTake t;
      t.session_id = *s;
      t.name = "take" + std::to_string(i);
      t.source_path = "/x/" + t.name;
      t.content_hash = std::string("h").append(std::to_string(i));
      t.motion = &m;
      ASSERT_TRUE(lib->InsertTake(t).ok());
    }
  }
  // Overwrite the middle of the file (table and index pages) with garbage.
  const auto size = fs::file_size(path);
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(size / 3));
    const std::string junk(size / 3, '\x7f');
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
  }
  auto lib = Library::Open(path, LibraryMode::kReadOnly);
  if (!lib.ok()) {
    EXPECT_EQ(lib.status().code(), StatusCode::kCorrupt);
    return;
  }
  // Damage past the header shows up when the pages are read or checked.
  bool reported = false;
  auto takes = (*lib)->ListTakes();
  if (!takes.ok()) {
    reported = true;
  } else {
    for (const TakeInfo& t : *takes) {
      if (!(*lib)->LoadMotion(t.id).ok()) reported = true;
    }
  }
  auto check = (*lib)->CheckConsistency();
  if (!check.ok() || !check->empty()) reported = true;
  EXPECT_TRUE(reported);
}

// Schema 003: several takes from one file, each with its clip, format and
// sampled rate; a take's removal list deletes other takes in its
// transaction (clips gone from a changed file).
TEST_P(LibraryOn, ClipTakesRecordTheirSourceAndRemoveGoneClips) {
  auto lib = OpenRw(Fresh("clips"));
  ASSERT_TRUE(lib);
  auto session = lib->EnsureSession({"s", "", "", ""});
  ASSERT_TRUE(session.ok());
  const Motion walk = SynthMotion("walk", 21), run = SynthMotion("run", 22);
  std::vector<std::int64_t> ids;
  for (const auto& [clip, motion] :
       {std::pair{"walk", &walk}, std::pair{"run", &run}}) {
    NewTake t;
    t.session_id = *session;
    t.name = std::string("a.glb#") + clip;
    t.source_path = "/data/a.glb";
    t.content_hash = std::string("clip-") + clip;
    t.source_hash = "file-a";
    t.source_format = "gltf";
    t.source_detail = "glTF 2.0 (.glb)";
    t.clip_name = clip;
    t.sampled_fps = 24;
    t.source_bytes = 500;
    t.motion = motion;
    auto id = lib->InsertTake(t);
    ASSERT_TRUE(id.ok()) << id.status().message();
    ids.push_back(*id);
  }
  auto found = lib->FindTake("s/a.glb#run");
  ASSERT_TRUE(found.ok()) << found.status().message();
  EXPECT_EQ(found->source_format, "gltf");
  EXPECT_EQ(found->source_detail, "glTF 2.0 (.glb)");
  EXPECT_EQ(found->clip_name, "run");
  EXPECT_EQ(found->source_hash, "file-a");
  EXPECT_DOUBLE_EQ(found->sampled_fps, 24);
  auto known = lib->LoadKnownFiles();
  ASSERT_TRUE(known.ok());
  ASSERT_EQ(known->takes_by_path.at("/data/a.glb").size(), 2u);
  EXPECT_EQ(known->takes_by_path.at("/data/a.glb")[1].clip_name, "run");
  EXPECT_EQ(known->take_by_source_hash.count("file-a"), 1u);
  // The changed file now holds only "walk": it replaces the old walk and
  // removes the old run in one transaction.
  NewTake t;
  t.session_id = *session;
  t.name = "a.glb#walk";
  t.source_path = "/data/a.glb";
  t.content_hash = "clip-walk-2";
  t.source_hash = "file-a2";
  t.source_format = "gltf";
  t.clip_name = "walk";
  t.motion = &walk;
  t.replaces_take = ids[0];
  t.removes_takes = {ids[1]};
  ASSERT_TRUE(lib->InsertTake(t).ok());
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  ASSERT_EQ(takes->size(), 1u);
  EXPECT_EQ(takes->front().name, "a.glb#walk");
  EXPECT_EQ(takes->front().source_hash, "file-a2");
  // A BVH without them: its file hash is its content hash, its rate its fps.
  NewTake b;
  b.session_id = *session;
  b.name = "w";
  b.source_path = "/data/w.bvh";
  b.content_hash = "hash-w";
  b.motion = &walk;
  ASSERT_TRUE(lib->InsertTake(b).ok());
  auto w = lib->FindTake("s/w");
  ASSERT_TRUE(w.ok());
  EXPECT_EQ(w->source_format, "bvh");
  EXPECT_EQ(w->source_hash, "hash-w");
  EXPECT_DOUBLE_EQ(w->sampled_fps, walk.fps);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST_P(LibraryOn, TakesSessionsLabelsAndStats) {
  const std::string path = Fresh("takes");
  auto lib = OpenRw(path);
  ASSERT_TRUE(lib);
  auto s1 = lib->EnsureSession({"day1", "alice", "2026-12-01", "stage A"});
  auto s2 = lib->EnsureSession({"day2", "", "", ""});
  ASSERT_TRUE(s1.ok() && s2.ok());
  // Updating keeps fields that are not given.
  auto again = lib->EnsureSession({"day1", "", "", "new notes"});
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*again, *s1);
  std::vector<Motion> motions;
  for (int i = 0; i < 4; ++i) motions.push_back(SynthMotion("walk", 10 + i));
  for (int i = 0; i < 4; ++i) {
    NewTake t;
    t.session_id = i < 3 ? *s1 : *s2;
    t.name = "t" + std::to_string(i);
    t.source_path = "/data/" + t.name + ".bvh";
    t.content_hash = "hash" + std::to_string(i);
    t.source_bytes = 1000;
    t.motion = &motions[i];
    t.labels = {{"content", i % 2 ? "run" : "walk"}, {"style", "normal"}};
    ASSERT_TRUE(lib->InsertTake(t).ok());
  }
  auto sessions = lib->ListSessions();
  ASSERT_TRUE(sessions.ok());
  ASSERT_EQ(sessions->size(), 2u);
  EXPECT_EQ((*sessions)[0].name, "day1");
  EXPECT_EQ((*sessions)[0].subject, "alice");
  EXPECT_EQ((*sessions)[0].notes, "new notes");
  EXPECT_EQ((*sessions)[0].takes, 3);
  EXPECT_EQ((*sessions)[0].frames, 3 * motions[0].num_frames);

  TakeFilter by_label;
  by_label.label = "run";
  auto runs = lib->ListTakes(by_label);
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 2u);
  by_label.label = "content=run";
  by_label.session = "day1";
  runs = lib->ListTakes(by_label);
  ASSERT_TRUE(runs.ok());
  ASSERT_EQ(runs->size(), 1u);
  EXPECT_EQ((*runs)[0].name, "t1");
  by_label.label = "style=run";
  EXPECT_TRUE(lib->ListTakes(by_label)->empty());

  auto st = lib->Stats();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->sessions, 2);
  EXPECT_EQ(st->takes, 4);
  EXPECT_EQ(st->skeletons, 1);
  EXPECT_EQ(st->source_bytes, 4000);
  EXPECT_NEAR(st->hours, 4 * motions[0].duration_s() / 3600, 1e-9);

  auto found = lib->FindTake("day2/t3");
  ASSERT_TRUE(found.ok());
  EXPECT_EQ(found->session, "day2");
  auto motion = lib->LoadMotion(found->id);
  ASSERT_TRUE(motion.ok());
  EXPECT_EQ(motion->num_frames, motions[3].num_frames);
  EXPECT_EQ(motion->skeleton.num_joints(), 22);
  EXPECT_FALSE(lib->FindTake("nope").ok());

  auto known = lib->LoadKnownFiles();
  ASSERT_TRUE(known.ok());
  EXPECT_EQ(known->take_by_hash.size(), 4u);
  EXPECT_EQ(known->take_by_path.at("/data/t2.bvh").content_hash, "hash2");
  auto problems = lib->CheckConsistency();
  ASSERT_TRUE(problems.ok());
  EXPECT_TRUE(problems->empty());
}

// The server polls this to see takes another process ingested.
TEST_P(LibraryOn, DataVersionChangesWhenAnotherConnectionCommits) {
  const std::string path = Fresh("data_version");
  auto writer = OpenRw(path);
  ASSERT_TRUE(writer);
  auto reader = Library::Open(path, LibraryMode::kReadOnly);
  ASSERT_TRUE(reader.ok()) << reader.status().message();
  auto v0 = (*reader)->DataVersion();
  ASSERT_TRUE(v0.ok()) << v0.status().message();
  EXPECT_EQ(*(*reader)->DataVersion(), *v0);  // nothing committed
  ASSERT_TRUE(writer->EnsureSession({"day1", "", "", ""}).ok());
  auto v1 = (*reader)->DataVersion();
  ASSERT_TRUE(v1.ok());
  EXPECT_NE(*v1, *v0);
  EXPECT_EQ(*(*reader)->DataVersion(), *v1);
}

TEST_P(LibraryOn, DuplicateContentHashIsRefusedAndRollsBackWholeTake) {
  auto lib = OpenRw(Fresh("dup"));
  ASSERT_TRUE(lib);
  auto s = lib->EnsureSession({"s", "", "", ""});
  const Motion m = SynthMotion("run", 1);
  NewTake t;
  t.session_id = *s;
  t.name = "a";
  t.source_path = "/a.bvh";
  t.content_hash = "same";
  t.motion = &m;
  t.labels = {{"content", "run"}};
  ASSERT_TRUE(lib->InsertTake(t).ok());
  t.name = "b";
  t.source_path = "/b.bvh";
  auto dup = lib->InsertTake(t);
  EXPECT_EQ(dup.status().code(), StatusCode::kAlreadyExists);
  EXPECT_NE(dup.status().message().find("same content as take 1 (s/a)"),
            std::string::npos)
      << dup.status().message();
  auto st = lib->Stats();
  EXPECT_EQ(st->takes, 1);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

// A take's mapping is stored with it and comes back exactly; a take whose
// skeleton cannot be mapped is stored, listed as not encodable, and its
// mapping is refused with the reason.
TEST_P(LibraryOn, MappingsAreStoredWithTheirTakes) {
  auto lib = OpenRw(Fresh("mapping"));
  ASSERT_TRUE(lib);
  auto s = lib->EnsureSession({"s", "", "", ""});
  const Motion m = SynthMotion("walk", 4);
  Result<SkeletonMapping> mapping = MapSkeleton(m);
  ASSERT_TRUE(mapping.ok()) << mapping.status().message();
  NewTake t;
  t.session_id = *s;
  t.name = "mapped";
  t.source_path = "/mapped.bvh";
  t.content_hash = "mapped";
  t.motion = &m;
  t.mapping = &*mapping;
  auto a = lib->InsertTake(t);
  ASSERT_TRUE(a.ok()) << a.status().message();
  t.name = "unmapped";
  t.source_path = "/unmapped.bvh";
  t.content_hash = "unmapped";
  t.mapping = nullptr;
  t.mapping_problem = "no legs";
  auto b = lib->InsertTake(t);
  ASSERT_TRUE(b.ok());
  Result<SkeletonMapping> back = lib->TakeMapping(*a, m);
  ASSERT_TRUE(back.ok()) << back.status().message();
  for (int p = 0; p < kNumBodyParts; ++p) {
    EXPECT_EQ(back->parts[p].joint, mapping->parts[p].joint);
    EXPECT_EQ(back->parts[p].blend_joint, mapping->parts[p].blend_joint);
    EXPECT_DOUBLE_EQ(back->parts[p].blend, mapping->parts[p].blend);
  }
  EXPECT_DOUBLE_EQ(back->leg_length, mapping->leg_length);
  EXPECT_EQ(back->up_axis, mapping->up_axis);
  Result<SkeletonMapping> refused = lib->TakeMapping(*b, m);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), StatusCode::kUnsupported);
  EXPECT_NE(refused.status().message().find("no legs"), std::string::npos);
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  ASSERT_EQ(takes->size(), 2u);
  for (const TakeInfo& info : *takes) {
    EXPECT_TRUE(info.mapped);
    EXPECT_EQ(info.encodable, info.name == "mapped");
    if (info.encodable) {
      EXPECT_EQ(info.convention, mapping->convention);
      EXPECT_DOUBLE_EQ(info.mapping_confidence, mapping->confidence);
    } else {
      EXPECT_EQ(info.mapping_problem, "no legs");
    }
  }
  // Storing a mapping later (reindex of an older take) replaces it.
  ASSERT_TRUE(lib->StoreMapping(*b, &*mapping, "").ok());
  EXPECT_TRUE(lib->TakeMapping(*b, m).ok());
}

TEST_P(LibraryOn, EncodingsAreStoredWholeAndReplaceable) {
  auto lib = OpenRw(Fresh("enc"));
  ASSERT_TRUE(lib);
  auto s = lib->EnsureSession({"s", "", "", ""});
  const Motion m = SynthMotion("jump", 2);
  NewModel nm;
  nm.name = "fake";
  nm.variant = "vq";
  nm.spacing = "learned";
  nm.fps = 30;
  nm.window_frames = 120;
  nm.keyframes = 4;
  nm.channels = 2;
  nm.config_json = "{}";
  nm.bytes = "not a real model";
  auto model = lib->AddModel(nm);
  ASSERT_TRUE(model.ok());
  // Two lengths: three 120-frame windows of 4 key-frames, two 30-frame
  // windows of 2.
  TakeEncoding e;
  e.channels = 2;
  WindowClassEncoding longer;
  longer.frames = 120;
  longer.stride_frames = 15;
  longer.keyframes = 4;
  longer.start_frames = {0, 15, 30};
  for (int i = 0; i < 12; ++i) longer.times.push_back(i / 12.0f);
  for (int i = 0; i < 12; ++i)
    longer.codes.push_back(static_cast<std::uint16_t>(i * 7));
  for (int i = 0; i < 24; ++i) longer.latents.push_back(i * 0.5f);
  WindowClassEncoding shorter;
  shorter.frames = 30;
  shorter.stride_frames = 8;
  shorter.keyframes = 2;
  shorter.start_frames = {0, 8};
  shorter.times = {0, 1, 0, 1};
  shorter.codes = {1, 2, 3, 4};
  for (int i = 0; i < 8; ++i) shorter.latents.push_back(-i * 0.25f);
  e.classes = {longer, shorter};
  NewTake t;
  t.session_id = *s;
  t.name = "j";
  t.source_path = "/j.bvh";
  t.content_hash = "j";
  t.motion = &m;
  t.model_id = *model;
  t.encoding = &e;
  auto id = lib->InsertTake(t);
  ASSERT_TRUE(id.ok());
  auto back = lib->LoadEncoding(*model, *id);
  ASSERT_TRUE(back.ok()) << back.status().message();
  ASSERT_EQ(back->classes.size(), 2u);
  for (std::size_t c = 0; c < 2; ++c) {
    const WindowClassEncoding& a = e.classes[c];
    const WindowClassEncoding& b = back->classes[c];
    EXPECT_EQ(b.frames, a.frames);
    EXPECT_EQ(b.keyframes, a.keyframes);
    EXPECT_EQ(b.stride_frames, a.stride_frames);
    EXPECT_EQ(b.start_frames, a.start_frames);
    EXPECT_EQ(b.times, a.times);
    EXPECT_EQ(b.codes, a.codes);
    EXPECT_EQ(b.latents, a.latents);
  }
  EXPECT_EQ(*lib->WindowLengths(*model), (std::vector<int>{120, 30}));
  auto w30 = lib->LoadModelWindows(*model, 30);
  ASSERT_TRUE(w30.ok()) << w30.status().message();
  EXPECT_EQ(w30->size(), 2u);
  EXPECT_EQ(w30->keyframes, 2);
  EXPECT_EQ(w30->latents, shorter.latents);
  EXPECT_EQ(lib->LoadModelWindows(*model, 120)->size(), 3u);
  // A reload reads the vectors only of windows past an id: every window is
  // listed, the vectors of those after it only.
  auto all = lib->LoadModelWindows(*model, 120);
  ASSERT_EQ(all->vectors_from, 0u);
  for (std::size_t skip : {0u, 1u, 3u}) {
    const std::int64_t after = skip == 0 ? 0 : all->window_ids[skip - 1];
    auto part = lib->LoadModelWindows(*model, 120, after);
    ASSERT_TRUE(part.ok()) << part.status().message();
    EXPECT_EQ(part->window_ids, all->window_ids);
    EXPECT_EQ(part->take_ids, all->take_ids);
    EXPECT_EQ(part->start_frames, all->start_frames);
    EXPECT_EQ(part->keyframes, 4);
    EXPECT_EQ(part->vectors_from, skip);
    EXPECT_EQ(part->latents, std::vector<float>(all->latents.begin() + skip * 8,
                                                all->latents.end()));
    EXPECT_EQ(part->codes,
              std::vector<std::uint16_t>(all->codes.begin() + skip * 4,
                                         all->codes.end()));
  }
  EXPECT_TRUE(lib->TakesNotEncodedBy(*model)->empty());
  // Replacing with fewer windows leaves exactly those.
  e.classes = {shorter};
  e.classes[0].start_frames = {0};
  e.classes[0].times.resize(2);
  e.classes[0].codes.resize(2);
  e.classes[0].latents.resize(4);
  ASSERT_TRUE(lib->StoreEncoding(*model, *id, e).ok());
  EXPECT_EQ(lib->LoadEncoding(*model, *id)->num_windows(), 1);
  EXPECT_EQ(*lib->WindowLengths(*model), (std::vector<int>{30}));
  EXPECT_TRUE(lib->CheckConsistency()->empty());
  auto st = lib->Stats();
  ASSERT_EQ(st->per_model.size(), 1u);
  EXPECT_EQ(st->per_model[0].windows, 1);
  // Wrong array sizes are a programmer error reported as a status.
  e.classes[0].latents.resize(3);
  EXPECT_FALSE(lib->StoreEncoding(*model, *id, e).ok());
  EXPECT_EQ(lib->LoadEncoding(*model, *id)->num_windows(), 1);
  ASSERT_TRUE(lib->SetActiveModel(*model).ok());
  EXPECT_EQ(**lib->ActiveModel(), *model);
  EXPECT_FALSE(lib->SetActiveModel(*model + 100).ok());
}

// Several writers (each its own connection, as separate processes would
// be) storing overlapping takes at once: each take is stored exactly once,
// every other attempt is kAlreadyExists naming it, and nothing is partial.
TEST_P(LibraryOn, ConcurrentWritersStoreEachTakeOnce) {
  const std::string path = Fresh("concurrent");
  { ASSERT_TRUE(OpenRw(path)); }
  constexpr int kTakes = 12, kWriters = 4;
  std::vector<Motion> motions;
  for (int i = 0; i < kTakes; ++i)
    motions.push_back(SynthMotion(i % 2 ? "run" : "walk", 40 + i, 3));
  std::atomic<int> stored{0}, already{0}, failed{0};
  std::vector<std::string> errors(kWriters);
  std::vector<std::thread> writers;
  for (int w = 0; w < kWriters; ++w) {
    writers.emplace_back([&, w] {
      auto lib = Library::Open(path, LibraryMode::kReadWrite);
      if (!lib.ok()) {
        errors[w] = lib.status().message();
        ++failed;
        return;
      }
      auto session = (*lib)->EnsureSession({"shared", "", "", ""});
      if (!session.ok()) {
        errors[w] = session.status().message();
        ++failed;
        return;
      }
      // Each writer its own order, so they meet on every take.
      for (int k = 0; k < kTakes; ++k) {
        const int i = (k * (w + 1) + w * 5) % kTakes;
        NewTake t;
        t.session_id = *session;
        t.name = "take" + std::to_string(i);
        t.name_if_taken = t.name + "~" + std::to_string(w);
        t.source_path = "/stage" + std::to_string(w) + "/" + t.name + ".bvh";
        t.content_hash = "content" + std::to_string(i);
        t.motion = &motions[i];
        t.labels = {{"writer", std::to_string(w)}};
        auto id = (*lib)->InsertTake(t);
        if (id.ok()) {
          ++stored;
        } else if (id.status().code() == StatusCode::kAlreadyExists &&
                   id.status().message().find("same content as take") !=
                       std::string::npos) {
          ++already;
        } else {
          errors[w] = id.status().message();
          ++failed;
        }
      }
    });
  }
  for (std::thread& t : writers) t.join();
  for (const std::string& e : errors) EXPECT_EQ(e, "");
  EXPECT_EQ(failed, 0);
  EXPECT_EQ(stored, kTakes);
  EXPECT_EQ(already, kTakes * (kWriters - 1));
  auto lib = OpenRw(path);
  ASSERT_TRUE(lib);
  auto st = lib->Stats();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->takes, kTakes);
  EXPECT_EQ(st->sessions, 1);
  EXPECT_EQ(st->skeletons, 1);
  auto takes = lib->ListTakes();
  ASSERT_TRUE(takes.ok());
  std::set<std::string> hashes;
  for (const TakeInfo& t : *takes) {
    hashes.insert(t.content_hash);
    EXPECT_EQ(t.labels.size(), 1u) << t.name;
    auto m = lib->LoadMotion(t.id);
    ASSERT_TRUE(m.ok()) << m.status().message();
  }
  EXPECT_EQ(hashes.size(), static_cast<std::size_t>(kTakes));
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

// Rows read as stored and written to another library (either backend) come
// back byte for byte, ids and timestamps included.
TEST_P(LibraryOn, StoredRowsCopyToEitherBackendUnchanged) {
  const std::string from = Fresh("stored_from");
  auto src = OpenRw(from);
  ASSERT_TRUE(src);
  auto s = src->EnsureSession({"day", "bob", "2026-12-02", "notes"});
  ASSERT_TRUE(s.ok());
  NewModel nm;
  nm.name = "m";
  nm.variant = "vq";
  nm.spacing = "learned";
  nm.fps = 29.97;
  nm.window_frames = 30;
  nm.keyframes = 2;
  nm.channels = 2;
  nm.config_json = "{\"a\": 1}";
  nm.bytes = std::string("model\0bytes", 11);
  auto model = src->AddModel(nm);
  ASSERT_TRUE(model.ok());
  ASSERT_TRUE(src->SetActiveModel(*model).ok());
  const Motion m = SynthMotion("walk", 77, 2);
  Result<SkeletonMapping> mapping = MapSkeleton(m);
  ASSERT_TRUE(mapping.ok());
  TakeEncoding e;
  e.channels = 2;
  WindowClassEncoding w;
  w.frames = 30;
  w.stride_frames = 10;
  w.keyframes = 2;
  w.start_frames = {0};  // one window: the stored stride is kept anyway
  w.times = {0, 1};
  w.codes = {9, 65535};
  w.latents = {0.1f, -2.5f, 1e-30f, 3.25f};
  e.classes = {w};
  NewTake t;
  t.session_id = *s;
  t.name = "a";
  t.source_path = "/a.bvh";
  t.content_hash = "abc";
  t.source_bytes = 123;
  t.motion = &m;
  t.mapping = &*mapping;
  t.labels = {{"content", "walk"}, {"Style", "b"}, {"style", "a"}};
  t.model_id = *model;
  t.encoding = &e;
  auto id = src->InsertTake(t);
  ASSERT_TRUE(id.ok()) << id.status().message();
  for (testing::Backend to :
       {testing::Backend::kSqlite, testing::Backend::kPostgres}) {
    SCOPED_TRACE(testing::BackendName(to));
    const std::string where = testing::FreshLibrary(
        to, std::string("stored_to_") + testing::BackendName(GetParam()) + "_" +
                testing::BackendName(to));
    ASSERT_FALSE(where.empty());
    auto dst = OpenRw(where);
    ASSERT_TRUE(dst);
    const auto src_sessions = src->ListSessions();
    for (const SessionInfo& x : *src_sessions)
      ASSERT_TRUE(dst->WriteStoredSession(x).ok());
    const auto src_models = src->ListModels();
    for (const ModelRecord& r : *src_models)
      ASSERT_TRUE(dst->WriteStoredModel(r, *src->ModelBytes(r.id)).ok());
    auto stored = src->ReadStoredTake(*id);
    ASSERT_TRUE(stored.ok()) << stored.status().message();
    auto enc = src->ReadStoredEncoding(*model, *id);
    ASSERT_TRUE(enc.ok()) << enc.status().message();
    Status wrote = dst->WriteStoredTake(*stored, {*enc});
    ASSERT_TRUE(wrote.ok()) << wrote.message();
    EXPECT_EQ(dst->WriteStoredTake(*stored, {*enc}).code(),
              StatusCode::kAlreadyExists);
    ASSERT_TRUE(dst->SetActiveModel(*model).ok());
    auto back = dst->ReadStoredTake(*id);
    ASSERT_TRUE(back.ok()) << back.status().message();
    EXPECT_EQ(back->motion, stored->motion);
    EXPECT_EQ(back->content_hash, stored->content_hash);
    EXPECT_EQ(back->ingested_at, stored->ingested_at);
    EXPECT_EQ(back->hierarchy, stored->hierarchy);
    EXPECT_EQ(back->skeleton_signature, stored->skeleton_signature);
    EXPECT_EQ(back->labels, stored->labels);
    EXPECT_EQ(back->fps, stored->fps);
    EXPECT_EQ(back->source_format, stored->source_format);
    EXPECT_EQ(back->source_hash, stored->source_hash);
    EXPECT_EQ(back->sampled_fps, stored->sampled_fps);
    ASSERT_TRUE(stored->motion_hash.has_value());
    EXPECT_EQ(back->motion_hash, stored->motion_hash);
    EXPECT_EQ(*stored->motion_hash, ContentHash(stored->motion));
    ASSERT_TRUE(back->mapping && stored->mapping);
    EXPECT_EQ(back->mapping->record, stored->mapping->record);
    EXPECT_EQ(back->mapping->hash, stored->mapping->hash);
    EXPECT_EQ(back->mapping->confidence, stored->mapping->confidence);
    auto enc_back = dst->ReadStoredEncoding(*model, *id);
    ASSERT_TRUE(enc_back.ok());
    EXPECT_EQ(enc_back->stride_frames, 10);
    ASSERT_EQ(enc_back->windows.size(), 1u);
    EXPECT_EQ(enc_back->windows[0].id, enc->windows[0].id);
    EXPECT_EQ(enc_back->windows[0].latents, enc->windows[0].latents);
    EXPECT_EQ(enc_back->windows[0].codes, enc->windows[0].codes);
    EXPECT_EQ(enc_back->windows[0].times, enc->windows[0].times);
    auto models = dst->ListModels();
    ASSERT_EQ(models->size(), 1u);
    EXPECT_EQ((*models)[0].created_at, (*src->ListModels())[0].created_at);
    EXPECT_EQ((*models)[0].fps, 29.97);
    EXPECT_TRUE((*models)[0].active);
    EXPECT_EQ(*dst->ModelBytes(*model), nm.bytes);
    auto sessions = dst->ListSessions();
    EXPECT_EQ((*sessions)[0].created_at, (*src->ListSessions())[0].created_at);
    EXPECT_TRUE(dst->CheckConsistency()->empty());
    // A take ingested after the copy gets a new id, not a copied one.
    NewTake later = t;
    later.name = "later";
    later.content_hash = "later";
    later.encoding = nullptr;
    later.model_id.reset();
    auto next = dst->InsertTake(later);
    ASSERT_TRUE(next.ok()) << next.status().message();
    EXPECT_GT(*next, *id);
  }
}

// Each SQLite migration has its PostgreSQL dialect (schema/pg/NNN_*.sql),
// so both backends are at one schema version.
TEST(Library, EveryMigrationHasItsPostgresDialect) {
  std::set<std::string> sqlite, pg;
  for (const auto& e :
       fs::directory_iterator(fs::path(MOCAPDB_SOURCE_DIR) / "schema"))
    if (e.path().extension() == ".sql") sqlite.insert(e.path().filename());
  for (const auto& e :
       fs::directory_iterator(fs::path(MOCAPDB_SOURCE_DIR) / "schema" / "pg"))
    if (e.path().extension() == ".sql") pg.insert(e.path().filename());
  EXPECT_FALSE(sqlite.empty());
  EXPECT_EQ(sqlite, pg) << "write schema/pg/NNN_*.sql beside each migration";
  auto a = OpenRw(testing::FreshLibrary(testing::Backend::kSqlite, "ver"));
  auto b = OpenRw(testing::FreshLibrary(testing::Backend::kPostgres, "ver"));
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->schema_version(), b->schema_version());
  EXPECT_EQ(std::string(b->backend()), "postgresql");
}

TEST(PostgresLibrary, AnUnreachableServerIsAClearErrorWithoutThePassword) {
  auto r = Library::Open("postgresql://someone:secret@127.0.0.1:1/lib",
                         LibraryMode::kReadOnly);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kIoError);
  EXPECT_NE(r.status().message().find("cannot connect to the PostgreSQL "
                                      "server"),
            std::string::npos)
      << r.status().message();
  EXPECT_NE(r.status().message().find("postgresql://someone:***@127.0.0.1"),
            std::string::npos)
      << r.status().message();
  EXPECT_EQ(r.status().message().find("secret"), std::string::npos);
}

// A read-only open never writes (the server refuses it), and the generation
// moves with every commit and is announced (the hook replicas listen on).
TEST(PostgresLibrary, ReadOnlyNeverWritesAndCommitsAreAnnounced) {
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "pg_readonly");
  ASSERT_FALSE(url.empty());
  auto writer = OpenRw(url);
  ASSERT_TRUE(writer);
  auto reader = Library::Open(url, LibraryMode::kReadOnly);
  ASSERT_TRUE(reader.ok()) << reader.status().message();
  auto refused = (*reader)->EnsureSession({"nope", "", "", ""});
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.status().message().find("read-only"), std::string::npos)
      << refused.status().message();
  PGconn* listener = PQconnectdb(url.c_str());
  ASSERT_EQ(PQstatus(listener), CONNECTION_OK);
  PQclear(PQexec(listener, "LISTEN mocapdb_library"));
  const std::int64_t g0 = *(*reader)->DataVersion();
  ASSERT_TRUE(writer->EnsureSession({"yes", "", "", ""}).ok());
  const std::int64_t g1 = *(*reader)->DataVersion();
  EXPECT_EQ(g1, g0 + 1);
  std::string payload;
  for (int i = 0; i < 500 && payload.empty(); ++i) {
    PQconsumeInput(listener);
    if (PGnotify* n = PQnotifies(listener)) {
      payload = n->extra;
      PQfreemem(n);
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  PQfinish(listener);
  EXPECT_EQ(payload, std::to_string(g1));
}

// Schema 004 on PostgreSQL: a take's motion bytes changed behind the
// library's back are named by the check; backup refuses and names the
// server's tool and mocapdb copy.
TEST(PostgresLibrary, TheCheckNamesDamagedMotionAndBackupNamesPgDump) {
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "pg_damage");
  ASSERT_FALSE(url.empty());
  auto lib = OpenRw(url);
  ASSERT_TRUE(lib);
  auto session = lib->EnsureSession({"s", "", "", ""});
  ASSERT_TRUE(session.ok());
  const Motion walk = SynthMotion("walk", 31);
  NewTake t;
  t.session_id = *session;
  t.name = "w";
  t.source_path = "/data/w.bvh";
  t.content_hash = "hash-w";
  t.motion = &walk;
  auto id = lib->InsertTake(t);
  ASSERT_TRUE(id.ok()) << id.status().message();
  EXPECT_EQ(*lib->CheckConsistency(), std::vector<std::string>{});
  PGconn* c = PQconnectdb(url.c_str());
  ASSERT_EQ(PQstatus(c), CONNECTION_OK);
  PQclear(PQexec(c,
                 "UPDATE take_motion SET data = overlay(data placing "
                 "'\\xff'::bytea from 40)"));
  PQfinish(c);
  auto problems = lib->CheckConsistency();
  ASSERT_TRUE(problems.ok()) << problems.status().message();
  ASSERT_EQ(problems->size(), 1u);
  EXPECT_NE((*problems)[0].find("take " + std::to_string(*id) + " 's/w'"),
            std::string::npos)
      << (*problems)[0];
  EXPECT_NE((*problems)[0].find("does not match its hash"), std::string::npos)
      << (*problems)[0];
  auto backup = lib->Backup(::testing::TempDir() + "/pg_backup.db");
  ASSERT_FALSE(backup.ok());
  EXPECT_EQ(backup.status().code(), StatusCode::kUnsupported);
  EXPECT_NE(backup.status().message().find("pg_dump"), std::string::npos);
  EXPECT_NE(backup.status().message().find("mocapdb copy --from"),
            std::string::npos);
}

// A library made at schema 3 gets each stored motion's hash on opening
// (PostgreSQL has no XXH3 in SQL: the library computes it).
TEST(PostgresLibrary, SchemaFourHashesTheMotionStoredBeforeIt) {
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "pg_v3");
  ASSERT_FALSE(url.empty());
  std::string blob;
  {
    auto lib = OpenRw(url);
    ASSERT_TRUE(lib);
    auto session = lib->EnsureSession({"s", "", "", ""});
    const Motion walk = SynthMotion("walk", 32);
    NewTake t;
    t.session_id = *session;
    t.name = "w";
    t.source_path = "/data/w.bvh";
    t.content_hash = "hash-w";
    t.motion = &walk;
    ASSERT_TRUE(lib->InsertTake(t).ok());
    blob = EncodeMotionBlob(walk);
  }
  // Back to version 3: no hash column.
  PGconn* c = PQconnectdb(url.c_str());
  ASSERT_EQ(PQstatus(c), CONNECTION_OK);
  PGresult* r = PQexec(c,
                       "ALTER TABLE take_motion DROP COLUMN data_hash; UPDATE "
                       "mocapdb_library SET schema_version = 3");
  ASSERT_EQ(PQresultStatus(r), PGRES_COMMAND_OK) << PQerrorMessage(c);
  PQclear(r);
  PQfinish(c);
  auto lib = OpenRw(url);
  ASSERT_TRUE(lib);
  EXPECT_EQ(lib->schema_version(), 4);
  EXPECT_EQ(*lib->CheckConsistency(), std::vector<std::string>{});
  auto stored = lib->ReadStoredTake(lib->ListTakes()->front().id);
  ASSERT_TRUE(stored.ok());
  ASSERT_TRUE(stored->motion_hash.has_value());
  EXPECT_EQ(*stored->motion_hash, ContentHash(blob));
}

}  // namespace
}  // namespace mocapdb
