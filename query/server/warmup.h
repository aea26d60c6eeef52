// Warming a freshly opened engine before it is published: the first query
// on a new engine pays LibTorch's first run (~58 ms of encode), the first
// reads of the index and the library's first statements; the warm-up pays
// them instead, so /v1/ready says ready only when a query costs what the
// next ones do.
#pragma once

#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "engine/store/library.h"
#include "query/search_query.h"

namespace mocapdb::server {

struct WarmResult {
  int queries = 0;       // that ran and answered
  double ms = 0;         // all of them, far calibration included
  int far_kinds = 0;     // far thresholds measured (QueryEngine::CalibrateFar)
  double far_ms = 0;     // what measuring them cost
  int cached_takes = 0;  // takes read into the take cache first
  std::string error;     // the first failure (warming is best effort)
};

// The queries a first user sends, on the first encoded take of at least
// 0.5 s: a 4 s range and the whole take (at most 120 s), both spaces.
std::vector<QueryRequest> WarmRequests(const std::vector<TakeInfo>& takes,
                                       const std::set<std::int64_t>& encoded);

// Fills the engine's take cache (QueryEngine::WarmTakeCache), measures the
// engine's far thresholds not yet known for every kind of clip
// the API asks (part matching: it has no whole mode; the first query of a
// kind would otherwise calibrate its own, 2-3 s on bandai1), then runs the
// requests on `engine`; no take: no request runs.
// `far_threads`: calibration threads (a reload's warm-up takes one, to leave
// the old engine's queries the rest).
WarmResult WarmEngine(const QueryEngine& engine,
                      const std::vector<TakeInfo>& takes,
                      const std::set<std::int64_t>& encoded,
                      int far_threads = 1);

}  // namespace mocapdb::server
