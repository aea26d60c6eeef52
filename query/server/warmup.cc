#include "query/server/warmup.h"

#include <algorithm>
#include <chrono>

namespace mocapdb::server {

std::vector<QueryRequest> WarmRequests(const std::vector<TakeInfo>& takes,
                                       const std::set<std::int64_t>& encoded) {
  const TakeInfo* pick = nullptr;
  for (const TakeInfo& t : takes) {
    if (encoded.count(t.id) > 0 && t.duration_s() >= 0.5) {
      pick = &t;
      break;
    }
  }
  std::vector<QueryRequest> out;
  if (pick == nullptr) return out;
  QueryRequest range;
  range.take = std::to_string(pick->id);
  range.start = ClipTime{0, false};
  range.end = ClipTime{std::min(4.0, pick->duration_s()), false};
  range.spaces = {search::Space::kLatent, search::Space::kCodes};
  out.push_back(range);
  if (pick->duration_s() <= 120) {
    QueryRequest whole = range;
    whole.start.reset();
    whole.end.reset();
    out.push_back(whole);
  }
  return out;
}

WarmResult WarmEngine(const QueryEngine& engine,
                      const std::vector<TakeInfo>& takes,
                      const std::set<std::int64_t>& encoded, int far_threads) {
  WarmResult w;
  const auto t0 = std::chrono::steady_clock::now();
  // Refinement reads the library's motion: read it once, here (the cache
  // is shared with later engines of the model, which find it full).
  w.cached_takes = engine.WarmTakeCache();
  const auto t_far = std::chrono::steady_clock::now();
  Result<int> kinds = engine.CalibrateFar(far_threads, {MatchMode::kPart});
  if (kinds.ok()) {
    w.far_kinds = *kinds;
  } else {
    w.error = kinds.status().message();
  }
  w.far_ms = std::chrono::duration<double, std::milli>(
                 std::chrono::steady_clock::now() - t_far)
                 .count();
  for (const QueryRequest& rq : WarmRequests(takes, encoded)) {
    Result<QueryResult> r = engine.Run(rq);
    if (r.ok()) {
      ++w.queries;
    } else if (w.error.empty()) {
      w.error = r.status().message();
    }
  }
  w.ms = std::chrono::duration<double, std::milli>(
             std::chrono::steady_clock::now() - t0)
             .count();
  return w;
}

}  // namespace mocapdb::server
