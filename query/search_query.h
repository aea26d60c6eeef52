// `mocapdb query`: find library motion like an example clip.
//
// Pipeline: the clip (a BVH file or a library take, optionally trimmed and
// mirrored) is resampled to the model's rate and cut into windows every
// `query_stride_s`; each window is encoded and its nearest library windows
// found in each requested space; every neighbour votes for an alignment
// (take, offset = its start - the query window's start); votes within one
// library stride merge; alignments are scored, overlapping ones suppressed
// (no two hits overlap by more than half), and the top k returned.
//
// A clip shorter than the model's window is padded to it by holding its
// last pose, and answered with a note saying so.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/search/space_index.h"
#include "engine/store/library.h"

namespace mocapdb {

class KeyframeModel;

// A time on the clip: seconds ("2.5") or frames at the clip's rate ("120f").
struct ClipTime {
  double value = 0;
  bool frames = false;
  double Seconds(double fps) const { return frames ? value / fps : value; }
};
Result<ClipTime> ParseClipTime(const std::string& text);

struct QueryRequest {
  std::string clip_path;  // a BVH file, or
  std::string take;       // a library take (id, session/name or name), or
  const Motion* clip = nullptr;  // a motion in memory (not owned)
  std::optional<ClipTime> start, end;
  int k = 10;
  std::vector<search::Space> spaces = {search::Space::kLatent};
  bool exclude_take = false;  // drop hits on the clip's own take
  std::string session;        // only hits in this session
  std::string label;          // only hits with this label ("v" or "k=v")
  bool mirror = false;        // search for the clip's mirror image
  // Query windows start this often; 0: a fifth of the library stride
  // (0.1 s at 0.5 s), so that one of them lies within a tenth of a stride
  // of any library window. Every frame (1/30 s) measured no better on the
  // 200-cut test and costs 3x the encoding.
  double query_stride_s = 0;
  int neighbours_per_window = 32;
  // Verify the best alignments against the stored motion: each is re-scored
  // by the pose distance between the clip and the take (canonicalised,
  // normalised features) at the best offset within a library stride (the
  // whole take for a clip shorter than the window), and hits are ranked by
  // it. Off: hits are ranked by the vote score in the learned space alone.
  bool refine = true;
  int refine_candidates = 0;  // 0: max(16, 2k); clips under the window 48
  std::string export_dir;     // write each hit as a trimmed BVH here
};

struct QueryHit {
  int rank = 0;
  std::int64_t take_id = 0;
  std::string session, take;
  double start_s = 0, end_s = 0;
  int start_frame = 0, end_frame = 0;  // at the take's own rate, end exclusive
  double distance = 0;  // mean L2 of the matched windows in the space
  double score = 0;     // 0..1: how strongly the query windows agree
  // RMS difference of normalised pose features between the clip and the hit
  // (refined queries; -1 otherwise).
  double motion_distance = -1;
  std::string space;
  std::string exported;  // file written by --export
};

struct QueryTimings {
  double load_ms = 0, encode_ms = 0, search_ms = 0, vote_ms = 0, total_ms = 0;
};

struct QueryResult {
  std::vector<QueryHit> hits;
  QueryTimings timings;
  double clip_seconds = 0;
  int query_windows = 0;
  std::vector<std::string> notes;
};

struct QueryEngineOptions {
  std::optional<std::int64_t> model_id;  // default: the active model
  std::vector<search::Space> spaces = {search::Space::kLatent,
                                       search::Space::kCodes};
  search::IndexOptions index;
  int threads = 2;
  // Benchmarks: search these windows (which must point at the library's
  // takes) instead of the library's own; index files are then not written.
  const ModelWindows* windows_override = nullptr;
};

// The library, its model and its indexes, loaded once for many queries.
class QueryEngine {
 public:
  ~QueryEngine();
  static Result<std::unique_ptr<QueryEngine>> Open(
      const std::string& library_path, const QueryEngineOptions& options);
  // Thread-safe: several threads may run queries on one engine at once.
  Result<QueryResult> Run(const QueryRequest& request) const;

  // What opening did (indexes built or grown) and how long it took.
  const std::vector<std::string>& notes() const;
  double open_ms() const;
  std::int64_t model_id() const;
  const Library& library() const;
  const KeyframeModel& model() const;
  const search::SpaceIndex* index(search::Space space) const;
  const ModelWindows& windows() const;

  struct Impl;

 private:
  explicit QueryEngine(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Rotations of `motion` on `target` matched by joint name (the root's
// translation kept, other joints at the target's offsets). An error names
// the joints the target needs that the motion lacks, or whose parents
// differ.
Result<Motion> MapByJointNames(const Motion& motion, const Skeleton& target);

}  // namespace mocapdb
