// `mocapdb serve`: the library, its model and indexes kept warm behind an
// HTTP/JSON API under /v1, and the browser UI at /.
//
// Routes (docs/api.md documents the shapes):
//   GET  /v1/health  /v1/ready  /v1/metrics  /v1/sessions
//   GET  /v1/takes?session=&label=&q=&skeleton=&min_s=&max_s=&limit=&cursor=
//   GET  /v1/takes/{id}  /v1/takes/{id}/motion?start=&end=&fps=&format=
//   GET  /v1/takes/{id}/keyframes  /v1/takes/{id}/export.bvh?start=&end=
//   POST /v1/query
// Errors are {"error": {"code", "message"}} with 400 (bad input), 401 (no
// or wrong token), 404, 405, 408 (a head or body too slow), 413 (body too
// large), 414 (request line), 415 (content type), 431 (head too large) or
// 503 (not ready, or overloaded); a 500 is a fault of the server, never of
// the request (docs/api.md "Limits and errors").
//
// Threads: a fixed pool serves connections with a bounded backlog (see
// task_queue.h); queries run on the pool's threads against the snapshot
// they started under (snapshot.h), which a poller replaces when another
// process commits to the library. No request value reaches the file
// system: takes come from the library by id, uploads are parsed in memory,
// and the UI's files are compiled in.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string>

#include "engine/base/status.h"
#include "query/search_query.h"
#include "query/server/conn_guard.h"
#include "query/server/request_parse.h"
#include "query/server/snapshot.h"

namespace mocapdb::server {

struct ServerOptions {
  std::string library_path;
  std::string host = "127.0.0.1";
  int port = 8080;  // 0: any free port; port() says which
  // Connection workers; 0: max(32, 8 x cores). A kept-alive connection
  // holds its worker, and queries run on them: more workers than cores
  // share the CPU fairly instead of making later clients wait for a
  // connection to close (p99 at 32 clients, results/serve.md).
  int threads = 0;
  int queue = 0;          // connections waiting for a worker; 0: 4 x threads
  std::string token;      // when set: "Authorization: Bearer TOKEN" on /v1
  bool insecure = false;  // allow a non-loopback host without a token
  std::size_t max_body_bytes = std::size_t{16} << 20;
  // A read or write that stalls this long closes the connection; an idle
  // keep-alive connection is closed after keep_alive_timeout_s.
  int read_timeout_s = 5, write_timeout_s = 5, keep_alive_timeout_s = 5;
  int keep_alive_max = 20;  // requests per connection, then it is recycled
  // Request heads, slow requests and large bodies at once (conn_guard.h).
  GuardLimits guard;
  double poll_s = 1.0;  // how often the library is checked for commits
  QueryLimits limits;
  int max_motion_fps = 120;
  std::size_t max_motion_values = std::size_t{24} << 20;  // floats a reply
  QueryEngineOptions engine;  // threads 1: requests run in parallel instead
  // Tests: runs before a new engine's warm-up queries (snapshot.h).
  std::function<void()> before_warm;
  ServerOptions() { engine.threads = 1; }
};

// "localhost", 127.0.0.0/8 or ::1.
bool IsLoopbackHost(const std::string& host);
// A non-loopback host needs a token or `insecure`; the message says so.
Status CheckExposure(const ServerOptions& options);

class Server {
 public:
  // Opens the library (read-only); nothing is bound yet.
  static Result<std::unique_ptr<Server>> Create(const ServerOptions& options);
  ~Server();  // Stop()

  // Binds, serves on background threads, and loads the listings, then the
  // model and indexes, in the background (/v1/ready answers 503 until then).
  Status Start();
  int port() const;
  // Until the model and indexes are loaded, or it is known they cannot be
  // (no model): false past timeout_s.
  bool WaitLoaded(double timeout_s) const;
  // Checks the library for commits now (the poller does it every poll_s).
  Status Refresh();
  // Stops accepting, finishes the requests in progress, joins the threads.
  void Stop();

  std::shared_ptr<const Snapshot> snapshot() const;

  struct Impl;

 private:
  explicit Server(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocapdb::server
