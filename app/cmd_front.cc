// mocapdb front: one query endpoint over the shards of a library.
#include <signal.h>

#include <boost/program_options.hpp>
#include <cstdio>
#include <string>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/server/front.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunFront(int argc, char** argv) {
  server::FrontOptions o;
  std::string shards;
  double max_body_mb = 16;
  std::string merge = "exact";
  po::options_description visible(
      "usage: mocapdb front --shards URL,URL,... [--host 127.0.0.1] "
      "[--port 8090]\n"
      "                     [--deadline 2] [--token T | --insecure] "
      "[--shard-token T]\n"
      "                     [--merge exact|hits]\n\n"
      "Answers POST /v1/query over the shards of one library (each a\n"
      "'mocapdb serve --shard i/N'). By default as one node would: the\n"
      "shards' nearest windows are merged and voted on here, the shards\n"
      "align and place the chosen candidates (three rounds, each within\n"
      "--deadline seconds). --merge hits: one round, each shard answers\n"
      "the query and their hits are merged. The reply's \"shards\" says which\n"
      "answered; a query is a 200 with \"partial\": true when some did not\n"
      "and a 503 when none did. GET /v1/ready is 200 when every shard is\n"
      "ready on one model; other GET routes under /v1 and the exports onto\n"
      "a posted skeleton go to the first shard that answers. The browser UI\n"
      "is at /. See docs/scaling.md.\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "shards", po::value<std::string>(&shards),
      "the shards' base URLs, comma-separated: http://HOST:PORT,...")(
      "host", po::value<std::string>(&o.host)->default_value("127.0.0.1"),
      "address to listen on")("port",
                              po::value<int>(&o.port)->default_value(8090),
                              "port (0: any free port, printed)")(
      "deadline", po::value<double>(&o.deadline_s)->default_value(2.0),
      "seconds a shard may take to answer")(
      "threads", po::value<int>(&o.threads)->default_value(32),
      "connection workers")(
      "token", po::value<std::string>(&o.token),
      "require 'Authorization: Bearer T' on /v1 (but /v1/health)")(
      "insecure", po::bool_switch(&o.insecure),
      "allow a non-loopback --host without --token")(
      "shard-token", po::value<std::string>(&o.shard_token),
      "the token the shards require")(
      "max-body-mb", po::value<double>(&max_body_mb)->default_value(16),
      "largest request body (an uploaded clip), MB")(
      "merge", po::value<std::string>(&merge)->default_value("exact"),
      "exact: the front runs the pipeline's global stages; hits: merge the "
      "shards' finished hits");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("front", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  Result<std::vector<std::string>> urls = server::ParseShardUrls(shards);
  if (!urls.ok()) {
    std::fprintf(stderr, "mocapdb front: %s\n",
                 urls.status().message().c_str());
    return kExitUsage;
  }
  o.shards = std::move(*urls);
  if (merge != "exact" && merge != "hits") {
    std::fprintf(stderr, "mocapdb front: --merge must be exact or hits\n");
    return kExitUsage;
  }
  o.merge_hits = merge == "hits";
  if (!(o.deadline_s > 0 && o.deadline_s <= 600) || o.threads < 1 ||
      o.threads > 1024 || !(max_body_mb > 0 && max_body_mb <= 4096)) {
    std::fprintf(stderr,
                 "mocapdb front: --deadline must be above 0 and at most 600 "
                 "s, --threads 1 to 1024, --max-body-mb above 0 and at most "
                 "4096\n");
    return kExitUsage;
  }
  o.max_body_bytes = static_cast<std::size_t>(max_body_mb * (1 << 20));
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);
  Result<std::unique_ptr<server::Front>> f = server::Front::Create(o);
  if (!f.ok()) return Fail("front", f.status());
  if (Status st = (*f)->Start(); !st.ok()) return Fail("front", st);
  std::printf("mocapdb front: listening on http://%s:%d/ over %zu shards\n",
              o.host.c_str(), (*f)->port(), o.shards.size());
  std::fflush(stdout);
  int sig = 0;
  sigwait(&stop_signals, &sig);
  std::printf("mocapdb front: %s: stopping\n",
              sig == SIGINT ? "SIGINT" : "SIGTERM");
  std::fflush(stdout);
  (*f)->Stop();
  return kExitOk;
}

}  // namespace mocapdb::cli
