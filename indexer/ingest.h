// `mocapdb ingest`: motion files (BVH, FBX, glTF) into the library, one take
// per clip ("walk_03", "mannequiny.glb#run"), deduplicated by content, parsed
// on N threads, written by one thread in file order, one transaction per take
// (and, with an active model, its windows in that transaction).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"
#include "engine/store/library.h"
#include "indexer/encode.h"

namespace mocapdb {

// A file at a path the library already holds, with different bytes.
enum class OnChange {
  kReplace,   // the default: the new bytes replace the take, in the session
              // ingested into, keeping its name where that is free
  kSkip,      // keep the library's version; report the file as changed
  kKeepBoth,  // ingest the new bytes as another take
};
Result<OnChange> ParseOnChange(const std::string& s);

struct IngestOptions {
  SessionSpec session;
  std::vector<std::string> paths;  // files, folders (recursive), globs
  // Optional "key1,key2=REGEX" (or just REGEX, keys "name"): the capture
  // groups of REGEX searched in the file stem become labels.
  std::string label_from_name;
  // --skeleton-map: joints for canonical parts, applied to every file.
  MapOptions map_options;
  OnChange on_change = OnChange::kReplace;
  int threads = 2;
  bool encode = true;  // with the active model, when there is one
  // A library with no model gets the shipped default model (registered and
  // made active) before encoding.
  bool use_default_model = true;
  double stride_s = kDefaultLibraryStrideS;
  bool progress = true;
  // After encoding, bring the model's search index files up to date.
  bool update_indexes = true;
  // How FBX and glTF are parsed (in a child process by default).
  MotionReadOptions read_options;
  // Called on the writer thread after each take's transaction committed
  // (index among the files, take id). Lets a caller or test observe a
  // half-done ingest; it must not write to the library.
  std::function<void(int file_index, std::int64_t take_id)> after_commit;
};

struct IngestReport {
  // files: motion files found; the other counts are of takes (a clip each),
  // but for failed and changed_kept, which count files.
  int files = 0, ingested = 0, replaced = 0, duplicates = 0, changed_kept = 0,
      failed = 0;
  // Clips of changed files that the new bytes no longer hold: removed.
  int removed = 0;
  // Clips a reader skipped (under 0.5 s, one key; the notes say which).
  int skipped_clips = 0;
  // Files in the folders that are not motion files: counted and named,
  // never read (a .json sidecar beside a motion file is not one of them).
  std::vector<std::string> other_files;
  // other_skeleton: stored, but the skeleton cannot be mapped onto the
  // canonical body, so not encodable (the notes say why).
  int encoded = 0, too_short = 0, other_skeleton = 0;
  std::int64_t frames = 0, bytes = 0, windows = 0;
  double seconds = 0;
  double write_seconds = 0;  // of which the writer spent in transactions
  std::optional<std::int64_t> model_id;  // the model that encoded
  struct Item {
    std::string path, message;
  };
  std::vector<Item> failures;       // file:line:column: reason
  std::vector<Item> duplicates_of;  // path, "already in the library as ..."
  std::vector<Item> notes;          // changed files kept, label warnings, ...
  std::vector<std::string> index_notes;  // indexes built, grown or rebuilt
  double index_seconds = 0;
};

// Labels of a BVH file from its JSON sidecar (same stem, .json): each key
// with a string value is a label; an integer value indexes the lines of
// cfg/<key>_label.txt in the file's folder or up to two above it (Bandai's
// layout; a prefix shared by every line, like "dataset-1_", is dropped).
// Problems with a sidecar are warnings: the take still goes in.
std::vector<Label> SidecarLabels(const std::string& bvh_path,
                                 std::vector<std::string>* warnings);

// Labels from the file stem by the --label-from-name spec; an invalid regex
// is kInvalidArgument.
class NameLabeler {
 public:
  static Result<NameLabeler> Create(const std::string& spec);
  std::vector<Label> Labels(const std::string& stem) const;

 private:
  std::vector<std::string> keys_;
  std::shared_ptr<const void> regex_;  // std::regex, kept out of the header
};

// A take's content hash: a BVH's is its file's (ContentHash of the bytes);
// a clip's is the file's hash with the clip's index and name, so the takes
// of one file differ and the same bytes at another path are duplicates.
std::string ClipContentHash(const std::string& file_hash, MotionFormat format,
                            std::size_t index, const std::string& clip);

// Never aborts for one bad file: failures are reported and the rest go in.
// Errors are only those that stop the whole run (library, model, options).
Result<IngestReport> Ingest(Library* library, const IngestOptions& options);

}  // namespace mocapdb
