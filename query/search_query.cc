#include "query/search_query.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <unordered_map>

#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/rotations.h"
#include "indexer/encode.h"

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

int UpAxisIndex(const Eigen::Vector3d& up) {
  int axis = 0;
  up.cwiseAbs().maxCoeff(&axis);
  return axis;
}

// One neighbour's vote for an alignment of the query on a take.
struct Vote {
  int offset;  // library frame (model rate) where the query's frame 0 lands
  int window;  // query window
  float distance;
  float similarity;  // 0..1, relative to the window's own neighbour list
};

struct Alignment {
  std::int64_t take_id = 0;
  int offset = 0;
  double score = 0, distance = 0;
  double motion_distance = -1;
  Space space = Space::kLatent;
};

// Weighted mean squared difference of the raw features between the clip's
// frames [clip_start, clip_start + n) and the take's [take_start,
// take_start + n), each canonicalised at its first frame (as ExtractWindow
// does), on every `step`-th frame. The take's window is not materialised:
// only its root rotation and reference position depend on the window start.
// Returns infinity as soon as the mean must exceed `bound`.
class PoseMatcher {
 public:
  PoseMatcher(const PreparedTake& clip, const std::vector<float>& weight)
      : clip_(clip), weight_(weight) {}

  double Distance(int clip_start, const PreparedTake& take, int take_start,
                  int n, int step, double bound) {
    const FeatureLayout& L = take.layout;
    const int nj = L.num_joints, dim = L.dim(), pos = L.position_offset();
    const float* a = ClipFeatures(clip_start, n);
    const Eigen::Vector3d& up = L.up;
    const Eigen::Matrix3d undo_yaw =
        YawQuaternion(-take.reference_heading[take_start], up)
            .toRotationMatrix();
    const Eigen::Vector3d& p0 = take.reference_position[take_start];
    const Eigen::Vector3d ground = p0 - up * up.dot(p0);
    const int frames = (n + step - 1) / step;
    const double limit = bound * frames * dim;
    double sum = 0;
    for (int i = 0; i < n; i += step) {
      const int f = take_start + i;
      const float* row = a + static_cast<std::size_t>(i) * dim;
      const float* local = &take.local_6d[static_cast<std::size_t>(f) * nj * 6];
      float joints = 0;  // float, so the loop vectorises
      for (int c = 6; c < 6 * nj; ++c) {
        const float d = row[c] - local[c];
        joints += weight_[c] * d * d;
      }
      sum += joints;
      const Eigen::Matrix3d root =
          undo_yaw * take.root_rotation[f].toRotationMatrix();
      const Eigen::Vector3d p =
          undo_yaw * (take.reference_position[f] - ground);
      for (int k = 0; k < 3; ++k) {
        const double d0 = row[k] - root(k, 0), d1 = row[3 + k] - root(k, 1),
                     dp = row[pos + k] - p[k];
        sum += weight_[k] * d0 * d0 + weight_[3 + k] * d1 * d1 +
               weight_[pos + k] * dp * dp;
      }
      if (sum > limit) return std::numeric_limits<double>::infinity();
    }
    return sum / (static_cast<double>(frames) * dim);
  }

 private:
  // The clip's canonicalised features from clip_start (cached: most
  // candidates compare the clip from its first frame).
  const float* ClipFeatures(int clip_start, int n) {
    if (clip_start != cached_start_ || n != cached_n_) {
      cache_.resize(static_cast<std::size_t>(n) * clip_.layout.dim());
      ExtractWindow(clip_, clip_start, n, cache_.data());
      cached_start_ = clip_start;
      cached_n_ = n;
    }
    return cache_.data();
  }
  const PreparedTake& clip_;
  const std::vector<float>& weight_;
  std::vector<float> cache_;
  int cached_start_ = -1, cached_n_ = -1;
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

Result<Motion> MapByJointNames(const Motion& motion, const Skeleton& target) {
  std::vector<int> from(target.num_joints(), -1);
  std::string missing, reparented;
  for (int j = 0; j < target.num_joints(); ++j) {
    const Joint& tj = target.joints[j];
    from[j] = motion.skeleton.FindJoint(tj.name);
    if (from[j] < 0) {
      missing += (missing.empty() ? "" : ", ") + tj.name;
      continue;
    }
    const int p = motion.skeleton.joints[from[j]].parent;
    const std::string parent_name = p < 0 ? "" : motion.skeleton.joints[p].name;
    const std::string target_parent =
        tj.parent < 0 ? "" : target.joints[tj.parent].name;
    if (parent_name != target_parent) {
      reparented += (reparented.empty() ? "" : ", ") + tj.name;
    }
  }
  if (!missing.empty()) {
    return InvalidArgument("the clip lacks joints the model needs: " + missing);
  }
  if (!reparented.empty()) {
    return InvalidArgument(
        "the clip's hierarchy differs from the model's at: " + reparented);
  }
  Motion out;
  out.skeleton = target;
  out.fps = motion.fps;
  out.num_frames = motion.num_frames;
  const int nj = target.num_joints();
  out.rotations.resize(static_cast<std::size_t>(out.num_frames) * nj);
  out.translations.resize(out.rotations.size());
  for (int f = 0; f < out.num_frames; ++f) {
    for (int j = 0; j < nj; ++j) {
      out.rotation(f, j) = motion.rotation(f, from[j]);
      out.translations[out.index(f, j)] =
          j == 0 ? motion.translations[motion.index(f, from[0])]
                 : target.joints[j].offset;
    }
  }
  return out;
}

// A filter that leaves the nearest windows thin is searched exactly up to
// this many allowed windows: one distance each, so 50,000 latent windows
// are 25.6 M multiply-adds a query window.
constexpr std::size_t kMaxExactFilterWindows = 50000;

struct QueryEngine::Impl {
  std::unique_ptr<Library> library;
  std::unique_ptr<KeyframeModel> model;
  std::int64_t model_id = 0;
  ModelWindows windows;  // take ids and start frames (vectors freed)
  // Window positions of each take, for searching inside a filter.
  std::unordered_map<std::int64_t, std::vector<std::int64_t>> windows_of_take;
  std::map<std::int64_t, TakeInfo> takes;
  Skeleton model_skeleton;  // a library skeleton the model encodes
  std::map<Space, std::unique_ptr<SpaceIndex>> indexes;
  std::vector<std::string> notes;
  double open_ms = 0;
  int stride_frames = 1;
  int threads = 2;
  std::vector<float> feature_weight;  // 1 / std^2 per channel

  // One SQLite connection serves every thread that runs queries: calls on
  // it after Open hold this mutex (Run may be called concurrently).
  mutable std::mutex library_mutex;
  // Library takes at the model's rate, prepared for cutting windows; kept
  // across queries (a batch revisits the same takes).
  mutable std::mutex cache_mutex;
  mutable std::map<std::int64_t, std::shared_ptr<const PreparedTake>> prepared;
  Result<std::shared_ptr<const PreparedTake>> Prepared(
      std::int64_t take) const {
    std::lock_guard<std::mutex> lock(cache_mutex);
    if (auto it = prepared.find(take); it != prepared.end()) return it->second;
    Result<Motion> m = [&] {
      std::lock_guard<std::mutex> db(library_mutex);
      return library->LoadMotion(take);
    }();
    if (!m.ok()) return m.status();
    Result<Motion> r = Resample(*m, model->config().window.fps);
    if (!r.ok()) return r.status();
    if (prepared.size() >= 1024) prepared.clear();
    auto p =
        std::make_shared<const PreparedTake>(PrepareTake(*r, model->layout()));
    prepared[take] = p;
    return p;
  }
};

QueryEngine::QueryEngine(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
QueryEngine::~QueryEngine() = default;
const std::vector<std::string>& QueryEngine::notes() const {
  return impl_->notes;
}
double QueryEngine::open_ms() const { return impl_->open_ms; }
std::int64_t QueryEngine::model_id() const { return impl_->model_id; }
const Library& QueryEngine::library() const { return *impl_->library; }
const KeyframeModel& QueryEngine::model() const { return *impl_->model; }
const ModelWindows& QueryEngine::windows() const { return impl_->windows; }
const SpaceIndex* QueryEngine::index(Space space) const {
  auto it = impl_->indexes.find(space);
  return it == impl_->indexes.end() ? nullptr : it->second.get();
}

Result<std::unique_ptr<QueryEngine>> QueryEngine::Open(
    const std::string& path, const QueryEngineOptions& o) {
  const auto t0 = Clock::now();
  auto impl = std::make_unique<Impl>();
  impl->threads = o.threads;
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
                      ": the library has no active model to search with; "
                      "train one with 'mocapdb train --db " +
                      path + " --activate' or pass --model ID");
    }
    impl->model_id = **active;
  }
  Result<std::unique_ptr<KeyframeModel>> model =
      LoadLibraryModel(*impl->library, impl->model_id);
  if (!model.ok()) return model.status();
  impl->model = std::move(*model);
  SetModelThreads(o.threads);
  if (o.windows_override != nullptr) {
    impl->windows = *o.windows_override;
  } else {
    Result<ModelWindows> w = impl->library->LoadModelWindows(impl->model_id);
    if (!w.ok()) return w.status();
    impl->windows = std::move(*w);
  }
  if (impl->windows.size() == 0) {
    return NotFound(path + ": model " + std::to_string(impl->model_id) +
                    " has encoded no windows; run 'mocapdb reindex --db " +
                    path + "'");
  }
  Result<std::vector<TakeInfo>> takes = impl->library->ListTakes();
  if (!takes.ok()) return takes.status();
  for (TakeInfo& t : *takes) impl->takes.emplace(t.id, std::move(t));
  const auto first = impl->takes.find(impl->windows.take_ids[0]);
  if (first == impl->takes.end()) {
    return Status(StatusCode::kCorrupt, path + ": windows of a missing take");
  }
  Result<Skeleton> sk = impl->library->LoadSkeleton(first->second.skeleton_id);
  if (!sk.ok()) return sk.status();
  impl->model_skeleton = std::move(*sk);
  impl->stride_frames = std::max(
      1, static_cast<int>(std::lround(kDefaultLibraryStrideS *
                                      impl->model->config().window.fps)));

  {
    const FeatureStats stats = impl->model->normalisation();
    for (float sd : stats.std) impl->feature_weight.push_back(1.0f / (sd * sd));
  }
  search::IndexOptions io = o.index;
  io.threads = o.threads;
  if (o.windows_override != nullptr) io.write = false;
  const std::vector<float> codebook = impl->model->Codebook();
  for (Space space : o.spaces) {
    if (space == Space::kCodes && codebook.empty()) continue;  // AE model
    Result<std::unique_ptr<SpaceIndex>> index = search::OpenSpaceIndex(
        path, impl->model_id, space, impl->windows, codebook, io, &impl->notes);
    if (!index.ok()) return index.status();
    impl->indexes[space] = std::move(*index);
  }
  for (std::size_t i = 0; i < impl->windows.size(); ++i) {
    impl->windows_of_take[impl->windows.take_ids[i]].push_back(
        static_cast<std::int64_t>(i));
  }
  // The indexes hold their own copies; keep only where each window is.
  impl->windows.latents = {};
  impl->windows.codes = {};
  impl->open_ms = MsSince(t0);
  return std::unique_ptr<QueryEngine>(new QueryEngine(std::move(impl)));
}

Result<QueryResult> QueryEngine::Run(const QueryRequest& rq) const {
  const Impl& m = *impl_;
  const auto t0 = Clock::now();
  QueryResult out;
  if (rq.k < 1) return InvalidArgument("-k must be at least 1");
  if (rq.clip_path.empty() + rq.take.empty() + (rq.clip == nullptr) != 2) {
    return InvalidArgument("give one clip: a BVH file or --take NAME");
  }
  // ---- load the clip ------------------------------------------------------
  Motion clip;
  std::optional<std::int64_t> own_take;
  std::string clip_name;
  if (rq.clip != nullptr) {
    clip = *rq.clip;
    clip_name = "the clip";
  } else if (!rq.take.empty()) {
    std::lock_guard<std::mutex> db(m.library_mutex);
    Result<TakeInfo> t = m.library->FindTake(rq.take);
    if (!t.ok()) return t.status();
    Result<Motion> mo = m.library->LoadMotion(t->id);
    if (!mo.ok()) return mo.status();
    clip = std::move(*mo);
    own_take = t->id;
    clip_name = t->session + "/" + t->name;
  } else {
    Result<std::string> bytes = ReadFileToString(rq.clip_path);
    if (!bytes.ok()) return bytes.status();
    Result<Motion> mo = ParseBvh(*bytes, rq.clip_path);
    if (!mo.ok()) return mo.status();
    clip = std::move(*mo);
    clip_name = rq.clip_path;
    if (rq.exclude_take) {
      const std::string hash = ContentHash(*bytes);
      for (const auto& [id, info] : m.takes) {
        if (info.content_hash == hash) own_take = id;
      }
    }
  }
  const double duration = clip.num_frames / clip.fps;
  const double start_s = rq.start ? rq.start->Seconds(clip.fps) : 0;
  const double end_s = rq.end ? rq.end->Seconds(clip.fps) : duration;
  if (start_s >= end_s || end_s > duration + 0.5 / clip.fps) {
    char msg[200];
    std::snprintf(msg, sizeof msg,
                  "--start %.3f s / --end %.3f s do not lie within the clip "
                  "(0 to %.3f s)",
                  start_s, end_s, duration);
    return InvalidArgument(clip_name + ": " + msg);
  }
  if (start_s > 0 || end_s < duration) {
    Result<Motion> trimmed =
        TrimFrames(clip, static_cast<int>(std::lround(start_s * clip.fps)),
                   std::min(clip.num_frames,
                            static_cast<int>(std::lround(end_s * clip.fps))));
    if (!trimmed.ok()) return trimmed.status();
    clip = std::move(*trimmed);
  }
  out.clip_seconds = clip.num_frames / clip.fps;
  if (out.clip_seconds < 1 - 1e-9) {
    char msg[160];
    std::snprintf(msg, sizeof msg,
                  "the query is %.2f s long; give at least 1 s of motion",
                  out.clip_seconds);
    return InvalidArgument(clip_name + ": " + msg);
  }
  if (Status s = m.model->CheckSkeleton(clip.skeleton); !s.ok()) {
    Result<Motion> mapped = MapByJointNames(clip, m.model_skeleton);
    if (!mapped.ok()) {
      return InvalidArgument(
          clip_name + ": " + s.message() +
          "; mapping by joint names failed too: " + mapped.status().message());
    }
    clip = std::move(*mapped);
    out.notes.push_back(
        "the clip's skeleton differs from the model's; its "
        "joints were mapped by name");
  }
  if (rq.mirror) {
    const MirrorMap map =
        BuildMirrorMap(clip, UpAxisIndex(m.model->layout().up));
    if (map.num_pairs == 0) {
      return InvalidArgument(clip_name +
                             ": --mirror needs left/right joint names, and "
                             "none were found");
    }
    clip = Mirror(clip, map);
  }
  Result<Motion> resampled = Resample(clip, m.model->config().window.fps);
  if (!resampled.ok()) return resampled.status();
  Motion& q = *resampled;
  const int t_frames = m.model->frames(), q_frames = q.num_frames;
  if (q_frames < t_frames) {
    // Hold the last pose up to the window length.
    const int nj = q.num_joints(), last = q_frames - 1;
    for (int f = q_frames; f < t_frames; ++f) {
      for (int j = 0; j < nj; ++j) {
        q.rotations.push_back(q.rotation(last, j));
        q.translations.push_back(q.translations[q.index(last, j)]);
      }
    }
    q.num_frames = t_frames;
    char msg[200];
    std::snprintf(msg, sizeof msg,
                  "the query (%.2f s) is shorter than the model's %.2f s "
                  "window: it was padded by holding its last pose",
                  out.clip_seconds, m.model->config().window.window_s);
    out.notes.push_back(msg);
  }
  const int q_stride =
      rq.query_stride_s > 0
          ? std::max(1, static_cast<int>(std::lround(
                            rq.query_stride_s * m.model->config().window.fps)))
          : std::max(1, m.stride_frames / 5);
  const std::vector<int> starts =
      WindowStarts(q.num_frames, t_frames, q_stride);
  const PreparedTake prepared = PrepareTake(q, m.model->layout());
  const std::size_t wf = static_cast<std::size_t>(t_frames) * m.model->dim();
  std::vector<float> feats(starts.size() * wf);
  for (std::size_t w = 0; w < starts.size(); ++w) {
    ExtractWindow(prepared, starts[w], t_frames, feats.data() + w * wf);
  }
  out.query_windows = static_cast<int>(starts.size());
  out.timings.load_ms = MsSince(t0);

  // ---- encode ---------------------------------------------------------------
  const auto t1 = Clock::now();
  Result<KeyframeEncoding> enc =
      m.model->Encode(feats.data(), static_cast<int>(starts.size()));
  if (!enc.ok()) return enc.status();
  out.timings.encode_ms = MsSince(t1);

  // ---- search ---------------------------------------------------------------
  const auto t2 = Clock::now();
  const auto allowed = [&](std::int64_t take_id) {
    if (rq.exclude_take && own_take && take_id == *own_take) return false;
    const auto it = m.takes.find(take_id);
    if (it == m.takes.end()) return false;
    if (!rq.session.empty() && it->second.session != rq.session) return false;
    if (!rq.label.empty() && !HasLabel(it->second, rq.label)) return false;
    return true;
  };
  const bool filtered =
      rq.exclude_take || !rq.session.empty() || !rq.label.empty();
  const int per_window =
      std::max(rq.neighbours_per_window, 3 * rq.k) * (filtered ? 4 : 1);
  const std::size_t kfc =
      static_cast<std::size_t>(enc->keyframes) * enc->channels;
  std::map<Space, std::vector<std::vector<SpaceHit>>> found;
  for (Space space : rq.spaces) {
    const SpaceIndex* index = this->index(space);
    if (index == nullptr) {
      return Unsupported(
          std::string("the ") + search::SpaceName(space) +
          " space is not available for model " + std::to_string(m.model_id) +
          (space == Space::kCodes ? " (an AE model has no codes)" : ""));
    }
    auto& lists = found[space];
    for (std::size_t w = 0; w < starts.size(); ++w) {
      lists.push_back(index->Search(enc->latents.data() + w * kfc, per_window));
    }
  }
  if (filtered) {
    // A selective filter (a small session, a rare label) can leave few or
    // none of the nearest windows overall. Then the windows it allows are
    // searched exactly instead, when there are few enough of them.
    std::size_t kept = 0, lists_n = 0;
    for (const auto& [space, lists] : found) {
      for (const std::vector<SpaceHit>& hits : lists) {
        ++lists_n;
        for (const SpaceHit& h : hits)
          kept += allowed(m.windows.take_ids[h.point]);
      }
    }
    if (kept <
        lists_n * static_cast<std::size_t>(rq.neighbours_per_window) / 2) {
      std::vector<std::int64_t> points;
      for (const auto& [take, at] : m.windows_of_take) {
        if (points.size() > kMaxExactFilterWindows) break;
        if (allowed(take)) points.insert(points.end(), at.begin(), at.end());
      }
      if (!points.empty() && points.size() <= kMaxExactFilterWindows) {
        std::sort(points.begin(), points.end());
        for (auto& [space, lists] : found) {
          const SpaceIndex* index = this->index(space);
          for (std::size_t w = 0; w < starts.size(); ++w) {
            lists[w] = index->SearchAmong(enc->latents.data() + w * kfc,
                                          per_window, points);
          }
        }
        out.notes.push_back(
            "few of the nearest windows pass the filter: searched the " +
            std::to_string(points.size()) + " windows it allows exactly");
      }
    }
  }
  out.timings.search_ms = MsSince(t2);

  // ---- vote, merge, suppress
  // --------------------------------------------------
  const auto t3 = Clock::now();
  const int n_windows = static_cast<int>(starts.size());
  const int span = q_frames;  // the clip itself, not its padding
  std::vector<Alignment> alignments;
  for (auto& [space, lists] : found) {
    std::map<std::int64_t, std::vector<Vote>> by_take;
    for (int w = 0; w < n_windows; ++w) {
      const std::vector<SpaceHit>& hits = lists[w];
      if (hits.empty()) continue;
      const float ref = hits.back().distance * 1.0001f + 1e-12f;
      for (const SpaceHit& h : hits) {
        const std::int64_t take = m.windows.take_ids[h.point];
        if (!allowed(take)) continue;
        by_take[take].push_back({m.windows.start_frames[h.point] - starts[w], w,
                                 h.distance,
                                 std::max(0.0f, 1 - h.distance / ref)});
      }
    }
    // Each vote's offset is a candidate alignment; it collects, per query
    // window, the best vote within half a library stride of it. Query windows
    // at all phases of the library grid then agree on the true offset.
    const int tol = std::max(1, m.stride_frames / 2);
    for (auto& [take, votes] : by_take) {
      std::sort(votes.begin(), votes.end(), [](const Vote& a, const Vote& b) {
        return a.offset < b.offset;
      });
      std::vector<float> best_sim(n_windows), best_d(n_windows);
      std::size_t lo = 0, hi = 0;
      for (std::size_t c = 0; c < votes.size(); ++c) {
        if (c > 0 && votes[c].offset == votes[c - 1].offset) continue;
        const int centre = votes[c].offset;
        while (votes[lo].offset < centre - tol) ++lo;
        while (hi < votes.size() && votes[hi].offset <= centre + tol) ++hi;
        std::fill(best_sim.begin(), best_sim.end(), -1.0f);
        const Vote* best = &votes[c];
        for (std::size_t v = lo; v < hi; ++v) {
          const Vote& x = votes[v];
          if (x.similarity > best_sim[x.window]) {
            best_sim[x.window] = x.similarity;
            best_d[x.window] = x.distance;
          }
          if (x.distance < best->distance) best = &x;
        }
        Alignment a;
        a.take_id = take;
        a.offset = best->offset;
        a.space = space;
        int voters = 0;
        for (int w = 0; w < n_windows; ++w) {
          if (best_sim[w] < 0) continue;
          ++voters;
          a.score += best_sim[w];
          a.distance += best_d[w];
        }
        a.score /= n_windows;
        a.distance /= voters;
        alignments.push_back(a);
      }
    }
  }
  std::sort(alignments.begin(), alignments.end(),
            [](const Alignment& a, const Alignment& b) {
              if (a.score != b.score) return a.score > b.score;
              if (a.distance != b.distance) return a.distance < b.distance;
              return a.take_id != b.take_id ? a.take_id < b.take_id
                                            : a.offset < b.offset;
            });
  const double fps = m.model->config().window.fps;
  const auto take_frames_at_model_rate = [&](const TakeInfo& info) {
    return static_cast<int>(
               std::floor((info.num_frames - 1) / info.fps * fps)) +
           1;
  };
  if (rq.refine && !alignments.empty()) {
    const bool short_clip = q_frames < t_frames;
    // A clip as long as the window votes reliably; a shorter one (padded)
    // needs a wider net.
    const int want = rq.refine_candidates > 0
                         ? rq.refine_candidates
                         : std::max(short_clip ? 48 : 16, 2 * rq.k);
    // Candidates: the best alignments, one per library stride of a take (so
    // refinement can reach the true offset), until there are `want` of them
    // and 2k that cannot merge into one hit (so k hits survive suppression).
    std::vector<Alignment> picked, groups;
    for (const Alignment& a : alignments) {
      if (static_cast<int>(picked.size()) >= want &&
          static_cast<int>(groups.size()) >= 2 * rq.k) {
        break;
      }
      if (static_cast<int>(picked.size()) >= 4 * want) break;
      const auto near = [&](const std::vector<Alignment>& list, int within) {
        for (const Alignment& p : list) {
          if (p.take_id == a.take_id &&
              (short_clip || std::abs(p.offset - a.offset) <= within))
            return true;
        }
        return false;
      };
      if (near(picked, m.stride_frames / 2)) continue;
      picked.push_back(a);
      if (!near(groups, q_frames / 2)) groups.push_back(a);
    }
    PoseMatcher matcher(prepared, m.feature_weight);
    // Candidates that cannot make the best 2k are abandoned early: the
    // bound is twice the 2k-th best distance so far (the coarse pass
    // samples every 2nd frame, so it only approximates the final figure).
    std::vector<double> done;  // final squared distances, ascending
    const auto bound = [&]() {
      return done.size() < static_cast<std::size_t>(2 * rq.k)
                 ? std::numeric_limits<double>::infinity()
                 : 2 * done[2 * rq.k - 1];
    };
    for (Alignment& a : picked) {
      Result<std::shared_ptr<const PreparedTake>> take = m.Prepared(a.take_id);
      if (!take.ok()) return take.status();
      const int take_frames = (*take)->num_frames;
      // Offsets place the clip's frame 0 on the take. A take shorter than
      // the clip is compared whole against the part of the clip it covers
      // (negative offsets).
      const bool contained = take_frames >= q_frames;
      const int n = std::min(q_frames, take_frames);
      const int first = contained ? 0 : take_frames - q_frames;
      const int last = contained ? take_frames - q_frames : 0;
      const int lo = short_clip
                         ? first
                         : std::clamp(a.offset - m.stride_frames, first, last);
      const int hi = short_clip
                         ? last
                         : std::clamp(a.offset + m.stride_frames, first, last);
      // Coarse every 3 frames on every 4th frame, then every frame near the
      // three best coarse offsets (on every 2nd frame): periodic motion (a
      // walk) has near-equal minima a cycle apart, and the coarse grid may
      // favour the wrong one.
      const auto dist = [&](int o, int step, double bound) {
        return matcher.Distance(std::max(0, -o), **take, std::max(0, o), n,
                                step, bound);
      };
      const double inf = std::numeric_limits<double>::infinity();
      std::vector<std::pair<double, int>> coarse;
      for (int o = lo; o <= hi; o += 3)
        coarse.push_back({dist(o, 4, bound()), o});
      const std::size_t seeds = std::min<std::size_t>(3, coarse.size());
      std::partial_sort(coarse.begin(), coarse.begin() + seeds, coarse.end());
      if (seeds == 0 || !std::isfinite(coarse[0].first)) continue;  // hopeless
      int best = lo;
      double best_d = inf;
      for (std::size_t i = 0; i < seeds; ++i) {
        const int c = coarse[i].second;
        for (int o = std::max(lo, c - 2); o <= std::min(hi, c + 2); ++o) {
          const double d = dist(o, 2, best_d);
          if (d < best_d) best_d = d, best = o;
        }
      }
      best_d = dist(best, 1, inf);  // reported on every frame
      done.insert(std::upper_bound(done.begin(), done.end(), best_d), best_d);
      a.offset = best;
      a.motion_distance = std::sqrt(best_d);
    }
    std::erase_if(picked,
                  [](const Alignment& a) { return a.motion_distance < 0; });
    std::sort(picked.begin(), picked.end(),
              [](const Alignment& a, const Alignment& b) {
                return a.motion_distance != b.motion_distance
                           ? a.motion_distance < b.motion_distance
                           : a.take_id < b.take_id;
              });
    alignments = std::move(picked);
  }
  struct Kept {
    std::int64_t take;
    int begin, end;  // model frames
  };
  std::vector<Kept> kept;
  for (const Alignment& a : alignments) {
    if (static_cast<int>(out.hits.size()) >= rq.k) break;
    const TakeInfo& info = m.takes.at(a.take_id);
    const int take_frames = take_frames_at_model_rate(info);
    int begin = std::clamp(a.offset, 0, std::max(0, take_frames - span));
    int end = std::min(take_frames, begin + span);
    bool overlaps = false;
    for (const Kept& k : kept) {
      if (k.take != a.take_id) continue;
      const int inter = std::min(end, k.end) - std::max(begin, k.begin);
      if (inter * 2 > std::min(end - begin, k.end - k.begin)) overlaps = true;
    }
    if (overlaps) continue;
    kept.push_back({a.take_id, begin, end});
    QueryHit h;
    h.rank = static_cast<int>(out.hits.size()) + 1;
    h.take_id = a.take_id;
    h.session = info.session;
    h.take = info.name;
    h.start_s = begin / fps;
    h.end_s = end / fps;
    h.start_frame = static_cast<int>(std::lround(h.start_s * info.fps));
    h.end_frame = std::min(info.num_frames,
                           static_cast<int>(std::lround(h.end_s * info.fps)));
    h.distance = a.distance;
    h.score = a.score;
    h.motion_distance = a.motion_distance;
    h.space = search::SpaceName(a.space);
    out.hits.push_back(std::move(h));
  }
  out.timings.vote_ms = MsSince(t3);

  // ---- export -------------------------------------------------------------
  if (!rq.export_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(rq.export_dir, ec);
    if (ec) return IoError(rq.export_dir + ": " + ec.message());
    for (QueryHit& h : out.hits) {
      Result<Motion> mo = [&] {
        std::lock_guard<std::mutex> db(m.library_mutex);
        return m.library->LoadMotion(h.take_id);
      }();
      if (!mo.ok()) return mo.status();
      Result<Motion> seg = TrimFrames(*mo, h.start_frame, h.end_frame);
      if (!seg.ok()) return seg.status();
      char name[32];
      std::snprintf(name, sizeof name, "%02d_", h.rank);
      h.exported = rq.export_dir + "/" + name + FileSafe(h.session) + "_" +
                   FileSafe(h.take) + ".bvh";
      if (Status s = WriteBvhFile(*seg, h.exported); !s.ok()) return s;
    }
  }
  out.timings.total_ms = MsSince(t0);
  return out;
}

}  // namespace mocapdb
