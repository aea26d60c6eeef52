#include "query/server/shard_rounds.h"

#include <cmath>
#include <cstring>
#include <limits>

namespace mocapdb::server {

using nlohmann::json;

namespace {

// JSON has no infinity: an unplaced or unaligned figure is null.
json Number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

Result<double> NumberOf(const json& j, const char* key, double missing) {
  if (!j.contains(key)) return missing;
  const json& v = j[key];
  if (v.is_null()) return std::numeric_limits<double>::infinity();
  if (!v.is_number()) {
    return InvalidArgument(std::string("\"") + key + "\" must be a number");
  }
  return v.get<double>();
}

Result<long long> IntOf(const json& j, const char* key) {
  if (!j.contains(key) || !j[key].is_number_integer()) {
    return InvalidArgument(std::string("\"") + key + "\" must be an integer");
  }
  return j[key].get<long long>();
}

}  // namespace

json CandidateJson(const QueryCandidate& c) {
  return {{"take", c.take},
          {"space", search::SpaceName(c.space)},
          {"votes", c.votes},
          {"offset", c.offset},
          {"vote_offset", c.vote_offset},
          {"cost", Number(c.cost)},
          {"motion_distance", c.motion_distance},
          {"frame_distance", c.frame_distance},
          {"begin", c.begin},
          {"end", c.end},
          {"match", Number(c.match)},
          {"match_by", c.match_by}};
}

Result<QueryCandidate> CandidateFromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("a candidate must be an object");
  QueryCandidate c;
  Result<long long> take = IntOf(j, "take");
  if (!take.ok()) return take.status();
  c.take = *take;
  if (!j.contains("space") || !j["space"].is_string())
    return InvalidArgument("\"space\" must be latent or codes");
  Result<search::Space> space = search::ParseSpace(j["space"]);
  if (!space.ok()) return space.status();
  c.space = *space;
  for (const auto& [key, to] :
       {std::pair<const char*, int*>{"offset", &c.offset},
        {"vote_offset", &c.vote_offset},
        {"begin", &c.begin},
        {"end", &c.end}}) {
    if (!j.contains(key)) continue;
    Result<long long> v = IntOf(j, key);
    if (!v.ok()) return v.status();
    if (*v < std::numeric_limits<int>::min() ||
        *v > std::numeric_limits<int>::max())
      return InvalidArgument(std::string("\"") + key + "\" is out of range");
    *to = static_cast<int>(*v);
  }
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& [key, to, missing] :
       {std::tuple<const char*, double*, double>{"votes", &c.votes, 0},
        {"cost", &c.cost, inf},
        {"motion_distance", &c.motion_distance, -1},
        {"frame_distance", &c.frame_distance, -1},
        {"match", &c.match, inf}}) {
    Result<double> v = NumberOf(j, key, missing);
    if (!v.ok()) return v.status();
    *to = *v;
  }
  if (j.contains("match_by")) {
    if (!j["match_by"].is_string())
      return InvalidArgument("\"match_by\" must be a string");
    const std::string by = j["match_by"];
    c.match_by = nullptr;
    for (const char* known : kMatchBy)
      if (by == known) c.match_by = known;
    if (c.match_by == nullptr)
      return InvalidArgument("\"match_by\": unknown figure '" + by + "'");
  }
  return c;
}

json CandidatesJson(const std::vector<QueryCandidate>& cs) {
  json a = json::array();
  for (const QueryCandidate& c : cs) a.push_back(CandidateJson(c));
  return a;
}

Result<std::vector<QueryCandidate>> CandidatesFromJson(const json& j) {
  if (!j.is_array()) return InvalidArgument("\"candidates\" must be an array");
  std::vector<QueryCandidate> out;
  for (const json& c : j) {
    Result<QueryCandidate> r = CandidateFromJson(c);
    if (!r.ok()) return r.status();
    out.push_back(*r);
  }
  return out;
}

json PlanJson(const RefinePlan& plan) {
  return {{"count", plan.count},
          {"whole_cost_bound", Number(plan.whole_cost_bound)},
          {"by_motion", plan.by_motion}};
}

Result<RefinePlan> PlanFromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("\"plan\" must be an object");
  RefinePlan p;
  Result<long long> count = IntOf(j, "count");
  if (!count.ok()) return count.status();
  p.count = static_cast<int>(std::clamp<long long>(*count, 0, 1 << 20));
  Result<double> bound =
      NumberOf(j, "whole_cost_bound", std::numeric_limits<double>::infinity());
  if (!bound.ok()) return bound.status();
  p.whole_cost_bound = *bound;
  p.by_motion = j.value("by_motion", false);
  return p;
}

json NeighboursJson(const ShardNeighbours& n) {
  json found = json::object();
  for (const auto& [space, lists] : n.found) {
    json ls = json::array();
    for (const auto& list : lists) {
      // Columns, not objects: a list is up to hundreds of neighbours.
      json take = json::array(), start = json::array(), dist = json::array(),
           allowed = json::array(), window = json::array();
      for (const QueryNeighbour& h : list) {
        take.push_back(h.take);
        start.push_back(h.start);
        dist.push_back(h.distance);
        allowed.push_back(h.allowed);
        window.push_back(h.window);
      }
      ls.push_back({{"take", take},
                    {"start", start},
                    {"distance", dist},
                    {"allowed", allowed},
                    {"window", window}});
    }
    found[search::SpaceName(space)] = std::move(ls);
  }
  return {{"clip_frames", n.clip.clip_frames},
          {"starts", n.clip.starts},
          {"searched", n.clip.searched},
          {"window_frames", n.window_frames},
          {"per_window", n.per_window},
          {"fps", n.fps},
          {"clip_seconds", n.info.clip_seconds},
          {"window_s", n.info.window_seconds},
          {"query_windows", n.info.query_windows},
          {"notes", n.info.notes},
          {"found", std::move(found)}};
}

Result<ShardNeighbours> NeighboursFromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("neighbours: not an object");
  ShardNeighbours n;
  try {
    n.clip.clip_frames = j.at("clip_frames").get<int>();
    n.clip.starts = j.at("starts").get<std::vector<int>>();
    n.clip.searched = j.at("searched").get<std::vector<int>>();
    n.window_frames = j.at("window_frames").get<int>();
    n.per_window = j.at("per_window").get<int>();
    n.fps = j.at("fps").get<double>();
    n.info.clip_seconds = j.at("clip_seconds").get<double>();
    n.info.window_seconds = j.at("window_s").get<double>();
    n.info.query_windows = j.at("query_windows").get<int>();
    n.info.notes = j.at("notes").get<std::vector<std::string>>();
    for (const auto& [name, lists] : j.at("found").items()) {
      Result<search::Space> space = search::ParseSpace(name);
      if (!space.ok()) return space.status();
      auto& to = n.found[*space];
      for (const json& l : lists) {
        const auto take = l.at("take").get<std::vector<std::int64_t>>();
        const auto start = l.at("start").get<std::vector<int>>();
        const auto dist = l.at("distance").get<std::vector<double>>();
        const auto allowed = l.at("allowed").get<std::vector<bool>>();
        const auto window = l.at("window").get<std::vector<std::int64_t>>();
        if (start.size() != take.size() || dist.size() != take.size() ||
            allowed.size() != take.size() || window.size() != take.size())
          return InvalidArgument("neighbours: columns of unequal length");
        std::vector<QueryNeighbour> list(take.size());
        for (std::size_t i = 0; i < take.size(); ++i) {
          list[i] = {take[i], start[i], static_cast<float>(dist[i]),
                     static_cast<bool>(allowed[i]), window[i]};
        }
        to.push_back(std::move(list));
      }
    }
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("neighbours: ") + e.what());
  }
  for (int q : n.clip.searched) {
    if (q < 0 || q >= static_cast<int>(n.clip.starts.size()))
      return InvalidArgument("neighbours: a searched window out of range");
  }
  for (const auto& [space, lists] : n.found) {
    if (lists.size() != n.clip.searched.size())
      return InvalidArgument("neighbours: one list per searched window");
  }
  return n;
}

json TakeListingJson(const TakeInfo& t) {
  return {{"id", t.id},
          {"session", t.session},
          {"name", t.name},
          {"fps", t.fps},
          {"num_frames", t.num_frames}};
}

Result<TakeInfo> TakeListingFromJson(const json& j) {
  TakeInfo t;
  try {
    t.id = j.at("id").get<std::int64_t>();
    t.session = j.at("session").get<std::string>();
    t.name = j.at("name").get<std::string>();
    t.fps = j.at("fps").get<double>();
    t.num_frames = j.at("num_frames").get<int>();
  } catch (const json::exception& e) {
    return InvalidArgument(std::string("take listing: ") + e.what());
  }
  return t;
}

}  // namespace mocapdb::server
