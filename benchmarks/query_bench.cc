// Query latency: on the real library, then on synthetic growth (perturbed
// copies of the real windows of every length) to larger sizes.
//
// The library is bandai1 ingested with --model, or with the shipped default
// model (what `mocapdb ingest` registers in a new library) when none is
// given. Per library size: p50/p95 of the whole `mocapdb query` pipeline in
// a warm process for clips of 0.5, 1, 2, 4, 8 and 10 s (each read with the
// longest window length that fits in it) in both spaces at k = 10 and 60,
// with each stage's time; per window length, one query window's search
// through the index against the exact search; on the real library, the cold
// CLI (`--binary`: a fresh process per query).
// Growth (--sizes, windows over all lengths): perturbed copies of whole
// takes, each a take of its own (the engine reads its source's motion), so
// that takes keep a real library's lengths. Copies get noise drawn from
// their length's own covariance (top 64 directions, plus 5% of the
// per-dimension std in all dimensions), each copy's scale drawn from
// 0.1-0.5; their codes re-drawn, with that probability per key-frame, among
// the 8 codes nearest the original. The whole pipeline (voting, alignment,
// refinement) runs on them.
//
//   build/benchmarks/query_bench [--data DIR] [--model FILE.mkf]
//       [--sizes 1000000] [--queries N] [--binary build/mocapdb]
//       [--out FILE.md] [--quick]
#include <sys/resource.h>
#include <unistd.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/space_index.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "query/search_query.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::LoadAverage;
using bench::Since;
using search::Space;

namespace {

// Clip lengths, seconds: from the shortest query the engine answers to
// longer than the longest window (10 s clips cut several 4 s windows).
constexpr double kClipSeconds[] = {0.5, 1, 2, 4, 8, 10};
constexpr int kKs[] = {10, 60};
// The targets at 1M windows, p50 at k = 10 (twice that at k = 60).
constexpr double kTargetCodesMs = 10, kTargetLatentMs = 20;

struct Args {
  std::string data = MOCAPDB_DATA_DIR "/bandai1";
  std::string model, binary, out;
  std::vector<std::size_t> sizes = {1000000};
  int queries = 100;
  bool quick = false;
};

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double at = p * (v.size() - 1);
  const std::size_t i = static_cast<std::size_t>(at);
  const double f = at - i;
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

double PeakRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}

std::string CpuModel() {
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("model name", 0) == 0)
      return line.substr(line.find(':') + 2);
  }
  return "unknown CPU";
}

// The 1-minute load average: the lead's builds share the 2 cores.
Result<std::string> BuildLibrary(const Args& a, const std::string& dir) {
  const std::string db = dir + "/bench.db";
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(db + s);
  fs::remove_all(search::IndexDir(db));
  auto lib = Library::Open(db, LibraryMode::kReadWrite);
  if (!lib.ok()) return lib.status();
  if (!a.model.empty()) {
    auto id = RegisterModelFile(lib->get(), a.model, "bench", true);
    if (!id.ok()) return id.status();
  }
  // Without --model, Ingest registers the shipped model, as `mocapdb
  // ingest` does for a new library.
  IngestOptions o;
  o.session.name = "bench";
  o.paths = {a.data};
  o.progress = false;
  o.update_indexes = false;  // the engine builds them in memory when opened
  auto r = Ingest(lib->get(), o);
  if (!r.ok()) return r.status();
  if (r->encoded == 0) return NotFound("ingest encoded no takes");
  return db;
}

struct Cut {
  std::int64_t take;
  Motion motion;
};

// n cuts of `seconds` at random places of random encoded takes long enough.
std::vector<Cut> MakeCuts(const Library& lib, double seconds, int n,
                          std::uint64_t seed) {
  std::vector<TakeInfo> takes;
  // Held by name: a range-for over *Result-temporary would dangle.
  const std::vector<TakeInfo> all = *lib.ListTakes();
  for (const TakeInfo& t : all) {
    if (!t.encoded_by.empty() && t.duration_s() >= seconds + 0.1)
      takes.push_back(t);
  }
  std::mt19937_64 rng(seed);
  std::vector<Cut> cuts;
  for (int i = 0; i < n && !takes.empty(); ++i) {
    const TakeInfo& t = takes[rng() % takes.size()];
    Motion m = *lib.LoadMotion(t.id);
    const int len = static_cast<int>(std::lround(seconds * m.fps));
    const int begin = static_cast<int>(rng() % (m.num_frames - len + 1));
    cuts.push_back({t.id, *TrimFrames(m, begin, begin + len)});
  }
  return cuts;
}

struct Latency {
  std::vector<double> total, encode, search, vote, align, refine;
  std::vector<double> candidates;
  int rank1 = 0, failed = 0;
};

// Rank 1 is right on the cut's take or on one of its copies (`aliases`,
// copy -> source; null on the real library).
Latency RunQueries(const QueryEngine& e, const std::vector<Cut>& cuts,
                   Space space, int k,
                   const std::map<std::int64_t, std::int64_t>* aliases) {
  Latency l;
  // One untimed query first: LibTorch initialises lazily.
  QueryRequest warm;
  warm.clip = &cuts[0].motion;
  warm.spaces = {space};
  warm.check_far = false;  // its calibration is not a query's cost
  (void)e.Run(warm);
  for (const Cut& c : cuts) {
    QueryRequest rq;
    rq.clip = &c.motion;
    rq.spaces = {space};
    rq.k = k;
    rq.check_far = false;
    auto r = e.Run(rq);
    if (!r.ok()) {
      std::fprintf(stderr, "query failed: %s\n", r.status().message().c_str());
      ++l.failed;
      continue;
    }
    const QueryTimings& t = r->timings;
    l.total.push_back(t.total_ms);
    l.encode.push_back(t.encode_ms);
    l.search.push_back(t.search_ms);
    l.vote.push_back(t.vote_ms);
    l.align.push_back(t.align_ms);
    l.refine.push_back(t.refine_ms);
    l.candidates.push_back(r->candidates);
    if (!r->hits.empty()) {
      std::int64_t top = r->hits[0].take_id;
      if (aliases != nullptr) {
        if (auto it = aliases->find(top); it != aliases->end())
          top = it->second;
      }
      l.rank1 += top == c.take;
    }
  }
  return l;
}

std::string Ms(const std::vector<double>& v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.2f / %.2f", Percentile(v, 0.5),
                Percentile(v, 0.95));
  return b;
}
std::string P50(const std::vector<double>& v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", Percentile(v, 0.5));
  return b;
}

// Real query windows of each length: encodings of fresh cuts (random start
// frames, so not the stored windows themselves), the first window of each
// length a cut holds. [frames] -> n x KF x C.
std::map<int, std::vector<float>> QueryWindows(const QueryEngine& e, int n,
                                               std::uint64_t seed) {
  std::map<int, std::vector<float>> out;
  for (const Cut& c : MakeCuts(e.library(), 4.1, n, seed)) {
    auto mapping = e.library().TakeMapping(c.take, c.motion);
    if (!mapping.ok()) continue;
    auto enc = EncodeTake(e.model(), c.motion, *mapping, 4.0);
    if (!enc.ok()) continue;
    for (const WindowClassEncoding& w : enc->classes) {
      if (w.num_windows() == 0) continue;
      const int dim = w.keyframes * enc->channels;
      out[w.frames].insert(out[w.frames].end(), w.latents.begin(),
                           w.latents.begin() + dim);
    }
  }
  return out;
}

struct PerWindow {
  std::vector<double> ms;
  double recall = 0;
};

// recall: of the index's 10 nearest against the exact 10 (by window).
PerWindow TimeSearch(const search::SpaceIndex& index,
                     const std::vector<float>& queries, int dim, bool exact) {
  PerWindow p;
  const std::size_t n = queries.size() / dim;
  double recall = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const float* q = queries.data() + i * dim;
    const auto t0 = Clock::now();
    const auto hits = exact ? index.SearchExact(q, 10) : index.Search(q, 10);
    p.ms.push_back(1000 * Since(t0));
    if (!exact) {
      const auto truth = index.SearchExact(q, 10);
      int found = 0;
      for (const auto& t : truth)
        for (const auto& h : hits) found += h.point == t.point;
      recall += truth.empty() ? 1.0 : static_cast<double>(found) / truth.size();
    }
  }
  p.recall = n ? recall / n : 0;
  return p;
}

// How one length's real windows vary (see the top of the file): the noise a
// copy draws from, and the 8 codes nearest each code for re-drawing codes.
struct LengthNoise {
  int dim = 0, r = 0;
  Eigen::MatrixXf directions;  // dim x r, columns scaled by sqrt(eigenvalue)
  std::vector<float> sd;
};

LengthNoise MeasureNoise(const ModelWindows& real) {
  LengthNoise n;
  const int dim = real.keyframes * real.channels;
  const std::size_t n0 = real.size();
  n.dim = dim;
  std::vector<float> mean(dim, 0);
  n.sd.assign(dim, 0);
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) mean[d] += real.latents[i * dim + d] / n0;
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) {
      const float x = real.latents[i * dim + d] - mean[d];
      n.sd[d] += x * x / n0;
    }
  for (float& s : n.sd) s = std::sqrt(s);
  // Noise follows the real windows' own covariance (its top 64 directions):
  // new captures of similar motion vary the way real motion varies, not
  // equally in all dimensions.
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(dim, dim);
  for (std::size_t i = 0; i < n0; ++i) {
    Eigen::VectorXd x(dim);
    for (int d = 0; d < dim; ++d) x[d] = real.latents[i * dim + d] - mean[d];
    cov.selfadjointView<Eigen::Lower>().rankUpdate(x, 1.0 / n0);
  }
  cov = cov.selfadjointView<Eigen::Lower>();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(cov);
  n.r = std::min(64, dim);
  n.directions.resize(dim, n.r);
  for (int j = 0; j < n.r; ++j) {
    const int col = dim - 1 - j;
    n.directions.col(j) = (eig.eigenvectors().col(col) *
                           std::sqrt(std::max(0.0, eig.eigenvalues()[col])))
                              .cast<float>();
  }
  return n;
}

std::vector<std::array<std::uint16_t, 8>> NearestCodes(
    const std::vector<float>& codebook, int c) {
  const int cb = codebook.empty() ? 0 : static_cast<int>(codebook.size() / c);
  std::vector<std::array<std::uint16_t, 8>> near(cb);
  for (int i = 0; i < cb; ++i) {
    std::vector<std::pair<float, int>> d;
    for (int j = 0; j < cb; ++j) {
      if (j == i) continue;
      float s = 0;
      for (int k = 0; k < c; ++k) {
        const float x = codebook[i * c + k] - codebook[j * c + k];
        s += x * x;
      }
      d.push_back({s, j});
    }
    std::partial_sort(d.begin(), d.begin() + 8, d.end());
    for (int k = 0; k < 8; ++k)
      near[i][k] = static_cast<std::uint16_t>(d[k].second);
  }
  return near;
}

// The library grown to about `size` windows by perturbed copies of whole
// real takes (see the top of the file): each copy is a take of its own
// (an alias id above every real take's, which the engine reads the source's
// motion through), with all of the source's windows at every length and one
// noise scale, so take lengths, candidate counts and alignment costs stay
// those of a real library of that size. Window ids continue from first_id.
struct Growth {
  std::vector<ModelWindows> lengths;
  std::map<std::int64_t, std::int64_t> aliases;  // copy -> source take
};

Growth GrowLibrary(const std::vector<ModelWindows>& real,
                   const std::vector<float>& codebook, std::size_t size,
                   std::int64_t first_id) {
  Growth g;
  g.lengths = real;
  std::size_t total = 0;
  std::int64_t next_take = 1;
  // [length][take] -> that take's windows (indices) at that length.
  std::vector<std::map<std::int64_t, std::vector<std::size_t>>> of_take(
      real.size());
  std::vector<std::int64_t> takes;
  for (std::size_t l = 0; l < real.size(); ++l) {
    total += real[l].size();
    for (std::size_t i = 0; i < real[l].size(); ++i) {
      const std::int64_t t = real[l].take_ids[i];
      of_take[l][t].push_back(i);
      next_take = std::max(next_take, t + 1);
    }
  }
  for (const auto& [t, w] : of_take.front()) takes.push_back(t);
  for (std::size_t l = 1; l < real.size(); ++l)
    for (const auto& [t, w] : of_take[l]) takes.push_back(t);
  std::sort(takes.begin(), takes.end());
  takes.erase(std::unique(takes.begin(), takes.end()), takes.end());
  std::vector<LengthNoise> noise;
  for (const ModelWindows& w : real) noise.push_back(MeasureNoise(w));
  const int channels = real.empty() ? 0 : real.front().channels;
  const auto near = NearestCodes(codebook, channels);
  std::mt19937_64 rng(99);
  std::normal_distribution<float> gauss(0, 1);
  std::uniform_real_distribution<float> u(0, 1);
  std::int64_t next_id = first_id;
  while (total < size && !takes.empty()) {
    const std::int64_t src = takes[rng() % takes.size()];
    const std::int64_t copy = next_take++;
    g.aliases[copy] = src;
    const float scale = 0.1f + 0.4f * u(rng);
    for (std::size_t l = 0; l < real.size(); ++l) {
      const auto it = of_take[l].find(src);
      if (it == of_take[l].end()) continue;
      const ModelWindows& from = real[l];
      ModelWindows& to = g.lengths[l];
      const LengthNoise& n = noise[l];
      const int kf = from.keyframes;
      for (std::size_t i : it->second) {
        to.window_ids.push_back(next_id++);
        to.take_ids.push_back(copy);
        to.start_frames.push_back(from.start_frames[i]);
        Eigen::VectorXf z(n.r);
        for (int j = 0; j < n.r; ++j) z[j] = gauss(rng);
        const Eigen::VectorXf v = n.directions * z;
        for (int d = 0; d < n.dim; ++d) {
          to.latents.push_back(from.latents[i * n.dim + d] +
                               scale * (v[d] + 0.05f * n.sd[d] * gauss(rng)));
        }
        if (!from.codes.empty()) {
          for (int k = 0; k < kf; ++k) {
            const std::uint16_t code = from.codes[i * kf + k];
            to.codes.push_back(
                u(rng) < scale && !near.empty() ? near[code][rng() % 8] : code);
          }
        }
        ++total;
      }
    }
  }
  return g;
}

// p50 of the total per (clip seconds, space, k), for the summary.
using P50Key = std::tuple<double, Space, int>;

// One library size: open the engine (over `windows` when given), time the
// per-window searches and the whole pipeline; appends to md.
bool MeasureSize(const std::string& db, const Growth* grown,
                 const std::map<double, std::vector<Cut>>& cuts,
                 const std::map<int, std::vector<float>>& qwin,
                 const std::string& title, std::ostringstream& md,
                 std::map<P50Key, double>* p50) {
  QueryEngineOptions eo;
  if (grown != nullptr) {
    eo.windows_override = &grown->lengths;
    eo.take_aliases = &grown->aliases;
  }
  const auto t0 = Clock::now();
  auto engine = QueryEngine::Open(db, eo);
  if (!engine.ok()) {
    std::fprintf(stderr, "%s\n", engine.status().message().c_str());
    return false;
  }
  const double open_s = Since(t0);
  const QueryEngine& e = **engine;
  const double fps = e.model().config().window.fps;
  md << "## " << title << ": " << e.num_windows() << " windows\n\n";
  char line[1200];
  std::snprintf(line, sizeof line,
                "Engine open (model, windows, both spaces' indexes built in "
                "memory and tuned): %.1f s. Windows per length:",
                open_s);
  md << line;
  for (int frames : e.window_lengths()) {
    const search::SpaceIndex* ix = e.index(Space::kLatent, frames);
    std::snprintf(line, sizeof line, " %.2g s: %zu;", frames / fps,
                  ix != nullptr ? ix->size() : std::size_t{0});
    md << line;
  }
  md << "\n\nPer query window: the index's search against the exact search "
        "over the same windows (the baseline), 10 nearest; recall@10 of the "
        "index against exact.\n\n"
     << "| window | space | method | index MB | search | exact | exact / "
        "index | recall@10 |\n|---|---|---|---:|---:|---:|---:|---:|\n";
  for (int frames : e.window_lengths()) {
    auto q = qwin.find(frames);
    if (q == qwin.end()) continue;
    for (Space space : {Space::kLatent, Space::kCodes}) {
      const search::SpaceIndex* ix = e.index(space, frames);
      if (ix == nullptr) continue;
      const int dim = e.model().config().window.KeyframesFor(frames) *
                      e.model().config().channels;
      if (q->second.size() % dim != 0) continue;
      const PerWindow ap = TimeSearch(*ix, q->second, dim, false);
      const PerWindow ex = TimeSearch(*ix, q->second, dim, true);
      std::snprintf(
          line, sizeof line,
          "| %.2g s | %s | %s | %.0f | %s | %s | %.1fx | "
          "%.3f |\n",
          frames / fps, search::SpaceName(space), ix->describe().c_str(),
          ix->memory_bytes() / 1e6, Ms(ap.ms).c_str(), Ms(ex.ms).c_str(),
          Percentile(ex.ms, 0.5) / std::max(1e-9, Percentile(ap.ms, 0.5)),
          ap.recall);
      md << line;
    }
  }
  // Warm the engine's cache of prepared takes (refinement reads each
  // candidate take once, then keeps it): a server's steady state. Every
  // take is a candidate of some query at k = 60 long before this ends.
  for (const auto& [secs, cs] : cuts) {
    for (std::size_t i = 0; i < cs.size() && i < 4; ++i) {
      QueryRequest rq;
      rq.clip = &cs[i].motion;
      rq.k = 60;
      rq.spaces = {Space::kCodes, Space::kLatent};
      rq.check_far = false;
      (void)e.Run(rq);
    }
  }
  md << "\nWhole queries (clip cuts from random takes at random places, "
        "mapped and prepared per query as a clip file would be): total "
        "p50 / p95, then each stage's p50; rank 1 = the cut's own take (or a "
        "copy of it).\n\n"
     << "| clip | space | k | total | encode | search | vote | align | "
        "refine | candidates | rank 1 = source |\n"
     << "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const auto& [secs, cs] : cuts) {
    if (cs.empty()) continue;
    for (Space space : {Space::kCodes, Space::kLatent}) {
      for (int k : kKs) {
        const Latency l =
            RunQueries(e, cs, space, k, grown ? &grown->aliases : nullptr);
        std::snprintf(line, sizeof line,
                      "| %.3g s | %s | %d | %s | %s | %s | %s | %s | %s | %.0f "
                      "| %d/%zu |\n",
                      secs, search::SpaceName(space), k, Ms(l.total).c_str(),
                      P50(l.encode).c_str(), P50(l.search).c_str(),
                      P50(l.vote).c_str(), P50(l.align).c_str(),
                      P50(l.refine).c_str(), Percentile(l.candidates, 0.5),
                      l.rank1, cs.size());
        md << line;
        std::fputs(line, stdout);
        std::fflush(stdout);
        (*p50)[{secs, space, k}] = Percentile(l.total, 0.5);
      }
    }
  }
  md << "\n";
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const auto next = [&] { return bench::NextArg(argc, argv, &i); };
    if (k == "--data") {
      a.data = next();
    } else if (k == "--model") {
      a.model = next();
    } else if (k == "--binary") {
      a.binary = next();
    } else if (k == "--out") {
      a.out = next();
    } else if (k == "--queries") {
      a.queries = static_cast<int>(bench::ToInteger(k, next()));
    } else if (k == "--quick") {
      a.quick = true;
    } else if (k == "--sizes") {
      a.sizes.clear();
      std::stringstream s(next());
      for (std::string x; std::getline(s, x, ',');)
        a.sizes.push_back(static_cast<std::uint64_t>(bench::ToInteger(k, x)));
    } else {
      std::fprintf(stderr,
                   "usage: query_bench [--data DIR] [--model FILE.mkf] "
                   "[--sizes N,N] [--queries N] [--binary FILE] "
                   "[--out FILE.md] [--quick]\n");
      return 2;
    }
  }
  // CI's smoke run: every code path, small.
  if (a.quick) {
    a.queries = std::min(a.queries, 8);
    a.sizes = {20000};
  }
  std::string cmd = argv[0];
  for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
  const std::string dir = (fs::temp_directory_path() /
                           ("mocapdb_query_bench_" + std::to_string(getpid())))
                              .string();
  fs::create_directories(dir);
  const auto t_ingest = Clock::now();
  auto db = BuildLibrary(a, dir);
  if (!db.ok()) {
    std::fprintf(stderr, "%s\n", db.status().message().c_str());
    return 1;
  }
  const double ingest_s = Since(t_ingest);
  const double load_start = LoadAverage();

  // Cuts and query windows come from the real library, the same ones at
  // every size.
  std::map<double, std::vector<Cut>> cuts;
  std::map<int, std::vector<float>> qwin;
  std::vector<ModelWindows> real;
  std::vector<float> codebook;
  std::string model_name;
  {
    auto lib = Library::Open(*db, LibraryMode::kReadOnly);
    if (!lib.ok()) return 1;
    for (double s : kClipSeconds)
      cuts[s] = MakeCuts(**lib, s, a.queries, 11 + static_cast<int>(10 * s));
    const std::int64_t model = **(*lib)->ActiveModel();
    model_name = (*lib)->GetModel(model)->name;
    // Held by name: a range-for over *Result-temporary would dangle.
    const std::vector<int> lengths = *(*lib)->WindowLengths(model);
    for (int frames : lengths)
      real.push_back(*(*lib)->LoadModelWindows(model, frames));
  }

  std::ostringstream md;
  md << "# Query\n\nMade by `" << cmd << "` (Release, 2 threads";
  md << ", model " << model_name << ") on "
     << fs::path(a.data).filename().string() << " (ingested and encoded in "
     << static_cast<int>(ingest_s)
     << " s). Machine: " << std::thread::hardware_concurrency()
     << " cores (nproc), " << CpuModel() << ", 1-minute load average "
     << load_start
     << " at the start. Times in ms, p50 / p95, in a warm process (library "
        "open, indexes built) unless marked cold; "
     << a.queries << " queries per row.\n\n";

  std::map<P50Key, double> p50_real, p50_big;
  {
    auto e = QueryEngine::Open(*db, {});
    if (!e.ok()) {
      std::fprintf(stderr, "%s\n", e.status().message().c_str());
      return 1;
    }
    codebook = (*e)->model().Codebook();
    qwin = QueryWindows(**e, a.queries, 5);
  }
  if (!MeasureSize(*db, nullptr, cuts, qwin, "Real library", md, &p50_real))
    return 1;
  if (!a.binary.empty()) {
    // Cold: a fresh process per query (LibTorch load, library open, index
    // build: the benchmark's library has no index files, so the first run
    // writes them and the other four load them).
    std::vector<double> cold;
    auto lib = Library::Open(*db, LibraryMode::kReadOnly);
    const std::string take =
        std::to_string(MakeCuts(**lib, 4.0, 1, 3).at(0).take);
    for (int i = 0; i < 5; ++i) {
      const auto t0 = Clock::now();
      const std::string c = a.binary + " query --db " + *db + " --take " +
                            take + " --end 4 --json > /dev/null 2>&1";
      if (std::system(c.c_str()) != 0) {
        std::fprintf(stderr, "cold query failed: %s\n", c.c_str());
        return 1;
      }
      cold.push_back(1000 * Since(t0));
    }
    md << "Cold CLI, `mocapdb query --take T --end 4` (a 4 s query, fresh "
          "process each, 5 runs, the first writing the index files): "
       << Ms(cold) << " ms.\n\n";
  }

  std::size_t real_total = 0;
  std::set<std::int64_t> real_take_ids;
  for (const ModelWindows& w : real) {
    real_total += w.size();
    real_take_ids.insert(w.take_ids.begin(), w.take_ids.end());
  }
  const std::size_t real_takes = real_take_ids.size();
  std::int64_t next_id = 1;
  for (const ModelWindows& w : real)
    for (std::int64_t id : w.window_ids) next_id = std::max(next_id, id + 1);
  for (std::size_t size : a.sizes) {
    const auto tg = Clock::now();
    const Growth grown = GrowLibrary(real, codebook, size, next_id);
    char title[200];
    std::snprintf(title, sizeof title,
                  "Synthetic growth (perturbed copies of whole takes, %zu "
                  "takes, grown in %.1f s)",
                  grown.aliases.size() + real_takes, Since(tg));
    std::map<P50Key, double> p50;
    if (!MeasureSize(*db, &grown, cuts, qwin, title, md, &p50)) return 1;
    p50_big = p50;
  }

  // ---- summary against the targets -----------------------------------------
  if (!p50_big.empty()) {
    md << "## Against the targets\n\nAt the largest size (" << a.sizes.back()
       << " windows): p50 at k = 10 within " << kTargetCodesMs
       << " ms (codes) and " << kTargetLatentMs
       << " ms (latent), at k = 60 within twice that. Ratio: p50 at that "
          "size over p50 on the real library ("
       << real_total << " windows), the baseline of the same run.\n\n"
       << "| clip | space | k | p50 real | p50 grown | grown / real | target "
          "| met |\n|---:|---|---:|---:|---:|---:|---:|---|\n";
    int met = 0, rows = 0;
    for (const auto& [key, ms] : p50_big) {
      const auto [secs, space, k] = key;
      const double target =
          (space == Space::kCodes ? kTargetCodesMs : kTargetLatentMs) *
          (k == 10 ? 1 : 2);
      const double base = p50_real.count(key) ? p50_real.at(key) : 0;
      char line[300];
      std::snprintf(line, sizeof line,
                    "| %.3g s | %s | %d | %.2f | %.2f | %.2fx | %.0f | %s |\n",
                    secs, search::SpaceName(space), k, base, ms,
                    ms / std::max(1e-9, base), target,
                    ms <= target ? "yes" : "**no**");
      md << line;
      met += ms <= target;
      ++rows;
    }
    md << "\n"
       << met << " of " << rows << " rows meet their target.\n\n"
       << "What the grown figures leave out: each copy is a take of its own "
          "but reads its source's stored motion, so refinement's cache of "
          "prepared takes (1024) holds the sources of many candidates at "
          "once; a real library of this size would read more takes from "
          "SQLite. Rank 1 counts a hit on the cut's take or on any of its "
          "copies.\n\n";
  }
  md << "Peak RSS of the benchmark process: " << static_cast<int>(PeakRssMb())
     << " MB. 1-minute load average at the end: " << LoadAverage()
     << " (2 cores: above 2, other processes competed for them).\n";
  std::printf("%s", md.str().c_str());
  fs::remove_all(dir);
  if (!a.out.empty()) {
    std::ofstream(a.out) << md.str();
    std::printf("wrote %s\n", a.out.c_str());
  }
  return 0;
}
