// `mocapdb serve` soaked: 8 clients query and list without a pause while
// another process ingests a new session every --ingest-every seconds and
// the server reloads. Checked on every answer: a 200, and each hit's take
// in the library state (generation) the answer names: takes are only added
// (new ids, in order) here, so a state of N takes holds the first N ids of
// the final library. Sampled every few seconds: the server's resident
// memory and open descriptors; per minute: p50/p99 of each route.
//
//   build/benchmarks/soak_bench --binary build/mocapdb [--db LIB]
//       [--minutes 10] [--clients 8] [--ingest-every 30] [--out FILE.md]
//       [--smoke]
//
// Without --db it builds a library of 40 synthetic takes (mocapdb synth,
// encoded by the shipped model). --smoke: 1 minute, an ingest every 10 s,
// memory reported but not checked.
// Exits 1 when an answer failed or was inconsistent, memory after warm-up
// (the first fifth of the run) moved by more than 10 %, or the descriptors
// grew by more than the clients' connections.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
// Last: <resolv.h>, which it includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace fs = std::filesystem;
using mocapdb::bench::Clock;
using mocapdb::bench::Since;
using mocapdb::bench::StatusKb;
using nlohmann::json;

namespace {

struct Args {
  std::string binary, db, out;
  double minutes = 10, ingest_every = 30;
  int clients = 8, takes_per_session = 3;
  bool smoke = false;
  std::string command;
};

// Runs the binary with args, waits, and returns its exit code.
int Run(const std::string& binary, const std::vector<std::string>& args) {
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> argv = {const_cast<char*>(binary.c_str())};
    for (const std::string& a : args)
      argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const int null = open("/dev/null", O_WRONLY);
    dup2(null, 1);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
}

int OpenFds(pid_t pid) {
  int n = 0;
  std::error_code ec;
  for (auto it =
           fs::directory_iterator("/proc/" + std::to_string(pid) + "/fd", ec);
       !ec && it != fs::directory_iterator(); it.increment(ec)) {
    ++n;
  }
  return n;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::lround(p * (v.size() - 1)))];
}

std::unique_ptr<httplib::Client> Client(int port) {
  auto c = std::make_unique<httplib::Client>("127.0.0.1", port);
  c->set_keep_alive(true);
  c->set_tcp_nodelay(true);
  c->set_read_timeout(60, 0);
  return c;
}

// Every take of the library by id, through the API's pages; `long_ids`
// gets those of at least min_s seconds.
std::vector<std::int64_t> AllTakes(
    int port, std::int64_t* generation,
    std::vector<std::int64_t>* long_ids = nullptr, double min_s = 0) {
  std::vector<std::int64_t> ids;
  auto c = Client(port);
  std::string cursor;
  for (;;) {
    auto r = c->Get("/v1/takes?limit=500" +
                    (cursor.empty() ? "" : "&cursor=" + cursor));
    if (!r || r->status != 200) return {};
    const json j = json::parse(r->body);
    for (const json& t : j["takes"]) {
      ids.push_back(t["id"]);
      if (long_ids != nullptr && t["duration_s"].get<double>() >= min_s)
        long_ids->push_back(t["id"]);
    }
    if (generation != nullptr) *generation = j["generation"];
    if (j["next_cursor"].is_null()) break;
    cursor = j["next_cursor"];
  }
  return ids;
}

// One answer, as the client saw it.
struct Answer {
  double at_s = 0, ms = 0;
  bool query = false, ok = false;
  std::string why;  // a failure: its status and error code
  std::int64_t generation = 0, takes = 0;  // the state it names (queries)
  std::vector<std::int64_t> hits;
};

struct Sample {
  double at_s = 0;
  std::int64_t rss_kb = 0;
  int fds = 0;
};

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 0; i < argc; ++i) {
    if (i > 0) a.command += ' ';
    a.command += argv[i];
  }
  for (int i = 1; i < argc; ++i) {
    const std::string f = argv[i];
    if (f == "--binary")
      a.binary = mocapdb::bench::NextArg(argc, argv, &i);
    else if (f == "--db")
      a.db = mocapdb::bench::NextArg(argc, argv, &i);
    else if (f == "--out")
      a.out = mocapdb::bench::NextArg(argc, argv, &i);
    else if (f == "--minutes")
      a.minutes =
          mocapdb::bench::ToReal(f, mocapdb::bench::NextArg(argc, argv, &i));
    else if (f == "--ingest-every")
      a.ingest_every =
          mocapdb::bench::ToReal(f, mocapdb::bench::NextArg(argc, argv, &i));
    else if (f == "--clients")
      a.clients = static_cast<int>(mocapdb::bench::ToInteger(
          f, mocapdb::bench::NextArg(argc, argv, &i)));
    else if (f == "--smoke")
      a.smoke = true;
    else {
      std::fprintf(stderr,
                   "usage: soak_bench --binary MOCAPDB [--db LIB] [--minutes "
                   "10] [--clients 8] [--ingest-every 30] [--out FILE.md] "
                   "[--smoke]\n");
      return 2;
    }
  }
  if (a.smoke) {
    a.minutes = 1;
    a.ingest_every = 10;
  }
  if (a.binary.empty() || a.minutes <= 0 || a.clients < 1 ||
      a.ingest_every <= 0) {
    std::fprintf(stderr, "soak_bench: --binary is needed; durations > 0\n");
    return 2;
  }
  signal(SIGPIPE, SIG_IGN);
  const fs::path scratch =
      fs::temp_directory_path() / ("soak_bench_" + std::to_string(getpid()));
  fs::create_directories(scratch);
  const std::string db = (scratch / "lib.db").string();
  if (!a.db.empty()) {
    fs::copy_file(a.db, db);
  } else {
    const std::string data = (scratch / "base").string();
    if (Run(a.binary, {"synth", data, "--takes", "40", "--seed", "1"}) != 0 ||
        Run(a.binary, {"ingest", "--db", db, "--session", "base", "--quiet",
                       data}) != 0) {
      std::fprintf(stderr, "soak_bench: could not build the library\n");
      return 1;
    }
  }

  // ---- the server
  int port = 0;
  pid_t server = -1;
  {
    int out[2];
    if (pipe(out) != 0) return 1;
    server = fork();
    if (server == 0) {
      dup2(out[1], 1);
      close(out[0]);
      execl(a.binary.c_str(), a.binary.c_str(), "serve", "--db", db.c_str(),
            "--port", "0", "--poll", "0.5", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    std::string line;
    char c = 0;
    while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
    close(out[0]);
    const std::size_t at = line.find("127.0.0.1:");
    if (at == std::string::npos) {
      std::fprintf(stderr, "soak_bench: the server said '%s'\n", line.c_str());
      return 1;
    }
    port = std::stoi(line.substr(at + 10));
    const auto t0 = Clock::now();
    auto client = Client(port);
    for (;;) {
      auto r = client->Get("/v1/ready");
      if (r && r->status == 200) break;
      if (Since(t0) > 300) {
        std::fprintf(stderr, "soak_bench: not ready after 300 s\n");
        kill(server, SIGTERM);
        return 1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  std::int64_t generation0 = 0;
  // Queried: takes longer than the 2 s range.
  std::vector<std::int64_t> targets;
  const std::vector<std::int64_t> takes0 =
      AllTakes(port, &generation0, &targets, 2.5);
  if (targets.empty()) return 1;

  // ---- clients, ingest, samples
  const double seconds = a.minutes * 60;
  std::atomic<bool> stop{false};
  std::mutex mu;
  std::vector<Answer> answers;
  std::vector<Sample> samples;
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int c = 0; c < a.clients; ++c) {
    threads.emplace_back([&, c] {
      auto client = Client(port);
      std::mt19937_64 rng(7 + c);
      std::vector<Answer> mine;
      for (int i = 0; !stop; ++i) {
        Answer ans;
        ans.query = (i + c) % 2 == 0;
        const auto q0 = Clock::now();
        httplib::Result r = [&] {
          if (ans.query) {
            const std::int64_t id = targets[rng() % targets.size()];
            return client->Post("/v1/query",
                                json{{"take", id},
                                     {"start_s", 0},
                                     {"end_s", 2},
                                     {"k", 10},
                                     {"space", "latent"}}
                                    .dump(),
                                "application/json");
          }
          return client->Get("/v1/takes?limit=50&cursor=" +
                             std::to_string(rng() % (takes0.back() + 1)));
        }();
        ans.ms = std::chrono::duration<double, std::milli>(Clock::now() - q0)
                     .count();
        ans.at_s = Since(t0);
        ans.ok = r && r->status == 200;
        if (!r) {
          ans.why = "no answer: " + httplib::to_string(r.error());
        } else if (r->status != 200) {
          const json e = json::parse(r->body, nullptr, false);
          ans.why = std::to_string(r->status) + " " +
                    (e.is_object() && e.contains("error")
                         ? e["error"].value("code", "?") + ": " +
                               e["error"].value("message", "").substr(0, 80)
                         : r->body.substr(0, 80));
        }
        if (ans.ok && ans.query) {
          const json j = json::parse(r->body, nullptr, false);
          ans.ok = j.is_object() && j.contains("library");
          if (ans.ok) {
            ans.generation = j["library"]["generation"];
            ans.takes = j["library"]["takes"];
            for (const json& h : j["hits"]) ans.hits.push_back(h["take_id"]);
          }
        }
        mine.push_back(std::move(ans));
      }
      std::lock_guard<std::mutex> lock(mu);
      answers.insert(answers.end(), mine.begin(), mine.end());
    });
  }
  int sessions = 0, ingest_failures = 0;
  std::thread ingest([&] {
    for (int n = 1; !stop; ++n) {
      const auto next =
          t0 + std::chrono::duration_cast<Clock::duration>(
                   std::chrono::duration<double>(n * a.ingest_every));
      while (!stop && Clock::now() < next)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (stop) break;
      const std::string name = "soak" + std::to_string(n);
      const std::string dir = (scratch / name).string();
      const bool ok =
          Run(a.binary,
              {"synth", dir, "--takes", std::to_string(a.takes_per_session),
               "--seed", std::to_string(1000 + n)}) == 0 &&
          Run(a.binary,
              {"ingest", "--db", db, "--session", name, "--quiet", dir}) == 0;
      std::lock_guard<std::mutex> lock(mu);
      ok ? ++sessions : ++ingest_failures;
    }
  });
  const double sample_every = a.smoke ? 2 : 5;
  while (Since(t0) < seconds) {
    std::this_thread::sleep_for(std::chrono::duration<double>(sample_every));
    Sample s{Since(t0), StatusKb(server, "VmRSS"), OpenFds(server)};
    std::lock_guard<std::mutex> lock(mu);
    samples.push_back(s);
  }
  stop = true;
  for (std::thread& t : threads) t.join();
  ingest.join();
  // The final library: the poller settles within a second or two.
  std::this_thread::sleep_for(std::chrono::seconds(3));
  std::int64_t generation_end = 0;
  const std::vector<std::int64_t> takes_end = AllTakes(port, &generation_end);
  std::string metrics;
  if (auto r = Client(port)->Get("/v1/metrics")) metrics = r->body;
  kill(server, SIGTERM);
  int status = 0;
  waitpid(server, &status, 0);

  // ---- checks
  std::vector<std::int64_t> sorted = takes_end;
  std::sort(sorted.begin(), sorted.end());
  std::int64_t failed = 0, inconsistent = 0, queries = 0, listings = 0;
  std::map<std::string, int> why;
  for (const Answer& ans : answers) {
    (ans.query ? queries : listings) += 1;
    if (!ans.ok) {
      ++failed;
      ++why[std::string(ans.query ? "query " : "listing ") + ans.why];
      continue;
    }
    if (!ans.query) continue;
    // The state of N takes: the first N ids of the final library.
    const std::size_t n = static_cast<std::size_t>(ans.takes);
    bool good = n <= sorted.size() && n > 0;
    for (std::int64_t id : ans.hits) {
      good = good && std::binary_search(sorted.begin(), sorted.begin() + n, id);
    }
    if (!good) ++inconsistent;
  }
  const double warm_s = seconds / 5;
  std::int64_t rss_ref = -1, rss_min = 0, rss_max = 0;
  int fds_ref = -1, fds_min = 0, fds_max = 0;
  for (const Sample& s : samples) {
    if (s.at_s < warm_s) continue;
    if (rss_ref < 0) {
      rss_ref = rss_min = rss_max = s.rss_kb;
      fds_ref = fds_min = fds_max = s.fds;
    }
    rss_min = std::min(rss_min, s.rss_kb);
    rss_max = std::max(rss_max, s.rss_kb);
    fds_min = std::min(fds_min, s.fds);
    fds_max = std::max(fds_max, s.fds);
  }
  const double rss_spread =
      rss_ref > 0 ? static_cast<double>(rss_max - rss_min) / rss_ref : 0;
  // A minute holds no steady state (caches still fill as clients reach new
  // takes): the smoke reports memory and checks it only in a full run.
  const bool memory_ok = a.smoke || rss_spread <= 0.10;
  const bool fds_ok = fds_max - fds_ref <= a.clients + 4;
  auto metric = [&](const std::string& name) {
    const std::size_t at = metrics.find("\n" + name + " ");
    return at == std::string::npos
               ? -1.0
               : std::atof(metrics.c_str() + at + name.size() + 2);
  };

  // ---- the report
  std::ostringstream md;
  md << "# Soak\n\nMade by `" << a.command
     << "` (Release). The server (`mocapdb serve --poll 0.5`, the real "
        "binary) on a copy of the library; "
     << a.clients
     << " clients, each alternating a query (a 2 s range of a take of at "
        "least 2.5 s of the starting library, latent, k=10) and a page of the "
        "take listing, "
        "without a pause, over kept-alive connections; another process "
        "synthesises and ingests a session of "
     << a.takes_per_session << " takes every " << a.ingest_every
     << " s. The machine has 2 cores shared by all of it.\n\n";
  char line[640];
  std::snprintf(
      line, sizeof line,
      "| figure | value |\n|---|---:|\n"
      "| run | %.1f min |\n| answers | %lld (%lld queries, %lld listings) |\n"
      "| failed | %lld |\n| inconsistent (a hit outside its state) | %lld |\n"
      "| sessions ingested | %d (failed %d) |\n| takes | %zu -> %zu |\n"
      "| snapshot swaps / engine loads | %.0f / %.0f |\n"
      "| resident memory after warm-up (%.0f s) | %.1f - %.1f MB (spread "
      "%.1f %%) |\n| open descriptors after warm-up | %d - %d |\n"
      "| server exit on SIGTERM | %d |\n\n",
      seconds / 60, static_cast<long long>(answers.size()),
      static_cast<long long>(queries), static_cast<long long>(listings),
      static_cast<long long>(failed), static_cast<long long>(inconsistent),
      sessions, ingest_failures, takes0.size(), takes_end.size(),
      metric("mocapdb_library_reloads_total"),
      metric("mocapdb_library_engine_opens_total"), warm_s, rss_min / 1024.0,
      rss_max / 1024.0, 100 * rss_spread, fds_min, fds_max,
      WIFEXITED(status) ? WEXITSTATUS(status) : 128);
  md << line;
  md << "Per minute (latency measured by the client, end to end):\n\n"
        "| minute | queries | query p50 ms | query p99 ms | listings | "
        "listing p50 ms | listing p99 ms | RSS MB | fds |\n"
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  const int minutes = static_cast<int>(std::ceil(seconds / 60 - 1e-9));
  for (int m = 0; m < minutes; ++m) {
    std::vector<double> q, l;
    for (const Answer& ans : answers) {
      if (ans.at_s < m * 60 || ans.at_s >= (m + 1) * 60 || !ans.ok) continue;
      (ans.query ? q : l).push_back(ans.ms);
    }
    Sample last{};
    for (const Sample& s : samples)
      if (s.at_s < (m + 1) * 60) last = s;
    std::snprintf(
        line, sizeof line,
        "| %d | %zu | %.1f | %.1f | %zu | %.2f | %.2f | %.1f | %d |\n", m + 1,
        q.size(), Percentile(q, 0.5), Percentile(q, 0.99), l.size(),
        Percentile(l, 0.5), Percentile(l, 0.99), last.rss_kb / 1024.0,
        last.fds);
    md << line;
  }
  if (!why.empty()) {
    md << "\nFailed answers by kind:\n\n| answer | count |\n|---|---:|\n";
    for (const auto& [w, n] : why) md << "| " << w << " | " << n << " |\n";
  }
  md << "\n"
     << (failed == 0 && inconsistent == 0 && memory_ok && fds_ok
             ? "Every check held: "
             : "A check FAILED: ")
     << "0 failed and 0 inconsistent answers wanted; memory after warm-up "
        "within 10 %"
     << (a.smoke ? " (not checked in a smoke run)" : "")
     << "; descriptors not above the first post-warm-up count "
        "plus the clients' connections.\n";
  std::printf("%s", md.str().c_str());
  if (!a.out.empty()) std::ofstream(a.out) << md.str();
  fs::remove_all(scratch);
  return failed == 0 && inconsistent == 0 && memory_ok && fds_ok ? 0 : 1;
}
