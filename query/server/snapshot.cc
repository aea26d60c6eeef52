#include "query/server/snapshot.h"

#include <algorithm>
#include <chrono>
#include <thread>

#include "query/server/warmup.h"

namespace mocapdb::server {

const TakeInfo* Snapshot::FindTake(std::int64_t id) const {
  const auto it = index_.find(id);
  return it == index_.end() ? nullptr : &takes[it->second];
}

std::shared_ptr<const std::string> Snapshot::Cached(
    const std::string& key) const {
  std::lock_guard<std::mutex> lock(cache_mu_);
  const auto it = cache_.find(key);
  return it == cache_.end() ? nullptr : it->second;
}

void Snapshot::Cache(const std::string& key,
                     std::shared_ptr<const std::string> value) const {
  std::lock_guard<std::mutex> lock(cache_mu_);
  if (cache_.size() >= 256) cache_.erase(cache_.begin());
  cache_[key] = std::move(value);
}

Result<std::unique_ptr<SnapshotKeeper>> SnapshotKeeper::Open(
    const std::string& library_path, const QueryEngineOptions& engine,
    std::function<void()> before_warm, OnWorkers on_workers) {
  Result<std::unique_ptr<Library>> lib =
      Library::Open(library_path, LibraryMode::kReadOnly);
  if (!lib.ok()) return lib.status();
  std::unique_ptr<SnapshotKeeper> k(new SnapshotKeeper());
  k->path_ = library_path;
  k->engine_options_ = engine;
  k->before_warm_ = std::move(before_warm);
  k->on_workers_ = std::move(on_workers);
  k->poll_ = std::move(lib).value();
  k->current_ = std::make_shared<Snapshot>();
  auto empty = std::const_pointer_cast<Snapshot>(k->current_);
  empty->not_ready = "the library is being read";
  return k;
}

SnapshotKeeper::~SnapshotKeeper() = default;

std::shared_ptr<const Snapshot> SnapshotKeeper::Current() const {
  std::lock_guard<std::mutex> lock(mu_);
  return current_;
}

std::string SnapshotKeeper::last_error() const {
  std::lock_guard<std::mutex> lock(mu_);
  return last_error_;
}

Result<std::shared_ptr<Snapshot>> SnapshotKeeper::ReadListings(
    std::int64_t version) {
  auto s = std::make_shared<Snapshot>();
  s->data_version = version;
  Result<std::vector<SessionInfo>> sessions = poll_->ListSessions();
  if (!sessions.ok()) return sessions.status();
  s->sessions = std::move(*sessions);
  Result<std::vector<TakeInfo>> takes = poll_->ListTakes();
  if (!takes.ok()) return takes.status();
  s->takes = std::move(*takes);
  std::sort(s->takes.begin(), s->takes.end(),
            [](const TakeInfo& a, const TakeInfo& b) { return a.id < b.id; });
  std::map<std::int64_t, std::int64_t> per_skeleton;
  for (std::size_t i = 0; i < s->takes.size(); ++i) {
    const TakeInfo& t = s->takes[i];
    s->index_[t.id] = i;
    ++per_skeleton[t.skeleton_id];
    for (const Label& l : t.labels) s->labels[l.key].insert(l.value);
  }
  for (const auto& [id, n] : per_skeleton) {
    auto it = skeleton_joints_.find(id);
    if (it == skeleton_joints_.end()) {
      Result<Skeleton> sk = poll_->LoadSkeleton(id);
      if (!sk.ok()) return sk.status();
      it = skeleton_joints_.emplace(id, sk->num_joints()).first;
    }
    s->skeletons.push_back({id, it->second, n});
  }
  Result<std::optional<std::int64_t>> active = poll_->ActiveModel();
  if (!active.ok()) return active.status();
  s->active_model = *active;
  Result<std::vector<ModelRecord>> models = poll_->ListModels();
  if (!models.ok()) return models.status();
  s->models = std::move(*models);
  if (s->active_model) {
    for (const TakeInfo& t : s->takes) {
      for (std::int64_t m : t.encoded_by) {
        if (m == *s->active_model) s->encoded.insert(t.id);
      }
    }
  }
  return s;
}

Status SnapshotKeeper::Refresh(bool force, bool with_engine) {
  std::lock_guard<std::mutex> refresh(refresh_mu_);
  const auto t0 = std::chrono::steady_clock::now();
  // Read before the listings: a commit during the build changes it again,
  // and the next poll then builds another snapshot.
  Result<std::int64_t> version = poll_->DataVersion();
  if (!version.ok()) return version.status();
  const std::shared_ptr<const Snapshot> old = Current();
  const bool settled =
      !with_engine ||
      (old->engine != nullptr ? !old->engine_stale : old->engine_attempted);
  if (!force && old->generation > 0 && *version == old->data_version &&
      settled) {
    return Status::Ok();
  }
  auto fail = [&](const Status& s) {
    ++stats_.failures;
    std::lock_guard<std::mutex> lock(mu_);
    last_error_ = s.message();
    return s;
  };
  // The listings are several statements: read them again until no commit
  // came between them (the version is the same after as before), so a
  // snapshot labelled with a generation holds exactly that generation.
  // Under a steady ingest this may not settle; then the label is a lower
  // bound and the next poll reads again.
  std::int64_t listed_version = *version;
  auto read_whole = [&]() -> Result<std::shared_ptr<Snapshot>> {
    Result<std::shared_ptr<Snapshot>> r = ReadListings(listed_version);
    for (int attempt = 0; r.ok() && attempt < 4; ++attempt) {
      Result<std::int64_t> after = poll_->DataVersion();
      if (!after.ok()) return after.status();
      if (*after == listed_version) break;
      listed_version = *after;
      r = ReadListings(listed_version);
    }
    return r;
  };
  Result<std::shared_ptr<Snapshot>> next = read_whole();
  if (!next.ok()) return fail(next.status());
  std::shared_ptr<Snapshot> s = *next;
  // The engine is kept while its model's windows are the same: the same
  // active model, the same encoded takes (a replaced take has a new id).
  const bool fixed_windows = engine_options_.windows_override != nullptr;
  const bool same =
      old->active_model == s->active_model && old->encoded == s->encoded;
  // An engine costs a model load and a read of every window: while another
  // process ingests take by take, a new one is opened at most every
  // max(1 s, 4 x the last open's time). Meanwhile the listings are current,
  // queries use the engine they have, and the snapshot is marked stale so
  // that the next poll opens the new one even if nothing else commits.
  const auto since_open = std::chrono::steady_clock::now() - last_open_;
  const bool throttled = !force && old->engine != nullptr &&
                         since_open < std::chrono::duration<double, std::milli>(
                                          std::max(1000.0, 4 * last_open_ms_));
  const bool reuse =
      old->engine != nullptr && (fixed_windows || same || throttled);
  if (reuse) {
    s->engine = old->engine;
    s->windows = old->windows;
    s->engine_data_version = old->engine_data_version;
    s->engine_open_ms = old->engine_open_ms;
    s->warm_queries = old->warm_queries;
    s->warm_ms = old->warm_ms;
    if (!fixed_windows) {
      s->engine_stale = !same;
      s->encoded = old->encoded;  // what the engine searches
    }
  } else if (!with_engine) {
    s->not_ready = "the model and search indexes are loading";
  } else if (!s->active_model) {
    s->not_ready =
        "the library has no active model: train one (mocapdb train --db " +
        path_ +
        " --activate) or register one (mocapdb models --add M.mkf "
        "--activate), then mocapdb reindex";
  } else if (s->encoded.empty() && !fixed_windows) {
    s->not_ready =
        "no take is encoded by the active model yet: run mocapdb "
        "reindex --db " +
        path_;
  } else {
    ++stats_.engine_opens;
    const auto open_start = std::chrono::steady_clock::now();
    Result<std::unique_ptr<QueryEngine>> engine =
        QueryEngine::Open(path_, engine_options_, old->engine.get());
    last_open_ = std::chrono::steady_clock::now();
    last_open_ms_ =
        std::chrono::duration<double, std::milli>(last_open_ - open_start)
            .count();
    if (!engine.ok()) {
      if (old->engine != nullptr) {
        // Keep answering from the old state; say why in /v1/ready.
        s->engine = old->engine;
        s->windows = old->windows;
        s->encoded = old->encoded;
        s->engine_data_version = old->engine_data_version;
        fail(engine.status());
      } else {
        s->not_ready = engine.status().message();
        fail(engine.status());
      }
    } else {
      // Before it is published: /v1/ready stays 503 (or the old snapshot
      // answers) until a query on it costs what the next ones will.
      stats_.warming = true;
      if (before_warm_) before_warm_();
      // The first engine's far calibration has every core (nothing else
      // answers yet); a reload's leaves the old engine all but one.
      const int far_threads =
          old->engine == nullptr
              ? std::max(1,
                         static_cast<int>(std::thread::hardware_concurrency()))
              : 1;
      WarmResult warm = WarmEngine(**engine, s->takes, s->encoded, far_threads);
      std::shared_ptr<const QueryEngine> shared(std::move(*engine));
      const std::vector<QueryRequest> warm_rq =
          WarmRequests(s->takes, s->encoded);
      if (on_workers_ && !workers_warm_ && !warm_rq.empty()) {
        const auto t_workers = std::chrono::steady_clock::now();
        on_workers_([shared, rq = warm_rq.front()] { (void)shared->Run(rq); });
        warm.ms += std::chrono::duration<double, std::milli>(
                       std::chrono::steady_clock::now() - t_workers)
                       .count();
        workers_warm_ = true;
      }
      stats_.warm_queries += warm.queries;
      stats_.warming = false;
      s->warm_queries = warm.queries;
      s->warm_ms = warm.ms;
      s->engine_open_ms = shared->open_ms();
      s->windows = static_cast<std::int64_t>(shared->num_windows());
      s->engine_data_version = *version;
      s->engine = std::move(shared);
      // The listings again, now that the engine has read its state: every
      // take it can return is in them (takes are only added or replaced).
      Result<std::shared_ptr<Snapshot>> after = read_whole();
      if (after.ok()) {
        (*after)->engine = s->engine;
        (*after)->windows = s->windows;
        (*after)->engine_data_version = s->engine_data_version;
        (*after)->engine_open_ms = s->engine_open_ms;
        (*after)->warm_queries = s->warm_queries;
        (*after)->warm_ms = s->warm_ms;
        s = *after;
      }
    }
  }
  s->engine_attempted = with_engine;
  s->generation = old->generation + 1;
  {
    std::lock_guard<std::mutex> lock(mu_);
    current_ = s;
  }
  ++stats_.reloads;
  stats_.last_reload_ms = std::chrono::duration<double, std::milli>(
                              std::chrono::steady_clock::now() - t0)
                              .count();
  return Status::Ok();
}

}  // namespace mocapdb::server
