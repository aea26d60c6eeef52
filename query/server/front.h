// `mocapdb front`: one query fanned out to the shards of a library
// (`mocapdb serve --shard i/N`, query/shard_windows.h), answered as one.
//
// POST /v1/query goes to every shard at once with a deadline; the hits of
// the shards that answered are merged by their `match` figure (each shard
// ranks its own takes by it, and a take is on one shard only, so the
// best k of the union are the best k of the library: docs/scaling.md says
// where that is exact and where it is not), and the reply says which
// shards answered ("shards", "partial"). Some shards: 200 with the hits of
// those; none: 503. Other GET routes under /v1 (takes, motion, ...) go to
// the first shard that answers: every shard lists the whole library.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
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
