// Query latency and index cost: on the real library, then on synthetic
// growth (perturbed copies of the real windows) to larger sizes.
//
// Real library (bandai1 ingested with --model, or a random model when none
// is given): p50/p95 of the whole `mocapdb query` pipeline in a warm process
// for 2, 4 and 8 s cuts in each space, per-window FLANN vs exact search, and
// the cold CLI (`--binary`: a fresh process per query).
// Growth (--sizes): the windows are copied with noise drawn from their own
// covariance (top 64 directions, plus 5% of the per-dimension std in all
// dimensions), each copy's scale drawn from 0.1-0.5; its codes re-drawn,
// with that probability per key-frame, among the 8 codes nearest the
// original. Copies point at their source's take and start, so the whole
// pipeline (voting, refinement) still runs on them.
// Per size: index build time and memory, recall@10 against exact on real
// query windows, per-window latency of FLANN, exact, the ADC scan and FLANN
// over materialised codebook vectors, and the pipeline's p50/p95 for 4 s.
//
//   build/benchmarks/query_bench [--data DIR] [--model FILE.mkf]
//       [--sizes 100000,1000000] [--queries N] [--binary build/mocapdb]
//       [--out FILE.md] [--quick]
#include <sys/resource.h>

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
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/exact_search.h"
#include "engine/search/space_index.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "indexer/train.h"
#include "query/search_query.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::Since;
using search::Space;

namespace {

struct Args {
  std::string data = MOCAPDB_DATA_DIR "/bandai1";
  std::string model, binary, out;
  std::vector<std::size_t> sizes = {100000, 1000000};
  std::vector<int> reduced = {-1};  // PCA dims for FLANN; -1: the default
  int queries = 200;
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

Result<std::string> RandomModelFor(const std::string& data,
                                   const std::string& out) {
  auto files = CollectBvhFiles({data});
  if (!files.ok()) return files.status();
  auto m = ReadBvhFile(files->front());
  if (!m.ok()) return m.status();
  FeatureLayout layout;
  layout.num_joints = m->skeleton.num_joints();
  layout.reference_joint = FindReferenceJoint(m->skeleton);
  layout.up = DetectUpAxis(*m).up;
  FeatureStats stats;
  stats.mean.assign(layout.dim(), 0.0f);
  stats.std.assign(layout.dim(), 1.0f);
  auto model = KeyframeModel::Create(ModelConfig(), layout,
                                     SkeletonSignature(m->skeleton), stats, 3);
  if (!model.ok()) return model.status();
  if (Status s = (*model)->Save(out); !s.ok()) return s;
  return out;
}

Result<std::string> BuildLibrary(const Args& a, const std::string& dir) {
  const std::string db = dir + "/bench.db";
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(db + s);
  fs::remove_all(search::IndexDir(db));
  std::string model_path = a.model;
  if (model_path.empty()) {
    auto r = RandomModelFor(a.data, dir + "/random.mkf");
    if (!r.ok()) return r.status();
    model_path = *r;
  }
  auto lib = Library::Open(db, LibraryMode::kReadWrite);
  if (!lib.ok()) return lib.status();
  auto id = RegisterModelFile(lib->get(), model_path, "bench", true);
  if (!id.ok()) return id.status();
  IngestOptions o;
  o.session.name = "bench";
  o.paths = {a.data};
  o.progress = false;
  o.update_indexes = false;  // the benchmark times the build itself
  auto r = Ingest(lib->get(), o);
  if (!r.ok()) return r.status();
  return db;
}

struct Cut {
  std::int64_t take;
  Motion motion;
};

std::vector<Cut> MakeCuts(const QueryEngine& e, double seconds, int n,
                          std::uint64_t seed) {
  std::vector<TakeInfo> takes;
  const std::vector<TakeInfo> all = *e.library().ListTakes();
  for (const TakeInfo& t : all) {
    if (!t.encoded_by.empty() && t.duration_s() >= std::max(seconds, 4.0))
      takes.push_back(t);
  }
  std::mt19937_64 rng(seed);
  std::vector<Cut> cuts;
  for (int i = 0; i < n && !takes.empty(); ++i) {
    const TakeInfo& t = takes[rng() % takes.size()];
    Motion m = *e.library().LoadMotion(t.id);
    const int len = static_cast<int>(std::lround(seconds * m.fps));
    const int begin = static_cast<int>(rng() % (m.num_frames - len + 1));
    cuts.push_back({t.id, *TrimFrames(m, begin, begin + len)});
  }
  return cuts;
}

struct Latency {
  std::vector<double> total, encode, search, refine_vote;
  int rank1 = 0;
};

Latency RunQueries(const QueryEngine& e, const std::vector<Cut>& cuts,
                   Space space, bool refine = true) {
  Latency l;
  // One untimed query first: LibTorch initialises lazily.
  QueryRequest warm;
  warm.clip = &cuts[0].motion;
  warm.spaces = {space};
  (void)e.Run(warm);
  for (const Cut& c : cuts) {
    QueryRequest rq;
    rq.clip = &c.motion;
    rq.spaces = {space};
    rq.refine = refine;
    auto r = e.Run(rq);
    if (!r.ok()) {
      std::fprintf(stderr, "query failed: %s\n", r.status().message().c_str());
      continue;
    }
    l.total.push_back(r->timings.total_ms);
    l.encode.push_back(r->timings.encode_ms);
    l.search.push_back(r->timings.search_ms);
    l.refine_vote.push_back(r->timings.vote_ms);
    if (!r->hits.empty() && r->hits[0].take_id == c.take) ++l.rank1;
  }
  return l;
}

// Real query windows: the encodings of cuts of 4 s or more.
std::vector<float> QueryWindows(const QueryEngine& e, int n,
                                std::uint64_t seed) {
  std::vector<float> out;
  for (const Cut& c : MakeCuts(e, 4.0, n, seed)) {
    auto enc = EncodeTake(e.model(), c.motion, 4.0);
    if (enc.ok())
      out.insert(out.end(), enc->latents.begin(), enc->latents.end());
  }
  return out;
}

struct PerWindow {
  std::vector<double> ms;
  double recall = 0;
};

PerWindow TimeSearch(const search::SpaceIndex& index,
                     const std::vector<float>& queries, int dim, bool exact,
                     const search::SpaceIndex* reference = nullptr) {
  PerWindow p;
  const std::size_t n = queries.size() / dim;
  double recall = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const float* q = queries.data() + i * dim;
    const auto t0 = Clock::now();
    const auto hits = exact ? index.SearchExact(q, 10) : index.Search(q, 10);
    p.ms.push_back(1000 * Since(t0));
    if (reference != nullptr) {
      std::vector<search::Neighbor> a, b;
      for (const auto& h : reference->SearchExact(q, 10))
        a.push_back({h.point, h.distance * h.distance});
      for (const auto& h : hits)
        b.push_back({h.point, h.distance * h.distance});
      recall += search::RecallAtK(a, b);
    }
  }
  p.recall = n ? recall / n : 0;
  return p;
}

// scatter: each copy points at a random real window's take and start, not
// its source's, so a query's candidates spread over the library as they
// would among a million real windows (latency only; rank 1 is meaningless).
ModelWindows Grow(const ModelWindows& real, const std::vector<float>& codebook,
                  std::size_t size, std::uint64_t seed, bool scatter = false) {
  const int kf = real.keyframes, c = real.channels, dim = kf * c;
  const std::size_t n0 = real.size();
  std::vector<float> mean(dim, 0), sd(dim, 0);
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) mean[d] += real.latents[i * dim + d] / n0;
  for (std::size_t i = 0; i < n0; ++i)
    for (int d = 0; d < dim; ++d) {
      const float x = real.latents[i * dim + d] - mean[d];
      sd[d] += x * x / n0;
    }
  for (float& s : sd) s = std::sqrt(s);
  // Noise follows the real windows' own covariance (its top 64 directions):
  // new captures of similar motion vary the way real motion varies, not
  // equally in all 512 dimensions.
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(dim, dim);
  for (std::size_t i = 0; i < n0; ++i) {
    Eigen::VectorXd x(dim);
    for (int d = 0; d < dim; ++d) x[d] = real.latents[i * dim + d] - mean[d];
    cov.selfadjointView<Eigen::Lower>().rankUpdate(x, 1.0 / n0);
  }
  cov = cov.selfadjointView<Eigen::Lower>();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(cov);
  const int r = std::min(64, dim);
  Eigen::MatrixXf directions(dim, r);  // columns scaled by sqrt(eigenvalue)
  for (int j = 0; j < r; ++j) {
    const int col = dim - 1 - j;
    directions.col(j) = (eig.eigenvectors().col(col) *
                         std::sqrt(std::max(0.0, eig.eigenvalues()[col])))
                            .cast<float>();
  }
  // The 8 codes nearest each code, for re-drawing codes of a copy.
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
  ModelWindows w = real;
  w.window_ids.reserve(size);
  w.latents.reserve(size * dim);
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0, 1);
  std::uniform_real_distribution<float> u(0, 1);
  std::int64_t next_id = real.window_ids.back() + 1;
  while (w.size() < size) {
    const std::size_t src = rng() % n0;
    const float scale = 0.1f + 0.4f * u(rng);
    w.window_ids.push_back(next_id++);
    const std::size_t at = scatter ? rng() % n0 : src;
    w.take_ids.push_back(real.take_ids[at]);
    w.start_frames.push_back(real.start_frames[at]);
    Eigen::VectorXf z(r);
    for (int j = 0; j < r; ++j) z[j] = g(rng);
    const Eigen::VectorXf noise = directions * z;
    for (int d = 0; d < dim; ++d) {
      w.latents.push_back(real.latents[src * dim + d] +
                          scale * (noise[d] + 0.05f * sd[d] * g(rng)));
    }
    if (!real.codes.empty()) {
      for (int k = 0; k < kf; ++k) {
        const std::uint16_t code = real.codes[src * kf + k];
        w.codes.push_back(u(rng) < scale ? near[code][rng() % 8] : code);
      }
    }
  }
  return w;
}

std::string Ms(const std::vector<double>& v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.2f / %.2f", Percentile(v, 0.5),
                Percentile(v, 0.95));
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", k.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (k == "--data")
      a.data = next();
    else if (k == "--model")
      a.model = next();
    else if (k == "--binary")
      a.binary = next();
    else if (k == "--out")
      a.out = next();
    else if (k == "--queries")
      a.queries = std::stoi(next());
    else if (k == "--quick")
      a.quick = true;
    else if (k == "--reduced") {
      a.reduced.clear();
      std::stringstream s(next());
      for (std::string x; std::getline(s, x, ',');)
        a.reduced.push_back(std::stoi(x));
    } else if (k == "--sizes") {
      a.sizes.clear();
      std::stringstream s(next());
      for (std::string x; std::getline(s, x, ',');)
        a.sizes.push_back(std::stoull(x));
    } else {
      std::fprintf(
          stderr,
          "usage: query_bench [--data DIR] [--model FILE.mkf] "
          "[--sizes N,N] [--queries N] [--binary FILE] [--out FILE.md] "
          "[--quick]\n");
      return 2;
    }
  }
  if (a.quick) {
    a.queries = std::min(a.queries, 20);
    a.sizes = {20000};
  }
  std::string cmd = "build/benchmarks/query_bench";
  for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
  const std::string dir =
      (fs::temp_directory_path() / "mocapdb_query_bench").string();
  fs::create_directories(dir);
  auto db = BuildLibrary(a, dir);
  if (!db.ok()) {
    std::fprintf(stderr, "%s\n", db.status().message().c_str());
    return 1;
  }
  std::ostringstream md;
  md << "# Query\n\nMade by `" << cmd << "` (Release, 2 threads"
     << (a.model.empty() ? ", a random untrained model"
                         : ", model " + fs::path(a.model).filename().string())
     << ") on " << fs::path(a.data).filename().string()
     << ". Times in ms, p50 / p95, in a warm process (library open, index "
        "loaded) unless marked cold.\n\n";

  // ---- the real library ---------------------------------------------------
  QueryEngineOptions eo;
  const auto t_open = Clock::now();
  auto engine = QueryEngine::Open(*db, eo);
  if (!engine.ok()) {
    std::fprintf(stderr, "%s\n", engine.status().message().c_str());
    return 1;
  }
  const double open_s = Since(t_open);
  const QueryEngine& e = **engine;
  const std::size_t n_real = e.windows().size();
  md << "## Real library: " << n_real << " windows\n\n"
     << "Engine open (model, windows, index build and tuning): "
     << static_cast<int>(1000 * open_s) << " ms.\n\n"
     << "| query | space | total | encode | search | vote + refine | rank 1 = "
        "source take |\n"
     << "|---|---|---:|---:|---:|---:|---:|\n";
  for (double secs : {2.0, 4.0, 8.0}) {
    const auto cuts = MakeCuts(e, secs, a.queries, 11 + static_cast<int>(secs));
    if (cuts.empty()) continue;
    for (Space space : {Space::kLatent, Space::kCodes}) {
      const Latency l = RunQueries(e, cuts, space);
      char row[400];
      std::snprintf(row, sizeof row,
                    "| %.0f s | %s | %s | %s | %s | %s | %d/%zu |\n", secs,
                    search::SpaceName(space), Ms(l.total).c_str(),
                    Ms(l.encode).c_str(), Ms(l.search).c_str(),
                    Ms(l.refine_vote).c_str(), l.rank1, l.total.size());
      md << row;
      std::fputs(row, stdout);
    }
  }
  {
    const std::vector<float> q = QueryWindows(e, a.queries, 5);
    const int dim = e.windows().keyframes * e.windows().channels;
    md << "\nPer query window (" << q.size() / dim << " real windows):\n\n"
       << "| space | method | search | exact | recall@10 "
          "|\n|---|---|---:|---:|---:|\n";
    for (Space space : {Space::kLatent, Space::kCodes}) {
      const search::SpaceIndex* index = e.index(space);
      if (index == nullptr) continue;
      const PerWindow ap = TimeSearch(*index, q, dim, false, index);
      const PerWindow ex = TimeSearch(*index, q, dim, true);
      md << "| " << search::SpaceName(space) << " | " << index->describe()
         << " | " << Ms(ap.ms) << " | " << Ms(ex.ms) << " | " << ap.recall
         << " |\n";
    }
  }
  if (!a.binary.empty()) {
    // Cold: a fresh process per query (LibTorch load, library open, index
    // file load). The index exists by now.
    std::vector<double> cold;
    const std::string take = std::to_string(MakeCuts(e, 4.0, 1, 3)[0].take);
    for (int i = 0; i < 5; ++i) {
      const auto t0 = Clock::now();
      const std::string c = a.binary + " query --db " + *db + " --take " +
                            take + " --end 4 --json > /dev/null 2>&1";
      if (std::system(c.c_str()) != 0)
        std::fprintf(stderr, "cold query failed\n");
      cold.push_back(1000 * Since(t0));
    }
    md << "\nCold CLI, `mocapdb query --take T --end 4` (a 4 s query, fresh "
          "process each, 5 runs): "
       << Ms(cold) << " ms.\n";
  }

  // ---- synthetic growth ---------------------------------------------------
  const std::vector<float> codebook = e.model().Codebook();
  ModelWindows real = *e.library().LoadModelWindows(e.model_id());
  const std::vector<float> q = QueryWindows(e, a.queries, 7);
  const int dim = real.keyframes * real.channels;
  const auto cuts2 = MakeCuts(e, 2.0, a.queries, 22);
  const auto cuts4 = MakeCuts(e, 4.0, a.queries, 21);
  const auto cuts8 = MakeCuts(e, 8.0, a.queries, 23);
  md << "\n## Synthetic growth (perturbed copies)\n\n"
     << "Per query window, " << q.size() / dim << " real query windows; "
     << "a whole query = encode, search, vote, refine (2, 4 and 8 s "
        "cuts).\n\n"
     << "The last column re-points every copy at a random take (see Grow): "
        "the query's candidates then spread over the library as among real "
        "windows, which is what refinement costs.\n\n"
     << "| windows | space | method | build s | index MB | recall@10 | "
        "search | exact | speed-up | 2 s query | 4 s query | 8 s query | "
        "4 s query, scattered |\n"
     << "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
  for (std::size_t size : a.sizes) {
    ModelWindows grown = Grow(real, codebook, size, 99);
    struct Variant {
      Space space;
      search::CodesMethod method;
      int reduced;
    };
    std::vector<Variant> variants;
    for (int r : a.reduced)
      variants.push_back({Space::kLatent, search::CodesMethod::kFlann, r});
    if (!codebook.empty()) {
      variants.push_back({Space::kCodes, search::CodesMethod::kAdc, -1});
      variants.push_back({Space::kCodes, search::CodesMethod::kIvfAdc, -1});
      for (int r : a.reduced)
        variants.push_back({Space::kCodes, search::CodesMethod::kFlann, r});
    }
    for (const Variant& v : variants) {
      QueryEngineOptions go;
      go.windows_override = &grown;
      go.spaces = {v.space};
      go.index.codes_method = v.method;
      if (v.reduced >= 0) go.index.ann.reduced_dim = v.reduced;
      const auto tb = Clock::now();
      auto ge = QueryEngine::Open(*db, go);
      if (!ge.ok()) {
        std::fprintf(stderr, "%s\n", ge.status().message().c_str());
        return 1;
      }
      const double build_s = Since(tb);
      const search::SpaceIndex* index = (*ge)->index(v.space);
      const PerWindow ap = TimeSearch(*index, q, dim, false, index);
      const PerWindow ex = TimeSearch(*index, q, dim, true);
      const Latency l = RunQueries(**ge, cuts4, v.space);
      // FLANN over the codebook vectors is here for its recall and cost per
      // window; its whole-query figures at other lengths add nothing.
      const bool compared_only =
          v.space == Space::kCodes && v.method == search::CodesMethod::kFlann;
      std::vector<double> ms2, ms8;
      if (!compared_only) {
        ms2 = RunQueries(**ge, cuts2, v.space).total;
        ms8 = RunQueries(**ge, cuts8, v.space).total;
      }
      const std::string described = index->describe();
      const double index_mb = index->memory_bytes() / 1e6;
      ge->reset();  // one engine's copy of the windows at a time
      std::vector<double> scattered_ms;
      if (!compared_only) {
        ModelWindows spread = Grow(real, codebook, size, 99, /*scatter=*/true);
        QueryEngineOptions so = go;
        so.windows_override = &spread;
        auto se = QueryEngine::Open(*db, so);
        if (se.ok()) scattered_ms = RunQueries(**se, cuts4, v.space).total;
      }
      char row[900];
      std::snprintf(
          row, sizeof row,
          "| %zu | %s | %s | %.1f | %.0f | %.3f | %s | %s | %.0fx | %s | %s | "
          "%s | %s |\n",
          size, search::SpaceName(v.space), described.c_str(), build_s,
          index_mb, ap.recall, Ms(ap.ms).c_str(), Ms(ex.ms).c_str(),
          Percentile(ex.ms, 0.5) / std::max(1e-9, Percentile(ap.ms, 0.5)),
          ms2.empty() ? "-" : Ms(ms2).c_str(), Ms(l.total).c_str(),
          ms8.empty() ? "-" : Ms(ms8).c_str(),
          scattered_ms.empty() ? "-" : Ms(scattered_ms).c_str());
      md << row;
      std::fputs(row, stdout);
      std::fflush(stdout);
    }
  }
  md << "\nPeak RSS of the benchmark process: " << static_cast<int>(PeakRssMb())
     << " MB.\n";
  std::printf("%s", md.str().c_str());
  if (!a.out.empty()) {
    std::ofstream(a.out) << md.str();
    std::printf("wrote %s\n", a.out.c_str());
  }
  return 0;
}
