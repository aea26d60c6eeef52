// Label retrieval on the real library, leave-one-take-out: every encoded
// take is a query, the relevant answers are the other takes with its
// content label. Learned spaces (mocapdb query, with and without
// refinement) against two baselines on the same takes:
//  - DTW on canonicalised joint positions (the whole takes, 15 fps, exact);
//  - kNN on raw pose features: the model's input features of every 4 s
//    window at 0.5 s, normalised; a take's distance to another is the
//    smallest distance between their windows.
// Precision at 1/5/10 and mAP@10 over distinct takes, and time per query.
//
//   build/benchmarks/retrieval_bench [--data DIR] [--model FILE.mkf]
//       [--out FILE.md] [--quick]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/eval/retrieval_metrics.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/space_index.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "query/search_query.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::Since;

namespace {

std::string Content(const TakeInfo& t) {
  for (const Label& l : t.labels)
    if (l.key == "content") return l.value;
  return "";
}

struct Scores {
  double p1 = 0, p5 = 0, p10 = 0, map = 0, ms = 0;
  int queries = 0;
};

// ranked: other takes, best first (distinct).
void Add(Scores* s, const std::vector<std::int64_t>& ranked,
         const std::map<std::int64_t, std::string>& content, std::int64_t query,
         int relevant_total) {
  std::vector<bool> rel;
  for (std::int64_t id : ranked) {
    if (rel.size() == 10) break;
    rel.push_back(content.at(id) == content.at(query));
  }
  const RankingScores r = ScoreRanking(rel, relevant_total);
  s->p1 += r.p1;
  s->p5 += r.p5;
  s->p10 += r.p10;
  s->map += r.ap;
  ++s->queries;
}

// Joint positions per frame in the take's canonical frame (first frame),
// at 15 fps, flattened.
std::vector<std::vector<float>> CanonicalPositions(const Motion& m,
                                                   const FeatureLayout& L) {
  Motion r = *Resample(m, 15);
  r = Canonicalize(r, L.up, L.reference_joint);
  const GlobalPositions g = ComputeGlobalPositions(r);
  std::vector<std::vector<float>> out(r.num_frames);
  for (int f = 0; f < r.num_frames; ++f) {
    for (int j = 0; j < g.points_per_frame; ++j)
      for (int k = 0; k < 3; ++k)
        out[f].push_back(static_cast<float>(g.at(f, j)[k]));
  }
  return out;
}

// DTW with the mean per-frame distance along the path (so lengths compare).
double Dtw(const std::vector<std::vector<float>>& a,
           const std::vector<std::vector<float>>& b) {
  const std::size_t n = a.size(), m = b.size();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> prev(m + 1, inf), cur(m + 1, inf);
  std::vector<int> prev_len(m + 1, 0), cur_len(m + 1, 0);
  prev[0] = 0;
  for (std::size_t i = 1; i <= n; ++i) {
    cur[0] = inf;
    for (std::size_t j = 1; j <= m; ++j) {
      double d = 0;
      for (std::size_t k = 0; k < a[i - 1].size(); ++k) {
        const double x = a[i - 1][k] - b[j - 1][k];
        d += x * x;
      }
      d = std::sqrt(d);
      double best = prev[j - 1];
      int len = prev_len[j - 1];
      if (prev[j] < best) best = prev[j], len = prev_len[j];
      if (cur[j - 1] < best) best = cur[j - 1], len = cur_len[j - 1];
      cur[j] = best + d;
      cur_len[j] = len + 1;
    }
    std::swap(prev, cur);
    std::swap(prev_len, cur_len);
  }
  return prev[m] / std::max(1, prev_len[m]);
}

std::string Row(const std::string& name, const Scores& s) {
  char b[256];
  std::snprintf(b, sizeof b, "| %s | %.3f | %.3f | %.3f | %.3f | %.2f |\n",
                name.c_str(), s.p1 / s.queries, s.p5 / s.queries,
                s.p10 / s.queries, s.map / s.queries, s.ms / s.queries);
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  std::string data = MOCAPDB_DATA_DIR "/bandai1", model_path, out;
  bool quick = false;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    if (k == "--data" && i + 1 < argc)
      data = argv[++i];
    else if (k == "--model" && i + 1 < argc)
      model_path = argv[++i];
    else if (k == "--out" && i + 1 < argc)
      out = argv[++i];
    else if (k == "--quick")
      quick = true;
    else {
      std::fprintf(stderr,
                   "usage: retrieval_bench [--data DIR] --model FILE.mkf "
                   "[--out FILE.md] [--quick]\n");
      return 2;
    }
  }
  if (model_path.empty()) {
    std::fprintf(stderr, "retrieval_bench: --model FILE.mkf is required\n");
    return 2;
  }
  std::string cmd = "build/benchmarks/retrieval_bench";
  for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
  const std::string dir =
      (fs::temp_directory_path() / "mocapdb_retrieval_bench").string();
  fs::create_directories(dir);
  const std::string db = dir + "/bench.db";
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(db + s);
  fs::remove_all(search::IndexDir(db));
  {
    auto lib = Library::Open(db, LibraryMode::kReadWrite);
    if (!lib.ok()) {
      std::fprintf(stderr, "%s\n", lib.status().message().c_str());
      return 1;
    }
    auto id = RegisterModelFile(lib->get(), model_path, "bench", true);
    if (!id.ok()) {
      std::fprintf(stderr, "%s\n", id.status().message().c_str());
      return 1;
    }
    IngestOptions o;
    o.session.name = "bench";
    o.paths = {data};
    o.progress = false;
    if (!Ingest(lib->get(), o).ok()) return 1;
  }
  auto engine = QueryEngine::Open(db, {});
  if (!engine.ok()) {
    std::fprintf(stderr, "%s\n", engine.status().message().c_str());
    return 1;
  }
  const QueryEngine& e = **engine;
  const std::vector<TakeInfo> all_takes = *e.library().ListTakes();
  std::vector<TakeInfo> takes;
  std::map<std::int64_t, std::string> content;
  std::map<std::string, int> per_content;
  for (const TakeInfo& t : all_takes) {
    if (t.encoded_by.empty() || t.duration_s() < 4) continue;
    takes.push_back(t);
    content[t.id] = Content(t);
    ++per_content[Content(t)];
  }
  if (quick) takes.resize(std::min<std::size_t>(takes.size(), 30));
  std::vector<TakeInfo> queries;
  for (const TakeInfo& t : takes)
    if (per_content[content[t.id]] > 1) queries.push_back(t);

  std::ostringstream md;
  md << "# Label retrieval, leave one take out\n\nMade by `" << cmd
     << "` (Release, 2 threads) on " << fs::path(data).filename().string()
     << ": " << queries.size() << " query takes (encoded, >= 4 s, whose "
     << "content label another take shares) among " << takes.size()
     << ". Relevant: another take with the same content label. Precision and "
        "mAP@10 over distinct takes; ms per query.\n\n"
     << "| method | P@1 | P@5 | P@10 | mAP@10 | ms/query |\n"
     << "|---|---:|---:|---:|---:|---:|\n";
  double chance = 0;
  for (const TakeInfo& q : queries)
    chance += (per_content[content[q.id]] - 1.0) / (takes.size() - 1);
  chance /= queries.size();

  // ---- learned spaces ---------------------------------------------------
  std::set<std::int64_t> in_set;
  for (const TakeInfo& t : takes) in_set.insert(t.id);
  for (bool refine : {true, false}) {
    for (search::Space space :
         {search::Space::kLatent, search::Space::kCodes}) {
      Scores s;
      for (const TakeInfo& q : queries) {
        QueryRequest rq;
        rq.take = std::to_string(q.id);
        rq.exclude_take = true;
        rq.spaces = {space};
        rq.k = 30;
        rq.refine = refine;
        const auto t0 = Clock::now();
        auto r = e.Run(rq);
        s.ms += 1000 * Since(t0);
        if (!r.ok()) return 1;
        std::vector<std::int64_t> ranked;
        for (const QueryHit& h : r->hits) {
          if (in_set.count(h.take_id) && std::find(ranked.begin(), ranked.end(),
                                                   h.take_id) == ranked.end())
            ranked.push_back(h.take_id);
        }
        Add(&s, ranked, content, q.id, per_content[content[q.id]] - 1);
      }
      const std::string name =
          std::string("mocapdb query, ") + search::SpaceName(space) +
          (refine ? ", refined" : ", learned ranking only");
      md << Row(name, s);
      std::fputs(Row(name, s).c_str(), stdout);
    }
  }

  // ---- baselines: every other take ranked by a distance ---------------------
  const auto rank_all =
      [&](const std::function<double(std::int64_t, std::int64_t)>& distance) {
        Scores s;
        for (const TakeInfo& q : queries) {
          const auto t0 = Clock::now();
          std::vector<std::pair<double, std::int64_t>> d;
          for (const TakeInfo& t : takes)
            if (t.id != q.id) d.push_back({distance(q.id, t.id), t.id});
          std::sort(d.begin(), d.end());
          s.ms += 1000 * Since(t0);
          std::vector<std::int64_t> ranked;
          for (const auto& x : d) ranked.push_back(x.second);
          Add(&s, ranked, content, q.id, per_content[content[q.id]] - 1);
        }
        return s;
      };
  const FeatureLayout& L = e.model().layout();
  std::map<std::int64_t, Motion> motions;
  for (const TakeInfo& t : takes) motions[t.id] = *e.library().LoadMotion(t.id);
  {
    std::map<std::int64_t, std::vector<std::vector<float>>> pos;
    for (const TakeInfo& t : takes)
      pos[t.id] = CanonicalPositions(motions[t.id], L);
    const Scores s = rank_all(
        [&](std::int64_t a, std::int64_t b) { return Dtw(pos[a], pos[b]); });
    md << Row("DTW, canonicalised joint positions (15 fps)", s);
    std::fputs(Row("DTW", s).c_str(), stdout);
  }
  {
    const int t_frames = e.model().frames(), dim = e.model().dim();
    const FeatureStats stats = e.model().normalisation();
    std::map<std::int64_t, std::vector<std::vector<float>>> win;
    for (const TakeInfo& t : takes) {
      Motion r = *Resample(motions[t.id], e.model().config().window.fps);
      const PreparedTake p = PrepareTake(r, L);
      for (int s0 : WindowStarts(r.num_frames, t_frames, 15)) {
        std::vector<float> f(static_cast<std::size_t>(t_frames) * dim);
        ExtractWindow(p, s0, t_frames, f.data());
        for (std::size_t i = 0; i < f.size(); ++i)
          f[i] = (f[i] - stats.mean[i % dim]) / stats.std[i % dim];
        win[t.id].push_back(std::move(f));
      }
    }
    const Scores s = rank_all([&](std::int64_t qa, std::int64_t tb) {
      double best = std::numeric_limits<double>::infinity();
      for (const auto& a : win[qa])
        for (const auto& b : win[tb]) {
          double x = 0;
          for (std::size_t i = 0; i < a.size(); ++i) {
            const double y = a[i] - b[i];
            x += y * y;
          }
          best = std::min(best, x);
        }
      return best;
    });
    md << Row("kNN on raw pose features (4 s windows, exact)", s);
    std::fputs(Row("raw kNN", s).c_str(), stdout);
  }
  char c[128];
  std::snprintf(c, sizeof c,
                "\nChance (a random other take is relevant): %.3f.\n", chance);
  md << c;
  std::printf("%s", md.str().c_str());
  if (!out.empty()) std::ofstream(out) << md.str();
  return 0;
}
