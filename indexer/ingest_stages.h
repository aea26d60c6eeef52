// The stages of `Ingest` (indexer/ingest.h), each callable on its own:
// collect files -> open the run (model, session, what the library holds) ->
// per file: read and plan against the library, parse and encode -> write in
// file order -> update the search indexes. Ingest runs the per-file stages
// on worker threads and writes on its own thread.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "engine/model/keyframe_model.h"
#include "indexer/ingest.h"

namespace mocapdb::ingest_stages {

// Stage 1: the motion files to ingest, sorted; a path matching nothing
// becomes a failure in `report` (and counts as failed), files of other types
// in its folders go to report->other_files.
Result<std::vector<std::string>> CollectFiles(const IngestOptions& options,
                                              IngestReport* report);

// Stage 2: what every file's stages share, read once per run.
struct RunContext {
  const IngestOptions* options = nullptr;
  NameLabeler labeler;
  std::unique_ptr<KeyframeModel> model;  // null: store only
  std::int64_t session_id = 0;
  KnownFiles known;
  std::set<std::string> names;  // take names in the session
};
Result<RunContext> OpenRun(Library* library, const IngestOptions& options,
                           IngestReport* report);

// One clip of a file: a take to be (or already) in the library.
struct ParsedClip {
  std::string clip_name;  // '' for a BVH
  std::string take_name;  // ClipTakeName: "walk_03", "a.glb#run"
  std::string hash;       // the take's content_hash
  std::optional<std::int64_t> duplicate_of;  // the same clip is in already
  std::optional<std::int64_t> replaces;      // the clip's take at this path
  std::string replaced_name;  // of the replaced take, if in this session
  std::optional<Motion> motion;
  StorableMotion storable;
  std::optional<TakeEncoding> encoding;
  std::optional<SkeletonMapping> mapping;  // none: mapping_problem says why
  std::string mapping_problem;
  bool other_skeleton = false;
};

// One file's way through the per-file stages.
struct Parsed {
  enum class Kind {
    kFailed,
    kDuplicate,
    kChangedKept,
    kReady
  } kind = Kind::kFailed;
  std::string path, abs_path, hash, message;  // hash: of the file's bytes
  std::int64_t bytes = 0;
  MotionFormat format = MotionFormat::kBvh;
  bool format_known = false;  // by its bytes or extension
  std::string format_detail;
  std::optional<std::int64_t> existing_take;  // duplicate of / kept
  // kReplace of a changed file: the takes at its path, newest per clip name.
  bool replaces = false;
  std::map<std::string, KnownFiles::AtPath> old_clips;
  std::vector<std::int64_t> removes;  // old clips the new bytes do not hold
  std::vector<ParsedClip> clips;
  std::vector<Label> labels;
  std::vector<std::string> warnings;
  std::vector<std::string> notes;  // the reader's: clips skipped and why
};

// Stage 3a: reads and hashes the file and decides against what the library
// holds (a duplicate, a changed file kept, or to be parsed; replacing a
// take or not). `bytes` receives the file when it is to be parsed.
Parsed ReadAndPlan(const RunContext& run, const std::string& path,
                   std::string* bytes);

// Stage 3b: parses the planned file into clips, takes its labels, and per
// clip: checks it against the library, maps its skeleton and encodes it with
// the run's model. A changed file's clips replace its old ones by name.
void ParseAndEncode(const RunContext& run, const std::string& bytes, Parsed* p);

// Stage 3b's second half, for a file already read: its clips (with the
// reader's notes and warnings) checked, mapped and encoded into `p`.
void AddClips(const RunContext& run, MotionFile file, Parsed* p);

// Both per-file stages.
Parsed ProcessFile(const RunContext& run, const std::string& path);

// Stage 4, on the writer thread: one file's takes into the library, a
// transaction per clip, counted in `report`; old clips the file no longer
// holds are removed with its first new take. Only a library error that stops
// the run is returned.
struct WriterState {
  std::map<std::string, std::int64_t> hashes_this_run;
};
Status WriteParsed(Library* library, RunContext* run, int file_index, Parsed* p,
                   WriterState* state, IngestReport* report);

// Stage 5: the model's search indexes brought up to date after new windows.
Status UpdateIndexes(Library* library, const RunContext& run,
                     IngestReport* report);

}  // namespace mocapdb::ingest_stages
