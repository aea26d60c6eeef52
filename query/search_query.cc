#include "query/search_query.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <list>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <unordered_map>
#include <unordered_set>

#include "engine/io/gltf_writer.h"
#include "engine/io/motion_file.h"
#include "engine/model/canonical_motion.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "query/far_thresholds.h"

namespace mocapdb {

using search::Space;
using search::SpaceHit;
using search::SpaceIndex;

namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

bool HasLabel(const TakeInfo& t, const std::string& label) {
  const std::size_t eq = label.find('=');
  for (const Label& l : t.labels) {
    if (eq == std::string::npos
            ? l.value == label
            : l.key == label.substr(0, eq) && l.value == label.substr(eq + 1)) {
      return true;
    }
  }
  return false;
}

std::string FileSafe(std::string s) {
  for (char& c : s) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' &&
        c != '.') {
      c = '_';
    }
  }
  return s;
}

// Refined places this close to the clip (RMS of normalised window rows) are
// the clip's own motion: a cut of a library take, or a copy of it. Measured
// on bandai1 with the shipped model: a cut mapped on its own (its leg length
// from its own frames) measures 0.00-0.09 at its place; a different take of
// the same kind of motion 0.2 and more.
constexpr double kDuplicateDistance = 0.13;

// A filter that leaves the nearest windows thin is searched exactly up to
// this many allowed windows: one distance each, so 50,000 latent windows
// are 25.6 M multiply-adds a query window.
constexpr std::size_t kMaxExactFilterWindows = 50000;

// The clip as the pipeline reads it.
struct Clip {
  std::string name;
  std::optional<std::int64_t> own_take;
  double seconds = 0;
  PreparedTake prepared;  // at the model's rate, mirrored if asked
};

// The clip's windows of one length, encoded.
struct ClipWindows {
  int frames = 0, stride = 0;
  std::vector<int> starts;
  KeyframeEncoding encoding;
  std::vector<int> searched;  // which windows look up neighbours
  const float* latents(int w) const {
    return encoding.latents.data() +
           static_cast<std::size_t>(w) * encoding.keyframes * encoding.channels;
  }
};

using Candidate = QueryCandidate;

// Sorts candidates by their match, the ties in their present order.
void SortByMatch(std::vector<Candidate>::iterator begin,
                 std::vector<Candidate>::iterator end) {
  std::stable_sort(begin, end, [](const Candidate& a, const Candidate& b) {
    return a.match < b.match;
  });
}

// The trajectory's 1/std^2 weights are tiny (over a library its channels
// spread over metres and turns), so a clip's path counted for little
// against its pose. Measured on bandai2's held-out takes, the middle 2 s as
// queries ranked by PoseDistance: P@10 0.740 at 1x, 0.746 at 3x, 0.752 at
// 10x, 0.751 at 30x.
constexpr double kRefineTrajectoryWeight = 10;

// Ground vector (x, z) turned as the features turn it into a heading frame,
// c and s the cosine and sine of that frame's heading (radians).
inline Eigen::Vector2d TurnGround(double c, double s, double x, double z) {
  return {c * x - s * z, s * x + c * z};
}

// Mean squared weighted difference of window rows between the clip's
// frames [clip_start, clip_start + n) and the take's [take_start, ...), on
// every `step`-th frame: height and bone directions as they are, the
// trajectory (weighted kRefineTrajectoryWeight times more) relative to each
// side's first frame (as ExtractWindow gives it, without materialising the
// take's window). Infinity as soon as the mean must exceed `bound`.
double PoseDistance(const PreparedTake& clip, int clip_start,
                    const PreparedTake& take, int take_start, int n, int step,
                    const std::vector<float>& weight, double bound) {
  const int frames = (n + step - 1) / step;
  const double limit = bound * frames * kFeatureDim;
  const float* a0 = clip.row(clip_start);
  const float* b0 = take.row(take_start);
  const double ha = clip.heading[clip_start], hb = take.heading[take_start];
  const double ca = std::cos(ha), sa = std::sin(ha);
  const double cb = std::cos(hb), sb = std::sin(hb);
  const int g = kFeatureGround;
  double sum = 0;
  for (int i = 0; i < n; i += step) {
    const float* a = clip.row(clip_start + i);
    const float* b = take.row(take_start + i);
    float row = 0;  // float, so the loop vectorises
    for (int c = kFeatureBones; c < kFeatureDim; ++c) {
      const float d = a[c] - b[c];
      row += weight[c] * d * d;
    }
    const double dh = a[kFeatureHeight] - b[kFeatureHeight];
    const double ax = a[g] - a0[g], az = a[g + 1] - a0[g + 1];
    const double bx = b[g] - b0[g], bz = b[g + 1] - b0[g + 1];
    const Eigen::Vector2d d =
        TurnGround(ca, sa, ax, az) - TurnGround(cb, sb, bx, bz);
    const double dx = d.x(), dz = d.y();
    const double dt = (clip.heading[clip_start + i] - ha) -
                      (take.heading[take_start + i] - hb);
    sum +=
        row + kRefineTrajectoryWeight *
                  (weight[kFeatureHeight] * dh * dh + weight[g] * dx * dx +
                   weight[g + 1] * dz * dz + weight[kFeatureHeading] * dt * dt);
    if (sum > limit) return std::numeric_limits<double>::infinity();
  }
  return sum / (static_cast<double>(frames) * kFeatureDim);
}

// Frame alignment (stage 6) compares the head, hands and feet relative to
// the pelvis, each frame in its own heading frame (PoseTruth, leg lengths):
// what tells a wave from a raised hand, which 4 key-frames a second blur;
// and the pelvis's ground velocity in its heading frame (leg lengths per
// second, times kFrameVelocityWeight), which tells a walk from a sidestep.
constexpr BodyPart kEffectors[] = {BodyPart::kHead, BodyPart::kHandL,
                                   BodyPart::kHandR, BodyPart::kFootL,
                                   BodyPart::kFootR};
constexpr int kTrackVectors = 6;  // the 5 effectors, the velocity
// Measured with kWholeRefineTakes (search_query.h): 0.4 or 1.5 rank as well
// on bandai2; bandai1 (whose labels are walking directions) gains with it.
constexpr double kFrameVelocityWeight = 1.5;
using FrameTrack = std::vector<Eigen::Vector3f>;  // [frame][kTrackVectors]

// Frames [start, start + frames) of a take as a FrameTrack.
FrameTrack MakeFrameTrack(const PreparedTake& take, int start, int frames) {
  const std::vector<Eigen::Vector3d> pose = PoseTruth(take, start, frames);
  FrameTrack out;
  out.reserve(static_cast<std::size_t>(frames) * kTrackVectors);
  for (int f = 0; f < frames; ++f) {
    for (BodyPart part : kEffectors)
      out.push_back(
          pose[static_cast<std::size_t>(f) * kNumBodyParts + PartIndex(part)]
              .cast<float>());
    // Forward difference (backward on the last frame), turned by -heading.
    const int a = std::max(0, std::min(start + f, take.num_frames - 2));
    const int b = std::min(a + 1, take.num_frames - 1);
    const float* ra = take.row(a);
    const float* rb = take.row(b);
    const double dx = rb[kFeatureGround] - ra[kFeatureGround];
    const double dz = rb[kFeatureGround + 1] - ra[kFeatureGround + 1];
    const Eigen::Vector2d v = kFrameVelocityWeight * take.fps *
                              TurnGround(std::cos(take.heading[a]),
                                         std::sin(take.heading[a]), dx, dz);
    out.push_back(Eigen::Vector3f(static_cast<float>(v.x()), 0,
                                  static_cast<float>(v.y())));
  }
  return out;
}

// A DTW of two tracks stays within this many cells: longer tracks are read
// on every 2nd, 3rd... frame (two 8.5 s takes at 30 Hz still every frame).
constexpr double kFrameDtwCells = 65536;

// AlignSequences of two frame tracks, the distance between two frames the
// norm of their stacked vectors' differences: the mean along the path.
// kPart: a's frames against b's best-matching stretch.
double FrameDtw(const FrameTrack& a, const FrameTrack& b, MatchMode mode) {
  const int n = static_cast<int>(a.size()) / kTrackVectors;
  const int m = static_cast<int>(b.size()) / kTrackVectors;
  int step = 1;
  while (static_cast<double>((n + step - 1) / step) * ((m + step - 1) / step) >
         kFrameDtwCells)
    ++step;
  return AlignSequences(
             (n + step - 1) / step, (m + step - 1) / step, mode,
             [&](int i, int j) {
               const Eigen::Vector3f* x =
                   &a[static_cast<std::size_t>(i) * step * kTrackVectors];
               const Eigen::Vector3f* y =
                   &b[static_cast<std::size_t>(j) * step * kTrackVectors];
               float d2 = 0;
               for (int e = 0; e < kTrackVectors; ++e)
                 d2 += (x[e] - y[e]).squaredNorm();
               return std::sqrt(d2);
             })
      .cost;
}

// Least-recently-used map of shared values; not thread-safe (callers lock).
template <typename Value>
class LruCache {
 public:
  explicit LruCache(std::size_t capacity) : capacity_(capacity) {}
  std::shared_ptr<const Value> Find(std::int64_t key) {
    const auto it = where_.find(key);
    if (it == where_.end()) return nullptr;
    order_.splice(order_.begin(), order_, it->second);
    return it->second->second;
  }
  // Keeps an existing value (another thread's) and returns the one kept.
  std::shared_ptr<const Value> Insert(std::int64_t key,
                                      std::shared_ptr<const Value> value) {
    if (auto kept = Find(key)) return kept;
    order_.emplace_front(key, std::move(value));
    where_[key] = order_.begin();
    if (order_.size() > capacity_) {
      where_.erase(order_.back().first);
      order_.pop_back();
    }
    return order_.front().second;
  }
  // Drops the values whose key `keep` refuses.
  template <typename Keep>
  void Retain(Keep&& keep) {
    for (auto it = order_.begin(); it != order_.end();) {
      if (keep(it->first)) {
        ++it;
      } else {
        where_.erase(it->first);
        it = order_.erase(it);
      }
    }
  }

 private:
  using Entry = std::pair<std::int64_t, std::shared_ptr<const Value>>;
  std::size_t capacity_;
  std::list<Entry> order_;  // most recent first
  std::unordered_map<std::int64_t, typename std::list<Entry>::iterator> where_;
};

// Library takes kept prepared (and their frame tracks) across queries.
constexpr std::size_t kCachedTakes = 1024;
// Library takes kept as query clips (their stored motion and mapping).
constexpr std::size_t kCachedClipTakes = 256;

// A library take as a query's clip: what PrepareClip (and the server's
// player) would otherwise read from the library on every query of it.
struct StoredClip {
  TakeInfo info;
  Motion motion;
  SkeletonMapping mapping;
};

// FindTake's rule over the engine's listing (SESSION/NAME; a name; digits
// that name no take are an id). nullopt: not listed (a take added since the
// engine opened), so the library decides; ambiguity is an error as there.
Result<std::optional<std::int64_t>> FindListedTake(
    const std::map<std::int64_t, TakeInfo>& takes,
    const std::map<std::int64_t, std::int64_t>& aliases,
    const std::string& ref) {
  const auto slash = ref.find('/');
  std::vector<const TakeInfo*> found;
  for (const auto& [id, t] : takes) {
    if (aliases.count(id)) continue;  // a benchmark copy, not a library take
    if (slash != std::string::npos ? (t.session == ref.substr(0, slash) &&
                                      t.name == ref.substr(slash + 1))
                                   : t.name == ref)
      found.push_back(&t);
  }
  if (found.size() > 1) {
    std::string sessions;
    for (const TakeInfo* t : found)
      sessions += " " + t->session + "/" + t->name;
    return InvalidArgument("take name '" + ref +
                           "' is in several sessions; say which:" + sessions);
  }
  if (found.size() == 1) return std::optional<std::int64_t>(found[0]->id);
  const bool digits = slash == std::string::npos && !ref.empty() &&
                      ref.size() < 19 &&
                      ref.find_first_not_of("0123456789") == std::string::npos;
  if (digits) {
    const std::int64_t id = std::stoll(ref);
    if (takes.count(id) && !aliases.count(id))
      return std::optional<std::int64_t>(id);
  }
  return std::optional<std::int64_t>();
}

// Library takes at the model's rate, prepared, and their frame tracks
// (RefineWhole), kept across queries (a batch or a server revisits the same
// takes) and shared by the successive engines of one model (a server's
// reloads: a take never changes under its id), so that a new engine neither
// reads them again nor holds a second copy beside the old engine's.
struct TakeCaches {
  std::mutex mu;  // guards the three; held only to look up and insert
  LruCache<PreparedTake> prepared{kCachedTakes};  // without track.parts
  LruCache<FrameTrack> tracks{kCachedTakes};
  LruCache<StoredClip> clip_takes{kCachedClipTakes};
};

}  // namespace

Result<ClipTime> ParseClipTime(const std::string& text) {
  ClipTime t;
  std::string number = text;
  if (!number.empty() && (number.back() == 'f' || number.back() == 'F')) {
    t.frames = true;
    number.pop_back();
  } else if (!number.empty() && number.back() == 's') {
    number.pop_back();
  }
  char* end = nullptr;
  t.value = std::strtod(number.c_str(), &end);
  if (number.empty() || end != number.c_str() + number.size() ||
      !std::isfinite(t.value) || t.value < 0) {
    return InvalidArgument("'" + text +
                           "' is not a time: give seconds (2.5) or frames "
                           "with an f suffix (120f)");
  }
  return t;
}

Result<MatchMode> ParseMatchMode(const std::string& name) {
  if (name == "part") return MatchMode::kPart;
  if (name == "whole") return MatchMode::kWhole;
  return InvalidArgument("--match must be part or whole, not '" + name + "'");
}

Result<ExportFormat> ParseExportFormat(const std::string& name) {
  if (name == "bvh") return ExportFormat::kBvh;
  if (name == "glb") return ExportFormat::kGlb;
  return InvalidArgument("--format must be bvh or glb, not '" + name + "'");
}

const char* ExportExtension(ExportFormat format) {
  return format == ExportFormat::kGlb ? ".glb" : ".bvh";
}

// Windows of one length: where they are, and their indexes.
struct LengthClass {
  int frames = 0, stride = 0;
  ModelWindows windows;  // take ids and start frames (vectors freed)
  // Window positions of each take, by start frame.
  std::unordered_map<std::int64_t, std::vector<std::int64_t>> of_take;
  std::map<Space, std::shared_ptr<const SpaceIndex>> indexes;
  // The index of each space over this class's first `windows` windows,
  // shared by the engines opened after this one (immutable: searched by
  // them all); what they added after is in their own `indexes`.
  struct Shared {
    std::shared_ptr<const SpaceIndex> index;
    std::size_t windows = 0;
  };
  std::map<Space, Shared> shared;
};

struct QueryEngine::Impl {
  std::unique_ptr<Library> library;
  // Shared with the engine it was opened after, when of the same model.
  std::shared_ptr<KeyframeModel> model;
  std::int64_t model_id = 0;
  std::vector<LengthClass> classes;  // longest first
  std::vector<int> lengths;
  std::map<std::int64_t, TakeInfo> takes;
  std::map<std::int64_t, std::int64_t> alias_of;  // benchmark copies
  std::vector<std::string> notes;
  double open_ms = 0;
  int threads = 2;
  std::vector<float> feature_weight;  // 1 / std^2 per channel
  // The windows searched: the shard's, or a benchmark's override (whose
  // indexes a later engine must not share).
  std::string shard;
  bool windows_override = false;
  bool exact = false;  // QueryEngineOptions::exact

  // One SQLite connection serves every thread that runs queries: calls on
  // it after Open hold this mutex (Run may be called concurrently).
  mutable std::mutex library_mutex;
  std::shared_ptr<TakeCaches> caches = std::make_shared<TakeCaches>();
  // Far thresholds by calibration key, measured on first use (FarCheck)
  // under far_mutex and saved to far_file (empty: not saved).
  std::string far_file;
  std::uint64_t windows_hash = 0;
  mutable std::mutex far_mutex;
  mutable FarThresholds far;
  mutable std::atomic<int> far_on_query{0};

  const LengthClass* Class(int frames) const {
    for (const LengthClass& c : classes)
      if (c.frames == frames) return &c;
    return nullptr;
  }

  // The library take whose motion a take id reads (itself, or the source
  // of a benchmark copy).
  std::int64_t Source(std::int64_t take) const {
    const auto it = alias_of.find(take);
    return it == alias_of.end() ? take : it->second;
  }

  // The cache lock is held only to look up and insert: loading and
  // preparing run outside it, so concurrent queries (a server's) refining
  // different takes overlap; two may prepare one take, the first is kept.
  // The take comes back without its BodyTrack's positions (see CacheTake).
  Result<std::shared_ptr<const PreparedTake>> Prepared(
      std::int64_t copy_or_take) const {
    const std::int64_t take = Source(copy_or_take);
    {
      std::lock_guard<std::mutex> lock(caches->mu);
      if (auto hit = caches->prepared.Find(take)) return hit;
    }
    Result<PreparedTake> p = PrepareStored(take);
    if (!p.ok()) return p.status();
    return CacheTake(take, std::move(*p)).first;
  }

  // A library take read from the library and prepared at the model's rate.
  Result<PreparedTake> PrepareStored(std::int64_t take) const {
    Result<Motion> m = [&] {
      std::lock_guard<std::mutex> db(library_mutex);
      return library->LoadMotion(take);
    }();
    if (!m.ok()) return m.status();
    Result<SkeletonMapping> mapping = [&] {
      std::lock_guard<std::mutex> db(library_mutex);
      return library->TakeMapping(take, *m);
    }();
    if (!mapping.ok()) return mapping.status();
    return PrepareMotion(*m, model->config().window.fps, &*mapping);
  }

  // Caches a freshly prepared take as its frame track (RefineWhole) and the
  // take without track.parts: refinement reads only rows and headings, and
  // the positions were 60 % of a cached take's bytes (528 of 876 B a frame).
  std::pair<std::shared_ptr<const PreparedTake>,
            std::shared_ptr<const FrameTrack>>
  CacheTake(std::int64_t take, PreparedTake p) const {
    auto track =
        std::make_shared<const FrameTrack>(MakeFrameTrack(p, 0, p.num_frames));
    std::vector<Eigen::Vector3d>().swap(p.track.parts);
    auto lean = std::make_shared<const PreparedTake>(std::move(p));
    std::lock_guard<std::mutex> lock(caches->mu);
    return {caches->prepared.Insert(take, std::move(lean)),
            caches->tracks.Insert(take, std::move(track))};
  }

  // A library take named as a query's clip, cached like Prepared: takes
  // never change (a changed file is a new take id), and the engine is
  // replaced when the library's windows do. Only a take the engine does
  // not list asks the library (FindTake) before loading.
  // keep: cache the take once read (a calibration's sample does not: it
  // would fill the cache with takes nobody asked for, a library's worth).
  Result<std::shared_ptr<const StoredClip>> ClipTake(const std::string& ref,
                                                     bool keep = true) const {
    Result<std::optional<std::int64_t>> listed =
        FindListedTake(takes, alias_of, ref);
    if (!listed.ok()) return listed.status();
    if (*listed) {
      std::lock_guard<std::mutex> lock(caches->mu);
      if (auto hit = caches->clip_takes.Find(**listed)) return hit;
    }
    auto c = std::make_shared<StoredClip>();
    std::lock_guard<std::mutex> db(library_mutex);
    if (*listed) {
      c->info = takes.at(**listed);
    } else {
      Result<TakeInfo> t = library->FindTake(ref);
      if (!t.ok()) return t.status();
      c->info = std::move(*t);
    }
    Result<Motion> mo = library->LoadMotion(c->info.id);
    if (!mo.ok()) return mo.status();
    Result<SkeletonMapping> m = library->TakeMapping(c->info.id, *mo);
    if (!m.ok()) return m.status();
    c->motion = std::move(*mo);
    c->mapping = std::move(*m);
    if (!keep) return std::shared_ptr<const StoredClip>(std::move(c));
    const std::int64_t id = c->info.id;  // before c is moved from
    std::lock_guard<std::mutex> lock(caches->mu);
    return caches->clip_takes.Insert(id, std::move(c));
  }

  // A library take's whole FrameTrack, cached like Prepared (a cached
  // take has no positions to make it from: a miss prepares the take again).
  Result<std::shared_ptr<const FrameTrack>> Track(
      std::int64_t copy_or_take) const {
    const std::int64_t take = Source(copy_or_take);
    {
      std::lock_guard<std::mutex> lock(caches->mu);
      if (auto hit = caches->tracks.Find(take)) return hit;
    }
    Result<PreparedTake> p = PrepareStored(take);
    if (!p.ok()) return p.status();
    return CacheTake(take, std::move(*p)).second;
  }

  bool Allowed(const QueryRequest& rq, const Clip& clip,
               std::int64_t take_id) const {
    if (rq.exclude_take && clip.own_take && take_id == *clip.own_take)
      return false;
    const auto it = takes.find(take_id);
    if (it == takes.end()) return false;
    if (!rq.session.empty() && it->second.session != rq.session) return false;
    if (!rq.label.empty() && !HasLabel(it->second, rq.label)) return false;
    return true;
  }

  // Model frames of a take.
  int TakeFrames(std::int64_t take_id) const {
    const TakeInfo& info = takes.at(take_id);
    const double fps = model->config().window.fps;
    return static_cast<int>(
               std::floor((info.num_frames - 1) / info.fps * fps)) +
           1;
  }

  Result<Clip> PrepareClip(const QueryRequest& rq, QueryResult* out,
                           bool keep_clip) const;
  // Stages 1-2 (each round of a front's repeats them).
  struct Encoded {
    Clip clip;
    ClipWindows windows;
  };
  Result<Encoded> PrepareAndEncode(const QueryRequest& rq,
                                   QueryResult* out) const;
  // Candidates of takes with windows of the clip's length here.
  Status CheckCandidates(const ClipWindows& w,
                         const std::vector<Candidate>& candidates) const;
  Result<ClipWindows> EncodeClip(const Clip& clip, QueryResult* out) const;
  Result<std::map<Space, std::vector<std::vector<SpaceHit>>>> Search(
      const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
      QueryResult* out) const;
  std::vector<Candidate> Vote(
      const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
      const std::map<Space, std::vector<std::vector<SpaceHit>>>& found) const;
  void Align(const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
             std::vector<Candidate>* candidates) const;
  Status Refine(const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
                std::vector<Candidate>* candidates) const;
  Status PlaceCandidate(const Clip& clip, const ClipWindows& w,
                        const RefinePlan& plan, Candidate* c) const;
  Status PlaceWhole(const Clip& clip, int count,
                    std::vector<Candidate>* candidates) const;
  NeighbourLists Neighbours(
      const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
      const std::map<Space, std::vector<std::vector<SpaceHit>>>& found) const;
  void Suppress(const QueryRequest& rq, const Clip& clip,
                const std::vector<Candidate>& candidates,
                QueryResult* out) const;
  Status Export(const QueryRequest& rq, QueryResult* out) const;
  // The pipeline, stages 1-8.
  // keep_clip: cache a library take named as the clip (ClipTake).
  Result<QueryResult> Execute(const QueryRequest& rq,
                              bool keep_clip = true) const;
  // Whether the best hit of `out` is far (QueryResult::far).
  Status FarCheck(const QueryRequest& rq, QueryResult* out) const;
  std::vector<FarSample> FarEligible(const FarKind& kind) const;
  Result<FarThreshold> Calibrate(const FarKind& kind) const;
};

namespace {

// The index of `space` that `prior` shares and w can build on: its prefix of
// w's windows, not outgrown twice over (when a file would be rebuilt).
const LengthClass::Shared* SharedPrefix(const LengthClass* prior, Space space,
                                        const ModelWindows& w) {
  if (prior == nullptr) return nullptr;
  const auto it = prior->shared.find(space);
  if (it == prior->shared.end()) return nullptr;
  const std::size_t n0 = it->second.windows;
  const std::vector<std::int64_t>& ids = prior->windows.window_ids;
  const bool prefix =
      n0 <= ids.size() && n0 <= w.size() && n0 * 2 >= w.size() &&
      w.vectors_from <= n0 &&
      std::equal(ids.begin(), ids.begin() + n0, w.window_ids.begin());
  return prefix ? &it->second : nullptr;
}

// The id of the last window whose vectors a reload need not read: the end
// of the shortest prefix `prior` shares among `spaces` (0: read them all).
std::int64_t SharedVectorsEnd(const LengthClass* prior,
                              const std::vector<Space>& spaces,
                              bool has_codes) {
  if (prior == nullptr) return 0;
  std::size_t n0 = prior->windows.size();
  for (Space space : spaces) {
    if (space == Space::kCodes && !has_codes) continue;
    const auto it = prior->shared.find(space);
    if (it == prior->shared.end()) return 0;
    n0 = std::min(n0, it->second.windows);
  }
  return n0 == 0 ? 0 : prior->windows.window_ids[n0 - 1];
}

// Opens the index of `space` over a class's windows w into c: when `prior`
// (the class of the engine before, of the same model and shard) shares a
// prefix of w (SharedPrefix), its index of that prefix is shared and only
// the windows after it are indexed (in memory); otherwise the index is
// opened from its file (search::OpenSpaceIndex, which needs every window's
// vectors), and shared with the engines after this one.
// Reads again, with every vector, a class whose vectors were read only past
// the prior engine's shared prefix when that prefix cannot be shared after
// all (a take replaced inside it, or outgrown twice over); `keep` filters
// the windows as the first read was (the listed takes, the shard's).
template <typename Keep>
Status LoadUnsharedVectors(const Library& library, std::int64_t model_id,
                           const LengthClass* prior,
                           const std::vector<Space>& spaces, bool has_codes,
                           Keep&& keep, ModelWindows* w) {
  if (w->vectors_from == 0) return Status::Ok();
  for (Space space : spaces) {
    if (space == Space::kCodes && !has_codes) continue;
    if (SharedPrefix(prior, space, *w) == nullptr) {
      Result<ModelWindows> all = library.LoadModelWindows(model_id, w->frames);
      if (!all.ok()) return all.status();
      KeepWindows(&*all, keep);
      *w = std::move(*all);
      return Status::Ok();
    }
  }
  return Status::Ok();
}

Status OpenClassIndex(const std::string& path, std::int64_t model_id,
                      Space space, const ModelWindows& w,
                      const std::vector<float>& codebook,
                      const search::IndexOptions& io, const LengthClass* prior,
                      LengthClass* c, std::vector<std::string>* notes) {
  if (const LengthClass::Shared* shared = SharedPrefix(prior, space, w)) {
    const std::size_t n0 = shared->windows;
    c->shared[space] = *shared;
    if (w.size() == n0) {
      c->indexes[space] = shared->index;
      return Status::Ok();
    }
    Result<std::unique_ptr<SpaceIndex>> added =
        search::BuildAddedIndex(space, w, n0, codebook, io);
    if (!added.ok()) return added.status();
    c->indexes[space] = search::AppendedIndex(shared->index, std::move(*added));
    return Status::Ok();
  }
  Result<std::unique_ptr<SpaceIndex>> index =
      search::OpenSpaceIndex(path, model_id, space, w, codebook, io, notes);
  if (!index.ok()) return index.status();
  std::shared_ptr<const SpaceIndex> shared = std::move(*index);
  c->shared[space] = {shared, w.size()};
  c->indexes[space] = std::move(shared);
  return Status::Ok();
}

}  // namespace

QueryEngine::QueryEngine(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
QueryEngine::~QueryEngine() = default;
const std::vector<std::string>& QueryEngine::notes() const {
  return impl_->notes;
}
double QueryEngine::open_ms() const { return impl_->open_ms; }
std::int64_t QueryEngine::model_id() const { return impl_->model_id; }
const Library& QueryEngine::library() const { return *impl_->library; }

Result<std::shared_ptr<const Motion>> QueryEngine::TakeMotion(
    const std::string& ref) const {
  Result<std::shared_ptr<const StoredClip>> c = impl_->ClipTake(ref);
  if (!c.ok()) return c.status();
  return std::shared_ptr<const Motion>(*c, &(*c)->motion);
}
const KeyframeModel& QueryEngine::model() const { return *impl_->model; }
const std::vector<int>& QueryEngine::window_lengths() const {
  return impl_->lengths;
}
const SpaceIndex* QueryEngine::index(Space space, int frames) const {
  const LengthClass* c = impl_->Class(frames);
  if (c == nullptr) return nullptr;
  auto it = c->indexes.find(space);
  return it == c->indexes.end() ? nullptr : it->second.get();
}
std::size_t QueryEngine::num_windows() const {
  std::size_t n = 0;
  for (const LengthClass& c : impl_->classes) n += c.windows.size();
  return n;
}

Result<std::unique_ptr<QueryEngine>> QueryEngine::Open(
    const std::string& path, const QueryEngineOptions& o,
    const QueryEngine* previous) {
  const auto t0 = Clock::now();
  auto impl = std::make_unique<Impl>();
  impl->threads = o.threads;
  impl->exact = o.exact;
  Result<std::unique_ptr<Library>> lib =
      Library::Open(path, LibraryMode::kReadOnly);
  if (!lib.ok()) return lib.status();
  impl->library = std::move(*lib);
  if (o.model_id) {
    impl->model_id = *o.model_id;
  } else {
    Result<std::optional<std::int64_t>> active = impl->library->ActiveModel();
    if (!active.ok()) return active.status();
    if (!*active) {
      return NotFound(path +
                      ": the library has no active model: 'mocapdb reindex "
                      "--db " +
                      path +
                      "' encodes it with the shipped default model, or "
                      "train one with 'mocapdb train --db " +
                      path + " --activate'");
    }
    impl->model_id = **active;
  }
  const Impl* before = previous != nullptr ? previous->impl_.get() : nullptr;
  if (before != nullptr && before->model_id == impl->model_id) {
    impl->model = before->model;
    impl->caches = before->caches;
  } else {
    Result<std::unique_ptr<KeyframeModel>> model =
        LoadLibraryModel(*impl->library, impl->model_id);
    if (!model.ok()) return model.status();
    impl->model = std::move(*model);
  }
  SetModelThreads(o.threads);
  const WindowSpec& spec = impl->model->config().window;

  const std::vector<float> codebook = impl->model->Codebook();
  // A reload's engine shares the indexes of the windows the engine before
  // it had (of the same model and shard) and indexes only the new ones, so
  // it reads the vectors of those only.
  const bool shares = before != nullptr && before->model_id == impl->model_id &&
                      !before->windows_override &&
                      o.windows_override == nullptr &&
                      before->shard == o.shard.Name();
  std::vector<ModelWindows> loaded;
  if (o.windows_override != nullptr) {
    loaded = *o.windows_override;
  } else {
    Result<std::vector<int>> lengths =
        impl->library->WindowLengths(impl->model_id);
    if (!lengths.ok()) return lengths.status();
    for (int frames : *lengths) {
      const std::int64_t vectors_after =
          shares ? SharedVectorsEnd(before->Class(frames), o.spaces,
                                    !codebook.empty())
                 : 0;
      Result<ModelWindows> w = impl->library->LoadModelWindows(
          impl->model_id, frames, vectors_after);
      if (!w.ok()) return w.status();
      loaded.push_back(std::move(*w));
    }
  }
  std::sort(loaded.begin(), loaded.end(),
            [](const ModelWindows& a, const ModelWindows& b) {
              return a.frames > b.frames;
            });
  Result<std::vector<TakeInfo>> takes = impl->library->ListTakes();
  if (!takes.ok()) return takes.status();
  std::unordered_set<std::int64_t> mine;  // the shard's takes
  if (!o.shard.whole()) {
    for (const TakeInfo& t : *takes)
      if (InShard(t, o.shard)) mine.insert(t.id);
    for (ModelWindows& w : loaded)
      KeepWindows(&w, [&mine](std::int64_t take) { return mine.count(take); });
  }
  std::size_t total = 0;
  for (const ModelWindows& w : loaded) total += w.size();
  if (total == 0 && !o.shard.whole()) {
    return NotFound(path + ": shard " + o.shard.Name() +
                    " holds no window of model " +
                    std::to_string(impl->model_id) +
                    " (no encoded take's content hash falls in its range)");
  }
  if (total == 0) {
    return NotFound(path + ": model " + std::to_string(impl->model_id) +
                    " has encoded no windows; run 'mocapdb reindex --db " +
                    path + "'");
  }
  for (TakeInfo& t : *takes) impl->takes.emplace(t.id, std::move(t));
  if (o.take_aliases != nullptr) {
    for (const auto& [alias, source] : *o.take_aliases) {
      const auto it = impl->takes.find(source);
      if (it == impl->takes.end() || impl->takes.count(alias)) {
        return InvalidArgument("take alias " + std::to_string(alias) + " -> " +
                               std::to_string(source) +
                               ": the source is not a take of the library, "
                               "or the alias is");
      }
      TakeInfo copy = it->second;
      copy.id = alias;
      impl->takes.emplace(alias, std::move(copy));
      impl->alias_of[alias] = source;
    }
  }
  {
    // Takes gone from the library (replaced: a new id) leave the caches.
    std::lock_guard<std::mutex> lock(impl->caches->mu);
    const auto kept = [&](std::int64_t take) {
      return impl->takes.count(take) > 0;
    };
    impl->caches->prepared.Retain(kept);
    impl->caches->tracks.Retain(kept);
    impl->caches->clip_takes.Retain(kept);
  }
  {
    const FeatureStats stats = impl->model->normalisation();
    for (float sd : stats.std) impl->feature_weight.push_back(1.0f / (sd * sd));
  }
  search::IndexOptions io = o.index;
  io.threads = o.threads;
  if (o.windows_override != nullptr) io.write = false;
  if (!o.shard.whole() && io.dir.empty()) {
    io.dir = search::IndexDir(path) + "/shard-" +
             std::to_string(o.shard.index) + "-of-" +
             std::to_string(o.shard.count);
  }
  impl->shard = o.shard.Name();
  impl->windows_override = o.windows_override != nullptr;
  for (ModelWindows& w : loaded) {
    if (w.size() == 0) continue;
    LengthClass c;
    c.frames = w.frames;
    c.stride = ClassStrideFrames(spec, w.frames, kDefaultLibraryStrideS);
    const LengthClass* prior = shares ? before->Class(w.frames) : nullptr;
    if (Status s = LoadUnsharedVectors(
            *impl->library, impl->model_id, prior, o.spaces, !codebook.empty(),
            [&](std::int64_t take) {
              return impl->takes.count(take) > 0 &&
                     (o.shard.whole() || mine.count(take) > 0);
            },
            &w);
        !s.ok()) {
      return s;
    }
    for (Space space : o.spaces) {
      if (space == Space::kCodes && codebook.empty()) continue;  // AE model
      if (Status s = OpenClassIndex(path, impl->model_id, space, w, codebook,
                                    io, prior, &c, &impl->notes);
          !s.ok()) {
        return s;
      }
    }
    for (std::size_t i = 0; i < w.size(); ++i) {
      c.of_take[w.take_ids[i]].push_back(static_cast<std::int64_t>(i));
    }
    for (auto& [take, at] : c.of_take) {
      std::sort(at.begin(), at.end(), [&](std::int64_t a, std::int64_t b) {
        return w.start_frames[a] < w.start_frames[b];
      });
    }
    // The indexes hold their own copies; keep only where each window is.
    w.latents = {};
    w.codes = {};
    c.windows = std::move(w);
    impl->lengths.push_back(c.frames);
    impl->classes.push_back(std::move(c));
  }
  // FNV-1a over every window's take and start: what the thresholds were
  // measured on.
  std::uint64_t hash = 1469598103934665603ull;
  const auto mix = [&hash](std::int64_t v) {
    for (int b = 0; b < 8; ++b) {
      hash ^= static_cast<std::uint64_t>(v >> (8 * b)) & 0xff;
      hash *= 1099511628211ull;
    }
  };
  for (const LengthClass& c : impl->classes) {
    mix(c.frames);
    for (std::size_t i = 0; i < c.windows.size(); ++i) {
      mix(c.windows.take_ids[i]);
      mix(c.windows.start_frames[i]);
    }
  }
  for (const auto& [alias, source] : impl->alias_of) mix(alias), mix(source);
  impl->windows_hash = hash;
  if (io.write) {
    impl->far_file = FarThresholdFile(
        io.dir.empty() ? search::IndexDir(path) : io.dir, impl->model_id);
    impl->far =
        LoadFarThresholds(impl->far_file, impl->model_id, hash, kFarPercentile);
  }
  impl->open_ms = MsSince(t0);
  return std::unique_ptr<QueryEngine>(new QueryEngine(std::move(impl)));
}

// ---- 1. prepare -------------------------------------------------------------

Result<Clip> QueryEngine::Impl::PrepareClip(const QueryRequest& rq,
                                            QueryResult* out,
                                            bool keep_clip) const {
  Clip clip;
  Motion motion;
  std::optional<SkeletonMapping> mapping;
  if (rq.clip != nullptr) {
    motion = *rq.clip;
    clip.name = "the clip";
  } else if (!rq.take.empty()) {
    Result<std::shared_ptr<const StoredClip>> c = ClipTake(rq.take, keep_clip);
    if (!c.ok()) return c.status();
    mapping = (*c)->mapping;
    motion = (*c)->motion;
    clip.own_take = (*c)->info.id;
    clip.name = (*c)->info.session + "/" + (*c)->info.name;
  } else {
    const ClipRef ref = ParseClipRef(rq.clip_path);
    if (!ref.clip.empty() && !rq.clip_name.empty() && ref.clip != rq.clip_name)
      return InvalidArgument(rq.clip_path + ": names clip '" + ref.clip +
                             "' but --clip asks for '" + rq.clip_name + "'");
    Result<std::string> bytes = ReadFileToString(ref.path);
    if (!bytes.ok()) return bytes.status();
    std::optional<MotionFormat> format =
        SniffFormat(std::string_view(*bytes).substr(0, 4096));
    if (!format) format = FormatFromExtension(ref.path);
    MotionReadOptions read_options;
    const std::string dir =
        std::filesystem::path(ref.path).parent_path().string();
    read_options.base_dir = dir.empty() ? "." : dir;
    Result<MotionFile> file =
        ParseMotionBytes(*bytes, ref.path, format, read_options);
    if (!file.ok()) return file.status();
    Result<const MotionClip*> chosen =
        SelectClip(*file, ref.clip.empty() ? rq.clip_name : ref.clip, ref.path);
    if (!chosen.ok()) return chosen.status();
    const std::size_t index = *chosen - file->clips.data();
    motion = (*chosen)->motion;
    clip.name = file->format == MotionFormat::kBvh
                    ? ref.path
                    : ref.path + "#" + (*chosen)->name;
    if (rq.exclude_take) {
      const std::string hash = ClipContentHash(
          ContentHash(*bytes), file->format, index, (*chosen)->name);
      for (const auto& [id, info] : takes) {
        if (info.content_hash == hash) clip.own_take = id;
      }
    }
  }
  const double duration = motion.num_frames / motion.fps;
  const double start_s = rq.start ? rq.start->Seconds(motion.fps) : 0;
  const double end_s = rq.end ? rq.end->Seconds(motion.fps) : duration;
  if (start_s >= end_s || end_s > duration + 0.5 / motion.fps) {
    char msg[200];
    std::snprintf(msg, sizeof msg,
                  "--start %.3f s / --end %.3f s do not lie within the clip "
                  "(0 to %.3f s)",
                  start_s, end_s, duration);
    return InvalidArgument(clip.name + ": " + msg);
  }
  if (start_s > 0 || end_s < duration) {
    Result<Motion> trimmed =
        TrimFrames(motion, static_cast<int>(std::lround(start_s * motion.fps)),
                   std::min(motion.num_frames,
                            static_cast<int>(std::lround(end_s * motion.fps))));
    if (!trimmed.ok()) return trimmed.status();
    motion = std::move(*trimmed);
  }
  clip.seconds = motion.num_frames / motion.fps;
  out->clip_seconds = clip.seconds;
  const WindowSpec& spec = model->config().window;
  if (clip.seconds < spec.min_window_s - 1e-9) {
    char msg[160];
    std::snprintf(msg, sizeof msg,
                  "the query is %.2f s long; give at least %.2g s of motion",
                  clip.seconds, spec.min_window_s);
    return InvalidArgument(clip.name + ": " + msg);
  }
  if (!mapping) {
    Result<SkeletonMapping> m = MapSkeleton(motion, rq.map_options);
    if (!m.ok()) {
      // Bad input data, not a bad command line.
      return Unsupported(clip.name +
                         ": its skeleton cannot be mapped onto the canonical "
                         "body: " +
                         m.status().message());
    }
    mapping = std::move(*m);
    if (!takes.empty() && mapping->convention != "unknown") {
      out->notes.push_back("the clip's skeleton was read as " +
                           mapping->convention + " (mapping confidence " +
                           std::to_string(mapping->confidence).substr(0, 4) +
                           ")");
    }
  }
  Result<PreparedTake> p = PrepareMotion(motion, spec.fps, &*mapping);
  if (!p.ok()) return p.status();
  clip.prepared = std::move(*p);
  if (rq.mirror) MirrorPreparedTake(&clip.prepared);
  if (clip.prepared.num_frames < spec.min_frames()) {
    return InvalidArgument(clip.name + ": too short at the model's rate");
  }
  return clip;
}

// ---- 2. encode --------------------------------------------------------------

Result<ClipWindows> QueryEngine::Impl::EncodeClip(const Clip& clip,
                                                  QueryResult* out) const {
  ClipWindows w;
  const int n = clip.prepared.num_frames;
  for (int frames : lengths) {  // longest first
    if (frames <= n) {
      w.frames = frames;
      break;
    }
  }
  if (w.frames == 0) {
    char msg[200];
    std::snprintf(msg, sizeof msg,
                  "%s: the clip (%.2f s) is shorter than the library's "
                  "shortest windows (%.2f s)",
                  clip.name.c_str(), clip.seconds,
                  lengths.back() / model->config().window.fps);
    return InvalidArgument(msg);
  }
  w.stride = Class(w.frames)->stride;
  if (w.frames < lengths.front()) {
    char msg[200];
    std::snprintf(msg, sizeof msg,
                  "the clip (%.2f s) is shorter than the library's longest "
                  "windows (%.2g s): it is read with %.2g s windows",
                  clip.seconds, lengths.front() / model->config().window.fps,
                  w.frames / model->config().window.fps);
    out->notes.push_back(msg);
  }
  w.starts = WindowStarts(n, w.frames, w.stride);
  out->window_seconds = w.frames / model->config().window.fps;
  out->query_windows = static_cast<int>(w.starts.size());
  std::vector<float> rows(w.starts.size() * w.frames * kFeatureDim);
  for (std::size_t i = 0; i < w.starts.size(); ++i) {
    ExtractWindow(clip.prepared, w.starts[i], w.frames,
                  rows.data() + i * w.frames * kFeatureDim);
  }
  Result<KeyframeEncoding> e =
      model->Encode(rows.data(), static_cast<int>(w.starts.size()), w.frames);
  if (!e.ok()) return e.status();
  w.encoding = std::move(*e);
  // Up to kSearchWindows windows, spread evenly, first and last included.
  const int total = static_cast<int>(w.starts.size());
  const int pick = std::min(total, kSearchWindows);
  for (int i = 0; i < pick; ++i) {
    w.searched.push_back(
        pick == 1 ? 0
                  : static_cast<int>(std::lround(static_cast<double>(i) *
                                                 (total - 1) / (pick - 1))));
  }
  w.searched.erase(std::unique(w.searched.begin(), w.searched.end()),
                   w.searched.end());
  return w;
}

// ---- 3. search --------------------------------------------------------------

// Neighbours asked for in all, spread over the clip's searched windows.
constexpr int kNeighbourBudget = 256;

namespace {

bool Filtered(const QueryRequest& rq) {
  return rq.exclude_take || !rq.session.empty() || !rq.label.empty();
}

// Neighbours each searched window asks for. A clip of few windows (a short
// clip) asks each for more: its own place must be among them even where
// many takes look alike (standing still) or share codes (the 2 key-frames
// of a 0.5 s window).
int PerWindow(const QueryRequest& rq, const ClipWindows& w) {
  const int spread = kNeighbourBudget / static_cast<int>(w.searched.size());
  return std::max({rq.neighbours_per_window, 3 * rq.k, spread}) *
         (Filtered(rq) ? 4 : 1);
}

// What stage 4 reads of the clip's windows.
VoteClip VoteInput(const ClipWindows& w, const Clip& clip) {
  return {clip.prepared.num_frames, w.starts, w.searched};
}

}  // namespace

Result<std::map<Space, std::vector<std::vector<SpaceHit>>>>
QueryEngine::Impl::Search(const QueryRequest& rq, const Clip& clip,
                          const ClipWindows& w, QueryResult* out) const {
  const LengthClass& cls = *Class(w.frames);
  const bool filtered = Filtered(rq);
  const int per_window = PerWindow(rq, w);
  std::map<Space, std::vector<std::vector<SpaceHit>>> found;
  for (Space space : rq.spaces) {
    auto it = cls.indexes.find(space);
    if (it == cls.indexes.end()) {
      return Unsupported(
          std::string("the ") + search::SpaceName(space) +
          " space is not available for model " + std::to_string(model_id) +
          (space == Space::kCodes ? " (an AE model has no codes)" : ""));
    }
    auto& lists = found[space];
    for (int q : w.searched) {
      lists.push_back(exact ? it->second->SearchExact(w.latents(q), per_window)
                            : it->second->Search(w.latents(q), per_window));
    }
  }
  if (!filtered) return found;
  // A selective filter (a small session, a rare label) can leave few or none
  // of the nearest windows overall. Then the windows it allows are searched
  // exactly instead, when there are few enough of them.
  std::size_t kept = 0, lists_n = 0;
  for (const auto& [space, lists] : found) {
    for (const std::vector<SpaceHit>& hits : lists) {
      ++lists_n;
      for (const SpaceHit& h : hits)
        kept += Allowed(rq, clip, cls.windows.take_ids[h.point]);
    }
  }
  if (kept >= lists_n * static_cast<std::size_t>(rq.neighbours_per_window) / 2)
    return found;
  std::vector<std::int64_t> points;
  for (const auto& [take, at] : cls.of_take) {
    if (points.size() > kMaxExactFilterWindows) break;
    if (Allowed(rq, clip, take))
      points.insert(points.end(), at.begin(), at.end());
  }
  if (points.empty() || points.size() > kMaxExactFilterWindows) return found;
  std::sort(points.begin(), points.end());
  for (auto& [space, lists] : found) {
    const SpaceIndex& index = *cls.indexes.at(space);
    for (std::size_t i = 0; i < w.searched.size(); ++i) {
      lists[i] =
          index.SearchAmong(w.latents(w.searched[i]), per_window, points);
    }
  }
  out->notes.push_back(
      "few of the nearest windows pass the filter: searched the " +
      std::to_string(points.size()) + " windows it allows exactly");
  return found;
}

// ---- 4. vote ----------------------------------------------------------------

std::vector<Candidate> QueryEngine::Impl::Vote(
    const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
    const std::map<Space, std::vector<std::vector<SpaceHit>>>& found) const {
  return VoteCandidates(rq, VoteInput(w, clip), Neighbours(rq, clip, w, found));
}

// The index's hits as stage 4 reads them: take, start, filter, window id.
NeighbourLists QueryEngine::Impl::Neighbours(
    const QueryRequest& rq, const Clip& clip, const ClipWindows& w,
    const std::map<Space, std::vector<std::vector<SpaceHit>>>& found) const {
  const LengthClass& cls = *Class(w.frames);
  NeighbourLists out;
  for (const auto& [space, lists] : found) {
    auto& to = out[space];
    for (const std::vector<SpaceHit>& hits : lists) {
      std::vector<QueryNeighbour> list;
      list.reserve(hits.size());
      for (const SpaceHit& h : hits) {
        const std::int64_t take = cls.windows.take_ids[h.point];
        list.push_back({take, cls.windows.start_frames[h.point], h.distance,
                        Allowed(rq, clip, take),
                        cls.windows.window_ids[h.point]});
      }
      to.push_back(std::move(list));
    }
  }
  return out;
}

std::vector<QueryCandidate> VoteCandidates(const QueryRequest& rq,
                                           const VoteClip& clip,
                                           const NeighbourLists& found) {
  std::vector<Candidate> out;
  const int want = rq.candidates > 0 ? rq.candidates : std::max(64, 6 * rq.k);
  // Part matching keeps up to this many places per take (periodic motion
  // matches every cycle; the ranking below picks among them).
  const int places = rq.match == MatchMode::kWhole ? 1 : 3;
  const int apart = std::max(1, clip.clip_frames / 2);
  for (const auto& [space, lists] : found) {
    struct Vote {
      int offset, window;
      float similarity;
    };
    std::unordered_map<std::int64_t, std::vector<Vote>> by_take;
    for (std::size_t q = 0; q < lists.size(); ++q) {
      const std::vector<QueryNeighbour>& hits = lists[q];
      if (hits.empty()) continue;
      const float ref = hits.back().distance * 1.0001f + 1e-12f;
      for (const QueryNeighbour& h : hits) {
        if (!h.allowed) continue;
        by_take[h.take].push_back({h.start - clip.starts[clip.searched[q]],
                                   static_cast<int>(q),
                                   std::max(0.0f, 1 - h.distance / ref)});
      }
    }
    // Per take: places seeded by the strongest votes at least half a clip
    // apart; each place scores the mean over searched windows of the best
    // vote each gave within half a clip of it.
    struct Place {
      int offset;
      std::vector<float> best;
      double score = 0;
    };
    std::vector<std::pair<double, std::vector<Candidate>>> takes;
    for (auto& [take, votes] : by_take) {
      std::sort(votes.begin(), votes.end(), [](const Vote& a, const Vote& b) {
        return a.similarity > b.similarity;
      });
      std::vector<Place> found_places;
      for (const Vote& v : votes) {
        Place* near = nullptr;
        for (Place& p : found_places) {
          if (std::abs(p.offset - v.offset) <= apart) near = &p;
        }
        if (near == nullptr) {
          if (static_cast<int>(found_places.size()) >= places) continue;
          found_places.push_back(
              {v.offset, std::vector<float>(lists.size(), 0.0f)});
          near = &found_places.back();
        }
        near->best[v.window] = std::max(near->best[v.window], v.similarity);
      }
      std::vector<Candidate> cs;
      double top = 0;
      for (Place& p : found_places) {
        Candidate c;
        c.take = take;
        c.space = space;
        for (float b : p.best) c.votes += b;
        c.votes /= static_cast<double>(lists.size());
        c.offset = p.offset;
        top = std::max(top, c.votes);
        cs.push_back(c);
      }
      takes.push_back({top, std::move(cs)});
    }
    // The `want` takes with the strongest place, all their places.
    std::sort(takes.begin(), takes.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first
                                : a.second.front().take < b.second.front().take;
    });
    if (static_cast<int>(takes.size()) > want) takes.resize(want);
    for (auto& [score, cs] : takes) out.insert(out.end(), cs.begin(), cs.end());
  }
  return out;
}

// ---- 5. align ---------------------------------------------------------------

void QueryEngine::Impl::Align(const QueryRequest& rq, const Clip& clip,
                              const ClipWindows& w,
                              std::vector<Candidate>* candidates) const {
  const LengthClass& cls = *Class(w.frames);
  const int n = static_cast<int>(w.starts.size());
  const int clip_frames = clip.prepared.num_frames;
  // Per space, each query window's distances to stored windows, prepared
  // once for every candidate.
  std::map<Space, std::vector<std::unique_ptr<SpaceIndex::Distances>>> from;
  for (Candidate& c : *candidates) {
    auto& dq = from[c.space];
    if (dq.empty()) {
      const SpaceIndex& index = *cls.indexes.at(c.space);
      for (int i = 0; i < n; ++i)
        dq.push_back(index.DistancesFrom(w.latents(i)));
    }
    const std::vector<std::int64_t>& all = cls.of_take.at(c.take);
    const int take_frames = TakeFrames(c.take);
    // Part matching looks at the stretch of the take around where the votes
    // put the clip, with as much again on each side; whole matching at all.
    std::vector<std::int64_t> seq;
    if (rq.match == MatchMode::kWhole) {
      seq = all;
    } else {
      const int slack = std::max(clip_frames / 2, 4 * w.stride);
      for (std::int64_t p : all) {
        const int s = cls.windows.start_frames[p];
        if (s >= c.offset - slack && s <= c.offset + clip_frames + slack)
          seq.push_back(p);
      }
      if (seq.empty()) seq = all;
    }
    c.vote_offset = c.offset;
    const Alignment a =
        AlignSequences(n, static_cast<int>(seq.size()), rq.match,
                       [&](int i, int j) { return (*dq[i])(seq[j]); });
    c.cost = a.cost;
    if (rq.match == MatchMode::kWhole || a.query_longer) {
      c.offset = 0;
      c.begin = 0;
      c.end = take_frames;
    } else {
      // The clip's first window sits on the path's first take window.
      c.offset = cls.windows.start_frames[seq[a.begin]];
      c.begin = c.offset;
      c.end = std::min(take_frames, c.offset + clip_frames);
    }
  }
  SortAligned(candidates);
}

void SortAligned(std::vector<QueryCandidate>* candidates) {
  std::sort(candidates->begin(), candidates->end(),
            [](const Candidate& a, const Candidate& b) {
              if (a.cost != b.cost) return a.cost < b.cost;
              return a.take != b.take ? a.take < b.take : a.space < b.space;
            });
}

// ---- 6. refine
// ----------------------------------------------------------------

Status QueryEngine::Impl::Refine(const QueryRequest& rq, const Clip& clip,
                                 const ClipWindows& w,
                                 std::vector<Candidate>* candidates) const {
  const RefinePlan plan = PlanRefine(rq, static_cast<int>(w.starts.size()),
                                     clip.prepared.num_frames, *candidates);
  if (rq.refine && rq.match == MatchMode::kWhole) {
    if (Status s = PlaceWhole(clip, plan.count, candidates); !s.ok()) return s;
  } else if (rq.refine) {
    for (int ci = 0; ci < plan.count; ++ci) {
      Status s = PlaceCandidate(clip, w, plan, &(*candidates)[ci]);
      if (!s.ok()) return s;
    }
  }
  RankRefined(rq, plan, candidates);
  return Status::Ok();
}

// Stage 6 for one planned candidate (part matching): the clip placed
// against the take's motion near the alignment's offset and the votes'.
Status QueryEngine::Impl::PlaceCandidate(const Clip& clip, const ClipWindows& w,
                                         const RefinePlan& plan,
                                         Candidate* c) const {
  const int q_frames = clip.prepared.num_frames;
  const int refine_radius_frames =
      static_cast<int>(std::lround(2.0 * model->config().window.fps));
  const int short_clip_frames = refine_radius_frames;       // 2 s
  const int whole_take_frames = 30 * refine_radius_frames;  // 1 minute
  Result<std::shared_ptr<const PreparedTake>> take = Prepared(c->take);
  if (!take.ok()) return take.status();
  const int take_frames = (*take)->num_frames;
  // Offsets place the clip's frame 0 on the take. A take shorter than the
  // clip is compared whole against the part of the clip it covers
  // (negative offsets).
  const bool contained = take_frames >= q_frames;
  const int n = std::min(q_frames, take_frames);
  const int first = contained ? 0 : take_frames - q_frames;
  const int last = contained ? take_frames - q_frames : 0;
  // The alignment can sit a cycle of periodic motion (a walk) off the
  // true place, or more: search 2 s (or half the clip) either side of it
  // and of where the votes put the clip.
  const int radius = std::max({w.stride, refine_radius_frames, q_frames / 2});
  std::vector<std::pair<int, int>> ranges;  // [lo, hi], within [first, last]
  for (int at : {c->offset, c->vote_offset}) {
    const int lo = std::clamp(at - radius, first, last);
    const int hi = std::clamp(at + radius, first, last);
    if (!ranges.empty() && lo <= ranges[0].second && hi >= ranges[0].first) {
      ranges[0] = {std::min(lo, ranges[0].first),
                   std::max(hi, ranges[0].second)};
    } else {
      ranges.push_back({lo, hi});
    }
  }
  std::vector<std::vector<std::pair<int, int>>> searches = {ranges};
  // A clip of 2 s or less has few windows to place it by, and its place
  // in its own take can lie further off than that (bandai1, codes space:
  // 5 of 200 cuts came back on their take, 0.2-4.4 s off): it is also
  // placed over the whole take, with seeds of its own, in the best
  // aligned takes (and those tied with the last of them: two codes of a
  // 0.5 s window tie many takes) and in every take of at most a minute.
  if (q_frames <= short_clip_frames &&
      (c->cost <= plan.whole_cost_bound || take_frames <= whole_take_frames)) {
    searches.push_back({{first, last}});
  }
  const auto dist = [&](int o, int step, double bound) {
    return PoseDistance(clip.prepared, std::max(0, -o), **take, std::max(0, o),
                        n, step, feature_weight, bound);
  };
  // Coarse every 3 frames on every 4th frame, then every frame near the
  // three best coarse offsets of each search (on every 2nd frame):
  // periodic motion (a walk) has near-equal minima a cycle apart.
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<int> seeds;
  for (const auto& search_ranges : searches) {
    std::vector<std::pair<double, int>> coarse;
    for (const auto& [lo, hi] : search_ranges)
      for (int o = lo; o <= hi; o += 3) coarse.push_back({dist(o, 4, inf), o});
    const std::size_t top = std::min<std::size_t>(3, coarse.size());
    std::partial_sort(coarse.begin(), coarse.begin() + top, coarse.end());
    for (std::size_t i = 0; i < top; ++i) seeds.push_back(coarse[i].second);
  }
  int best = c->offset;
  double best_d = inf;
  for (int s : seeds) {
    for (int o = std::max(first, s - 2); o <= std::min(last, s + 2); ++o) {
      const double d = dist(o, 2, best_d);
      if (d < best_d) best_d = d, best = o;
    }
  }
  c->offset = best;
  c->motion_distance = std::sqrt(dist(best, 1, inf));
  c->begin = std::max(0, best);
  c->end = std::min(take_frames, best + q_frames);
  return Status::Ok();
}

// ---- 6. refine (the pure choices) ------------------------------------------

namespace {

// Candidates re-ranked by whole matching: those of the first
// kWholeRefineTakes distinct takes in alignment order.
int WholeRefineCount(const std::vector<QueryCandidate>& aligned) {
  std::set<std::int64_t> takes;  // a take in both spaces: once
  int count = 0;
  for (; count < static_cast<int>(aligned.size()); ++count) {
    const std::int64_t take = aligned[count].take;
    if (!takes.count(take)) {
      if (static_cast<int>(takes.size()) == kWholeRefineTakes) break;
      takes.insert(take);
    }
  }
  return count;
}

// The rest follow in alignment order, each counted at the largest frame
// distance measured: never below a re-ranked take (its cost is no lower,
// nor its frame distance), so the one figure keeps the order.
void RankWhole(int count, std::vector<QueryCandidate>* candidates) {
  double worst = 0;
  for (int i = 0; i < count; ++i)
    worst = std::max(worst, (*candidates)[i].frame_distance);
  for (int i = 0; i < static_cast<int>(candidates->size()); ++i) {
    Candidate& c = (*candidates)[i];
    c.match = c.cost * (i < count ? c.frame_distance : worst);
    c.match_by = "aligned x frames";
  }
  SortByMatch(candidates->begin(), candidates->end());
}

}  // namespace

RefinePlan PlanRefine(const QueryRequest& rq, int query_windows,
                      int clip_frames,
                      const std::vector<QueryCandidate>& aligned) {
  RefinePlan plan;
  if (!rq.refine) return plan;
  if (rq.match == MatchMode::kWhole) {
    plan.count = WholeRefineCount(aligned);
    return plan;
  }
  const int q_frames = clip_frames;
  // A short clip is cheap to place and ambiguous (standing still looks the
  // same in every take): more candidates are placed, up to 64 for 1 s.
  // A clip of a window or two is ranked by its placement (below); in the
  // codes space their alignment ties many takes, so more are placed.
  plan.by_motion = query_windows <= kRankByPlacementWindows;
  const bool codes = std::find(rq.spaces.begin(), rq.spaces.end(),
                               Space::kCodes) != rq.spaces.end();
  plan.count = std::min<int>(
      static_cast<int>(aligned.size()),
      std::max({16, 2 * rq.k, std::min(64, 16 * 120 / std::max(1, q_frames)),
                plan.by_motion && codes ? kPlacedCodesCandidates : 0}));
  // Candidates are in alignment order: the best kWholeTakeRefineCandidates
  // and those tied with the last of them cost at most this.
  if (plan.count > kWholeTakeRefineCandidates)
    plan.whole_cost_bound = aligned[kWholeTakeRefineCandidates - 1].cost;
  return plan;
}

void RankRefined(const QueryRequest& rq, const RefinePlan& plan,
                 std::vector<QueryCandidate>* candidates) {
  if (!rq.refine) {
    for (Candidate& c : *candidates) c.match = c.cost;  // in Align's order
    return;
  }
  if (rq.match == MatchMode::kWhole) return RankWhole(plan.count, candidates);
  const bool by_motion = plan.by_motion;
  // A place where the clip is the take's own motion (a cut of it, or a
  // copy) ranks first, nearest first; everything else by its alignment.
  // A clip of one or two windows is ranked by its placed distance, not by
  // the alignment of so few windows (which only chose the candidates):
  // bandai2's held-out takes by their middle 2 s, P@1 0.933 -> 0.967,
  // P@10 0.711 -> 0.752 (latent). One figure orders them all: the placed
  // distance (below kDuplicateDistance for the clip's own motion), or the
  // alignment's cost floored at kDuplicateDistance; a clip of few windows
  // ranks its unplaced candidates last (no figure: they are not hits).
  // Ties of the alignment (clips of few windows in the codes space) go to
  // the nearer placed distance.
  const double inf = std::numeric_limits<double>::infinity();
  for (Candidate& c : *candidates) {
    const bool placed = c.motion_distance >= 0;
    if (placed && (by_motion || c.motion_distance < kDuplicateDistance)) {
      c.match = c.motion_distance;
      c.match_by = "placed";
    } else {
      c.match = by_motion ? inf : std::max(c.cost, kDuplicateDistance);
      c.match_by = "aligned";
    }
  }
  std::stable_sort(candidates->begin(), candidates->end(),
                   [](const Candidate& a, const Candidate& b) {
                     if (a.match != b.match) return a.match < b.match;
                     const double ma = a.motion_distance < 0
                                           ? std::numeric_limits<double>::max()
                                           : a.motion_distance;
                     const double mb = b.motion_distance < 0
                                           ? std::numeric_limits<double>::max()
                                           : b.motion_distance;
                     return ma < mb;
                   });
}

// Whole matching: the kWholeRefineTakes best-aligned takes are re-ranked by
// their alignment cost times the FrameDtw of the clip's frames against the
// whole take's: both must agree (a product, so neither's scale matters).
// Measured (retrieval_bench --only whole, all of bandai2, 300 queries, shipped
// 24-epoch model): latent P@1 0.987 -> 0.997, mAP@10 0.968 -> 0.971; by the
// frames alone 1.000 there but bandai1's whole takes P@1 0.776 -> 0.685 (the
// product: 0.806). This places the first `count` (PlanRefine).
Status QueryEngine::Impl::PlaceWhole(const Clip& clip, int count,
                                     std::vector<Candidate>* candidates) const {
  const PreparedTake& q = clip.prepared;
  const FrameTrack clip_track = MakeFrameTrack(q, 0, q.num_frames);
  std::map<std::int64_t, double> by_take;  // a take in both spaces: once
  for (int i = 0; i < count && i < static_cast<int>(candidates->size()); ++i) {
    Candidate& c = (*candidates)[i];
    auto it = by_take.find(c.take);
    if (it == by_take.end()) {
      Result<std::shared_ptr<const FrameTrack>> track = Track(c.take);
      if (!track.ok()) return track.status();
      it =
          by_take
              .emplace(c.take, FrameDtw(clip_track, **track, MatchMode::kWhole))
              .first;
    }
    c.frame_distance = it->second;
  }
  return Status::Ok();
}

// ---- 7. suppress
// --------------------------------------------------------------

void QueryEngine::Impl::Suppress(const QueryRequest& rq, const Clip&,
                                 const std::vector<Candidate>& candidates,
                                 QueryResult* out) const {
  SuppressOverlaps(rq, model->config().window.fps, candidates, takes, out);
}

void SuppressOverlaps(const QueryRequest& rq, double fps,
                      const std::vector<QueryCandidate>& candidates,
                      const std::map<std::int64_t, TakeInfo>& takes,
                      QueryResult* out) {
  struct Kept {
    std::int64_t take;
    int begin, end;  // model frames
  };
  std::vector<Kept> kept;
  for (const Candidate& c : candidates) {
    if (static_cast<int>(out->hits.size()) >= rq.k) break;
    if (!std::isfinite(c.cost) || !std::isfinite(c.match)) continue;
    bool overlaps = false;
    for (const Kept& k : kept) {
      if (k.take != c.take) continue;
      const int inter = std::min(c.end, k.end) - std::max(c.begin, k.begin);
      if (inter * 2 > std::min(c.end - c.begin, k.end - k.begin))
        overlaps = true;
    }
    if (overlaps) continue;
    kept.push_back({c.take, c.begin, c.end});
    const TakeInfo& info = takes.at(c.take);
    QueryHit h;
    h.rank = static_cast<int>(out->hits.size()) + 1;
    h.take_id = c.take;
    h.session = info.session;
    h.take = info.name;
    h.start_s = c.begin / fps;
    h.end_s = c.end / fps;
    h.start_frame = static_cast<int>(std::lround(h.start_s * info.fps));
    h.end_frame = std::min(info.num_frames,
                           static_cast<int>(std::lround(h.end_s * info.fps)));
    h.match = c.match;
    h.match_by = c.match_by;
    h.distance = c.cost;
    h.score = c.votes;
    h.motion_distance = c.motion_distance;
    h.frame_distance = c.frame_distance;
    h.space = search::SpaceName(c.space);
    out->hits.push_back(std::move(h));
  }
}

// ---- 8. export
// ----------------------------------------------------------------

Status QueryEngine::Impl::Export(const QueryRequest& rq,
                                 QueryResult* out) const {
  if (rq.export_dir.empty()) return Status::Ok();
  std::error_code ec;
  std::filesystem::create_directories(rq.export_dir, ec);
  if (ec) return IoError(rq.export_dir + ": " + ec.message());
  for (QueryHit& h : out->hits) {
    Result<Motion> mo = [&] {
      std::lock_guard<std::mutex> db(library_mutex);
      return library->LoadMotion(Source(h.take_id));
    }();
    if (!mo.ok()) return mo.status();
    Result<Motion> seg = TrimFrames(*mo, h.start_frame, h.end_frame);
    if (!seg.ok()) return seg.status();
    const bool glb = rq.export_format == ExportFormat::kGlb;
    std::optional<Result<SkeletonMapping>> map;
    if (rq.export_canonical || glb || rq.export_onto != nullptr) {
      std::lock_guard<std::mutex> db(library_mutex);
      map = library->TakeMapping(Source(h.take_id), *mo);
    }
    if (rq.export_onto != nullptr) {
      if (!map->ok()) return map->status();
      Result<RetargetRig> from = MakeRetargetRig(mo->skeleton, **map);
      if (!from.ok()) return from.status();
      seg = Retarget(*seg, *from, *rq.export_onto);
      if (!seg.ok()) return seg.status();
    } else if (rq.export_canonical) {
      if (!map->ok()) return map->status();
      seg = CanonicalMotion(*seg, **map);
      if (!seg.ok()) return seg.status();
    }
    char name[32];
    std::snprintf(name, sizeof name, "%02d_", h.rank);
    h.exported = rq.export_dir + "/" + name + FileSafe(h.session) + "_" +
                 FileSafe(h.take) + ExportExtension(rq.export_format);
    if (glb) {
      // Units and up from the whole take's mapping; a take that does not
      // map (not a humanoid) has them guessed from its motion.
      // Onto a character: its units and up axis.
      GltfWriteOptions o =
          rq.export_canonical ? GltfOptionsForCanonicalBody()
          : rq.export_onto != nullptr
              ? GltfOptionsForMotion(*seg, &rq.export_onto->mapping)
              : GltfOptionsForMotion(*mo, map->ok() ? &**map : nullptr);
      o.name = h.take;
      o.extras = {{"take", h.take},
                  {"session", h.session},
                  {"skeleton", rq.export_canonical         ? "canonical"
                               : rq.export_onto != nullptr ? "character"
                                                           : "take"}};
      if (Status s = WriteGlbFile(*seg, h.exported, o); !s.ok()) return s;
    } else if (Status s = WriteBvhFile(*seg, h.exported); !s.ok()) {
      return s;
    }
  }
  return Status::Ok();
}

// ---- far: is anything close? -----------------------------------------------

namespace {

// The kind of clip a threshold holds for: the best hit's figure, space and
// window length, and the match mode.
std::string FarKey(MatchMode mode, const std::string& figure, Space space,
                   int frames) {
  return std::string(mode == MatchMode::kWhole ? "whole" : "part") + "/" +
         figure + "/" + search::SpaceName(space) + "/" +
         std::to_string(frames) + "f";
}

}  // namespace

std::string FarKindKey(const FarKind& kind) {
  return FarKey(kind.mode, kind.figure, kind.space, kind.frames);
}

Result<FarKind> ParseFarKindKey(std::string_view key) {
  const auto bad = [&] {
    std::string shown(key.substr(0, 80));
    shown.insert(0, 1, '\'');
    shown +=
        "' is not a far calibration kind (part|whole/FIGURE/latent|codes/Nf)";
    return InvalidArgument(shown);
  };
  std::vector<std::string> parts;
  std::size_t at = 0;
  while (parts.size() < 5) {
    const std::size_t slash = key.find('/', at);
    parts.emplace_back(key.substr(at, slash - at));
    if (slash == std::string_view::npos) break;
    at = slash + 1;
  }
  if (parts.size() != 4 || (parts[0] != "part" && parts[0] != "whole"))
    return bad();
  FarKind kind;
  kind.mode = parts[0] == "whole" ? MatchMode::kWhole : MatchMode::kPart;
  kind.figure = parts[1];
  Result<Space> space = search::ParseSpace(parts[2]);
  if (!space.ok()) return bad();
  kind.space = *space;
  const std::string& f = parts[3];
  if (f.size() < 2 || f.size() > 6 || f.back() != 'f') return bad();
  kind.frames = 0;
  for (std::size_t i = 0; i + 1 < f.size(); ++i) {
    if (f[i] < '0' || f[i] > '9') return bad();
    kind.frames = kind.frames * 10 + (f[i] - '0');
  }
  if (kind.frames < 1 || FarKindKey(kind) != key) return bad();
  return kind;
}

std::vector<std::size_t> FarSampleIndices(std::size_t eligible) {
  const std::size_t count = std::min<std::size_t>(kFarSamples, eligible);
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < count; ++i) {
    out.push_back(count == 1 ? 0
                             : static_cast<std::size_t>(
                                   std::lround(static_cast<double>(i) *
                                               (eligible - 1) / (count - 1))));
  }
  return out;
}

bool FarSampleCounts(const QueryResult& r, const FarKind& kind, double fps) {
  return !r.hits.empty() && r.hits.front().match_by == kind.figure &&
         std::lround(r.window_seconds * fps) == kind.frames;
}

FarThreshold FarThresholdOf(const std::vector<double>& best) {
  FarThreshold f;
  f.samples = static_cast<int>(best.size());
  if (f.samples >= kFarMinSamples)
    f.value = NearestRankPercentile(best, kFarPercentile);
  return f;
}

void JudgeFar(MatchMode mode, const FarThreshold& t, QueryResult* result) {
  if (t.samples < kFarMinSamples || result->hits.empty()) return;
  const QueryHit& h = result->hits.front();
  QueryResult::Far f;
  f.far = h.match > t.value;
  f.threshold = t.value;
  f.percentile = kFarPercentile;
  f.samples = t.samples;
  char what[160];
  std::snprintf(what, sizeof what, "%s, %s, %s, %.2g s windows",
                mode == MatchMode::kWhole ? "whole takes" : "cuts",
                h.match_by.c_str(), h.space.c_str(), result->window_seconds);
  f.calibration = what;
  result->far = f;
}

// Library takes of the kind, each as the kind of clip the key names with
// its own take left out, in take order.
std::vector<FarSample> QueryEngine::Impl::FarEligible(
    const FarKind& kind) const {
  const int frames = kind.frames;
  const LengthClass* cls = Class(frames);
  if (cls == nullptr) return {};
  // Clips of 1 window (placed), of 3 or more (aligned), or whole takes:
  // the take's own window length class is this one.
  const bool whole = kind.mode == MatchMode::kWhole;
  int cut = kind.figure == "placed" ? frames : frames + 3 * cls->stride;
  for (int l : lengths)  // below the next longer windows
    if (l > frames) cut = std::min(cut, l - 3);
  std::vector<std::int64_t> eligible;
  for (const auto& [take, at] : cls->of_take) {
    if (alias_of.count(take)) continue;
    const int n = TakeFrames(take);
    if (whole) {
      const auto fits = std::find_if(lengths.begin(), lengths.end(),
                                     [n](int l) { return l <= n; });
      if (fits != lengths.end() && *fits == frames) eligible.push_back(take);
    } else if (n >= cut + 2) {
      eligible.push_back(take);
    }
  }
  std::sort(eligible.begin(), eligible.end());
  const double fps = model->config().window.fps;
  std::vector<FarSample> out;
  for (std::int64_t take : eligible) {
    FarSample sample;
    sample.take = take;
    QueryRequest& rq = sample.request;
    rq.take = std::to_string(take);
    rq.exclude_take = true;
    rq.spaces = {kind.space};
    rq.match = kind.mode;
    rq.refine = kind.figure != "aligned";
    rq.check_far = false;
    if (!whole) {
      // The middle of the take, a frame over the cut so that rounding at
      // the model's rate keeps its window length.
      const double len_s = (cut + 1) / fps;
      const double dur_s = takes.at(take).duration_s();
      rq.start = ClipTime{std::max(0.0, (dur_s - len_s) / 2), false};
      rq.end = ClipTime{std::min(dur_s, rq.start->value + len_s), false};
    }
    out.push_back(std::move(sample));
  }
  return out;
}

// The eligible takes spread evenly (kFarSamples at most), their best
// matches' kFarPercentile-th percentile. A clip whose best hit comes out of
// another kind (figure or window length) is not counted.
Result<FarThreshold> QueryEngine::Impl::Calibrate(const FarKind& kind) const {
  const std::vector<FarSample> eligible = FarEligible(kind);
  const double fps = model->config().window.fps;
  std::vector<double> best;
  for (std::size_t i : FarSampleIndices(eligible.size())) {
    Result<QueryResult> r = Execute(eligible[i].request, /*keep_clip=*/false);
    // Not ok or no hits: e.g. a single-take library.
    if (r.ok() && FarSampleCounts(*r, kind, fps))
      best.push_back(r->hits.front().match);
  }
  return FarThresholdOf(best);
}

Status QueryEngine::Impl::FarCheck(const QueryRequest& rq,
                                   QueryResult* out) const {
  if (out->hits.empty()) return Status::Ok();
  const QueryHit& h = out->hits.front();
  Result<Space> space = search::ParseSpace(h.space);
  if (!space.ok()) return space.status();
  const double fps = model->config().window.fps;
  const int frames = static_cast<int>(std::lround(out->window_seconds * fps));
  const std::string key = FarKey(rq.match, h.match_by, *space, frames);
  FarThreshold t;
  {
    std::lock_guard<std::mutex> lock(far_mutex);
    auto it = far.find(key);
    if (it == far.end()) {
      Result<FarThreshold> c =
          Calibrate(FarKind{rq.match, h.match_by, *space, frames});
      if (!c.ok()) return c.status();
      ++far_on_query;
      out->timings.far_calibrated = true;
      it = far.emplace(key, *c).first;
      if (!far_file.empty()) {
        if (Status s = SaveFarThresholds(far_file, model_id, windows_hash,
                                         kFarPercentile, far);
            !s.ok()) {
          out->notes.push_back("the far threshold is not saved: " +
                               s.message());
        }
      }
    }
    t = it->second;
  }
  JudgeFar(rq.match, t, out);
  return Status::Ok();
}

int QueryEngine::WarmTakeCache() const {
  // The takes the indexes hold (a take with no windows is never a hit);
  // one that cannot be prepared is left to the query that meets it.
  std::set<std::int64_t> indexed;
  for (const LengthClass& c : impl_->classes)
    for (const auto& [take, at] : c.of_take)
      if (impl_->alias_of.count(take) == 0) indexed.insert(take);
  int n = 0;
  for (std::int64_t take : indexed) {
    if (n == static_cast<int>(kCachedTakes)) break;
    if (impl_->Prepared(take).ok()) ++n;
  }
  return n;
}

int QueryEngine::far_calibrations_on_query() const {
  return impl_->far_on_query.load();
}

std::vector<FarKind> QueryEngine::FarKinds(
    const std::vector<MatchMode>& modes) const {
  std::vector<FarKind> out;
  for (const LengthClass& c : impl_->classes) {
    for (const auto& [space, index] : c.indexes) {
      for (const auto& [mode, figure] :
           {std::pair{MatchMode::kPart, "placed"},
            std::pair{MatchMode::kPart, "aligned"},
            std::pair{MatchMode::kWhole, "aligned x frames"}}) {
        if (std::find(modes.begin(), modes.end(), mode) != modes.end())
          out.push_back({mode, figure, space, c.frames});
      }
    }
  }
  return out;
}

std::vector<FarSample> QueryEngine::FarEligible(const FarKind& kind) const {
  return impl_->FarEligible(kind);
}

double QueryEngine::model_fps() const {
  return impl_->model->config().window.fps;
}

Result<int> QueryEngine::CalibrateFar(
    int threads, const std::vector<MatchMode>& modes) const {
  const Impl& m = *impl_;
  std::vector<FarKind> todo;
  {
    std::lock_guard<std::mutex> lock(m.far_mutex);
    for (FarKind& kind : FarKinds(modes))
      if (m.far.count(FarKindKey(kind)) == 0) todo.push_back(std::move(kind));
  }
  // Kinds in parallel (queries of one engine may run at once); each
  // stores its own result slot, merged under the lock at the end.
  std::vector<Result<FarThreshold>> got(todo.size(), FarThreshold{});
  std::atomic<std::size_t> next{0};
  const auto work = [&] {
    for (std::size_t i = next++; i < todo.size(); i = next++) {
      got[i] = m.Calibrate(todo[i]);
    }
  };
  const int n = std::clamp(threads > 0 ? threads : m.threads, 1,
                           std::max<int>(1, todo.size()));
  std::vector<std::thread> pool;
  for (int t = 1; t < n; ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
  std::lock_guard<std::mutex> lock(m.far_mutex);
  for (std::size_t i = 0; i < todo.size(); ++i) {
    if (!got[i].ok()) return got[i].status();
    m.far.emplace(FarKindKey(todo[i]), *got[i]);
  }
  if (!todo.empty() && !m.far_file.empty()) {
    if (Status s = SaveFarThresholds(m.far_file, m.model_id, m.windows_hash,
                                     kFarPercentile, m.far);
        !s.ok()) {
      return s;
    }
  }
  return static_cast<int>(todo.size());
}

namespace {

Status CheckRequest(const QueryRequest& rq) {
  if (rq.k < 1) return InvalidArgument("-k must be at least 1");
  if (rq.clip_path.empty() + rq.take.empty() + (rq.clip == nullptr) != 2) {
    return InvalidArgument("give one clip: a BVH file or --take NAME");
  }
  return Status::Ok();
}

}  // namespace

// ---- the rounds of an exact front -------------------------------------------

const TakeInfo* QueryEngine::ListedTake(std::int64_t id) const {
  const auto it = impl_->takes.find(id);
  return it == impl_->takes.end() ? nullptr : &it->second;
}

Result<QueryEngine::Impl::Encoded> QueryEngine::Impl::PrepareAndEncode(
    const QueryRequest& rq, QueryResult* out) const {
  if (Status s = CheckRequest(rq); !s.ok()) return s;
  Result<Clip> clip = PrepareClip(rq, out, /*keep_clip=*/true);
  if (!clip.ok()) return clip.status();
  Result<ClipWindows> w = EncodeClip(*clip, out);
  if (!w.ok()) return w.status();
  return Encoded{std::move(*clip), std::move(*w)};
}

Status QueryEngine::Impl::CheckCandidates(
    const ClipWindows& w, const std::vector<Candidate>& candidates) const {
  const LengthClass& cls = *Class(w.frames);
  for (const Candidate& c : candidates) {
    if (!cls.of_take.count(c.take) || !cls.indexes.count(c.space)) {
      return InvalidArgument("candidate take " + std::to_string(c.take) +
                             " has no " + search::SpaceName(c.space) +
                             " windows of " + std::to_string(w.frames) +
                             " frames here (not this shard's)");
    }
  }
  return Status::Ok();
}

Result<ShardNeighbours> QueryEngine::Neighbours(const QueryRequest& rq) const {
  const Impl& m = *impl_;
  ShardNeighbours out;
  Result<Impl::Encoded> e = m.PrepareAndEncode(rq, &out.info);
  if (!e.ok()) return e.status();
  auto found = m.Search(rq, e->clip, e->windows, &out.info);
  if (!found.ok()) return found.status();
  out.clip = VoteInput(e->windows, e->clip);
  out.window_frames = e->windows.frames;
  out.per_window = PerWindow(rq, e->windows);
  out.found = m.Neighbours(rq, e->clip, e->windows, *found);
  out.fps = m.model->config().window.fps;
  return out;
}

Result<std::vector<QueryCandidate>> QueryEngine::AlignCandidates(
    const QueryRequest& rq, std::vector<QueryCandidate> candidates) const {
  const Impl& m = *impl_;
  QueryResult info;
  Result<Impl::Encoded> e = m.PrepareAndEncode(rq, &info);
  if (!e.ok()) return e.status();
  if (Status s = m.CheckCandidates(e->windows, candidates); !s.ok()) return s;
  m.Align(rq, e->clip, e->windows, &candidates);
  return candidates;
}

Result<std::vector<QueryCandidate>> QueryEngine::PlaceCandidates(
    const QueryRequest& rq, const RefinePlan& plan,
    std::vector<QueryCandidate> candidates) const {
  const Impl& m = *impl_;
  QueryResult info;
  Result<Impl::Encoded> e = m.PrepareAndEncode(rq, &info);
  if (!e.ok()) return e.status();
  if (Status s = m.CheckCandidates(e->windows, candidates); !s.ok()) return s;
  if (rq.match == MatchMode::kWhole) {
    Status s =
        m.PlaceWhole(e->clip, static_cast<int>(candidates.size()), &candidates);
    if (!s.ok()) return s;
    return candidates;
  }
  for (Candidate& c : candidates) {
    if (Status s = m.PlaceCandidate(e->clip, e->windows, plan, &c); !s.ok())
      return s;
  }
  return candidates;
}

Result<QueryResult> QueryEngine::Run(const QueryRequest& rq) const {
  Result<QueryResult> out = impl_->Execute(rq);
  if (!out.ok() || !rq.check_far) return out;
  const auto t = Clock::now();
  if (Status s = impl_->FarCheck(rq, &*out); !s.ok()) return s;
  out->timings.far_ms = MsSince(t);
  out->timings.total_ms += out->timings.far_ms;
  return out;
}

Result<QueryResult> QueryEngine::Impl::Execute(const QueryRequest& rq,
                                               bool keep_clip) const {
  const Impl& m = *this;
  const auto t0 = Clock::now();
  QueryResult out;
  if (Status s = CheckRequest(rq); !s.ok()) return s;
  Result<Clip> clip = m.PrepareClip(rq, &out, keep_clip);
  if (!clip.ok()) return clip.status();
  out.timings.load_ms = MsSince(t0);

  auto t = Clock::now();
  Result<ClipWindows> windows = m.EncodeClip(*clip, &out);
  if (!windows.ok()) return windows.status();
  out.timings.encode_ms = MsSince(t);

  t = Clock::now();
  auto found = m.Search(rq, *clip, *windows, &out);
  if (!found.ok()) return found.status();
  out.timings.search_ms = MsSince(t);

  t = Clock::now();
  std::vector<Candidate> candidates = m.Vote(rq, *clip, *windows, *found);
  out.candidates = static_cast<int>(candidates.size());
  out.timings.vote_ms = MsSince(t);

  t = Clock::now();
  m.Align(rq, *clip, *windows, &candidates);
  out.timings.align_ms = MsSince(t);

  t = Clock::now();
  if (Status s = m.Refine(rq, *clip, *windows, &candidates); !s.ok()) return s;
  out.timings.refine_ms = MsSince(t);
  out.placed = static_cast<int>(
      std::count_if(candidates.begin(), candidates.end(), [](const auto& c) {
        return c.motion_distance >= 0 || c.frame_distance >= 0;
      }));

  m.Suppress(rq, *clip, candidates, &out);
  if (Status s = m.Export(rq, &out); !s.ok()) return s;
  out.timings.total_ms = MsSince(t0);
  return out;
}

}  // namespace mocapdb
