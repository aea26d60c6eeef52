// Label retrieval, leave the take out: a seeded sample of the library's
// takes are queries (--max-queries; every other labelled take of the
// library is searched), the relevant answers are the other takes with the
// query's content label (the JSON sidecar's "content"). Two kinds of query:
//  - the whole take, against whole takes: mocapdb query (match whole) in
//    each space against DTW (steps (1,1), (1,0), (0,1), mean cost along the
//    path) over every other take;
//  - the take's middle 2 s, against the best-matching stretch of a take:
//    mocapdb query (match part, refined) against subsequence DTW (free start
//    and end in the take).
// DTW runs on end-effector positions: head, hands and feet relative to the
// pelvis, each frame in its own heading frame, on the canonical body (leg
// lengths), at the model's rate: skeleton-agnostic as the model's features
// are, and blind to where the take goes.
// Scores over distinct takes: P@1, P@10, mAP@10, and time per query. For
// mocapdb query also its candidates: the takes that reach alignment (see
// Candidates), and the share of them that are relevant.
//
//   build/benchmarks/retrieval_bench --data DIR [--model FILE.mkf]
//       [--max-queries 300] [--seed 1] [--out FILE.md] [--quick] [--misses]
//       [--only whole|part]
//
// --misses lists every query whose first answer is not relevant (the query,
// its label, the answer and its label) on stderr, per method.
//
// DIR: bandai2's takes (`bash scripts/unpack-bandai2.sh` prints the folder).
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/eval/retrieval_metrics.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/canonical_body.h"
#include "engine/search/space_index.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "indexer/train.h"
#include "query/search_query.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::Since;

namespace {

// The middle-of-the-take queries.
constexpr double kPartSeconds = 2;
// Candidate takes mocapdb query aligns at k = 10: max(64, 6k).
constexpr int kCandidates = 64;

std::string Content(const TakeInfo& t) {
  for (const Label& l : t.labels)
    if (l.key == "content") return l.value;
  return "";
}

struct Scores {
  double p1 = 0, p10 = 0, map = 0, ms = 0;
  // Candidates: how many, the relevant share of them, and the share of all
  // relevant takes they hold (and its ceiling: kCandidates / relevant).
  double candidates = 0, cand_precision = 0, cand_recall = 0, cand_ceiling = 0;
  int queries = 0, failed = 0;
  bool has_candidates = false;
};

struct Truth {
  std::map<std::int64_t, std::string> content;
  std::map<std::string, int> per_content;
  int Relevant(std::int64_t q) const {
    return per_content.at(content.at(q)) - 1;
  }
  bool Same(std::int64_t a, std::int64_t b) const {
    auto it = content.find(b);
    return it != content.end() && it->second == content.at(a);
  }
};

// ranked: other takes, best first (distinct).
void Add(Scores* s, const std::vector<std::int64_t>& ranked, const Truth& t,
         std::int64_t query) {
  std::vector<bool> rel;
  for (std::int64_t id : ranked) {
    if (rel.size() == 10) break;
    rel.push_back(t.Same(query, id));
  }
  const RankingScores r = ScoreRanking(rel, t.Relevant(query));
  s->p1 += r.p1;
  s->p10 += r.p10;
  s->map += r.ap;
  ++s->queries;
}

void AddCandidates(Scores* s, const std::set<std::int64_t>& takes,
                   const Truth& t, std::int64_t query) {
  int rel = 0;
  for (std::int64_t id : takes) rel += t.Same(query, id);
  s->has_candidates = true;
  s->candidates += takes.size();
  s->cand_precision += takes.empty() ? 0.0 : double(rel) / takes.size();
  s->cand_recall += double(rel) / t.Relevant(query);
  s->cand_ceiling += std::min(1.0, double(kCandidates) / t.Relevant(query));
}

// Distinct takes of a result's hits, in rank order.
std::vector<std::int64_t> RankedTakes(const QueryResult& r) {
  std::vector<std::int64_t> out;
  for (const QueryHit& h : r.hits)
    if (std::find(out.begin(), out.end(), h.take_id) == out.end())
      out.push_back(h.take_id);
  return out;
}

// End effectors: 5 parts x 3 floats per frame.
constexpr BodyPart kEffectors[] = {BodyPart::kHead, BodyPart::kHandL,
                                   BodyPart::kHandR, BodyPart::kFootL,
                                   BodyPart::kFootR};
constexpr int kEffDim = 3 * 5;
using Track = std::vector<float>;  // [frame][kEffDim]

Track EffectorTrack(const PreparedTake& p) {
  const std::vector<Eigen::Vector3d> pose = PoseTruth(p, 0, p.num_frames);
  Track out;
  out.reserve(static_cast<std::size_t>(p.num_frames) * kEffDim);
  for (int f = 0; f < p.num_frames; ++f)
    for (BodyPart part : kEffectors)
      for (int k = 0; k < 3; ++k)
        out.push_back(static_cast<float>(
            pose[static_cast<std::size_t>(f) * kNumBodyParts + PartIndex(part)]
                [k]));
  return out;
}

// DTW of a (n frames) against b (m frames), the mean per-step distance along
// the best path (so takes of different lengths compare). subsequence: the
// path may start and end anywhere in b (a's first and last frames fixed).
// Both rows of the cost matrix carry the path length alongside the sum.
double Dtw(const Track& a, const Track& b, bool subsequence) {
  const std::size_t n = a.size() / kEffDim, m = b.size() / kEffDim;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> prev(m + 1, subsequence ? 0.0 : inf), cur(m + 1, inf);
  std::vector<int> prev_len(m + 1, 0), cur_len(m + 1, 0);
  prev[0] = 0;
  for (std::size_t i = 1; i <= n; ++i) {
    cur[0] = inf;
    const float* x = a.data() + (i - 1) * kEffDim;
    for (std::size_t j = 1; j <= m; ++j) {
      const float* y = b.data() + (j - 1) * kEffDim;
      float d2 = 0;
      for (int k = 0; k < kEffDim; ++k) {
        const float t = x[k] - y[k];
        d2 += t * t;
      }
      double best = prev[j - 1];
      int len = prev_len[j - 1];
      if (prev[j] < best) best = prev[j], len = prev_len[j];
      if (cur[j - 1] < best) best = cur[j - 1], len = cur_len[j - 1];
      cur[j] = best + std::sqrt(d2);
      cur_len[j] = len + 1;
    }
    std::swap(prev, cur);
    std::swap(prev_len, cur_len);
  }
  if (!subsequence) return prev[m] / std::max(1, prev_len[m]);
  double best = inf;
  for (std::size_t j = 1; j <= m; ++j)
    best = std::min(best, prev[j] / std::max(1, prev_len[j]));
  return best;
}

std::string Row(const std::string& name, const Scores& s) {
  char b[512];
  const double q = std::max(1, s.queries);
  char cand[160] = "- | - | -";
  if (s.has_candidates)
    std::snprintf(cand, sizeof cand, "%.1f | %.3f | %.3f (of %.3f)",
                  s.candidates / q, s.cand_precision / q, s.cand_recall / q,
                  s.cand_ceiling / q);
  std::snprintf(b, sizeof b, "| %s | %.3f | %.3f | %.3f | %.2f | %s |\n",
                name.c_str(), s.p1 / q, s.p10 / q, s.map / q, s.ms / q, cand);
  return b;
}

struct Args {
  std::string data, model, out;
  int max_queries = 300;
  std::uint64_t seed = 1;
  bool quick = false;
  bool misses = false;  // list the rank-1 misses on stderr
  std::string only;     // "whole" or "part": that kind of query only
  // With a value: only the takes a model trained with this split seed (and
  // the default 20%) held out, so neither queries nor library were seen.
  std::optional<std::uint64_t> held_out_seed;
};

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
    } else if (k == "--out") {
      a.out = next();
    } else if (k == "--max-queries") {
      a.max_queries = static_cast<int>(bench::ToInteger(k, next()));
    } else if (k == "--seed") {
      a.seed = static_cast<std::uint64_t>(bench::ToInteger(k, next()));
    } else if (k == "--quick") {
      a.quick = true;
    } else if (k == "--misses") {
      a.misses = true;
    } else if (k == "--only") {
      a.only = next();
      if (a.only != "whole" && a.only != "part") {
        a.data.clear();  // prints the usage
        break;
      }
    } else if (k == "--held-out") {
      a.held_out_seed = static_cast<std::uint64_t>(bench::ToInteger(k, next()));
    } else {
      a.data.clear();
      break;
    }
  }
  if (a.data.empty()) {
    std::fprintf(stderr,
                 "usage: retrieval_bench --data DIR [--model FILE.mkf] "
                 "[--max-queries 300] [--seed 1] [--held-out SPLIT_SEED]\n"
                 "                       [--out FILE.md] [--quick] "
                 "[--misses] [--only whole|part]\n"
                 "DIR: bandai2's takes (bash scripts/unpack-bandai2.sh "
                 "prints the folder)\n");
    return 2;
  }
  if (a.quick) a.max_queries = std::min(a.max_queries, 20);
  std::string cmd = argv[0];
  for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
  const std::string dir =
      (fs::temp_directory_path() /
       ("mocapdb_retrieval_bench_" + std::to_string(getpid())))
          .string();
  fs::create_directories(dir);
  const std::string db = dir + "/bench.db";
  const auto t_ingest = Clock::now();
  {
    auto lib = Library::Open(db, LibraryMode::kReadWrite);
    if (!lib.ok()) {
      std::fprintf(stderr, "%s\n", lib.status().message().c_str());
      return 1;
    }
    if (!a.model.empty()) {
      auto id = RegisterModelFile(lib->get(), a.model, "bench", true);
      if (!id.ok()) {
        std::fprintf(stderr, "%s\n", id.status().message().c_str());
        return 1;
      }
    }
    // Without --model, Ingest registers the shipped model, as `mocapdb
    // ingest` does for a new library.
    IngestOptions o;
    o.session.name = "bench";
    o.paths = {a.data};
    if (a.held_out_seed) {
      Result<std::vector<std::string>> files = CollectBvhFiles({a.data});
      if (!files.ok()) {
        std::fprintf(stderr, "%s\n", files.status().message().c_str());
        return 1;
      }
      std::vector<std::string> subjects;
      for (const std::string& f : *files)
        subjects.push_back(SubjectFromPath(f));
      std::string split_by;
      const std::vector<bool> is_test =
          SplitTestTakes(*files, subjects, *a.held_out_seed, 0.2, &split_by);
      o.paths.clear();
      for (std::size_t i = 0; i < files->size(); ++i)
        if (is_test[i]) o.paths.push_back((*files)[i]);
      std::fprintf(stderr,
                   "held out (split seed %llu, by %s): %zu of %zu takes\n",
                   static_cast<unsigned long long>(*a.held_out_seed),
                   split_by.c_str(), o.paths.size(), files->size());
    }
    o.progress = false;
    o.update_indexes = false;  // the engine builds them in memory
    auto r = Ingest(lib->get(), o);
    if (!r.ok()) {
      std::fprintf(stderr, "%s\n", r.status().message().c_str());
      return 1;
    }
  }
  const double ingest_s = Since(t_ingest);
  auto engine = QueryEngine::Open(db, {});
  if (!engine.ok()) {
    std::fprintf(stderr, "%s\n", engine.status().message().c_str());
    return 1;
  }
  const QueryEngine& e = **engine;
  const double fps = e.model().config().window.fps;

  // The library: encoded takes with a content label. Queries: a seeded
  // sample of those at least kPartSeconds long whose label another take
  // shares; the same queries for every method.
  Truth truth;
  std::vector<TakeInfo> takes, pool;
  {
    const std::vector<TakeInfo> all = *e.library().ListTakes();
    for (const TakeInfo& t : all) {
      if (t.encoded_by.empty() || Content(t).empty()) continue;
      takes.push_back(t);
      truth.content[t.id] = Content(t);
      ++truth.per_content[Content(t)];
    }
  }
  for (const TakeInfo& t : takes)
    if (truth.Relevant(t.id) > 0 && t.duration_s() >= kPartSeconds)
      pool.push_back(t);
  std::mt19937_64 rng(a.seed);
  std::shuffle(pool.begin(), pool.end(), rng);
  std::vector<TakeInfo> queries(
      pool.begin(),
      pool.begin() + std::min<std::size_t>(pool.size(), a.max_queries));
  std::sort(queries.begin(), queries.end(),
            [](const TakeInfo& x, const TakeInfo& y) { return x.id < y.id; });
  if (queries.empty()) {
    std::fprintf(stderr, "retrieval_bench: no query takes in %s\n",
                 a.data.c_str());
    return 1;
  }
  double chance = 0;
  for (const TakeInfo& q : queries)
    chance += double(truth.Relevant(q.id)) / (takes.size() - 1);
  chance /= queries.size();

  std::ostringstream md;
  md << "# Label retrieval, leave the take out\n\nMade by `" << cmd
     << "` (Release, 2 threads, " << std::thread::hardware_concurrency()
     << " cores) on " << fs::path(a.data).parent_path().filename().string()
     << "/" << fs::path(a.data).filename().string() << ": " << takes.size()
     << " encoded takes with a content label (ingested and encoded in "
     << static_cast<int>(ingest_s) << " s, " << truth.per_content.size()
     << " labels), of which " << queries.size()
     << " are queries: a sample (seed " << a.seed << ", --max-queries "
     << a.max_queries << ") of the " << pool.size() << " takes of at least "
     << kPartSeconds
     << " s whose label another take shares. Each query is answered from "
        "the whole library but its own take. Relevant: another take with "
        "the same content label. P@k and mAP@10 over distinct takes; ms per "
        "query, wall clock, 2 threads (DTW splits the library's takes over "
        "them).\n\n"
     << "Candidates (mocapdb query only): the distinct takes of the "
        "places the engine aligns (stage 5). QueryResult gives only their "
        "count, so the list is read from a second, untimed run of the same "
        "query with k = "
     << kCandidates << " and " << kCandidates
     << " candidates, unrefined, whose hits are all its aligned places. It "
        "asks the index for more neighbours per window (3k) than the k = 10 "
        "run does, so its list is a little wider than that run's. Columns: "
        "their number, the share of them that are relevant, and the share "
        "of all relevant takes among them (with its ceiling: "
     << kCandidates << " / relevant takes, as every label has over "
     << kCandidates << ").\n\n";
  const char* header =
      "| method | P@1 | P@10 | mAP@10 | ms/query | candidate takes | "
      "relevant share | recall of relevant (ceiling) |\n"
      "|---|---:|---:|---:|---:|---:|---:|---:|\n";

  std::map<std::int64_t, std::string> names;
  for (const TakeInfo& t : takes) names[t.id] = t.name;
  const auto note_miss = [&](const std::string& method, std::int64_t query,
                             const std::vector<std::int64_t>& ranked) {
    if (!a.misses || (!ranked.empty() && truth.Same(query, ranked[0]))) return;
    const std::int64_t top = ranked.empty() ? -1 : ranked[0];
    std::fprintf(stderr, "miss [%s] %s (%s) -> %s (%s)\n", method.c_str(),
                 names[query].c_str(), truth.content.at(query).c_str(),
                 top < 0 ? "nothing" : names[top].c_str(),
                 top < 0 ? "-" : truth.content[top].c_str());
  };

  // ---- mocapdb query --------------------------------------------------------
  const auto run_engine = [&](search::Space space, bool part) {
    Scores s;
    // One untimed query first: LibTorch initialises lazily.
    {
      QueryRequest warm;
      warm.take = std::to_string(queries[0].id);
      warm.spaces = {space};
      warm.check_far = false;  // its calibration is not a query's cost
      (void)e.Run(warm);
    }
    for (const TakeInfo& q : queries) {
      QueryRequest rq;
      rq.take = std::to_string(q.id);
      rq.exclude_take = true;
      rq.spaces = {space};
      rq.k = 10;
      rq.check_far = false;
      if (part) {
        const double mid = q.duration_s() / 2;
        rq.start = ClipTime{mid - kPartSeconds / 2};
        rq.end = ClipTime{mid + kPartSeconds / 2};
        rq.match = MatchMode::kPart;
      } else {
        rq.match = MatchMode::kWhole;
      }
      const auto t0 = Clock::now();
      auto r = e.Run(rq);
      s.ms += 1000 * Since(t0);
      if (!r.ok()) {
        std::fprintf(stderr, "query %lld failed: %s\n",
                     static_cast<long long>(q.id),
                     r.status().message().c_str());
        ++s.failed;
        Add(&s, {}, truth, q.id);
        continue;
      }
      Add(&s, RankedTakes(*r), truth, q.id);
      note_miss(
          std::string(search::SpaceName(space)) + (part ? " part" : " whole"),
          q.id, RankedTakes(*r));
      QueryRequest wide = rq;
      wide.k = kCandidates * 3;  // every place of every candidate take
      wide.candidates = kCandidates;
      wide.refine = false;
      auto w = e.Run(wide);
      if (w.ok()) {
        const std::vector<std::int64_t> c = RankedTakes(*w);
        AddCandidates(&s, {c.begin(), c.end()}, truth, q.id);
      }
    }
    return s;
  };

  // ---- DTW ------------------------------------------------------------------
  const auto t_tracks = Clock::now();
  std::map<std::int64_t, Track> tracks;
  for (const TakeInfo& t : takes) {
    auto m = e.library().LoadMotion(t.id);
    if (!m.ok()) continue;
    auto mapping = e.library().TakeMapping(t.id, *m);
    if (!mapping.ok()) continue;
    auto p = PrepareMotion(*m, fps, &*mapping);
    if (!p.ok()) continue;
    tracks[t.id] = EffectorTrack(*p);
  }
  const double tracks_s = Since(t_tracks);
  const auto run_dtw = [&](bool part) {
    Scores s;
    std::vector<std::int64_t> ids;
    for (const auto& [id, track] : tracks) ids.push_back(id);
    for (const TakeInfo& q : queries) {
      const auto t0 = Clock::now();
      Track query = tracks.at(q.id);
      if (part) {
        // The same frames the engine's clip holds, at the model's rate.
        const int n = static_cast<int>(query.size() / kEffDim);
        const int len = static_cast<int>(std::lround(kPartSeconds * fps));
        const int begin = std::max(0, (n - len) / 2);
        query = Track(query.begin() + begin * kEffDim,
                      query.begin() + std::min(n, begin + len) * kEffDim);
      }
      std::vector<std::pair<double, std::int64_t>> d(ids.size());
      const auto work = [&](std::size_t from, std::size_t step) {
        for (std::size_t i = from; i < ids.size(); i += step) {
          d[i] = {ids[i] == q.id ? std::numeric_limits<double>::infinity()
                                 : Dtw(query, tracks.at(ids[i]), part),
                  ids[i]};
        }
      };
      std::thread other(work, 1, 2);
      work(0, 2);
      other.join();
      std::sort(d.begin(), d.end());
      s.ms += 1000 * Since(t0);
      std::vector<std::int64_t> ranked;
      for (const auto& [dist, id] : d)
        if (id != q.id) ranked.push_back(id);
      Add(&s, ranked, truth, q.id);
      note_miss(part ? "subsequence DTW" : "DTW", q.id, ranked);
    }
    return s;
  };

  for (bool part : {false, true}) {
    if (a.only == (part ? "whole" : "part")) continue;
    if (!part) {
      md << "## Whole take against whole takes\n\n" << header;
    } else {
      md << "\n## The middle " << kPartSeconds
         << " s of the take against stretches of takes\n\n"
         << header;
    }
    for (search::Space space :
         {search::Space::kLatent, search::Space::kCodes}) {
      const Scores s = run_engine(space, part);
      const std::string name =
          std::string("mocapdb query, ") + search::SpaceName(space) +
          (part ? ", match part, refined" : ", match whole");
      md << Row(name, s);
      std::fputs(Row(name, s).c_str(), stdout);
      std::fflush(stdout);
      if (s.failed > 0)
        md << "\n" << s.failed << " queries failed (scored as empty).\n\n";
    }
    const Scores s = run_dtw(part);
    const std::string name =
        part ? "subsequence DTW (free start and end), end effectors"
             : "DTW, end effectors";
    md << Row(name, s);
    std::fputs(Row(name, s).c_str(), stdout);
    std::fflush(stdout);
  }
  char c[400];
  std::snprintf(c, sizeof c,
                "\nChance (a random other take is relevant): %.3f. DTW's "
                "end-effector tracks of all %zu takes were computed once "
                "beforehand in %.1f s (not in ms/query).\n",
                chance, tracks.size(), tracks_s);
  md << c;
  std::printf("%s", md.str().c_str());
  fs::remove_all(dir);
  if (!a.out.empty()) {
    std::ofstream(a.out) << md.str();
    std::printf("wrote %s\n", a.out.c_str());
  }
  return 0;
}
