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

// Stage 1: the files to ingest, sorted; a path matching nothing becomes a
// failure in `report` (and counts as failed).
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

// One file's way through the per-file stages.
struct Parsed {
  enum class Kind {
    kFailed,
    kDuplicate,
    kChangedKept,
    kReady
  } kind = Kind::kFailed;
  std::string path, abs_path, hash, message;
  std::int64_t bytes = 0;
  std::optional<std::int64_t> existing_take;  // duplicate of / replaces
  bool replaces = false;
  std::string replaced_name;  // of the replaced take, if in this session
  std::optional<Motion> motion;
  StorableMotion storable;
  std::vector<Label> labels;
  std::vector<std::string> warnings;
  std::optional<TakeEncoding> encoding;
  std::optional<SkeletonMapping> mapping;  // none: mapping_problem says why
  std::string mapping_problem;
  bool other_skeleton = false;
};

// Stage 3a: reads and hashes the file and decides against what the library
// holds (a duplicate, a changed file kept, or to be parsed; replacing a
// take or not). `bytes` receives the file when it is to be parsed.
Parsed ReadAndPlan(const RunContext& run, const std::string& path,
                   std::string* bytes);

// Stage 3b: parses the planned file, takes its labels, maps its skeleton and
// encodes it with the run's model.
void ParseAndEncode(const RunContext& run, const std::string& bytes, Parsed* p);

// Both per-file stages.
Parsed ProcessFile(const RunContext& run, const std::string& path);

// Stage 4, on the writer thread: one file's takes into the library, counted
// in `report`. Only a library error that stops the run is returned.
struct WriterState {
  std::map<std::string, std::int64_t> hashes_this_run;
};
Status WriteParsed(Library* library, RunContext* run, int file_index, Parsed* p,
                   WriterState* state, IngestReport* report);

// Stage 5: the model's search indexes brought up to date after new windows.
Status UpdateIndexes(Library* library, const RunContext& run,
                     IngestReport* report);

}  // namespace mocapdb::ingest_stages
