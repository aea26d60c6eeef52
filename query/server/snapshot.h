// The library as the server sees it: one immutable Snapshot (the listings
// and a QueryEngine over the same state) shared by every request that
// started under it, replaced whole when another process commits to the
// library. A request holds its snapshot for its whole run, so a query never
// sees half an update; the old snapshot is freed when its last request ends.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include "engine/base/status.h"
#include "engine/store/library.h"
#include "query/search_query.h"

namespace mocapdb::server {

struct SkeletonFacet {
  std::int64_t id = 0;
  int joints = 0;
  std::int64_t takes = 0;
};

struct Snapshot {
  std::uint64_t generation = 0;   // 1, 2, ... in this process
  std::int64_t data_version = 0;  // Library::DataVersion when it was read
  // DataVersion read before the engine's windows were (its library
  // generation; older than data_version while the engine is stale).
  std::int64_t engine_data_version = 0;
  std::vector<SessionInfo> sessions;
  std::vector<TakeInfo> takes;  // id order
  std::vector<SkeletonFacet> skeletons;
  std::map<std::string, std::set<std::string>> labels;  // key -> values
  std::optional<std::int64_t> active_model;
  std::vector<ModelRecord> models;
  // The model and indexes; null until loaded or when the library has none
  // (then `not_ready` says why and how to fix it).
  std::shared_ptr<const QueryEngine> engine;
  std::string not_ready;
  bool engine_attempted = false;  // false: listings only, engine to come
  // The engine is older than the listings (opening a new one is rate
  // limited while an ingest commits take by take); the next poll opens it.
  bool engine_stale = false;
  std::int64_t windows = 0;        // in the engine's indexes
  std::set<std::int64_t> encoded;  // takes the engine's model encoded
  double engine_open_ms = 0;
  // The warm-up queries the engine answered before it was published, and
  // what they cost (warmup.h).
  int warm_queries = 0;
  double warm_ms = 0;

  const TakeInfo* FindTake(std::int64_t id) const;

  // Per-snapshot memo of rendered responses (the key-frame summaries cost a
  // model decode); bounded.
  std::shared_ptr<const std::string> Cached(const std::string& key) const;
  void Cache(const std::string& key,
             std::shared_ptr<const std::string> value) const;

 private:
  std::unordered_map<std::int64_t, std::size_t> index_;
  mutable std::mutex cache_mu_;
  mutable std::map<std::string, std::shared_ptr<const std::string>> cache_;
  friend class SnapshotKeeper;
};

struct KeeperStats {
  std::atomic<std::int64_t> reloads{0}, engine_opens{0}, failures{0};
  std::atomic<double> last_reload_ms{0};
  std::atomic<bool> warming{false};           // a new engine is being warmed
  std::atomic<std::int64_t> warm_queries{0};  // since start
};

class SnapshotKeeper {
 public:
  // Opens the library's poll connection; no snapshot is built yet.
  // `before_warm` (tests) runs before each new engine's warm-up queries.
  // `on_workers` runs a function once on each thread that will run queries
  // (the server's workers): the first engine's warm-up runs a query there
  // too, since a thread's first encode costs ~20-30 ms more (LibTorch and
  // allocator state per thread).
  using OnWorkers = std::function<void(std::function<void()>)>;
  static Result<std::unique_ptr<SnapshotKeeper>> Open(
      const std::string& library_path, const QueryEngineOptions& engine,
      std::function<void()> before_warm = {}, OnWorkers on_workers = {});
  ~SnapshotKeeper();

  // The current snapshot (an empty one before the first Refresh).
  std::shared_ptr<const Snapshot> Current() const;

  // When the library changed since the current snapshot (or `force`):
  // reads the listings and, if the model's windows changed, opens a new
  // engine, then swaps the snapshot in. `with_engine` false publishes the
  // listings alone (start-up, before the slower model load). An error
  // keeps the current snapshot.
  Status Refresh(bool force = false, bool with_engine = true);

  const KeeperStats& stats() const { return stats_; }
  std::string last_error() const;

 private:
  SnapshotKeeper() = default;
  Result<std::shared_ptr<Snapshot>> ReadListings(std::int64_t version);

  std::string path_;
  QueryEngineOptions engine_options_;
  std::function<void()> before_warm_;
  OnWorkers on_workers_;
  bool workers_warm_ = false;
  std::unique_ptr<Library> poll_;  // used by Refresh only (one at a time)
  std::mutex refresh_mu_;
  std::map<std::int64_t, int> skeleton_joints_;  // skeletons never change
  std::chrono::steady_clock::time_point last_open_{};
  double last_open_ms_ = 0;
  mutable std::mutex mu_;
  std::shared_ptr<const Snapshot> current_;
  std::string last_error_;
  KeeperStats stats_;
};

}  // namespace mocapdb::server
