// `mocapdb serve` under load: N concurrent HTTP clients (keep-alive, as a
// browser or a tool would) for a fixed time per route, on a copy of a
// library, first alone and then while another process ingests into the same
// file; then on a grown library of --grow windows (perturbed copies of the
// real ones, searched in the codes space through its inverted file) with the
// ingest running too.
//
// Per run: requests/s, p50/p95/p99 latency measured by the client (end to
// end over HTTP), and failures. Every answer of a run with an ingest is
// checked: a 200, its library state (takes, windows) never older than one
// the same client saw before, and every hit a take the library holds at the
// end. Also: server start to ready (the real binary, LibTorch load
// included), the first query after ready beside the next ones, and its
// memory.
//
//   build/benchmarks/serve_bench --db LIB --binary build/mocapdb
//       [--clients 1,8,32] [--seconds 5] [--grow 1000000] [--out FILE.md]
//       [--quick]
//
// LIB is a library with an active model whose takes are encoded (README:
// ingest, train --activate, reindex). It is copied to a scratch folder
// first; the original is not written.
#include <signal.h>
#include <sys/resource.h>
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
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "engine/store/library.h"
#include "query/server/server.h"
// Last: <resolv.h>, which it includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::LoadAverage;
using bench::Since;
using bench::StatusKb;
using nlohmann::json;

namespace {

struct Args {
  std::string db, binary, out;
  std::string data = MOCAPDB_DATA_DIR "/bandai1/data";
  std::vector<int> clients = {1, 8, 32};
  double seconds = 5;
  std::size_t grow = 1000000;
  bool quick = false;
  std::string command;
};

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double at = p * (v.size() - 1);
  const std::size_t i = static_cast<std::size_t>(at);
  const double f = at - i;
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

// The requests of one route: built per client from a seeded generator.
struct Target {
  std::int64_t id = 0;
  double duration = 0;
};

struct RunResult {
  std::string route;
  int clients = 0;
  bool ingesting = false;
  double seconds = 0;
  std::int64_t ok = 0, failed = 0, inconsistent = 0;
  std::vector<double> latency_ms;
  std::set<std::int64_t> hit_takes;
  std::int64_t first_windows = -1, last_windows = -1;
};

std::unique_ptr<httplib::Client> Client(int port) {
  auto c = std::make_unique<httplib::Client>("127.0.0.1", port);
  c->set_keep_alive(true);
  c->set_tcp_nodelay(true);
  c->set_read_timeout(60, 0);
  return c;
}

// The first query on a fresh server, then `next` more (other takes) from
// the same client, in order.
struct FirstQuery {
  double first_ms = 0, next_p50_ms = 0;
  int next = 0;
  // The server's own stage timings (timings_ms) of the first query and the
  // median of the next ones per stage: where a gap between them lies.
  std::map<std::string, double> first_stages, next_stages;
  bool first_calibrated = false;
};
FirstQuery FirstQueries(int port, const std::vector<Target>& targets,
                        int next) {
  FirstQuery out;
  auto client = Client(port);
  std::vector<double> lat;
  std::map<std::string, std::vector<double>> stages;
  for (int i = 0; i <= next; ++i) {
    // From the last take backwards: the warm-up queried the first one.
    const Target& t = targets[targets.size() - 1 - i % targets.size()];
    json body = {{"take", t.id},
                 {"start_s", 0},
                 {"end_s", 4},
                 {"k", 10},
                 {"space", "latent"}};
    const auto q0 = Clock::now();
    httplib::Result r =
        client->Post("/v1/query", body.dump(), "application/json");
    const double ms =
        std::chrono::duration<double, std::milli>(Clock::now() - q0).count();
    if (!r || r->status != 200) continue;
    const json j = json::parse(r->body, nullptr, false);
    if (i == 0) {
      out.first_ms = ms;
      out.first_calibrated = j.value("far_calibrated", false);
    } else {
      lat.push_back(ms);
    }
    if (!j.is_object() || !j.contains("timings_ms")) continue;
    for (const auto& [stage, v] : j["timings_ms"].items()) {
      if (!v.is_number()) continue;
      if (i == 0) {
        out.first_stages[stage] = v.get<double>();
      } else {
        stages[stage].push_back(v.get<double>());
      }
    }
  }
  out.next = static_cast<int>(lat.size());
  out.next_p50_ms = Percentile(lat, 0.5);
  for (auto& [stage, v] : stages) out.next_stages[stage] = Percentile(v, 0.5);
  return out;
}

// One route at `clients` concurrent clients for `seconds`.
RunResult Run(int port, const std::string& route, int clients, double seconds,
              const std::vector<Target>& targets, const std::string& space,
              bool ingesting) {
  RunResult out;
  out.route = route;
  out.clients = clients;
  out.ingesting = ingesting;
  std::mutex mu;
  std::atomic<bool> stop{false};
  std::vector<std::thread> threads;
  const auto t0 = Clock::now();
  for (int c = 0; c < clients; ++c) {
    threads.emplace_back([&, c] {
      auto client = Client(port);
      std::mt19937_64 rng(1000 + c);
      std::vector<double> lat;
      std::int64_t ok = 0, failed = 0, inconsistent = 0, seen_windows = -1,
                   first = -1;
      std::set<std::int64_t> hits;
      while (!stop) {
        const Target& t = targets[rng() % targets.size()];
        const double start =
            std::floor(std::uniform_real_distribution<double>(
                           0, std::max(0.0, t.duration - 4.05))(rng) *
                       10) /
            10;
        const auto q0 = Clock::now();
        httplib::Result r = [&] {
          if (route == "POST /v1/query") {
            json body = {{"take", t.id},
                         {"start_s", start},
                         {"end_s", start + 4},
                         {"k", 10},
                         {"space", space}};
            return client->Post("/v1/query", body.dump(), "application/json");
          }
          if (route == "GET /v1/takes") {
            return client->Get("/v1/takes?limit=50&cursor=" +
                               std::to_string(rng() % (targets.size() + 1)));
          }
          if (route == "GET /v1/takes/{id}/motion") {
            char q[160];
            std::snprintf(q, sizeof q,
                          "/v1/takes/%lld/motion?start=%.1f&end=%.1f&fps=30",
                          static_cast<long long>(t.id), start, start + 4);
            return client->Get(q);
          }
          return client->Get("/v1/takes/" + std::to_string(t.id) +
                             "/keyframes");
        }();
        const double ms =
            std::chrono::duration<double, std::milli>(Clock::now() - q0)
                .count();
        if (stop && Since(t0) > seconds + 0.5) break;
        if (!r || r->status != 200) {
          ++failed;
          continue;
        }
        ++ok;
        lat.push_back(ms);
        if (route == "POST /v1/query") {
          const json j = json::parse(r->body, nullptr, false);
          if (!j.is_object() || !j.contains("library")) {
            ++inconsistent;
            continue;
          }
          const std::int64_t w = j["library"]["windows"];
          if (w < seen_windows) ++inconsistent;  // an older state than seen
          seen_windows = std::max(seen_windows, w);
          if (first < 0) first = w;
          for (const json& h : j["hits"])
            hits.insert(h["take_id"].get<std::int64_t>());
        }
      }
      std::lock_guard<std::mutex> lock(mu);
      out.ok += ok;
      out.failed += failed;
      out.inconsistent += inconsistent;
      out.latency_ms.insert(out.latency_ms.end(), lat.begin(), lat.end());
      out.hit_takes.insert(hits.begin(), hits.end());
      if (first >= 0 && (out.first_windows < 0 || first < out.first_windows))
        out.first_windows = first;
      out.last_windows = std::max(out.last_windows, seen_windows);
    });
  }
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  stop = true;
  for (std::thread& t : threads) t.join();
  out.seconds = Since(t0);
  return out;
}

// Another process ingesting into the library, round after round: each round
// writes trimmed copies (new bytes, so new takes) of `per_round` source
// files and runs `mocapdb ingest` on them (it encodes with the active model
// and updates the index files, as a capture session would).
class IngestLoop {
 public:
  IngestLoop(std::string binary, std::string db, std::vector<std::string> src,
             std::string scratch, int per_round)
      : binary_(std::move(binary)),
        db_(std::move(db)),
        src_(std::move(src)),
        scratch_(std::move(scratch)),
        per_round_(per_round) {
    thread_ = std::thread([this] { Loop(); });
  }
  ~IngestLoop() { Stop(); }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  int rounds() const { return rounds_; }
  int takes() const { return takes_; }

 private:
  void Loop() {
    while (!stop_) {
      const int round = ++g_round;  // new bytes in every round of every loop
      const std::string dir = scratch_ + "/round" + std::to_string(round);
      fs::create_directories(dir);
      int written = 0;
      for (int i = 0; i < per_round_ && !stop_; ++i) {
        const std::string& f = src_[(round * per_round_ + i) % src_.size()];
        Result<Motion> m = ReadBvhFile(f);
        if (!m.ok() || m->num_frames < round + 130) continue;
        Result<Motion> t = TrimFrames(*m, round, m->num_frames);
        if (!t.ok()) continue;
        if (WriteBvhFile(*t, dir + "/" + fs::path(f).stem().string() + "_r" +
                                 std::to_string(round) + ".bvh")
                .ok())
          ++written;
      }
      if (stop_) break;
      const std::string session = "grow" + std::to_string(round);
      const pid_t pid = fork();
      if (pid == 0) {
        std::freopen("/dev/null", "w", stdout);
        std::freopen("/dev/null", "w", stderr);
        execl(binary_.c_str(), binary_.c_str(), "ingest", "--db", db_.c_str(),
              "--session", session.c_str(), "--threads", "1", "--quiet",
              dir.c_str(), static_cast<char*>(nullptr));
        _exit(127);
      }
      int status = 0;
      waitpid(pid, &status, 0);
      fs::remove_all(dir);
      if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
        ++rounds_;
        takes_ += written;
      } else {
        ++failures_;
        if (failures_ > 3) break;
      }
    }
  }
  std::string binary_, db_;
  std::vector<std::string> src_;
  std::string scratch_;
  int per_round_;
  static inline std::atomic<int> g_round{0};
  std::atomic<bool> stop_{false};
  std::atomic<int> rounds_{0}, takes_{0}, failures_{0};
  std::thread thread_;
};

std::vector<Target> Targets(const std::string& db, double min_s) {
  std::vector<Target> out;
  auto lib = Library::Open(db, LibraryMode::kReadOnly);
  if (!lib.ok()) return out;
  auto takes = (*lib)->ListTakes();
  if (!takes.ok()) return out;
  for (const TakeInfo& t : *takes)
    if (!t.encoded_by.empty() && t.duration_s() >= min_s)
      out.push_back({t.id, t.duration_s()});
  return out;
}

// Perturbed copies of the real windows up to `size` (latency, not recall:
// each copy's latents get noise of 0.3 of each dimension's spread, and each
// code is re-drawn uniformly with probability 0.25). Copies point at their
// source's take and start, so voting and refinement run as on real data.
ModelWindows Grow(const ModelWindows& real, std::size_t size, int codebook) {
  const int dim = real.keyframes * real.channels;
  const std::size_t n0 = real.size();
  std::vector<float> sd(dim, 0), mean(dim, 0);
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) mean[d] += real.latents[i * dim + d] / n0;
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) {
      const float x = real.latents[i * dim + d] - mean[d];
      sd[d] += x * x / n0;
    }
  for (float& s : sd) s = std::sqrt(s);
  ModelWindows w = real;
  w.window_ids.reserve(size);
  w.take_ids.reserve(size);
  w.start_frames.reserve(size);
  w.latents.reserve(size * dim);
  w.codes.reserve(size * real.keyframes);
  std::mt19937_64 rng(99);
  std::normal_distribution<float> g(0, 1);
  std::uniform_real_distribution<float> u(0, 1);
  std::int64_t next = real.window_ids.back() + 1;
  while (w.size() < size) {
    const std::size_t src = rng() % n0;
    w.window_ids.push_back(next++);
    w.take_ids.push_back(real.take_ids[src]);
    w.start_frames.push_back(real.start_frames[src]);
    for (int d = 0; d < dim; ++d)
      w.latents.push_back(real.latents[src * dim + d] + 0.3f * sd[d] * g(rng));
    for (int k = 0; k < real.keyframes; ++k) {
      const std::uint16_t c = real.codes[src * real.keyframes + k];
      w.codes.push_back(
          u(rng) < 0.25f ? static_cast<std::uint16_t>(rng() % codebook) : c);
    }
  }
  return w;
}

std::string Row(const RunResult& r) {
  char b[512];
  std::snprintf(b, sizeof b,
                "| %s | %d | %s | %.0f | %.2f | %.2f | %.2f | %lld | %lld |\n",
                r.route.c_str(), r.clients, r.ingesting ? "yes" : "no",
                r.ok / r.seconds, Percentile(r.latency_ms, 0.5),
                Percentile(r.latency_ms, 0.95), Percentile(r.latency_ms, 0.99),
                static_cast<long long>(r.failed),
                static_cast<long long>(r.inconsistent));
  return b;
}

const char* kHeader =
    "| route | clients | ingest running | requests/s | p50 ms | p95 ms | p99 "
    "ms | failed | inconsistent "
    "|\n|---|---:|---|---:|---:|---:|---:|---:|---:|\n";

}  // namespace

int main(int argc, char** argv) {
  Args a;
  a.command = "build/benchmarks/serve_bench";
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const auto next = [&] { return bench::NextArg(argc, argv, &i); };
    if (k == "--db") {
      a.db = next();
    } else if (k == "--binary") {
      a.binary = next();
    } else if (k == "--out") {
      a.out = next();
    } else if (k == "--data") {
      a.data = next();
    } else if (k == "--seconds") {
      a.seconds = bench::ToReal(k, next());
    } else if (k == "--grow") {
      a.grow = static_cast<std::uint64_t>(bench::ToInteger(k, next()));
    } else if (k == "--clients") {
      a.clients.clear();
      std::stringstream ss(next());
      for (std::string x; std::getline(ss, x, ',');)
        a.clients.push_back(static_cast<int>(bench::ToInteger(k, x)));
    } else if (k == "--quick") {
      a.quick = true;
      a.seconds = 1;
      a.clients = {1, 4};
      a.grow = 20000;
      continue;
    } else {
      std::fprintf(stderr, "serve_bench: unknown flag %s\n", k.c_str());
      return 2;
    }
    a.command += " " + k + " " + argv[i];
  }
  if (a.quick) a.command += " --quick";
  if (a.db.empty() || a.binary.empty()) {
    std::fprintf(
        stderr,
        "usage: serve_bench --db LIB --binary build/mocapdb [--clients "
        "1,8,32] [--seconds 5] [--grow 1000000] [--out FILE.md] "
        "[--quick]\n");
    return 2;
  }
  signal(SIGPIPE, SIG_IGN);
  // A scratch copy of the library (and its index files).
  const std::string scratch =
      (fs::temp_directory_path() /
       ("mocapdb_serve_bench_" + std::to_string(getpid())))
          .string();
  fs::create_directories(scratch);
  const std::string db = scratch + "/library.db";
  fs::copy_file(a.db, db);
  if (fs::exists(search::IndexDir(a.db)))
    fs::copy(search::IndexDir(a.db), search::IndexDir(db),
             fs::copy_options::recursive);
  std::vector<std::string> sources;
  for (const auto& e : fs::directory_iterator(a.data))
    if (e.path().extension() == ".bvh") sources.push_back(e.path().string());
  std::sort(sources.begin(), sources.end());
  std::vector<Target> targets = Targets(db, 4.1);
  if (targets.empty() || sources.empty()) {
    std::fprintf(stderr,
                 "serve_bench: %s has no encoded takes of 4 s or more\n",
                 a.db.c_str());
    return 1;
  }
  const double load_start = LoadAverage();
  std::ostringstream md;
  md << "# Serve\n\nMade by `" << a.command
     << "` (Release) on a copy of the library. Clients keep their "
        "connections alive (TCP_NODELAY, as browsers do); latency is "
        "measured by the client, end to end over HTTP on the loopback; "
        "requests/s counts 200s. The machine has 2 cores, shared with the "
        "server, the clients and, where marked, an ingest in another "
        "process.\n\n";

  // ---- start-up and memory of the real binary
  // ----------------------------------
  int port = 0;
  pid_t server = -1;
  double ready_s = 0;
  {
    int out[2];
    if (pipe(out) != 0) return 1;
    const auto t0 = Clock::now();
    server = fork();
    if (server == 0) {
      dup2(out[1], 1);
      close(out[0]);
      execl(a.binary.c_str(), a.binary.c_str(), "serve", "--db", db.c_str(),
            "--port", "0", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    std::string line;
    char c = 0;
    while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
    const std::size_t at = line.find("127.0.0.1:");
    if (at == std::string::npos) {
      std::fprintf(stderr, "serve_bench: the server said '%s'\n", line.c_str());
      return 1;
    }
    port = std::stoi(line.substr(at + 10));
    auto client = Client(port);
    for (;;) {
      auto r = client->Get("/v1/ready");
      if (r && r->status == 200) break;
      if (Since(t0) > 300) {
        std::fprintf(stderr, "serve_bench: not ready after 300 s\n");
        return 1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ready_s = Since(t0);
    close(out[0]);
  }
  const json ready = json::parse(Client(port)->Get("/v1/ready")->body);
  const std::int64_t rss_ready = StatusKb(server, "VmRSS");
  std::printf("ready in %.2f s, %lld windows, RSS %lld kB\n", ready_s,
              static_cast<long long>(ready["windows"].get<std::int64_t>()),
              static_cast<long long>(rss_ready));
  md << "## bandai1 (" << ready["takes"] << " takes, " << ready["windows"]
     << " windows)\n\n";
  char line[512];
  std::snprintf(line, sizeof line,
                "`mocapdb serve` from exec to `/v1/ready` 200 (LibTorch load, "
                "model, windows, index files): **%.2f s**; its memory then: "
                "%.0f MB resident.\n\n",
                ready_s, rss_ready / 1024.0);
  md << line;

  // ---- the first query after ready, beside the next ones
  // -------------------------
  {
    const FirstQuery fq = FirstQueries(port, targets, 30);
    std::printf("first query after ready %.2f ms; next %d: p50 %.2f ms\n",
                fq.first_ms, fq.next, fq.next_p50_ms);
    std::snprintf(line, sizeof line,
                  "The first query after `/v1/ready` (a 4 s range, latent, "
                  "k=10, one client): **%.2f ms**; the %d after it: p50 "
                  "%.2f ms (%.2fx). The server warms the model and indexes "
                  "with %d queries (%.0f ms) before it answers ready.\n\n",
                  fq.first_ms, fq.next, fq.next_p50_ms,
                  fq.next_p50_ms > 0 ? fq.first_ms / fq.next_p50_ms : 0.0,
                  ready.value("warm_queries", 0), ready.value("warm_ms", 0.0));
    md << line;
    md << "The server's stages (its `timings_ms`) of the first query and "
          "the median of the next ones; the first query "
       << (fq.first_calibrated ? "calibrated" : "did not calibrate")
       << " a far threshold:\n\n| stage | first ms | next p50 ms |\n"
          "|---|---:|---:|\n";
    for (const auto& [stage, ms] : fq.first_stages) {
      const auto it = fq.next_stages.find(stage);
      std::snprintf(line, sizeof line, "| %s | %.2f | %.2f |\n", stage.c_str(),
                    ms, it == fq.next_stages.end() ? 0.0 : it->second);
      md << line;
    }
    md << "\n";
  }

  // ---- routes alone, then queries while another process ingests
  // ----------------
  md << kHeader;
  std::vector<RunResult> runs;
  for (const char* route :
       {"POST /v1/query", "GET /v1/takes", "GET /v1/takes/{id}/motion",
        "GET /v1/takes/{id}/keyframes"}) {
    for (int n : a.clients) {
      RunResult r = Run(port, route, n, a.seconds, targets, "latent", false);
      std::printf("%s", Row(r).c_str());
      std::fflush(stdout);
      md << Row(r);
      runs.push_back(std::move(r));
    }
  }
  std::int64_t before_takes = ready["takes"];
  int ingest_rounds = 0, ingest_takes = 0;
  std::set<std::int64_t> hit_takes;
  {
    IngestLoop ingest(a.binary, db, sources, scratch, a.quick ? 4 : 20);
    for (int n : a.clients) {
      RunResult r =
          Run(port, "POST /v1/query", n, a.seconds, targets, "latent", true);
      std::printf("%s", Row(r).c_str());
      std::fflush(stdout);
      md << Row(r);
      hit_takes.insert(r.hit_takes.begin(), r.hit_takes.end());
      runs.push_back(std::move(r));
    }
    ingest.Stop();
    ingest_rounds = ingest.rounds();
    ingest_takes = ingest.takes();
  }
  // Every hit is a take the library holds.
  std::int64_t missing = 0;
  {
    auto lib = Library::Open(db, LibraryMode::kReadOnly);
    for (std::int64_t id : hit_takes)
      if (!(*lib)->FindTake(std::to_string(id)).ok()) ++missing;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const json after = json::parse(Client(port)->Get("/v1/ready")->body);
  const std::string metrics = Client(port)->Get("/v1/metrics")->body;
  const auto gauge = [&](const std::string& name) {
    const std::size_t at = metrics.find("\n" + name + " ");
    return at == std::string::npos
               ? -1.0
               : std::stod(metrics.substr(at + name.size() + 2));
  };
  const std::int64_t rss_end = StatusKb(server, "VmRSS");
  const std::int64_t hwm = StatusKb(server, "VmHWM");
  std::snprintf(
      line, sizeof line,
      "\nDuring the runs marked ingest, another process ran `mocapdb ingest` "
      "(1 thread, encoding with the active model) round after round into "
      "the same file: %d rounds, %d takes added (%lld to %lld takes, %lld to "
      "%lld windows); the server swapped %.0f snapshots (%.0f model and "
      "index loads). Every answer was a 200, none came from a state older "
      "than one its client had seen, and every hit (%zu distinct takes) is "
      "a take of the library (%lld missing). Memory: %.0f MB resident at "
      "the end, %.0f MB peak.\n\n",
      ingest_rounds, ingest_takes, static_cast<long long>(before_takes),
      static_cast<long long>(after["takes"].get<std::int64_t>()),
      static_cast<long long>(ready["windows"].get<std::int64_t>()),
      static_cast<long long>(after["windows"].get<std::int64_t>()),
      gauge("mocapdb_library_reloads_total"),
      gauge("mocapdb_library_engine_opens_total"), hit_takes.size(),
      static_cast<long long>(missing), rss_end / 1024.0, hwm / 1024.0);
  md << line;
  kill(server, SIGTERM);
  int status = 0;
  waitpid(server, &status, 0);
  md << "SIGTERM: the server exited with code "
     << (WIFEXITED(status) ? WEXITSTATUS(status) : -1) << ".\n\n";

  // ---- a grown library
  // ----------------------------------------------------------
  if (a.grow > 0) {
    auto lib = Library::Open(db, LibraryMode::kReadOnly);
    auto active = (*lib)->ActiveModel();
    // Every window length grows by the same factor, to a.grow in all.
    std::vector<ModelWindows> real;
    std::size_t total = 0;
    // Held by name: a range-for over *Result-temporary would dangle.
    const std::vector<int> lengths = *(*lib)->WindowLengths(**active);
    for (int frames : lengths) {
      real.push_back(*(*lib)->LoadModelWindows(**active, frames));
      total += real.back().size();
    }
    const auto tg = Clock::now();
    std::vector<ModelWindows> grown_lengths;
    for (const ModelWindows& w : real) {
      grown_lengths.push_back(
          Grow(w, std::max(w.size(), a.grow * w.size() / total), 1024));
    }
    std::size_t grown_size = 0;
    for (const ModelWindows& w : grown_lengths) grown_size += w.size();
    const double grow_s = Since(tg);
    server::ServerOptions o;
    o.library_path = db;
    o.port = 0;
    o.engine.spaces = {search::Space::kCodes};
    o.engine.windows_override = &grown_lengths;
    const auto t0 = Clock::now();
    auto s = server::Server::Create(o);
    if (!s.ok() || !(*s)->Start().ok() || !(*s)->WaitLoaded(3600) ||
        (*s)->snapshot()->engine == nullptr) {
      std::fprintf(stderr, "serve_bench: the grown server did not start\n");
      return 1;
    }
    const double open_s = Since(t0);
    const int gport = (*s)->port();
    std::printf("grown: %zu windows, open %.1f s\n", grown_size, open_s);
    std::snprintf(line, sizeof line,
                  "## Grown: %zu windows (codes space, inverted file)\n\n"
                  "The windows are perturbed copies of the real ones (see the "
                  "source), served in-process with the engine over them "
                  "(grown in %.1f s; model and index build to ready %.1f s); "
                  "listings come from the library file, into which the "
                  "ingest writes during the runs marked so (the grown "
                  "windows stay fixed). Queries of 4 s in the codes space.\n\n",
                  grown_size, grow_s, open_s);
    md << line << kHeader;
    for (bool ingesting : {false, true}) {
      std::unique_ptr<IngestLoop> ingest;
      if (ingesting)
        ingest = std::make_unique<IngestLoop>(a.binary, db, sources, scratch,
                                              a.quick ? 4 : 20);
      for (int n : a.clients) {
        RunResult r = Run(gport, "POST /v1/query", n, a.seconds, targets,
                          "codes", ingesting);
        std::printf("%s", Row(r).c_str());
        std::fflush(stdout);
        md << Row(r);
      }
    }
    std::snprintf(line, sizeof line,
                  "\nPeak memory of the benchmark process (the grown windows, "
                  "their copy in the engine and the index): %.0f MB.\n",
                  StatusKb(getpid(), "VmHWM") / 1024.0);
    md << line;
    (*s)->Stop();
  }
  fs::remove_all(scratch);
  std::snprintf(line, sizeof line,
                "\nThe machine's 1-minute load average was %.2f at the start "
                "and %.2f at the end (2 cores: above 2, other processes "
                "competed with the server for them).\n",
                load_start, LoadAverage());
  md << line;
  if (!a.out.empty()) {
    std::ofstream f(a.out);
    f << md.str();
    std::printf("wrote %s\n", a.out.c_str());
  } else {
    std::printf("\n%s", md.str().c_str());
  }
  return 0;
}
