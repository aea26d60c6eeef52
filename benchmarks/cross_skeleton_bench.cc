// Cross-skeleton retrieval: the same synth motions written on every
// skeleton convention `mocapdb synth --skeleton` knows, one session per
// convention in one library (encoded with the shipped default model). For
// each ordered pair (A, B), every take on A queries the library filtered to
// session B; a hit is right when its top take is the same motion (same file
// name) on B. Also the cost of mapping a skeleton and preparing a take's
// canonical features, and ingest throughput without a model.
//
//   cross_skeleton_bench [--takes N] [--seconds S] [--out FILE.md]
// (default 20 takes of 6 s a convention: with 10, one miss moves a pair
// from 1.00 to 0.90, and 0.95 cannot be measured)
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/model/features.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/skeleton_map.h"
#include "engine/store/library.h"
#include "indexer/ingest.h"
#include "indexer/synth.h"
#include "query/search_query.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::Since;

namespace {

struct Args {
  int takes = 20;
  double seconds = 6;
  std::string out = "benchmarks/results/cross_skeleton.md";
};

bool ParseArgs(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const bool has = i + 1 < argc;
    if (k == "--takes" && has) {
      a->takes = static_cast<int>(bench::ToInteger(k, argv[++i]));
    } else if (k == "--seconds" && has) {
      a->seconds = bench::ToReal(k, argv[++i]);
    } else if (k == "--out" && has) {
      a->out = argv[++i];
    } else {
      std::fprintf(stderr,
                   "usage: cross_skeleton_bench [--takes N] [--seconds S] "
                   "[--out FILE.md]\n");
      return false;
    }
  }
  if (a->takes < 5 || a->takes > 200 || a->seconds < 1 || a->seconds > 60) {
    std::fprintf(stderr, "--takes 5..200, --seconds 1..60\n");
    return false;
  }
  return true;
}

std::string Stem(const std::string& path) {
  return fs::path(path).stem().string();
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  if (!ParseArgs(argc, argv, &a)) return 2;
  const fs::path dir = fs::temp_directory_path() / "mocapdb_cross_skeleton";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string db = (dir / "lib.db").string();
  const std::string bare_db = (dir / "bare.db").string();

  // ---- the same motions on every convention
  std::vector<std::string> names;
  std::map<std::string, std::vector<std::string>> files;  // convention ->
  for (const SynthSkeletonInfo& s : SynthSkeletons()) {
    SynthOptions o;
    o.takes = a.takes;
    o.seed = 7;
    o.min_seconds = o.max_seconds = a.seconds;
    o.skeleton = s.name;
    Result<SynthReport> r = WriteSynthTakes((dir / s.name).string(), o);
    if (!r.ok()) {
      std::fprintf(stderr, "%s\n", r.status().message().c_str());
      return 1;
    }
    names.push_back(s.name);
    files[s.name] = r->files;
  }

  // ---- mapping and feature cost per take
  double map_s = 0, prepare_s = 0;
  std::int64_t frames = 0;
  int mapped = 0;
  for (const std::string& c : names) {
    for (const std::string& f : files[c]) {
      Result<Motion> m = ReadBvhFile(f);
      if (!m.ok()) return 1;
      const auto t0 = Clock::now();
      Result<SkeletonMapping> mapping = MapSkeleton(*m);
      map_s += Since(t0);
      if (!mapping.ok()) {
        std::fprintf(stderr, "%s: %s\n", f.c_str(),
                     mapping.status().message().c_str());
        return 1;
      }
      const auto t1 = Clock::now();
      Result<PreparedTake> p = PrepareMotion(*m, 30, &*mapping);
      prepare_s += Since(t1);
      if (!p.ok()) return 1;
      frames += m->num_frames;
      ++mapped;
    }
  }

  // ---- ingest without a model (the mapping runs at ingest), then with it
  auto ingest_all = [&](const std::string& path, bool encode,
                        double* seconds) -> int {
    Result<std::unique_ptr<Library>> lib =
        Library::Open(path, LibraryMode::kReadWrite);
    if (!lib.ok()) return 1;
    *seconds = 0;
    for (const std::string& c : names) {
      IngestOptions o;
      o.session.name = c;
      o.paths = {(dir / c).string()};
      o.encode = encode;
      o.progress = false;
      const auto t0 = Clock::now();
      Result<IngestReport> r = Ingest(lib->get(), o);
      *seconds += Since(t0);
      if (!r.ok() || r->failed > 0 || r->other_skeleton > 0) {
        std::fprintf(stderr, "ingest %s failed\n", c.c_str());
        return 1;
      }
    }
    return 0;
  };
  double bare_s = 0, encoded_s = 0;
  if (ingest_all(bare_db, false, &bare_s) != 0) return 1;
  if (ingest_all(db, true, &encoded_s) != 0) return 1;

  // ---- every ordered pair
  Result<std::unique_ptr<QueryEngine>> engine = QueryEngine::Open(db, {});
  if (!engine.ok()) {
    std::fprintf(stderr, "%s\n", engine.status().message().c_str());
    return 1;
  }
  const int n = static_cast<int>(names.size());
  std::vector<std::vector<double>> rate(n, std::vector<double>(n, 1.0));
  double query_s = 0;
  int queries = 0;
  std::string misses;  // markdown rows
  for (int i = 0; i < n; ++i) {
    std::vector<Motion> clips;
    for (const std::string& f : files[names[i]])
      clips.push_back(*ReadBvhFile(f));
    for (int j = 0; j < n; ++j) {
      if (i == j) continue;
      int right = 0;
      for (std::size_t t = 0; t < clips.size(); ++t) {
        QueryRequest rq;
        rq.clip = &clips[t];
        rq.session = names[j];
        rq.k = 1;
        rq.check_far = false;  // timed: no one-off calibration
        const auto t0 = Clock::now();
        Result<QueryResult> r = (*engine)->Run(rq);
        query_s += Since(t0);
        ++queries;
        if (!r.ok()) {
          std::fprintf(stderr, "%s\n", r.status().message().c_str());
          return 1;
        }
        const bool ok =
            !r->hits.empty() && r->hits[0].take == Stem(files[names[i]][t]);
        right += ok;
        if (!ok) {
          char m[400];
          std::snprintf(m, sizeof m, "| %s | %s | %s | %s |\n",
                        names[i].c_str(), names[j].c_str(),
                        Stem(files[names[i]][t]).c_str(),
                        r->hits.empty() ? "(none)" : r->hits[0].take.c_str());
          misses += m;
        }
      }
      rate[i][j] = static_cast<double>(right) / clips.size();
    }
    std::fprintf(stderr, "%s done\n", names[i].c_str());
  }

  // ---- report
  double worst = 1, sum = 0;
  std::string worst_pair;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      if (i == j) continue;
      sum += rate[i][j];
      if (rate[i][j] < worst) {
        worst = rate[i][j];
        worst_pair = names[i] + " -> " + names[j];
      }
    }
  std::string md;
  char b[512];
  std::snprintf(
      b, sizeof b,
      "# Cross-skeleton retrieval\n\n"
      "`build/benchmarks/cross_skeleton_bench --takes %d --seconds %g`\n\n"
      "%d synth motions (%.0f s each, seed 7) written on each of %d "
      "skeleton conventions; one library, one session per convention, "
      "encoded with the shipped default model. Each take on convention A "
      "queries session B (k=1, latent space); right when the top hit is the "
      "same motion. %d hardware threads.\n\n",
      a.takes, a.seconds, a.takes, a.seconds, n,
      std::thread::hardware_concurrency());
  md += b;
  std::snprintf(b, sizeof b,
                "**Rank-1 over all %d ordered pairs: mean %.3f, worst %.3f "
                "(%s); target >= 0.95 for every pair.**\n\n",
                n * (n - 1), sum / (n * (n - 1)), worst,
                worst_pair.empty() ? "-" : worst_pair.c_str());
  md += b;
  if (!misses.empty()) {
    md +=
        "Misses (the top hit on the library's convention):\n\n"
        "| query on | library | take | top hit |\n|---|---|---|---|\n" +
        misses + "\n";
  }
  md += "| query \\ library |";
  for (const std::string& c : names) md += " " + c.substr(0, 6) + " |";
  md += " min |\n|---|";
  for (int j = 0; j <= n; ++j) md += "---|";
  md += "\n";
  for (int i = 0; i < n; ++i) {
    md += "| " + names[i] + " |";
    double row_min = 1;
    for (int j = 0; j < n; ++j) {
      if (i == j) {
        md += " - |";
        continue;
      }
      row_min = std::min(row_min, rate[i][j]);
      std::snprintf(b, sizeof b, " %.2f |", rate[i][j]);
      md += b;
    }
    std::snprintf(b, sizeof b, " %.2f |\n", row_min);
    md += b;
  }
  std::snprintf(
      b, sizeof b,
      "\n| cost | figure |\n|---|---|\n"
      "| map a skeleton (MapSkeleton, frames sampled) | %.2f ms per take |\n"
      "| canonical features (PrepareMotion, %d takes, %lld frames) | %.2f ms "
      "per take, %.0f frames/s |\n"
      "| ingest without a model (parse, map, store) | %.0f frames/s, "
      "%.2f ms per take |\n"
      "| ingest with the shipped model (+ encode, index) | %.0f frames/s |\n"
      "| query, k=1, session filter | %.1f ms mean over %d |\n",
      1e3 * map_s / mapped, mapped, static_cast<long long>(frames),
      1e3 * prepare_s / mapped, frames / std::max(1e-9, prepare_s),
      frames / std::max(1e-9, bare_s), 1e3 * bare_s / std::max(1, mapped),
      frames / std::max(1e-9, encoded_s), 1e3 * query_s / std::max(1, queries),
      queries);
  md += b;
  md +=
      "\nIngest here is one call per convention of a few short takes on "
      "skeletons of up to 68 joints (UE's fingers and twist bones), so "
      "per-call and per-take costs dominate its frames/s; mapping is the "
      "first row's share of each take. The ingest target (100k frames/s "
      "without a model) is measured on bandai1 by ingest_bench "
      "(benchmarks/results/ingest.md), where the mapping runs too.\n";
  std::printf("%s", md.c_str());
  std::ofstream(a.out) << md;
  fs::remove_all(dir);
  return 0;
}
