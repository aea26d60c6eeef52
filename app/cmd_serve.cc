// mocapdb serve: the library behind an HTTP/JSON API and the browser UI.
#include <signal.h>

#include <boost/program_options.hpp>
#include <cstdio>
#include <string>
#include <thread>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/server/server.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunServe(int argc, char** argv) {
  server::ServerOptions o;
  o.library_path = DefaultDbPath();
  double max_body_mb = 16;
  std::string shard;
  po::options_description visible(
      "usage: mocapdb serve [--db LIB] [--host 127.0.0.1] [--port 8080] "
      "[--threads N]\n"
      "                     [--shard i/N] [--exact]\n"
      "                     [--token T | --insecure] [--max-body-mb 16]\n\n"
      "Serves the library: an HTTP/JSON API under /v1 and the browser UI at\n"
      "/ (open http://HOST:PORT/). The model and search indexes load once;\n"
      "takes that another process ingests appear without a restart. Binds\n"
      "to the loopback address unless --host says otherwise, which then\n"
      "needs --token (clients send 'Authorization: Bearer T') or\n"
      "--insecure. SIGINT or SIGTERM stop it after the requests in\n"
      "progress. See docs/api.md for the routes.\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "db", po::value<std::string>(&o.library_path),
      "library file (default $MOCAPDB_DB or ./mocapdb.db)")(
      "host", po::value<std::string>(&o.host)->default_value("127.0.0.1"),
      "address to listen on")("port",
                              po::value<int>(&o.port)->default_value(8080),
                              "port (0: any free port, printed)")(
      "threads", po::value<int>(&o.threads)->default_value(0),
      "connection workers (0: max(32, 8 x cores))")(
      "token", po::value<std::string>(&o.token),
      "require 'Authorization: Bearer T' on /v1 (but /v1/health)")(
      "insecure", po::bool_switch(&o.insecure),
      "allow a non-loopback --host without --token")(
      "max-body-mb", po::value<double>(&max_body_mb)->default_value(16),
      "largest request body (an uploaded BVH), MB")(
      "poll", po::value<double>(&o.poll_s)->default_value(1.0),
      "seconds between checks for takes ingested by other processes")(
      "shard", po::value<std::string>(&shard),
      "i/N: search only the takes of hash range i of N (0 to N-1), for "
      "'mocapdb front' (docs/scaling.md)")(
      "exact", po::bool_switch(&o.engine.exact),
      "search each space by an exact scan of its stored vectors, not its "
      "approximate index (a front over exact shards gives one node's hits)");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("serve", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (o.threads < 0 || o.threads > 1024) {
    std::fprintf(stderr, "mocapdb serve: --threads must be from 0 to 1024\n");
    return kExitUsage;
  }
  if (!(max_body_mb > 0 && max_body_mb <= 4096)) {
    std::fprintf(stderr,
                 "mocapdb serve: --max-body-mb must be above 0 and at most "
                 "4096\n");
    return kExitUsage;
  }
  if (!(o.poll_s >= 0.05 && o.poll_s <= 3600)) {
    std::fprintf(stderr, "mocapdb serve: --poll must be 0.05 to 3600 s\n");
    return kExitUsage;
  }
  o.max_body_bytes = static_cast<std::size_t>(max_body_mb * (1 << 20));
  if (!shard.empty()) {
    Result<ShardSpec> spec = ParseShardSpec(shard);
    if (!spec.ok()) {
      std::fprintf(stderr, "mocapdb serve: %s\n",
                   spec.status().message().c_str());
      return kExitUsage;
    }
    o.engine.shard = *spec;
  }
  // SIGINT/SIGTERM are taken by sigwait below, on this thread: block them
  // before any other thread starts, so none of those gets them.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);  // a client that hangs up is not fatal

  Result<std::unique_ptr<server::Server>> s = server::Server::Create(o);
  if (!s.ok()) return Fail("serve", s.status());
  if (Status st = (*s)->Start(); !st.ok()) return Fail("serve", st);
  std::printf("mocapdb serve: listening on http://%s:%d/ (library %s)\n",
              o.host.find(':') != std::string::npos
                  ? ("[" + o.host + "]").c_str()
                  : o.host.c_str(),
              (*s)->port(), o.library_path.c_str());
  std::fflush(stdout);
  std::thread announce([&] {
    if (!(*s)->WaitLoaded(3600)) return;
    auto snap = (*s)->snapshot();
    if (snap->engine) {
      std::printf(
          "mocapdb serve: ready: model %lld, %lld windows, %zu takes in %zu "
          "sessions (model and indexes loaded in %.0f ms)\n",
          static_cast<long long>(snap->engine->model_id()),
          static_cast<long long>(snap->windows), snap->takes.size(),
          snap->sessions.size(), snap->engine_open_ms);
    } else {
      std::printf("mocapdb serve: not ready for queries: %s\n",
                  snap->not_ready.c_str());
    }
    std::fflush(stdout);
  });
  int sig = 0;
  sigwait(&stop_signals, &sig);
  std::printf("mocapdb serve: %s: stopping\n",
              sig == SIGINT ? "SIGINT" : "SIGTERM");
  std::fflush(stdout);
  (*s)->Stop();
  announce.join();
  return kExitOk;
}

}  // namespace mocapdb::cli
