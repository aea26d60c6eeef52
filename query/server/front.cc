#include "query/server/front.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cstring>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <tuple>

#include "query/api_json.h"
#include "query/server/bind.h"
#include "query/server/request_parse.h"
#include "query/server/server.h"
#include "query/server/shard_rounds.h"
#include "query/server/ui_files.h"

// After Eigen (through server.h): a system header httplib pulls in
// defines names that Eigen's products use.
#include <httplib.h>

namespace mocapdb::server {

using nlohmann::json;

namespace {

using FrontClock = std::chrono::steady_clock;

double FrontMsSince(FrontClock::time_point t0) {
  return std::chrono::duration<double, std::milli>(FrontClock::now() - t0)
      .count();
}

void FrontError(httplib::Response& res, int status, const std::string& code,
                const std::string& message, json extra = json::object()) {
  extra["error"] = {{"code", code}, {"message", message}};
  res.status = status;
  res.set_content(extra.dump(), "application/json");
}

// A shard's error message from its JSON error body, else the status.
std::string ReplyError(const ShardReply& r) {
  if (!r.error.empty()) return r.error;
  json j = json::parse(r.body, nullptr, false);
  if (j.is_object() && j.contains("error") && j["error"].is_object() &&
      j["error"].contains("message") && j["error"]["message"].is_string()) {
    return "HTTP " + std::to_string(r.status) + ": " +
           j["error"]["message"].get<std::string>();
  }
  return "HTTP " + std::to_string(r.status);
}

bool SameFrontToken(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d |= a[i] ^ b[i];
  return d == 0;
}

// The hits asked for: "k" of a JSON body or of the URL parameters (the
// shards check its range), else the engine's default.
int RequestedK(const httplib::Request& req) {
  long k = 10;
  json j = json::parse(req.body, nullptr, false);
  if (j.is_object() && j.contains("k") && j["k"].is_number_integer()) {
    k = j["k"].get<long>();
  } else if (req.has_param("k")) {
    k = std::strtol(req.get_param_value("k").c_str(), nullptr, 10);
  }
  return static_cast<int>(std::clamp<long>(k, 1, 100000));
}

}  // namespace

Result<std::vector<std::string>> ParseShardUrls(const std::string& list) {
  std::vector<std::string> urls;
  std::size_t at = 0;
  while (at <= list.size()) {
    std::size_t comma = list.find(',', at);
    if (comma == std::string::npos) comma = list.size();
    std::string url = list.substr(at, comma - at);
    while (!url.empty() && url.back() == '/') url.pop_back();
    const std::size_t colon = url.rfind(':');
    if (url.rfind("http://", 0) != 0 || colon == std::string::npos ||
        colon < 7 || url.find('/', 7) != std::string::npos ||
        url.size() == colon + 1 ||
        url.find_first_not_of("0123456789", colon + 1) != std::string::npos) {
      return InvalidArgument("--shards: '" + url +
                             "' is not http://HOST:PORT (give the shards as "
                             "a comma-separated list)");
    }
    urls.push_back(url);
    at = comma + 1;
  }
  if (urls.empty()) return InvalidArgument("--shards: give at least one URL");
  return urls;
}

Merged MergeQueryReplies(const std::vector<ShardReply>& replies, int k,
                         double deadline_s) {
  Merged m;
  json hits = json::array(), shards = json::array(), notes = json::array();
  std::set<std::string> seen_notes, models, window_lengths;
  int answered = 0;
  long long candidates = 0, placed_total = 0, windows = 0;
  double shards_max_ms = 0;
  json first;  // the first answer: the clip's figures, the same on every shard
  const ShardReply* user_error = nullptr;
  for (std::size_t i = 0; i < replies.size(); ++i) {
    const ShardReply& r = replies[i];
    json entry = {{"shard", i},
                  {"url", r.url},
                  {"answered", false},
                  {"status", r.status},
                  {"ms", r.ms}};
    json j;
    if (r.status == 200) j = json::parse(r.body, nullptr, false);
    if (r.status == 200 && j.is_object() && j.contains("hits") &&
        j["hits"].is_array()) {
      ++answered;
      entry["answered"] = true;
      entry["hits"] = j["hits"].size();
      for (json& h : j["hits"]) {
        h["shard"] = i;
        hits.push_back(std::move(h));
      }
      if (j.contains("notes") && j["notes"].is_array()) {
        for (const json& n : j["notes"])
          if (n.is_string() && seen_notes.insert(n.get<std::string>()).second)
            notes.push_back(n);
      }
      candidates += j.value("candidates", 0LL);
      placed_total += j.value("placed", 0LL);
      if (j.contains("model")) models.insert(j["model"].dump());
      if (j.contains("window_s")) window_lengths.insert(j["window_s"].dump());
      if (j.contains("library") && j["library"].is_object())
        windows += j["library"].value("windows", 0LL);
      if (j.contains("timings_ms") && j["timings_ms"].is_object()) {
        const double t = j["timings_ms"].value("server", 0.0);
        entry["server_ms"] = t;
        shards_max_ms = std::max(shards_max_ms, t);
      }
      if (first.is_null()) first = std::move(j);
    } else {
      entry["error"] = ReplyError(r);
      if (r.status >= 400 && r.status < 500 && r.status != 408 &&
          r.status != 429 && user_error == nullptr) {
        user_error = &r;
      }
    }
    shards.push_back(std::move(entry));
  }
  const int total = static_cast<int>(replies.size());
  if (answered == 0) {
    if (user_error != nullptr) {
      // The request itself is wrong (every shard reads it the same way).
      json j = json::parse(user_error->body, nullptr, false);
      if (!j.is_object()) j = json::object();
      j["shards"] = shards;
      m.status = user_error->status;
      m.body = std::move(j);
      return m;
    }
    m.status = 503;
    std::string why;
    for (const json& s : shards) {
      if (!why.empty()) why += "; ";
      why += s["url"].get<std::string>() + ": " + s["error"].get<std::string>();
    }
    m.body = {{"error",
               {{"code", "no_shard_answered"},
                {"message", "none of the " + std::to_string(total) +
                                " shards answered within " +
                                std::to_string(deadline_s) + " s: " + why}}},
              {"shards", shards},
              {"shards_answered", 0},
              {"shards_total", total},
              {"partial", true}};
    return m;
  }
  // Each shard's hits are in order of `match`; a take is on one shard, so
  // the union needs no suppression across shards, only the engine's order:
  // match, then the placed distance (unplaced last), then the alignment's
  // distance, then the take (search_query.cc, stage 6), so that the order
  // does not depend on which shard answered first.
  const auto placed = [](const json& h) {
    return h.contains("motion_distance") ? h["motion_distance"].get<double>()
                                         : std::numeric_limits<double>::max();
  };
  std::stable_sort(hits.begin(), hits.end(), [&](const json& a, const json& b) {
    const double ma = a.value("match", 0.0), mb = b.value("match", 0.0);
    if (ma != mb) return ma < mb;
    if (placed(a) != placed(b)) return placed(a) < placed(b);
    const double da = a.value("distance", 0.0), db = b.value("distance", 0.0);
    if (da != db) return da < db;
    const long long ta = a.value("take_id", 0LL), tb = b.value("take_id", 0LL);
    if (ta != tb) return ta < tb;
    return a.value("start_frame", 0) < b.value("start_frame", 0);
  });
  if (static_cast<int>(hits.size()) > k)
    hits.erase(hits.begin() + k, hits.end());
  for (std::size_t i = 0; i < hits.size(); ++i) hits[i]["rank"] = i + 1;
  if (answered < total) {
    notes.push_back(std::to_string(total - answered) + " of " +
                    std::to_string(total) +
                    " shards did not answer: the hits are from the others' "
                    "takes only (see \"shards\")");
  }
  if (models.size() > 1 || window_lengths.size() > 1) {
    notes.push_back(
        "the shards answered with different models or window lengths: their "
        "match figures are not comparable (restart them on one library)");
  }
  notes.push_back(
      "far: not judged across shards (each shard's threshold is measured on "
      "its own takes only)");
  m.body = {{"hits", hits},
            {"far", nullptr},
            {"far_threshold", nullptr},
            {"clip_seconds", first.value("clip_seconds", 0.0)},
            {"window_s", first.value("window_s", 0.0)},
            {"query_windows", first.value("query_windows", 0)},
            {"candidates", candidates},
            {"placed", placed_total},
            {"notes", notes},
            {"model", first.contains("model") ? first["model"] : json()},
            {"library",
             {{"windows", windows},
              {"takes", first.contains("library")
                            ? first["library"].value("takes", 0LL)
                            : 0LL}}},
            {"shards", shards},
            {"shards_answered", answered},
            {"shards_total", total},
            {"partial", answered < total},
            {"timings_ms", {{"shards_max", shards_max_ms}}}};
  return m;
}

struct Front::Impl {
  FrontOptions options;
  httplib::Server http;
  std::thread listener;
  int port = 0;

  // The request to every shard at once; each reply after the deadline
  // counts as no answer.
  std::vector<ShardReply> FanOut(const std::string& method,
                                 const std::string& path,
                                 const httplib::Request& req) const;
  // A JSON body to each shard that has one (others: no request, status 0
  // and an empty error), at once.
  std::vector<ShardReply> Round(
      const std::string& path,
      const std::vector<std::optional<std::string>>& bodies) const;
  // POST /v1/query as one node answers it (front.h): the three rounds for
  // a query body's JSON text (an upload converted).
  void ExactQuery(const std::string& body_text, httplib::Response& res) const;
  // The answer of the first shard that gives one below 500, as it is.
  void Forward(const std::string& method, const httplib::Request& req,
               httplib::Response& res) const;
  ShardReply Ask(const std::string& url, const std::string& method,
                 const std::string& path, const httplib::Request& req,
                 double timeout_s) const;
  void Install();

  // Far thresholds by kind (FarKindKey) of one library state (the model
  // and the shards' engine generations), measured over the shards as one
  // node measures them over its library; held while one is measured.
  mutable std::mutex far_mu;
  mutable std::string far_state;
  mutable std::map<std::string, FarThreshold> far;
  // The threshold of `key` in library `state`, if measured; a threshold
  // measured in `state` (a new state forgets the old one's).
  std::optional<FarThreshold> KnownFar(const std::string& state,
                                       const std::string& key) const {
    std::lock_guard<std::mutex> lock(far_mu);
    if (far_state != state) return std::nullopt;
    const auto it = far.find(key);
    if (it == far.end()) return std::nullopt;
    return it->second;
  }
  void KeepFar(const std::string& state, const std::string& key,
               const FarThreshold& t) const {
    std::lock_guard<std::mutex> lock(far_mu);
    if (far_state != state) {
      far.clear();
      far_state = state;
    }
    far.emplace(key, t);
  }
  // Measures every kind once the shards answer, so that a first query of
  // a kind costs what the next ones do (serve warms before ready alike).
  void WarmFar();
  std::thread far_warmer;
  std::atomic<bool> stopping{false};
};

namespace {

std::string LowerCase(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(c));
  return s;
}

// The request's path with its URL parameters, as the shards get it.
std::string PathWithParams(const httplib::Request& req) {
  std::string q;
  for (const auto& [key, value] : req.params) {
    q += q.empty() ? "?" : "&";
    q += httplib::detail::encode_query_param(key) + "=" +
         httplib::detail::encode_query_param(value);
  }
  return req.path + q;
}

}  // namespace

ShardReply Front::Impl::Ask(const std::string& url, const std::string& method,
                            const std::string& path,
                            const httplib::Request& req,
                            double timeout_s) const {
  ShardReply r;
  r.url = url;
  const auto t0 = FrontClock::now();
  httplib::Client c(url);
  const auto sec = static_cast<time_t>(timeout_s);
  const auto usec = static_cast<time_t>((timeout_s - sec) * 1e6);
  c.set_connection_timeout(sec, usec);
  c.set_read_timeout(sec, usec);
  c.set_write_timeout(sec, usec);
  c.set_keep_alive(false);
  if (!options.shard_token.empty())
    c.set_bearer_token_auth(options.shard_token);
  httplib::Result res =
      method == "POST" ? c.Post(path, req.body,
                                req.get_header_value("Content-Type").empty()
                                    ? "application/json"
                                    : req.get_header_value("Content-Type"))
                       : c.Get(path);
  r.ms = FrontMsSince(t0);
  if (!res) {
    r.error = "no answer: " + httplib::to_string(res.error());
    return r;
  }
  if (r.ms > timeout_s * 1000) {
    r.error = "answered after the deadline (" + std::to_string(r.ms) + " ms)";
    return r;
  }
  r.status = res->status;
  r.body = std::move(res->body);
  for (const auto& [name, value] : res->headers) {
    const std::string lower = LowerCase(name);
    if (lower != "content-length" && lower != "transfer-encoding" &&
        lower != "connection" && lower != "keep-alive" &&
        lower != "content-encoding")
      r.headers.emplace_back(name, value);
  }
  return r;
}

void Front::Impl::Forward(const std::string& method,
                          const httplib::Request& req,
                          httplib::Response& res) const {
  std::string why;
  for (const std::string& url : options.shards) {
    ShardReply r =
        Ask(url, method, PathWithParams(req), req, options.deadline_s);
    if (r.status > 0 && r.status < 500) {
      std::string type = "application/json";
      for (const auto& [name, value] : r.headers) {
        if (LowerCase(name) == "content-type") {
          type = value;
        } else {
          res.set_header(name, value);
        }
      }
      res.status = r.status;
      res.set_content(std::move(r.body), type);
      return;
    }
    why += (why.empty() ? "" : "; ") + url + ": " + ReplyError(r);
  }
  FrontError(res, 503, "no_shard_answered", "no shard answered: " + why);
}

std::vector<ShardReply> Front::Impl::FanOut(const std::string& method,
                                            const std::string& path,
                                            const httplib::Request& req) const {
  std::vector<ShardReply> replies(options.shards.size());
  std::vector<std::thread> threads;
  threads.reserve(options.shards.size());
  for (std::size_t i = 0; i < options.shards.size(); ++i) {
    threads.emplace_back([&, i] {
      replies[i] =
          Ask(options.shards[i], method, path, req, options.deadline_s);
    });
  }
  for (std::thread& t : threads) t.join();
  return replies;
}

std::vector<ShardReply> Front::Impl::Round(
    const std::string& path,
    const std::vector<std::optional<std::string>>& bodies) const {
  std::vector<ShardReply> replies(options.shards.size());
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < options.shards.size(); ++i) {
    replies[i].url = options.shards[i];
    if (!bodies[i]) continue;
    threads.emplace_back([&, i] {
      httplib::Request req;
      req.body = *bodies[i];
      req.set_header("Content-Type", "application/json");
      replies[i] =
          Ask(options.shards[i], "POST", path, req, options.deadline_s);
    });
  }
  for (std::thread& t : threads) t.join();
  return replies;
}

namespace {

// One shard's part in an exact query, over its rounds.
struct ShardState {
  bool answered = true;  // every round it was asked
  int status = 0;
  double ms = 0, server_ms = 0;
  std::string error;
  int hits = 0;
};

// A round's reply as JSON, or null with why recorded in `state`.
json RoundAnswer(const ShardReply& r, const std::string& round,
                 ShardState* state) {
  state->ms += r.ms;
  state->status = r.status;
  if (r.status == 200) {
    json j = json::parse(r.body, nullptr, false);
    if (j.is_object()) {
      state->server_ms += j.value("server_ms", 0.0);
      return j;
    }
    state->error = round + ": the reply is not JSON";
  } else {
    state->error = round + ": " + ReplyError(r);
  }
  state->answered = false;
  return json();
}

// The library's nearest windows of each list: the nearest of the shards'
// nearest, by distance, then window id (the order of one node's exact scan:
// its windows in id order, ties to the first), the first `per_window`.
NeighbourLists MergeNeighbours(const std::vector<const ShardNeighbours*>& parts,
                               int per_window) {
  NeighbourLists out;
  for (const auto& [space, lists] : parts.front()->found) {
    auto& to = out[space];
    for (std::size_t q = 0; q < lists.size(); ++q) {
      std::vector<QueryNeighbour> all;
      for (const ShardNeighbours* p : parts) {
        const auto it = p->found.find(space);
        if (it == p->found.end() || q >= it->second.size()) continue;
        all.insert(all.end(), it->second[q].begin(), it->second[q].end());
      }
      std::stable_sort(all.begin(), all.end(),
                       [](const QueryNeighbour& a, const QueryNeighbour& b) {
                         if (a.distance != b.distance)
                           return a.distance < b.distance;
                         return a.window < b.window;
                       });
      // A window listed twice (shards that overlap) counts once.
      all.erase(
          std::unique(all.begin(), all.end(),
                      [](const QueryNeighbour& a, const QueryNeighbour& b) {
                        return a.window == b.window && a.distance == b.distance;
                      }),
          all.end());
      if (static_cast<int>(all.size()) > per_window) all.resize(per_window);
      to.push_back(std::move(all));
    }
  }
  return out;
}

// A candidate's place in Vote's order: a take's places in one space lie
// more than half a clip apart, so (take, space, votes' offset) names one.
using CandidateKey = std::tuple<std::int64_t, int, int>;
CandidateKey KeyOf(const QueryCandidate& c, bool aligned) {
  return {c.take, static_cast<int>(c.space),
          aligned ? c.vote_offset : c.offset};
}

// The library state a far threshold is of: the model and each shard's
// engine generation, in shard order (each as JSON text).
std::string LibraryStateOf(const json& model,
                           const std::vector<std::string>& generations) {
  std::string s = model.dump();
  for (const std::string& g : generations) {
    s += '/';
    s += g;
  }
  return s;
}

// A round's candidates from a shard's answer `j`, or nullopt with the shard
// marked out of the query (and why). `expected`: the count it must hold.
std::optional<std::vector<QueryCandidate>> RoundCandidates(
    const json& j, const std::string& round, ShardState* state,
    std::optional<std::size_t> expected = std::nullopt) {
  Result<std::vector<QueryCandidate>> cs =
      CandidatesFromJson(j.value("candidates", json()));
  if (cs.ok() && (!expected || cs->size() == *expected)) return std::move(*cs);
  state->answered = false;
  state->error = round + ": " +
                 (cs.ok() ? std::string("a reply of another length")
                          : cs.status().message());
  return std::nullopt;
}

// One POST /v1/query through the exact front's rounds, a stage each:
// Neighbours (round 1) -> Vote -> Align (round 2) -> Place (round 3) ->
// Answer. A shard that fails a round leaves with its takes (`state`).
class ExactRun {
 public:
  ExactRun(const Front::Impl& front, const QueryRequest& rq, json query)
      : front_(front),
        rq_(rq),
        query_(std::move(query)),
        n_(static_cast<int>(front.options.shards.size())),
        state_(n_),
        parts_(n_) {}

  // Round 1: every shard's nearest windows; false when none answered
  // (first_replies() says why).
  bool Neighbours() {
    const auto t = FrontClock::now();
    first_ = Send("neighbours",
                  std::vector<std::optional<json>>(n_, json::object()));
    for (int i = 0; i < n_; ++i) {
      json j = RoundAnswer(first_[i], "neighbours", &state_[i]);
      if (j.is_null()) continue;
      Result<ShardNeighbours> p = NeighboursFromJson(j);
      if (!p.ok()) {
        state_[i].answered = false;
        state_[i].error = "neighbours: " + p.status().message();
        continue;
      }
      parts_[i] = std::move(*p);
      const ShardNeighbours& a = parts_[i];
      if (!answered_.empty()) {
        const ShardNeighbours& b = *answered_.front();
        if (a.window_frames != b.window_frames ||
            a.per_window != b.per_window || a.clip.starts != b.clip.starts ||
            a.clip.searched != b.clip.searched ||
            a.clip.clip_frames != b.clip.clip_frames ||
            j.value("model", json()) != models_.front()) {
          state_[i].answered = false;
          state_[i].error =
              "neighbours: read the clip otherwise than the first shard "
              "(another model or other window lengths: restart the shards on "
              "one library)";
          continue;
        }
      }
      answered_.push_back(&a);
      models_.push_back(j.value("model", json()));
      if (clip_json_.is_null() && j.contains("clip")) clip_json_ = j["clip"];
      if (j.contains("library") && j["library"].is_object()) {
        windows_ += j["library"].value("windows", 0LL);
        takes_listed_ = j["library"].value("takes", 0LL);
        generations_.push_back(
            j["library"].value("engine_generation", json()).dump());
      }
    }
    neighbours_ms_ = FrontMsSince(t);
    return !answered_.empty();
  }
  const std::vector<ShardReply>& first_replies() const { return first_; }

  // The library's nearest windows, voted on as one node votes.
  void Vote() {
    const auto t = FrontClock::now();
    for (int i = 0; i < n_; ++i) {
      if (!state_[i].answered) continue;
      for (const auto& [space, lists] : parts_[i].found)
        for (const auto& list : lists)
          for (const QueryNeighbour& h : list) shard_of_[h.take] = i;
    }
    const NeighbourLists found = MergeNeighbours(answered_, clip().per_window);
    voted_ = VoteCandidates(rq_, clip().clip, found);
    vote_ms_ = FrontMsSince(t);
  }

  // Round 2: each shard aligns the candidates on its takes; they come back
  // in Vote's order, then Align's sort: the order one node's sort makes.
  void Align() {
    const auto t = FrontClock::now();
    std::vector<std::optional<json>> align(n_);
    for (const QueryCandidate& c : voted_) {
      const int i = shard_of_.at(c.take);
      if (!align[i]) align[i] = json{{"candidates", json::array()}};
      (*align[i])["candidates"].push_back(CandidateJson(c));
    }
    const std::vector<ShardReply> second = Send("align", align);
    std::map<CandidateKey, QueryCandidate> aligned_by_key;
    for (int i = 0; i < n_; ++i) {
      if (!align[i] || !state_[i].answered) continue;
      json j = RoundAnswer(second[i], "align", &state_[i]);
      if (j.is_null()) continue;
      const auto cs = RoundCandidates(j, "align", &state_[i]);
      if (!cs) continue;
      for (const QueryCandidate& c : *cs) aligned_by_key[KeyOf(c, true)] = c;
      if (j.contains("takes") && j["takes"].is_object()) {
        for (const auto& [id, info] : j["takes"].items()) {
          Result<TakeInfo> ti = TakeListingFromJson(info);
          if (ti.ok()) listing_[ti->id] = std::move(*ti);
        }
      }
    }
    for (const QueryCandidate& c : voted_) {
      if (!state_[shard_of_.at(c.take)].answered) continue;
      const auto it = aligned_by_key.find(KeyOf(c, false));
      if (it != aligned_by_key.end() && listing_.count(c.take))
        candidates_.push_back(it->second);
    }
    SortAligned(&candidates_);
    align_ms_ = FrontMsSince(t);
  }

  // Round 3: the shards place the candidates refinement chose.
  void Place() {
    const auto t = FrontClock::now();
    plan_ = PlanRefine(rq_, static_cast<int>(clip().clip.starts.size()),
                       clip().clip.clip_frames, candidates_);
    if (rq_.refine && plan_.count > 0) {
      std::vector<std::optional<json>> place(n_);
      std::vector<std::vector<int>> where(n_);  // positions in candidates_
      for (int ci = 0; ci < plan_.count; ++ci) {
        const int i = shard_of_.at(candidates_[ci].take);
        if (!place[i])
          place[i] =
              json{{"candidates", json::array()}, {"plan", PlanJson(plan_)}};
        (*place[i])["candidates"].push_back(CandidateJson(candidates_[ci]));
        where[i].push_back(ci);
      }
      const std::vector<ShardReply> third = Send("place", place);
      for (int i = 0; i < n_; ++i) {
        if (!place[i] || !state_[i].answered) continue;
        json j = RoundAnswer(third[i], "place", &state_[i]);
        if (j.is_null()) continue;
        const auto cs =
            RoundCandidates(j, "place", &state_[i], where[i].size());
        if (!cs) continue;
        for (std::size_t k = 0; k < where[i].size(); ++k)
          candidates_[where[i][k]] = (*cs)[k];
      }
      // A shard that failed here leaves with all its candidates (its hits
      // are missing, as when it fails earlier); the plan counts the rest.
      std::vector<QueryCandidate> kept;
      int count = 0;
      for (int ci = 0; ci < static_cast<int>(candidates_.size()); ++ci) {
        if (!state_[shard_of_.at(candidates_[ci].take)].answered) continue;
        count += ci < plan_.count;
        kept.push_back(candidates_[ci]);
      }
      candidates_ = std::move(kept);
      plan_.count = count;
    }
    place_ms_ = FrontMsSince(t);
  }

  // Ranked and suppressed as one node does.
  QueryResult Ranked() {
    QueryResult result;
    result.clip_seconds = clip().info.clip_seconds;
    result.window_seconds = clip().info.window_seconds;
    result.query_windows = clip().info.query_windows;
    result.candidates = static_cast<int>(voted_.size());
    RankRefined(rq_, plan_, &candidates_);
    result.placed = static_cast<int>(std::count_if(
        candidates_.begin(), candidates_.end(), [](const auto& c) {
          return c.motion_distance >= 0 || c.frame_distance >= 0;
        }));
    SuppressOverlaps(rq_, clip().fps, candidates_, listing_, &result);
    std::set<std::string> seen;
    for (const ShardNeighbours* p : answered_)
      for (const std::string& note : p->info.notes)
        if (seen.insert(note).second) result.notes.push_back(note);
    const int ok = answered();
    if (ok < n_) {
      result.notes.push_back(
          std::to_string(n_ - ok) + " of " + std::to_string(n_) +
          " shards did not answer every round: the hits are from the others' "
          "takes only (see \"shards\")");
    }
    return result;
  }

  // The shards that answered every round; whole() when all did (a partial
  // answer's hits are not the library's).
  int answered() const {
    return static_cast<int>(
        std::count_if(state_.begin(), state_.end(),
                      [](const ShardState& s) { return s.answered; }));
  }
  bool whole() const { return answered() == n_; }
  int window_frames() const { return clip().window_frames; }
  // The library's state the answer comes from: the model and every
  // shard's engine generation (a far threshold is of one state).
  std::string LibraryState() const {
    return LibraryStateOf(models_.empty() ? json() : models_.front(),
                          generations_);
  }

  // In serve's shape plus the shards' part (front.h); t0: when the request
  // came in.
  json Answer(const QueryResult& result, FrontClock::time_point t0) {
    const int ok = answered();
    json j = QueryResultJson(result);
    for (json& h : j["hits"]) {
      const int i = shard_of_.at(h.value("take_id", 0LL));
      h["shard"] = i;
      ++state_[i].hits;
    }
    json shards = json::array();
    double shards_max = 0;
    for (int i = 0; i < n_; ++i) {
      const ShardState& s = state_[i];
      json e = {{"shard", i},
                {"url", front_.options.shards[i]},
                {"answered", s.answered},
                {"status", s.status},
                {"ms", s.ms},
                {"server_ms", s.server_ms},
                {"hits", s.hits}};
      if (!s.answered) e["error"] = s.error;
      shards_max = std::max(shards_max, s.server_ms);
      shards.push_back(std::move(e));
    }
    j["merge"] = "exact";
    j["model"] = models_.front();
    j["library"] = {{"windows", windows_}, {"takes", takes_listed_}};
    if (!clip_json_.is_null()) j["clip"] = clip_json_;
    j["shards"] = std::move(shards);
    j["shards_answered"] = ok;
    j["shards_total"] = n_;
    j["partial"] = ok < n_;
    // "total": the whole query, as serve's "total" is (the UI shows it).
    const double front_ms = FrontMsSince(t0);
    j["timings_ms"] = {{"neighbours", neighbours_ms_},
                       {"vote", vote_ms_},
                       {"align", align_ms_},
                       {"place", place_ms_},
                       {"shards_max", shards_max},
                       {"far", result.timings.far_ms},
                       {"far_calibrated", result.timings.far_calibrated},
                       {"front", front_ms},
                       {"total", front_ms}};
    return j;
  }

 private:
  // The first shard that answered round 1 read the clip as they all did.
  const ShardNeighbours& clip() const { return *answered_.front(); }

  // The round's body to each shard still in and given `extra` (the query
  // added), at once.
  std::vector<ShardReply> Send(const std::string& round,
                               const std::vector<std::optional<json>>& extra) {
    std::vector<std::optional<std::string>> bodies(n_);
    for (int i = 0; i < n_; ++i) {
      if (!state_[i].answered || !extra[i]) continue;
      json b = *extra[i];
      b["query"] = query_;
      bodies[i] = b.dump();
    }
    return front_.Round("/v1/shard/" + round, bodies);
  }

  const Front::Impl& front_;
  const QueryRequest& rq_;
  const json query_;
  const int n_;
  std::vector<ShardState> state_;
  std::vector<ShardNeighbours> parts_;
  std::vector<const ShardNeighbours*> answered_;  // into parts_
  std::vector<ShardReply> first_;
  json models_ = json::array();
  json clip_json_;  // "return_clip": the first shard's copy of the clip
  std::vector<std::string> generations_;  // per answering shard, as JSON
  long long windows_ = 0, takes_listed_ = 0;
  std::map<std::int64_t, int> shard_of_;  // a take's windows: on one shard
  std::vector<QueryCandidate> voted_, candidates_;
  std::map<std::int64_t, TakeInfo> listing_;
  RefinePlan plan_;
  double neighbours_ms_ = 0, vote_ms_ = 0, align_ms_ = 0, place_ms_ = 0;
};

// Room in a shard's body limit for the candidates and plan the align and
// place rounds add to the query (a few hundred candidates, ~200 B each).
constexpr std::size_t kRoundHeadroomBytes = std::size_t{1} << 20;

// The front reads a request only for the pipeline's choices (k, the match
// mode, the spaces); the shards check it against their own limits.
QueryLimits FrontLimits() {
  QueryLimits lax;
  lax.max_k = std::numeric_limits<int>::max();
  lax.max_clip_s = 1e7;
  lax.max_json_values = 100000;
  return lax;
}

// One node's calibration of `kind` (QueryEngine::Impl::Calibrate) over the
// shards: their eligible takes merged in take order, the same samples
// chosen, each queried through the three rounds. Fails when a shard does
// not list its samples or leaves a round (the threshold would not be the
// library's).
Result<FarThreshold> CalibrateOverShards(const Front::Impl& front,
                                         const FarKind& kind) {
  const std::string key = FarKindKey(kind);
  const std::vector<ShardReply> replies = front.FanOut(
      "GET", "/v1/shard/far?kind=" + httplib::detail::encode_query_param(key),
      httplib::Request());
  std::vector<std::pair<std::int64_t, json>> samples;
  double fps = 0;
  for (const ShardReply& r : replies) {
    const json j = json::parse(r.body, nullptr, false);
    if (r.status != 200 || !j.is_object() || !j.contains("samples") ||
        !j["samples"].is_array()) {
      return IoError(r.url + " did not list its samples (" + ReplyError(r) +
                     ")");
    }
    fps = j.value("fps", 0.0);
    for (const json& sample : j["samples"]) {
      if (!sample.is_object() || !sample.contains("query")) continue;
      samples.emplace_back(sample.value("take", 0LL), sample["query"]);
    }
  }
  std::stable_sort(
      samples.begin(), samples.end(),
      [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<double> best;
  for (std::size_t i : FarSampleIndices(samples.size())) {
    if (front.stopping) return IoError("the front is stopping");
    Result<QueryBody> body = ParseQueryJson(samples[i].second, FrontLimits());
    if (!body.ok()) continue;
    ExactRun run(front, body->request, samples[i].second);
    // A sample no shard answers (a single-take library) does not count, as
    // on one node.
    if (!run.Neighbours()) continue;
    run.Vote();
    run.Align();
    run.Place();
    if (!run.whole())
      return IoError("a shard left the rounds while it was measured");
    const QueryResult r = run.Ranked();
    if (FarSampleCounts(r, kind, fps)) best.push_back(r.hits.front().match);
  }
  return FarThresholdOf(best);
}

// The threshold of `kind` in library `state`: the one kept, else measured
// (unlocked: other queries go on; the same figures whoever measures them)
// and kept. *measured says which.
Result<FarThreshold> FarOverShards(const Front::Impl& front,
                                   const std::string& state,
                                   const FarKind& kind, bool* measured) {
  const std::string key = FarKindKey(kind);
  *measured = false;
  if (std::optional<FarThreshold> known = front.KnownFar(state, key))
    return *known;
  Result<FarThreshold> t = CalibrateOverShards(front, kind);
  if (!t.ok()) return t.status();
  *measured = true;
  front.KeepFar(state, key, *t);
  return *t;
}

// Sets result->far as one node does (QueryEngine::Impl::FarCheck): the best
// hit against the threshold of its kind, measured on first use.
void JudgeFarOverShards(const Front::Impl& front, const QueryRequest& rq,
                        const ExactRun& run, QueryResult* result) {
  if (!rq.check_far || result->hits.empty() || !run.whole()) return;
  const QueryHit& h = result->hits.front();
  Result<search::Space> space = search::ParseSpace(h.space);
  if (!space.ok()) return;
  const FarKind kind{rq.match, h.match_by, *space, run.window_frames()};
  Result<FarThreshold> t = FarOverShards(front, run.LibraryState(), kind,
                                         &result->timings.far_calibrated);
  if (!t.ok()) {
    result->notes.push_back("far: not judged: " + t.status().message());
    return;
  }
  JudgeFar(rq.match, *t, result);
}

}  // namespace

void Front::Impl::ExactQuery(const std::string& body_text,
                             httplib::Response& res) const {
  const auto t0 = FrontClock::now();
  Result<QueryBody> body = ParseQueryJsonText(body_text, FrontLimits());
  if (!body.ok()) {
    if (body.status().code() == StatusCode::kParseError)
      return FrontError(res, 400, "bad_json", body.status().message());
    return FrontError(res, 400, "invalid_argument", body.status().message());
  }
  ExactRun run(*this, body->request, json::parse(body_text, nullptr, false));
  if (!run.Neighbours()) {
    // No shard answered: its error (every shard reads a request alike), or
    // a 503 naming each, as the one-round merge says it.
    Merged m = MergeQueryReplies(run.first_replies(), body->request.k,
                                 options.deadline_s);
    if (m.status == 503) res.set_header("Retry-After", "1");
    res.status = m.status;
    res.set_content(m.body.dump(), "application/json");
    return;
  }
  run.Vote();
  run.Align();
  run.Place();
  QueryResult result = run.Ranked();
  const auto far_t0 = FrontClock::now();
  JudgeFarOverShards(*this, body->request, run, &result);
  result.timings.far_ms = FrontMsSince(far_t0);
  const json answer = run.Answer(result, t0);
  res.status = 200;
  res.set_content(answer.dump(), "application/json");
}

void Front::Impl::Install() {
  http.new_task_queue = [this] {
    return new httplib::ThreadPool(static_cast<std::size_t>(options.threads));
  };
  http.set_payload_max_length(options.max_body_bytes);
  http.set_tcp_nodelay(true);
  http.set_pre_routing_handler(
      [this](const httplib::Request& req, httplib::Response& res) {
        if (!options.token.empty() && req.path.rfind("/v1/", 0) == 0 &&
            req.path != "/v1/health") {
          const std::string auth = req.get_header_value("Authorization");
          if (auth.rfind("Bearer ", 0) != 0 ||
              !SameFrontToken(auth.substr(7), options.token)) {
            res.set_header("WWW-Authenticate", "Bearer");
            FrontError(res, 401, "unauthorized",
                       "this front needs a token: send 'Authorization: Bearer "
                       "TOKEN'");
            return httplib::Server::HandlerResponse::Handled;
          }
        }
        return httplib::Server::HandlerResponse::Unhandled;
      });
  http.Get("/v1/health",
           [this](const httplib::Request&, httplib::Response& res) {
             res.set_content(json({{"status", "ok"},
                                   {"role", "front"},
                                   {"shards", options.shards.size()}})
                                 .dump(),
                             "application/json");
           });
  http.Get("/v1/ready", [this](const httplib::Request& req,
                               httplib::Response& res) {
    const std::vector<ShardReply> replies = FanOut("GET", "/v1/ready", req);
    json shards = json::array();
    bool all = true;
    long long windows = 0;
    // Every shard lists the whole library; the first ready one's counts.
    json takes, sessions, first_model;
    std::set<std::string> models;  // as JSON text
    for (std::size_t i = 0; i < replies.size(); ++i) {
      const ShardReply& r = replies[i];
      json entry = {{"shard", i}, {"url", r.url}, {"ready", r.status == 200}};
      json j = json::parse(r.body, nullptr, false);
      if (r.status == 200 && j.is_object()) {
        windows += j.value("windows", 0LL);
        entry["windows"] = j.value("windows", 0LL);
        const json model = j.value("model", json());
        entry["model"] = model;
        entry["library_generation"] = j.value("library_generation", json());
        if (models.insert(model.dump()).second && first_model.is_null())
          first_model = model;
        if (takes.is_null()) takes = j.value("takes", json());
        if (sessions.is_null()) sessions = j.value("sessions", json());
        if (j.contains("shard")) entry["range"] = j["shard"];
      } else {
        entry["error"] = ReplyError(r);
        all = false;
      }
      shards.push_back(std::move(entry));
    }
    json body = {{"ready", all && models.size() == 1},
                 {"sessions", sessions},
                 {"takes", takes},
                 {"windows", windows},
                 {"shards", shards}};
    if (models.size() == 1) body["model"] = first_model;
    if (!all) {
      body["error"] = {
          {"code", "not_ready"},
          {"message", "not every shard is ready (see \"shards\")"}};
    } else if (models.size() > 1) {
      // Their windows would not compare: the exact front refuses the mix.
      body["error"] = {{"code", "not_ready"},
                       {"message",
                        "the shards serve different models (see \"shards\"): "
                        "activate one model on the library and let them "
                        "reload"}};
    }
    res.status = body["ready"].get<bool>() ? 200 : 503;
    res.set_content(body.dump(), "application/json");
  });
  http.Post("/v1/query", [this](const httplib::Request& req,
                                httplib::Response& res) {
    const std::string type = MediaType(req.get_header_value("Content-Type"));
    std::optional<MotionFormat> named;
    std::string note;  // why an upload goes the one-round way
    if (!options.merge_hits && type == "application/json") {
      if (!req.params.empty()) {
        return FrontError(res, 400, "invalid_argument",
                          "with a JSON body, give every field in the body, "
                          "not as URL parameters");
      }
      return ExactQuery(req.body, res);
    }
    if (!options.merge_hits && IsUploadType(type, &named) &&
        !req.body.empty()) {
      // The rounds resend the query as JSON: the upload becomes the JSON
      // body that asks the same ("bvh" or "file_base64").
      // Parameters it cannot convert go to the shards as they are, whose
      // 400 names them as one node's does.
      Result<json> q = UploadAsQueryJson(
          req.params, req.body, named == MotionFormat::kBvh, FrontLimits());
      if (q.ok()) {
        std::string text = q->dump();
        // A shard takes a body as large as the front does; the align and
        // place rounds add their candidates to the query.
        if (text.size() + kRoundHeadroomBytes <= options.max_body_bytes)
          return ExactQuery(text, res);
        note =
            "the upload was merged in one round (each shard's own hits): "
            "as JSON it is " +
            HumanNumber(static_cast<double>(text.size()) / (1 << 20)) +
            " MB, too large to resend to the shards in three rounds";
      }
    }
    const auto t0 = FrontClock::now();
    const std::vector<ShardReply> replies =
        FanOut("POST", PathWithParams(req), req);
    Merged m = MergeQueryReplies(replies, RequestedK(req), options.deadline_s);
    if (m.status == 200) {
      const double front_ms = FrontMsSince(t0);
      m.body["timings_ms"]["front"] = front_ms;
      m.body["timings_ms"]["total"] = front_ms;
    }
    if (m.status == 200 && !note.empty()) m.body["notes"].push_back(note);
    if (m.status == 503) res.set_header("Retry-After", "1");
    res.status = m.status;
    res.set_content(m.body.dump(), "application/json");
  });
  // Listings, motion and exports (also onto a posted skeleton): every
  // shard holds the whole library's.
  http.Get("/v1/.*",
           [this](const httplib::Request& req, httplib::Response& res) {
             Forward("GET", req, res);
           });
  http.Post(R"(/v1/takes/\d+/export\.(bvh|glb))",
            [this](const httplib::Request& req, httplib::Response& res) {
              Forward("POST", req, res);
            });
  // The browser UI, whose API calls then come to the front.
  http.Get(".*", [](const httplib::Request& req, httplib::Response& res) {
    if (ServeUiFile(req, res) != UiFile::kServed) {
      FrontError(res, 404, "not_found",
                 "no such page; the UI is at / and the API under /v1");
    }
  });
  http.set_error_handler([](const httplib::Request& req,
                            httplib::Response& res) {
    if (!res.body.empty()) return;
    if (res.status == 404) {
      FrontError(res, 404, "not_found",
                 req.method + " " + req.path +
                     ": the front answers POST /v1/query, GET /v1/health, "
                     "/v1/ready, the shards' other GET routes under /v1, "
                     "POST /v1/takes/{id}/export.{bvh,glb} and the UI at /");
    } else if (res.status == 413) {
      FrontError(res, 413, "too_large",
                 "the request body is larger than this front accepts "
                 "(--max-body-mb)");
    } else if (res.status >= 400) {
      FrontError(res, res.status, "bad_request",
                 "the request could not be read (HTTP " +
                     std::to_string(res.status) + ")");
    }
  });
  http.set_exception_handler(
      [](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
        FrontError(res, 500, "internal", "the front failed on this request");
      });
}

Front::Front(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Front::~Front() { Stop(); }

Result<std::unique_ptr<Front>> Front::Create(const FrontOptions& options) {
  if (options.shards.empty()) {
    return InvalidArgument("a front needs at least one shard URL");
  }
  if (!IsLoopbackHost(options.host) && options.token.empty() &&
      !options.insecure) {
    return InvalidArgument("--host " + options.host +
                           " is not a loopback address: give --token (or "
                           "--insecure to serve without one)");
  }
  if (!(options.deadline_s > 0) || options.threads < 1) {
    return InvalidArgument("the deadline must be above 0 s and threads >= 1");
  }
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->Install();
  return std::unique_ptr<Front>(new Front(std::move(impl)));
}

Status Front::Start() {
  Impl& m = *impl_;
  Result<int> port = BindListener(m.http, m.options.host, m.options.port);
  if (!port.ok()) return port.status();
  m.port = *port;
  m.listener = std::thread([&m] { m.http.listen_after_bind(); });
  if (!m.options.merge_hits) m.far_warmer = std::thread([&m] { m.WarmFar(); });
  return Status::Ok();
}

void Front::Impl::WarmFar() {
  // Until every shard lists the kinds it answers (they may still be
  // loading), then each kind; a query may measure one first.
  std::vector<std::string> kinds;
  std::string state;
  while (!stopping) {
    const std::vector<ShardReply> replies =
        FanOut("GET", "/v1/shard/far", httplib::Request());
    kinds.clear();
    json model;
    std::vector<std::string> generations;
    for (const ShardReply& r : replies) {
      const json j = json::parse(r.body, nullptr, false);
      if (r.status != 200 || !j.is_object() || !j.contains("kinds")) break;
      if (generations.empty()) {
        model = j.value("model", json());
        for (const json& k : j["kinds"])
          if (k.is_string()) kinds.push_back(k.get<std::string>());
      }
      generations.push_back(j.value("library", json::object())
                                .value("engine_generation", json())
                                .dump());
    }
    if (generations.size() == replies.size()) {
      state = LibraryStateOf(model, generations);
      break;
    }
    for (int i = 0; i < 10 && !stopping; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  for (const std::string& key : kinds) {
    if (stopping) return;
    Result<FarKind> kind = ParseFarKindKey(key);
    bool measured = false;
    if (kind.ok()) (void)FarOverShards(*this, state, *kind, &measured);
  }
}

int Front::port() const { return impl_->port; }

void Front::Stop() {
  if (!impl_) return;
  impl_->stopping = true;
  impl_->http.stop();
  if (impl_->listener.joinable()) impl_->listener.join();
  if (impl_->far_warmer.joinable()) impl_->far_warmer.join();
}

}  // namespace mocapdb::server
