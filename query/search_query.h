// `mocapdb query`: find library motion like an example clip.
//
// The pipeline, one stage each (every stage a function a test can call):
//  1. prepare: the clip (a BVH file, a library take or a motion; trimmed,
//     mapped onto the canonical body, mirrored if asked) at the model's rate;
//     the window length is the longest of the library's lengths that fits
//     in it (4, 2, 1 or 0.5 s), so a clip of any length from 0.5 s is read
//     from its real frames only.
//  2. encode: the clip's windows of that length at the library's stride.
//  3. search: up to kSearchWindows of them, spread over the clip, look up
//     their nearest library windows of the same length in the space's index.
//  4. vote: each neighbour votes for its take at the offset it implies; the
//     takes with the strongest votes become candidates (generously: the
//     ranking below decides).
//  5. align: each candidate is ranked by aligning the clip's window
//     sequence with the take's stored window sequence (dynamic time
//     warping over distances in the space): over the whole take, or over
//     the best-matching stretch of it (a clip shorter than the take).
//  6. refine: the best candidates are placed exactly against the stored
//     motion (pose distance at every frame offset near the alignment's);
//     matching whole takes, the best are re-ranked by a DTW of their frames
//     (times the alignment's cost).
//  7. suppress: overlapping hits of one take are dropped; the top k remain.
//  8. export: each hit as a trimmed BVH or .glb on the take's own skeleton.
#pragma once

#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/motion/retarget.h"
#include "engine/motion/skeleton_map.h"
#include "engine/search/space_index.h"
#include "engine/store/library.h"
#include "query/far_thresholds.h"
#include "query/shard_windows.h"

namespace mocapdb {

class KeyframeModel;
struct PreparedTake;

// A time on the clip: seconds ("2.5") or frames at the clip's rate ("120f").
struct ClipTime {
  double value = 0;
  bool frames = false;
  double Seconds(double fps) const { return frames ? value / fps : value; }
};
Result<ClipTime> ParseClipTime(const std::string& text);

// How a clip's window sequence is aligned with a candidate take's.
enum class MatchMode {
  kPart,   // the clip against the take's best-matching stretch (default)
  kWhole,  // the clip against the whole take, start to start, end to end
};
Result<MatchMode> ParseMatchMode(const std::string& name);

// The file format of exports: BVH, or glTF 2.0 binary (engine/io/gltf_writer.h:
// metres, Y up).
enum class ExportFormat { kBvh, kGlb };
Result<ExportFormat> ParseExportFormat(const std::string& name);  // bvh, glb
const char* ExportExtension(ExportFormat format);  // ".bvh", ".glb"

struct QueryRequest {
  // A motion file (BVH, FBX, glTF; "FILE#CLIP" names a clip), or
  std::string clip_path;
  std::string take;  // a library take (id, session/name or name), or
  const Motion* clip = nullptr;  // a motion in memory (not owned)
  // The clip of a clip_path file that holds several (name or index); a file
  // of several clips without one is an error listing them.
  std::string clip_name;
  std::optional<ClipTime> start, end;
  int k = 10;
  std::vector<search::Space> spaces = {search::Space::kLatent};
  bool exclude_take = false;  // drop hits on the clip's own take
  std::string session;        // only hits in this session
  std::string label;          // only hits with this label ("v" or "k=v")
  bool mirror = false;        // search for the clip's mirror image
  MatchMode match = MatchMode::kPart;
  MapOptions map_options;  // --skeleton-map for a clip file
  // Candidate takes aligned (stage 5); 0: max(64, 6k).
  int candidates = 0;
  int neighbours_per_window = 32;
  // Place the best hits against the stored motion (stage 6). Off: hits sit
  // where the alignment put them.
  bool refine = true;
  std::string export_dir;  // write each hit as a trimmed file here
  ExportFormat export_format = ExportFormat::kBvh;
  // ... on the canonical body (CanonicalMotion) instead of the take's own
  // skeleton.
  bool export_canonical = false;
  // ... retargeted onto this character instead (query/retarget_export.h).
  std::shared_ptr<const RetargetRig> export_onto;
  // Say whether the best hit is far (QueryResult::far); the first query of
  // a kind may calibrate the threshold (kFarSamples queries, then cached).
  bool check_far = true;
};

struct QueryHit {
  int rank = 0;
  // What ranked the hit, lower nearer: hits are in non-decreasing order of
  // it. Its unit follows match_by:
  //  "placed": the RMS pose distance at the hit's place (motion_distance):
  //    clips of 1-2 windows, and any hit within kDuplicateDistance (0.13)
  //    of the clip (its own motion), which ranks first;
  //  "aligned": the alignment's mean distance in the space (distance),
  //    floored at 0.13 when placed hits are ranked (below the placed ones);
  //  "aligned x frames": matching whole takes, distance * frame_distance;
  //    a take past the kWholeRefineTakes re-ranked ones counts the largest
  //    frame_distance measured in the query.
  double match = 0;
  std::string match_by;
  std::int64_t take_id = 0;
  std::string session, take;
  double start_s = 0, end_s = 0;
  int start_frame = 0, end_frame = 0;  // at the take's own rate, end exclusive
  // Mean distance in the space along the alignment path: what ranks hits,
  // except the clip's own motion and clips of 1-2 windows (motion_distance).
  double distance = 0;
  double score = 0;  // 0..1: how strongly the clip's nearest windows voted
  // RMS difference of normalised pose features between the clip and the hit
  // at its place (refined hits; -1 otherwise). Ranks a place within 0.13
  // (a cut or a copy) first, and all hits of a clip of 1-2 windows.
  double motion_distance = -1;
  // Matching whole takes: the mean distance along a DTW of the clip's frames
  // against the take's (head, hands and feet relative to the pelvis, leg
  // lengths, and the pelvis's ground velocity), for the kWholeRefineTakes
  // best-aligned takes, which rank by distance * frame_distance; else -1.
  double frame_distance = -1;
  std::string space;
  std::string exported;  // file written by --export
};

struct QueryTimings {
  double load_ms = 0, encode_ms = 0, search_ms = 0, vote_ms = 0, align_ms = 0,
         refine_ms = 0, total_ms = 0;
  // The far check after the pipeline (in total_ms), with a calibration
  // when this query was the first of its kind (far_calibrated).
  double far_ms = 0;
  bool far_calibrated = false;
};

struct QueryResult {
  std::vector<QueryHit> hits;
  QueryTimings timings;
  double clip_seconds = 0;
  double window_seconds = 0;  // the window length the clip was read with
  int query_windows = 0;      // encoded
  int candidates = 0;         // takes aligned
  int placed = 0;  // of them compared with their motion (refine stage)
  std::vector<std::string> notes;
  // Whether the best hit is far from anything the library holds: its match
  // past `threshold`, the kFarPercentile-th percentile of the best match of
  // `samples` library clips of the same kind queried against the rest of
  // the library (each leaving its own take out). Unset: no hits, or too few
  // takes of that kind to calibrate with.
  struct Far {
    bool far = false;
    double threshold = 0;
    double percentile = 0;
    int samples = 0;
    std::string calibration;  // the kind of clip: mode, figure, space, window
  };
  std::optional<Far> far;
};

// The far threshold's percentile of the library's own leave-own-take-out
// nearest matches, and how many clips it is measured on (at least
// kFarMinSamples, or no threshold).
constexpr double kFarPercentile = 95;
constexpr int kFarSamples = 64;
constexpr int kFarMinSamples = 8;

// A kind of clip a far threshold holds for (QueryResult::Far::calibration):
// the match mode, the figure that ranks the best hit ("placed", "aligned",
// "aligned x frames"), its space and the window length (frames at the
// model's rate). Its key: "part/placed/latent/60f".
struct FarKind {
  MatchMode mode = MatchMode::kPart;
  std::string figure;
  search::Space space = search::Space::kLatent;
  int frames = 0;
};
std::string FarKindKey(const FarKind& kind);
Result<FarKind> ParseFarKindKey(std::string_view key);

// A library take a calibration may sample, as the clip it queries: the
// kind's clip of the take (the middle, or the whole take), its own take
// left out, no far check.
struct FarSample {
  std::int64_t take = 0;
  QueryRequest request;
};
// Which of `eligible` samples (in take order) a calibration queries: at most
// kFarSamples, spread evenly. A sample's answer counts when its best hit is
// ranked by the kind's figure and read with its window length (`fps`: the
// model's window rate); the threshold is the counted best matches'
// kFarPercentile-th percentile, with at least kFarMinSamples.
std::vector<std::size_t> FarSampleIndices(std::size_t eligible);
bool FarSampleCounts(const QueryResult& r, const FarKind& kind, double fps);
FarThreshold FarThresholdOf(const std::vector<double>& best);
// Sets result->far: the best hit against the threshold of its kind (none
// with fewer than kFarMinSamples samples or no hits).
void JudgeFar(MatchMode mode, const FarThreshold& t, QueryResult* result);

struct QueryEngineOptions {
  std::optional<std::int64_t> model_id;  // default: the active model
  std::vector<search::Space> spaces = {search::Space::kLatent,
                                       search::Space::kCodes};
  search::IndexOptions index;
  int threads = 2;
  // Benchmarks: search these windows (which must point at the library's
  // takes, one ModelWindows per window length) instead of the library's
  // own; index files are then not written.
  const std::vector<ModelWindows>* windows_override = nullptr;
  // Benchmarks: take ids of windows_override that stand for copies of a
  // library take (alias -> that take): each is listed, aligned and ranked as
  // a take of its own, and reads the library take's motion and info.
  const std::map<std::int64_t, std::int64_t>* take_aliases = nullptr;
  // Search only the takes of this shard (query/shard_windows.h); its index
  // files go to "<IndexDir>/shard-I-of-N" unless index.dir says otherwise.
  ShardSpec shard;
  // Search each space by an exact scan of its stored vectors (SearchExact)
  // instead of its approximate index: what makes a front over shards give
  // one node's hits exactly (verification; slower on large libraries).
  bool exact = false;
};

// Up to this many of a clip's windows look up neighbours (stage 3): the
// cost of a query stays flat in the clip's length.
constexpr int kSearchWindows = 8;
// Refinement (stage 6) places a clip of 2 s or less over the whole of this
// many best-aligned takes (and of every take up to a minute long), not only
// near where the alignment put it.
constexpr int kWholeTakeRefineCandidates = 8;
// Whole matching re-ranks this many best-aligned takes by a DTW of their
// frames (stage 6). On all of bandai2 it took a whole-take query from 7.3 to
// 17.9 ms (retrieval_bench, latent), loading uncached takes included.
constexpr int kWholeRefineTakes = 10;
// A clip read as at most this many windows is ranked by its refined
// (placed) distance rather than by its alignment.
constexpr int kRankByPlacementWindows = 2;
// Such a clip searched in the codes space is placed in this many of its
// best-aligned candidates (otherwise 16 to 64 by its length): bandai2's
// takes by their middle 2 s, codes, P@10 0.933 -> 0.949 and 0.933 -> 0.950
// (retrieval_bench, seeds 1 and 2), 5.7 -> 7.0 ms a query.
constexpr int kPlacedCodesCandidates = 64;

// ---- the stages a front over shards shares with one node -----------------
// An exact front (query/server/front.cc) runs the pipeline's global
// decisions (vote, the order of the alignment, what refinement places, the
// final order and suppression) on the shards' partial answers with these
// same functions, which QueryEngine's own pipeline calls.

// A take the votes proposed (stage 4), then aligned (5) and placed (6).
struct QueryCandidate {
  std::int64_t take = 0;
  search::Space space = search::Space::kLatent;
  double votes = 0;     // summed best similarity per searched window
  int offset = 0;       // library frame where the clip's frame 0 lands
  int vote_offset = 0;  // where the votes put it, before the alignment
  double cost = std::numeric_limits<double>::infinity();
  double motion_distance = -1;
  double frame_distance = -1;  // FrameDtw, for the re-ranked candidates
  int begin = 0, end = 0;      // the hit, model frames
  // What ranks it (QueryHit::match): the final order is by this alone.
  double match = std::numeric_limits<double>::infinity();
  const char* match_by = "aligned";  // one of kMatchBy
};
// The figures a match is by (QueryHit::match_by).
constexpr const char* kMatchBy[] = {"placed", "aligned", "aligned x frames"};

// A library window among a query window's nearest (stage 3).
struct QueryNeighbour {
  std::int64_t take = 0;
  int start = 0;  // model frame
  float distance = 0;
  bool allowed = true;      // the request's filters allow its take
  std::int64_t window = 0;  // the window's id: ties of distance go by it
};
using NeighbourLists =
    std::map<search::Space, std::vector<std::vector<QueryNeighbour>>>;

// What stage 4 reads of the clip's windows.
struct VoteClip {
  int clip_frames = 0;        // the prepared clip's frames
  std::vector<int> starts;    // every window's start
  std::vector<int> searched;  // the windows whose neighbours are `found`
};
// Stage 4: each list's neighbours (in order of distance) vote for their
// takes; the max(64, 6k) takes with the strongest place, all their places.
std::vector<QueryCandidate> VoteCandidates(const QueryRequest& rq,
                                           const VoteClip& clip,
                                           const NeighbourLists& found);
// Stage 5's order: by cost, then take, then space.
void SortAligned(std::vector<QueryCandidate>* candidates);

// Stage 6's choices over the aligned candidates (in SortAligned's order).
struct RefinePlan {
  int count = 0;  // the first `count` are placed (whole: re-ranked)
  // Part matching: a short clip is also placed over the whole take in
  // candidates costing at most this.
  double whole_cost_bound = std::numeric_limits<double>::infinity();
  bool by_motion = false;  // a clip of few windows ranks by placement
};
RefinePlan PlanRefine(const QueryRequest& rq, int query_windows,
                      int clip_frames,
                      const std::vector<QueryCandidate>& aligned);
// Stage 6's ranking once the planned candidates are placed: each one's
// match, then the order by it.
void RankRefined(const QueryRequest& rq, const RefinePlan& plan,
                 std::vector<QueryCandidate>* candidates);
// Stage 7: the first k candidates that do not overlap one kept before on
// their take, as hits; `info` gives a take's listing.
void SuppressOverlaps(const QueryRequest& rq, double fps,
                      const std::vector<QueryCandidate>& candidates,
                      const std::map<std::int64_t, TakeInfo>& info,
                      QueryResult* out);

// A shard's part of a query (round 1 of an exact front): the clip's
// windows as stage 4 reads them and each space's nearest windows per
// searched window, from this engine's windows only.
struct ShardNeighbours {
  VoteClip clip;
  int window_frames = 0;
  int per_window = 0;  // neighbours asked per list (the same on any shard)
  NeighbourLists found;
  double fps = 0;    // the model's
  QueryResult info;  // clip_seconds, window_seconds, query_windows, notes
};

// The library, its model and its indexes, loaded once for many queries.
class QueryEngine {
 public:
  ~QueryEngine();
  // `previous` (an engine of the same library and options, e.g. the one a
  // server reloads from): of the same model, its model and take caches are
  // shared with the new engine instead of loaded again, and so are its
  // indexes of the windows both hold (the library's windows then grew at
  // their end, to at most twice the shared index): only the new windows
  // are indexed, searched beside them (search::AppendedIndex).
  static Result<std::unique_ptr<QueryEngine>> Open(
      const std::string& library_path, const QueryEngineOptions& options,
      const QueryEngine* previous = nullptr);
  // Thread-safe: several threads may run queries on one engine at once.
  Result<QueryResult> Run(const QueryRequest& request) const;

  // What opening did (indexes built or grown) and how long it took.
  const std::vector<std::string>& notes() const;
  double open_ms() const;
  std::int64_t model_id() const;
  const Library& library() const;
  // A library take's stored motion (id, SESSION/NAME or name, as
  // Library::FindTake), cached by take id with a bound: a server's player
  // and its queries of one take read it from the library once.
  Result<std::shared_ptr<const Motion>> TakeMotion(
      const std::string& ref) const;
  const KeyframeModel& model() const;
  // The window lengths the library holds (longest first), and the index of
  // `space` over the windows of one of them (null when absent).
  const std::vector<int>& window_lengths() const;
  const search::SpaceIndex* index(search::Space space, int frames) const;
  std::size_t num_windows() const;  // over every length

  // Measures the far threshold of every kind of clip the engine answers in
  // `modes` (part matching: placed and aligned; whole matching; each
  // indexed space and window length) that it does not hold yet, on
  // `threads` threads (0: the engine's), and saves them: a server's first
  // query of a kind then costs what the next ones do. Returns the kinds
  // measured.
  Result<int> CalibrateFar(int threads = 0,
                           const std::vector<MatchMode>& modes = {
                               MatchMode::kPart, MatchMode::kWhole}) const;
  // The kinds CalibrateFar measures (in `modes`), and a kind's samples on
  // this engine's takes: a front calibrates over its shards with them as
  // one node does over its library.
  std::vector<FarKind> FarKinds(const std::vector<MatchMode>& modes = {
                                    MatchMode::kPart, MatchMode::kWhole}) const;
  std::vector<FarSample> FarEligible(const FarKind& kind) const;
  double model_fps() const;  // the model's window rate, frames a second
  // Reads and prepares the indexed takes (at most the cache's 1024) into
  // the take cache that refinement reads: a first query otherwise spends
  // ~100 ms of its refine stage loading its candidates' motion (bandai1).
  // Returns the takes now cached.
  int WarmTakeCache() const;
  // Queries that calibrated a threshold themselves (the first of a kind
  // CalibrateFar did not measure), since Open.
  int far_calibrations_on_query() const;

  // The rounds of an exact front, each on this engine's takes (a shard's);
  // each prepares and encodes the clip again. Round 1: stages 1-3.
  Result<ShardNeighbours> Neighbours(const QueryRequest& rq) const;
  // Round 2: stage 5 on candidates of this engine's takes (cost, offsets,
  // the hit's range), in SortAligned's order.
  Result<std::vector<QueryCandidate>> AlignCandidates(
      const QueryRequest& rq, std::vector<QueryCandidate> candidates) const;
  // Round 3: stage 6's placing of the candidates the plan chose (part:
  // motion_distance, offsets, range; whole: frame_distance), in order.
  Result<std::vector<QueryCandidate>> PlaceCandidates(
      const QueryRequest& rq, const RefinePlan& plan,
      std::vector<QueryCandidate> candidates) const;
  // The engine's listing of a take (null: not listed).
  const TakeInfo* ListedTake(std::int64_t id) const;

  struct Impl;

 private:
  explicit QueryEngine(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// ---- stages as library calls, for tests -----------------------------------

// Dynamic time warping of a query sequence (n) against a take's (m) over a
// distance d(i, j): steps (1,1), (1,0), (0,1), the cost the mean distance
// along the path. kPart lets the path start and end anywhere in the longer
// sequence; kWhole runs corner to corner. Returns the cost and, for kPart,
// the first and last index of the longer sequence on the path.
struct Alignment {
  double cost = 0;
  int begin = 0, end = 0;  // in the take's sequence (or the query's when
                           // the query is the longer one)
  bool query_longer = false;
};
template <typename Distance>
Alignment AlignSequences(int n, int m, MatchMode mode, Distance&& d);

}  // namespace mocapdb

#include "query/align_sequences.inl"
