// `mocapdb front`: one query fanned out to the shards of a library
// (`mocapdb serve --shard i/N`, query/shard_windows.h), answered as one.
//
// POST /v1/query (by default, the exact front): round 1 asks every shard
// for its nearest windows of each query window; the front keeps the
// library's nearest (the nearest of the shards' nearest) and votes the
// candidates as one node does; round 2 has each shard align the candidates
// on its takes; the front orders them and chooses those refinement places;
// round 3 has their shards place them; the front ranks and suppresses as
// one node does (search_query.h: the stages both call). With exact search
// on the shards (serve --exact) the hits are one node's exactly.
//
// With --merge hits, POST /v1/query goes to every shard at once with a
// deadline; the hits of the shards that answered are merged by their `match`
// figure (each shard ranks its own takes by it, and a take is on one shard
// only, so the best k of the union are the best k of the library:
// docs/scaling.md says where that is exact and where it is not), and the reply
// says which shards answered ("shards", "partial"). Some shards: 200 with the
// hits of those; none: 503. Other GET routes under /v1 (takes, motion, ...)
// and the exports onto a posted skeleton go to the first shard that answers:
// every shard lists the whole library. The front serves the browser UI at /.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "engine/base/status.h"

namespace mocapdb::server {

struct FrontOptions {
  std::vector<std::string> shards;  // base URLs: http://HOST:PORT
  std::string host = "127.0.0.1";
  int port = 8090;          // 0: any free port; port() says which
  std::string token;        // "Authorization: Bearer TOKEN" from clients
  bool insecure = false;    // a non-loopback host without a token
  std::string shard_token;  // sent to the shards
  double deadline_s = 2.0;  // a shard answering later is not waited for
                            // (per round of the exact front)
  // POST /v1/query: false, the exact front (the shards' nearest windows,
  // then the pipeline's global choices on the front, in three rounds);
  // true, one round: each shard answers the query, their hits merged.
  bool merge_hits = false;
  int threads = 32;
  std::size_t max_body_bytes = std::size_t{16} << 20;
};

// One shard's reply to a fanned-out request.
struct ShardReply {
  std::string url;
  int status = 0;     // HTTP status; 0: no answer (see error)
  std::string error;  // why there is no usable answer
  double ms = 0;
  std::string body;
  // The answer's headers but the connection's own (Content-Length, ...):
  // Content-Type, an export's Content-Disposition, the f32 motion's
  // X-Mocapdb-*.
  std::vector<std::pair<std::string, std::string>> headers;
};

// The merged reply to a query: the HTTP status and the JSON body. `k` is
// the hits asked for. Pure (a test calls it on made-up replies).
struct Merged {
  int status = 200;
  nlohmann::json body;
};
Merged MergeQueryReplies(const std::vector<ShardReply>& replies, int k,
                         double deadline_s);

// "URL,URL,...": each http://HOST:PORT (no path); at least one.
Result<std::vector<std::string>> ParseShardUrls(const std::string& list);

class Front {
 public:
  static Result<std::unique_ptr<Front>> Create(const FrontOptions& options);
  ~Front();        // Stop()
  Status Start();  // binds and serves on background threads
  int port() const;
  void Stop();

  struct Impl;

 private:
  explicit Front(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocapdb::server
