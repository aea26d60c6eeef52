#include "engine/store/library.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <filesystem>
#include <fstream>

#include "engine/motion/bvh_reader.h"
#include "engine/store/motion_blob.h"
#include "indexer/synth.h"
#include "tests/test_data.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

std::string FreshPath(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / "mocapdb_store_tests";
  fs::create_directories(dir);
  const std::string p = (dir / name).string();
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(p + s);
  return p;
}

std::unique_ptr<Library> OpenRw(const std::string& path) {
  auto lib = Library::Open(path, LibraryMode::kReadWrite);
  EXPECT_TRUE(lib.ok()) << lib.status().message();
  return lib.ok() ? std::move(lib).value() : nullptr;
}

Motion SynthMotion(const std::string& content, std::uint64_t seed,
                   double seconds = 5) {
  auto m = SynthesizeTake(content, "normal", seconds, 30, seed);
  EXPECT_TRUE(m.ok());
  return *m;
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

TEST(Library, CreatesSchemaAndReopens) {
  const std::string path = FreshPath("create.db");
  {
    auto lib = OpenRw(path);
    ASSERT_TRUE(lib);
    EXPECT_EQ(lib->schema_version(), 1);
  }
  auto ro = Library::Open(path, LibraryMode::kReadOnly);
  ASSERT_TRUE(ro.ok()) << ro.status().message();
  auto st = (*ro)->Stats();
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->takes, 0);
  EXPECT_GT(st->db_bytes, 0);
}

TEST(Library, ReadOnlyOpenOfMissingFileSaysHowToCreateOne) {
  auto r = Library::Open(FreshPath("missing.db"), LibraryMode::kReadOnly);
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

TEST(Library, RefusesForeignSqliteDatabase) {
  const std::string path = FreshPath("foreign.db");
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE people(name TEXT)", nullptr, nullptr,
                         nullptr),
            SQLITE_OK);
  sqlite3_close(db);
  auto r = Library::Open(path, LibraryMode::kReadWrite);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("SQLite database, but not a mocapdb"),
            std::string::npos)
      << r.status().message();
}

TEST(Library, RefusesLibraryFromNewerVersion) {
  const std::string path = FreshPath("newer.db");
  { ASSERT_TRUE(OpenRw(path)); }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  ASSERT_EQ(
      sqlite3_exec(db, "PRAGMA user_version = 99", nullptr, nullptr, nullptr),
      SQLITE_OK);
  sqlite3_close(db);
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
      t.content_hash = "h" + std::to_string(i);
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

TEST(Library, TakesSessionsLabelsAndStats) {
  const std::string path = FreshPath("takes.db");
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
TEST(Library, DataVersionChangesWhenAnotherConnectionCommits) {
  const std::string path = FreshPath("data_version.db");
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

TEST(Library, DuplicateContentHashIsRefusedAndRollsBackWholeTake) {
  auto lib = OpenRw(FreshPath("dup.db"));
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
  EXPECT_FALSE(lib->InsertTake(t).ok());
  auto st = lib->Stats();
  EXPECT_EQ(st->takes, 1);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
}

TEST(Library, EncodingsAreStoredWholeAndReplaceable) {
  auto lib = OpenRw(FreshPath("enc.db"));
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
  TakeEncoding e;
  e.stride_frames = 15;
  e.keyframes = 4;
  e.channels = 2;
  e.start_frames = {0, 15, 30};
  for (int i = 0; i < 12; ++i) e.times.push_back(i / 12.0f);
  for (int i = 0; i < 12; ++i)
    e.codes.push_back(static_cast<std::uint16_t>(i * 7));
  for (int i = 0; i < 24; ++i) e.latents.push_back(i * 0.5f);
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
  EXPECT_EQ(back->start_frames, e.start_frames);
  EXPECT_EQ(back->times, e.times);
  EXPECT_EQ(back->codes, e.codes);
  EXPECT_EQ(back->latents, e.latents);
  EXPECT_TRUE(lib->TakesNotEncodedBy(*model)->empty());
  // Replacing with fewer windows leaves exactly those.
  e.start_frames = {0};
  e.times.resize(4);
  e.codes.resize(4);
  e.latents.resize(8);
  ASSERT_TRUE(lib->StoreEncoding(*model, *id, e).ok());
  EXPECT_EQ(lib->LoadEncoding(*model, *id)->num_windows(), 1);
  EXPECT_TRUE(lib->CheckConsistency()->empty());
  auto st = lib->Stats();
  ASSERT_EQ(st->per_model.size(), 1u);
  EXPECT_EQ(st->per_model[0].windows, 1);
  // Wrong array sizes are a programmer error reported as a status.
  e.latents.resize(3);
  EXPECT_FALSE(lib->StoreEncoding(*model, *id, e).ok());
  EXPECT_EQ(lib->LoadEncoding(*model, *id)->num_windows(), 1);
  ASSERT_TRUE(lib->SetActiveModel(*model).ok());
  EXPECT_EQ(**lib->ActiveModel(), *model);
  EXPECT_FALSE(lib->SetActiveModel(*model + 100).ok());
}

}  // namespace
}  // namespace mocapdb
