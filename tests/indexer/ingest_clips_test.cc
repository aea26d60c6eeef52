// Ingest of files that hold clips (FBX, glTF): a take per clip named
// FILE#CLIP, per-clip deduplication and replacement, gone clips removed,
// skipped clips as notes, other files in a folder named. The stages are
// driven with a reader's output built here, so these tests do not need the
// FBX/glTF readers; ingest_formats_test.cc reads the shared files.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "indexer/ingest.h"
#include "indexer/ingest_stages.h"
#include "indexer/synth.h"
#include "tests/indexer/library_fixtures.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

Motion Synth(const std::string& content, std::uint64_t seed) {
  auto m = SynthesizeTake(content, "normal", 3, 30, seed);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return *m;
}

// What a glTF reader makes of a file: these clips, one note.
MotionFile GltfFile(const std::vector<std::pair<std::string, Motion>>& clips) {
  MotionFile f;
  f.format = MotionFormat::kGltf;
  f.format_detail = "glTF 2.0 (.glb)";
  for (const auto& [name, m] : clips) f.clips.push_back({name, m});
  f.notes.push_back("clip 'RESET': one key; skipped");
  return f;
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

// One file through the stages as Ingest runs them, with `file` as what the
// reader returned.
IngestReport IngestOne(Library* lib, const IngestOptions& opt,
                       const std::string& path, const MotionFile& file) {
  using namespace ingest_stages;
  IngestReport report;
  auto run = OpenRun(lib, opt, &report);
  EXPECT_TRUE(run.ok()) << run.status().message();
  std::string bytes;
  Parsed p = ReadAndPlan(*run, path, &bytes);
  if (p.kind == Parsed::Kind::kReady) AddClips(*run, file, &p);
  WriterState state;
  EXPECT_TRUE(WriteParsed(lib, &*run, 0, &p, &state, &report).ok());
  return report;
}

std::map<std::string, TakeInfo> TakesByName(Library* lib) {
  std::map<std::string, TakeInfo> out;
  auto takes = lib->ListTakes();
  EXPECT_TRUE(takes.ok()) << takes.status().message();
  if (takes.ok())
    for (const TakeInfo& t : *takes) out[t.name] = t;
  return out;
}

TEST(IngestClips, AChangedFileReplacesItsClipsAndGoneClipsAreRemoved) {
  const std::string dir = FreshDir("clips_replace");
  auto lib = LibraryAt(dir + "/lib.db");
  IngestOptions opt;
  opt.session.name = "s";
  opt.encode = false;
  opt.progress = false;
  const std::string path = dir + "/a.glb";
  const Motion walk = Synth("walk", 1), run = Synth("run", 2),
               jump = Synth("jump", 3);
  WriteBytes(path, "glTF version one");
  IngestReport r =
      IngestOne(lib.get(), opt, path, GltfFile({{"walk", walk}, {"run", run}}));
  EXPECT_EQ(r.ingested, 2);
  EXPECT_EQ(r.failed, 0);
  EXPECT_EQ(r.skipped_clips, 1);  // the note is not a failure
  ASSERT_FALSE(r.notes.empty());
  EXPECT_NE(r.notes[0].message.find("'RESET'"), std::string::npos);
  auto takes = TakesByName(lib.get());
  ASSERT_EQ(takes.size(), 2u);
  ASSERT_TRUE(takes.count("a.glb#walk") && takes.count("a.glb#run"));
  const TakeInfo w = takes["a.glb#walk"];
  EXPECT_EQ(w.source_format, "gltf");
  EXPECT_EQ(w.source_detail, "glTF 2.0 (.glb)");
  EXPECT_EQ(w.clip_name, "walk");
  EXPECT_EQ(w.source_hash, ContentHash("glTF version one"));
  EXPECT_NE(w.content_hash, takes["a.glb#run"].content_hash);
  EXPECT_DOUBLE_EQ(w.sampled_fps, 30);
  EXPECT_EQ(w.num_frames, walk.num_frames);
  const std::int64_t run_id = takes["a.glb#run"].id;

  // The same bytes again: both clips are duplicates, nothing is written.
  r = IngestOne(lib.get(), opt, path, GltfFile({{"walk", walk}, {"run", run}}));
  EXPECT_EQ(r.ingested, 0);
  EXPECT_EQ(r.duplicates, 2);
  EXPECT_EQ(TakesByName(lib.get()).size(), 2u);

  // Changed: "walk" is replaced in place (its name kept), "jump" is new and
  // "run", gone from the file, is removed.
  WriteBytes(path, "glTF version two");
  r = IngestOne(lib.get(), opt, path,
                GltfFile({{"walk", walk}, {"jump", jump}}));
  EXPECT_EQ(r.ingested, 2);
  EXPECT_EQ(r.replaced, 1);
  EXPECT_EQ(r.removed, 1);
  bool said = false;
  for (const auto& n : r.notes) {
    if (n.message.find("clip 'run' is no longer in the file: take " +
                       std::to_string(run_id)) != std::string::npos)
      said = true;
  }
  EXPECT_TRUE(said);
  takes = TakesByName(lib.get());
  ASSERT_EQ(takes.size(), 2u);
  ASSERT_TRUE(takes.count("a.glb#walk") && takes.count("a.glb#jump"));
  EXPECT_NE(takes["a.glb#walk"].content_hash, w.content_hash);
  EXPECT_EQ(takes["a.glb#walk"].source_hash, ContentHash("glTF version two"));
  EXPECT_TRUE(lib->CheckConsistency()->empty());

  // --on-change skip keeps the library's clips and says so.
  WriteBytes(path, "glTF version three");
  opt.on_change = OnChange::kSkip;
  r = IngestOne(lib.get(), opt, path, GltfFile({{"walk", walk}}));
  EXPECT_EQ(r.changed_kept, 1);
  EXPECT_EQ(r.ingested, 0);
  EXPECT_EQ(TakesByName(lib.get()).size(), 2u);
}

TEST(IngestClips, TheSameClipBytesAtAnotherPathAreDuplicates) {
  const std::string dir = FreshDir("clips_copy");
  auto lib = LibraryAt(dir + "/lib.db");
  IngestOptions opt;
  opt.session.name = "s";
  opt.encode = false;
  WriteBytes(dir + "/a.glb", "glTF same bytes");
  WriteBytes(dir + "/copy.glb", "glTF same bytes");
  const MotionFile f = GltfFile({{"walk", Synth("walk", 4)}});
  EXPECT_EQ(IngestOne(lib.get(), opt, dir + "/a.glb", f).ingested, 1);
  IngestReport r = IngestOne(lib.get(), opt, dir + "/copy.glb", f);
  EXPECT_EQ(r.ingested, 0);
  EXPECT_EQ(r.duplicates, 1);
  ASSERT_EQ(r.duplicates_of.size(), 1u);
  EXPECT_NE(r.duplicates_of[0].path.find("copy.glb#walk"), std::string::npos);
}

// A file's hash is its take's for a BVH, so libraries from before clips
// deduplicate as they did.
TEST(IngestClips, ABvhTakeHashIsItsFileHash) {
  EXPECT_EQ(ClipContentHash("abc", MotionFormat::kBvh, 0, ""), "abc");
  EXPECT_NE(ClipContentHash("abc", MotionFormat::kFbx, 0, "run"),
            ClipContentHash("abc", MotionFormat::kFbx, 1, "walk"));
  EXPECT_NE(ClipContentHash("abc", MotionFormat::kFbx, 0, "run"), "abc");
}

TEST(IngestClips, OtherFilesInAFolderAreCountedAndNamed) {
  const std::string data = SynthDir("clips_other", 3, 31);
  WriteBytes(data + "/notes.txt", "not motion");
  fs::create_directories(data + "/sub");
  WriteBytes(data + "/sub/README", "nor this");
  auto lib = LibraryAt(FreshDir("clips_other_db") + "/lib.db");
  IngestOptions opt;
  opt.session.name = "s";
  opt.paths = {data};
  opt.progress = false;
  opt.encode = false;
  auto r = Ingest(lib.get(), opt);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->ingested, 3);
  EXPECT_EQ(r->failed, 0);
  // synth writes .json sidecars beside its takes: those are not "other".
  ASSERT_EQ(r->other_files.size(), 2u);
  EXPECT_EQ(fs::path(r->other_files[0]).filename(), "notes.txt");
  EXPECT_EQ(fs::path(r->other_files[1]).filename(), "README");
}

TEST(IngestClips, AFolderWithoutMotionFilesIsAnErrorNamingWhatItHolds) {
  const std::string dir = FreshDir("clips_nothing");
  WriteBytes(dir + "/a.txt", "x");
  WriteBytes(dir + "/b.obj", "y");
  const std::string db = FreshDir("clips_nothing_db") + "/lib.db";
  auto r = RunBinary(
      {"ingest", "--db", db, "--session", "s", "--quiet", "--no-encode", dir});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("no motion files (.bvh .fbx .glb .gltf)"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("2 other files"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("a.txt"), std::string::npos) << r.output;
  r = RunBinary({"ingest", "--db", db, "--session", "s", "--quiet",
                 "--no-encode", "--json", dir});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("\"other_files\": 2"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace mocapdb
