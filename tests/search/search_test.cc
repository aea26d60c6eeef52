// The search structures against their exact references, and the index
// files' life cycle (build, reuse, grow, rebuild when stale or corrupt).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "engine/eval/retrieval_metrics.h"
#include "engine/search/ann_index.h"
#include "engine/search/exact_search.h"
#include "engine/search/ivf_adc.h"
#include "engine/search/pq_scan.h"
#include "engine/search/space_index.h"

namespace mocapdb::search {
namespace {

std::vector<float> Clustered(std::size_t n, int dim, int clusters,
                             std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0, 1);
  std::vector<float> centres(static_cast<std::size_t>(clusters) * dim);
  for (float& c : centres) c = 4 * g(rng);
  std::vector<float> v(n * dim);
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t c = rng() % clusters;
    for (int d = 0; d < dim; ++d) {
      v[i * dim + d] = centres[c * dim + d] + g(rng);
    }
  }
  return v;
}

std::vector<Neighbor> Naive(const std::vector<float>& v, int dim,
                            const float* q, int k) {
  std::vector<Neighbor> all;
  for (std::size_t i = 0; i < v.size() / dim; ++i) {
    double d = 0;
    for (int j = 0; j < dim; ++j) {
      const double x = v[i * dim + j] - q[j];
      d += x * x;
    }
    all.push_back({static_cast<std::int64_t>(i), static_cast<float>(d)});
  }
  std::sort(all.begin(), all.end());
  all.resize(k);
  return all;
}

TEST(ExactKnn, MatchesANaiveScanAcrossBlocks) {
  const int dim = 24;
  const std::vector<float> v = Clustered(9000, dim, 30, 1);  // > 2 blocks
  const std::vector<float> norms = SquaredNorms(v.data(), 9000, dim);
  const std::vector<float> q = Clustered(5, dim, 30, 2);
  const auto got = ExactKnn(v.data(), norms.data(), 9000, dim, q.data(), 5, 10);
  for (int j = 0; j < 5; ++j) {
    const auto want = Naive(v, dim, q.data() + j * dim, 10);
    ASSERT_EQ(got[j].size(), 10u);
    for (int i = 0; i < 10; ++i) {
      EXPECT_EQ(got[j][i].point, want[i].point);
      EXPECT_NEAR(got[j][i].distance_sq, want[i].distance_sq,
                  1e-3 * want[i].distance_sq + 1e-3);
    }
  }
}

TEST(RecallAtK, CountsTiesAndMisses) {
  const std::vector<Neighbor> exact = {{1, 1}, {2, 2}, {3, 3}, {4, 4}};
  EXPECT_DOUBLE_EQ(RecallAtK(exact, exact), 1.0);
  // Point 9 at the same distance as the 4th: a tie, not a miss.
  EXPECT_DOUBLE_EQ(RecallAtK(exact, {{1, 1}, {2, 2}, {3, 3}, {9, 4}}), 1.0);
  EXPECT_DOUBLE_EQ(RecallAtK(exact, {{1, 1}, {2, 2}, {7, 5}, {8, 6}}), 0.5);
}

TEST(PqScanner, ScanEqualsExactSearchOverTheCodebookVectors) {
  const int kf = 6, c = 8, cb = 64;
  std::mt19937_64 rng(3);
  std::normal_distribution<float> g(0, 1);
  std::vector<float> codebook(cb * c);
  for (float& x : codebook) x = g(rng);
  const std::size_t n = 70000;  // scanned on 2 threads
  std::vector<std::uint16_t> codes(n * kf);
  for (auto& x : codes) x = static_cast<std::uint16_t>(rng() % cb);
  PqScanner pq(codebook, cb, c, kf);
  const std::vector<float> mat = pq.Materialise(codes.data(), n);
  const std::vector<float> norms = SquaredNorms(mat.data(), n, kf * c);
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<float> q(kf * c);
    for (float& x : q) x = g(rng);
    const auto want =
        ExactKnn(mat.data(), norms.data(), n, kf * c, q.data(), 1, 10)[0];
    for (int threads : {1, 2}) {
      const auto got =
          pq.Scan(pq.LookupTable(q.data()), codes.data(), n, 10, threads);
      ASSERT_EQ(got.size(), 10u);
      EXPECT_DOUBLE_EQ(RecallAtK(want, got), 1.0);
      for (int i = 0; i < 10; ++i) {
        EXPECT_NEAR(got[i].distance_sq, want[i].distance_sq,
                    1e-4 * want[i].distance_sq);
      }
    }
  }
}

double MeanRecall(const AnnIndex& index, const std::vector<float>& queries,
                  int dim) {
  double sum = 0;
  const std::size_t nq = queries.size() / dim;
  for (std::size_t i = 0; i < nq; ++i) {
    sum += RecallAtK(index.SearchExact(queries.data() + i * dim, 10),
                     index.Search(queries.data() + i * dim, 10));
  }
  return sum / nq;
}

// Clustered points on a 12-dimensional subspace of R^dim plus a little
// noise: what PCA can reduce without losing the neighbours.
std::vector<float> LowRank(std::size_t n, int dim, std::uint64_t seed) {
  const std::vector<float> z = Clustered(n, 12, 50, seed);
  std::mt19937_64 rng(99);  // the same subspace for every call
  std::normal_distribution<float> g(0, 1);
  std::vector<float> a(12 * dim);
  for (float& x : a) x = g(rng) / std::sqrt(12.0f);
  std::mt19937_64 noise(seed + 1);
  std::vector<float> v(n * dim);
  for (std::size_t i = 0; i < n; ++i) {
    for (int d = 0; d < dim; ++d) {
      float x = 0.05f * g(noise);
      for (int j = 0; j < 12; ++j) x += a[j * dim + d] * z[i * 12 + j];
      v[i * dim + d] = x;
    }
  }
  return v;
}

TEST(AnnIndex, TunedChecksReachTheTargetRecallOnNewQueries) {
  const int dim = 64;
  const std::size_t n = 20000, nq = 300;
  for (int reduced : {0, 16}) {
    // The last nq points are held out as queries.
    const std::vector<float> v =
        reduced == 0 ? Clustered(n + nq, dim, 100, 4) : LowRank(n + nq, dim, 4);
    AnnParams p;
    p.reduced_dim = reduced;
    auto index = AnnIndex::Build(v.data(), n, dim, p, 1);
    ASSERT_TRUE(index.ok()) << index.status().message();
    auto t = (*index)->Tune(10, 0.97, 200, 2);
    ASSERT_TRUE(t.ok());
    EXPECT_GE(t->recall, 0.97);
    const std::vector<float> queries(v.begin() + n * dim, v.end());
    const double recall = MeanRecall(**index, queries, dim);
    std::printf("PCA %d: checks %d, tuned recall %.3f, held-out queries %.3f\n",
                reduced, (*index)->params().checks, t->recall, recall);
    EXPECT_GE(recall, 0.95);
  }
}

// Two indexes (an original and its serialised copy) give the same points
// for every query.
template <typename Index>
void ExpectSameAnswers(const Index& a, const Index& b,
                       const std::vector<float>& queries, int dim) {
  for (std::size_t i = 0; i < queries.size() / dim; ++i) {
    const auto x = a.Search(queries.data() + i * dim, 10);
    const auto y = b.Search(queries.data() + i * dim, 10);
    ASSERT_EQ(x.size(), y.size());
    for (std::size_t j = 0; j < x.size(); ++j)
      EXPECT_EQ(x[j].point, y[j].point);
  }
}

TEST(AnnIndex, SerialisedTreesGiveTheSameAnswers) {
  const int dim = 32;
  const std::vector<float> v = Clustered(5000, dim, 40, 6);
  AnnParams p;
  p.reduced_dim = 12;
  p.checks = 64;
  auto index = AnnIndex::Build(v.data(), 5000, dim, p, 1);
  ASSERT_TRUE(index.ok());
  auto bytes = (*index)->Serialize();
  ASSERT_TRUE(bytes.ok());
  auto loaded = AnnIndex::Deserialize(*bytes, v.data(), 5000, dim);
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  ExpectSameAnswers(**index, **loaded, Clustered(50, dim, 40, 7), dim);
  // Fewer vectors than it was built over, or other dimensions: refused.
  EXPECT_EQ(AnnIndex::Deserialize(*bytes, v.data(), 4000, dim).status().code(),
            StatusCode::kCorrupt);
  EXPECT_EQ(
      AnnIndex::Deserialize(*bytes, v.data(), 5000, dim - 1).status().code(),
      StatusCode::kCorrupt);
  EXPECT_FALSE(
      AnnIndex::Deserialize(bytes->substr(0, 40), v.data(), 5000, dim).ok());
}

TEST(AnnIndex, AddedPointsAreFound) {
  const int dim = 16;
  const std::vector<float> v = Clustered(3000, dim, 20, 8);
  auto index = AnnIndex::Build(v.data(), 2000, dim, AnnParams{}, 1);
  ASSERT_TRUE(index.ok());
  ASSERT_TRUE((*index)->Add(v.data() + 2000 * dim, 1000).ok());
  EXPECT_EQ((*index)->size(), 3000u);
  EXPECT_EQ((*index)->size_at_build(), 2000u);
  (*index)->set_checks(512);
  int self = 0;
  for (int i = 2000; i < 3000; ++i) {
    const auto hits = (*index)->Search(v.data() + i * dim, 1);
    self += !hits.empty() && hits[0].point == i;
  }
  EXPECT_GE(self, 990);
}

// ---- inverted file over the codes ---------------------------------------

// Windows of product-quantised motion: each a copy of one of `motifs`
// prototype code sequences with a fifth of its codes re-drawn, like takes
// that repeat a few movements. Queries (continuous latents) are a window's
// codebook vectors plus noise.
struct CodedSet {
  static constexpr int kKf = 8, kC = 8, kCb = 256;
  std::vector<float> codebook;
  std::vector<std::uint16_t> codes;
  std::mt19937_64 rng{17};

  CodedSet() {
    std::normal_distribution<float> g(0, 1);
    codebook.resize(kCb * kC);
    for (float& x : codebook) x = g(rng);
    for (int m = 0; m < 300; ++m) {
      for (int k = 0; k < kKf; ++k)
        motifs.push_back(static_cast<std::uint16_t>(rng() % kCb));
    }
  }
  std::vector<std::uint16_t> Draw(std::size_t n) {
    std::vector<std::uint16_t> out(n * kKf);
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t m = rng() % (motifs.size() / kKf);
      for (int k = 0; k < kKf; ++k) {
        out[i * kKf + k] = rng() % 5 == 0
                               ? static_cast<std::uint16_t>(rng() % kCb)
                               : motifs[m * kKf + k];
      }
    }
    return out;
  }
  std::vector<float> Queries(const std::vector<std::uint16_t>& of) {
    std::normal_distribution<float> g(0, 0.3f);
    std::vector<float> q = Scanner().Materialise(of.data(), of.size() / kKf);
    for (float& x : q) x += g(rng);
    return q;
  }
  PqScanner Scanner() const { return PqScanner(codebook, kCb, kC, kKf); }
  std::vector<std::uint16_t> motifs;
};

TEST(IvfAdc, TunedProbesReachTheTargetRecallOnNewQueries) {
  CodedSet set;
  const std::size_t n = 40000;
  const std::vector<std::uint16_t> codes = set.Draw(n);
  const std::vector<float> own = set.Queries(codes);  // tuning queries
  auto index =
      IvfAdcIndex::Build(set.Scanner(), codes.data(), n, IvfParams{}, 1);
  ASSERT_TRUE(index.ok()) << index.status().message();
  IvfAdcIndex& ivf = **index;
  EXPECT_EQ(ivf.params().lists, 256);  // about sqrt(40,000), a power of two
  EXPECT_LT(ivf.largest_list(), n / 20) << "the k-means left lists unbalanced";
  const AnnTuning t = ivf.Tune(10, 0.97, 200, 2, own.data());
  EXPECT_GE(t.recall, 0.97);
  // It must prune: a quarter of the lists at most on this data.
  EXPECT_LE(ivf.params().probes, ivf.params().lists / 4);

  const std::vector<float> q = set.Queries(set.Draw(200));  // not indexed
  const int dim = CodedSet::kKf * CodedSet::kC;
  double recall = 0;
  for (int i = 0; i < 200; ++i) {
    const float* x = q.data() + i * dim;
    const auto exact = ivf.SearchExact(x, 10);
    const auto got = ivf.Search(x, 10);
    ASSERT_EQ(got.size(), 10u);
    recall += RecallAtK(exact, got);
    // The full scan is the exact answer, and what is found is scored exactly.
    EXPECT_DOUBLE_EQ(RecallAtK(exact, ivf.SearchFull(x, 10)), 1.0);
    const std::vector<float> v = set.Scanner().Materialise(
        codes.data() + got[0].point * CodedSet::kKf, 1);
    float d = 0;
    for (int j = 0; j < dim; ++j) d += (v[j] - x[j]) * (v[j] - x[j]);
    EXPECT_NEAR(got[0].distance_sq, d, 1e-4 * d);
  }
  std::printf("IVF: %d lists, %d probed, tuned recall %.3f, new queries %.3f\n",
              ivf.params().lists, ivf.params().probes, t.recall, recall / 200);
  EXPECT_GE(recall / 200, 0.95);
}

TEST(IvfAdc, SerialisedListsGiveTheSameAnswersAndAddedWindowsAreFound) {
  CodedSet set;
  const std::vector<std::uint16_t> codes = set.Draw(6000);
  const int kf = CodedSet::kKf, dim = kf * CodedSet::kC;
  IvfParams p;
  p.probes = 6;
  auto index = IvfAdcIndex::Build(set.Scanner(), codes.data(), 5000, p, 1);
  ASSERT_TRUE(index.ok());
  auto bytes = (*index)->Serialize();
  ASSERT_TRUE(bytes.ok());
  // Loaded over more windows than it was saved with: the rest are added.
  auto loaded =
      IvfAdcIndex::Deserialize(*bytes, set.Scanner(), codes.data(), 6000);
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  EXPECT_EQ((*loaded)->size(), 6000u);
  EXPECT_EQ((*loaded)->size_at_build(), 5000u);
  ASSERT_TRUE((*index)->size() == 5000u);
  (*index)->Add(codes.data() + 5000 * kf, 1000);
  ExpectSameAnswers(**index, **loaded, set.Queries(set.Draw(50)), dim);
  // An added window queried by its own codebook vectors is at distance 0.
  const std::vector<float> own =
      set.Scanner().Materialise(codes.data() + 5000 * kf, 1000);
  for (int i = 0; i < 1000; i += 10) {
    const auto hits = (*loaded)->Search(own.data() + i * dim, 1);
    ASSERT_EQ(hits.size(), 1u);
    EXPECT_NEAR(hits[0].distance_sq, 0, 1e-3);
  }
}

TEST(IvfAdc, MalformedBytesAreRefusedNotTrusted) {
  CodedSet set;
  const std::vector<std::uint16_t> codes = set.Draw(3000);
  auto index =
      IvfAdcIndex::Build(set.Scanner(), codes.data(), 3000, IvfParams{}, 1);
  ASSERT_TRUE(index.ok());
  const std::string bytes = *(*index)->Serialize();
  const auto open = [&](const std::string& b, std::size_t n = 3000) {
    return IvfAdcIndex::Deserialize(b, set.Scanner(), codes.data(), n).status();
  };
  EXPECT_TRUE(open(bytes).ok());
  EXPECT_EQ(open(bytes, 2999).code(), StatusCode::kCorrupt);  // fewer windows
  for (std::size_t cut : {std::size_t{3}, std::size_t{40}, bytes.size() - 1}) {
    const Status s = open(bytes.substr(0, cut));
    EXPECT_EQ(s.code(), StatusCode::kCorrupt) << cut;
  }
  // The last window's list (the final uint32) pointed past the lists.
  std::string bad = bytes;
  const std::uint32_t huge = 1u << 30;
  std::memcpy(&bad[bad.size() - 4], &huge, 4);
  EXPECT_NE(open(bad).message().find("a list it does not have"),
            std::string::npos)
      << open(bad).message();
  // Another code layout (a model with a different codebook size).
  std::vector<float> other(128 * CodedSet::kC, 0.5f);
  EXPECT_EQ(IvfAdcIndex::Deserialize(
                bytes, PqScanner(other, 128, CodedSet::kC, CodedSet::kKf),
                codes.data(), 3000)
                .status()
                .code(),
            StatusCode::kCorrupt);
}

// Searching among a subset of the windows is exact over that subset, in
// every structure.
TEST(SearchAmong, EqualsANaiveScanOfTheSubset) {
  CodedSet set;
  const std::size_t n = 5000;
  const int dim = CodedSet::kKf * CodedSet::kC;
  const std::vector<std::uint16_t> codes = set.Draw(n);
  const std::vector<float> mat = set.Scanner().Materialise(codes.data(), n);
  std::vector<std::int64_t> subset;
  for (std::size_t i = 0; i < n; i += 7) subset.push_back(i);
  std::vector<float> sub_mat;
  for (std::int64_t p : subset)
    sub_mat.insert(sub_mat.end(), mat.begin() + p * dim,
                   mat.begin() + (p + 1) * dim);
  auto ann = AnnIndex::Build(mat.data(), n, dim, AnnParams{}, 1);
  auto ivf = IvfAdcIndex::Build(set.Scanner(), codes.data(), n, IvfParams{}, 1);
  ASSERT_TRUE(ann.ok() && ivf.ok());
  const PqScanner pq = set.Scanner();
  const std::vector<float> q = set.Queries(set.Draw(20));
  for (int i = 0; i < 20; ++i) {
    const float* x = q.data() + i * dim;
    std::vector<Neighbor> want = Naive(sub_mat, dim, x, 10);
    for (Neighbor& nb : want) nb.point = subset[nb.point];
    for (const auto& got :
         {(*ann)->SearchAmong(x, 10, subset),
          (*ivf)->SearchAmong(x, 10, subset),
          pq.ScanAmong(pq.LookupTable(x), codes.data(), subset, 10)}) {
      ASSERT_EQ(got.size(), 10u);
      for (int j = 0; j < 10; ++j) {
        EXPECT_EQ(got[j].point % 7, 0);  // only the subset
        EXPECT_NEAR(got[j].distance_sq, want[j].distance_sq,
                    1e-3 * want[j].distance_sq);
      }
    }
  }
}

// ---- index files --------------------------------------------------------

ModelWindows FakeWindows(std::size_t n, std::int64_t first_id,
                         std::uint64_t seed) {
  ModelWindows w;
  w.frames = 120;
  w.keyframes = 4;
  w.channels = 8;
  w.latents = Clustered(n, 32, 10, seed);
  for (std::size_t i = 0; i < n; ++i) {
    w.window_ids.push_back(first_id + static_cast<std::int64_t>(i));
    w.take_ids.push_back(1 + static_cast<std::int64_t>(i / 10));
    w.start_frames.push_back(static_cast<int>(i % 10) * 15);
  }
  return w;
}

void Append(ModelWindows* w, const ModelWindows& more) {
  w->window_ids.insert(w->window_ids.end(), more.window_ids.begin(),
                       more.window_ids.end());
  w->take_ids.insert(w->take_ids.end(), more.take_ids.begin(),
                     more.take_ids.end());
  w->start_frames.insert(w->start_frames.end(), more.start_frames.begin(),
                         more.start_frames.end());
  w->latents.insert(w->latents.end(), more.latents.begin(), more.latents.end());
}

class IndexFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        (std::filesystem::temp_directory_path() /
         ("mocapdb_index_" +
          std::string(
              ::testing::UnitTest::GetInstance()->current_test_info()->name())))
            .string();
    std::filesystem::remove_all(dir_);
    options_.dir = dir_;
    options_.tune_queries = 50;
  }
  std::vector<std::string> Open(const ModelWindows& w, bool expect_ok = true) {
    std::vector<std::string> notes;
    auto index = OpenSpaceIndex(dir_ + "/lib.db", 3, Space::kLatent, w, {},
                                options_, &notes);
    EXPECT_EQ(index.ok(), expect_ok) << index.status().message();
    if (index.ok()) {
      EXPECT_EQ((*index)->size(), w.size());
    }
    return notes;
  }
  std::string File() const { return IndexFile(dir_, 3, Space::kLatent, 120); }
  std::string dir_;
  IndexOptions options_;
};

std::string Joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}

TEST_F(IndexFiles, BuiltOnceThenReused) {
  const ModelWindows w = FakeWindows(500, 1, 1);
  auto notes = Open(w);
  ASSERT_EQ(notes.size(), 1u);
  EXPECT_NE(notes[0].find("building the latent index of model 3"),
            std::string::npos);
  ASSERT_TRUE(std::filesystem::exists(File()));
  const auto written = std::filesystem::last_write_time(File());
  EXPECT_TRUE(Open(w).empty()) << Joined(Open(w));
  EXPECT_EQ(std::filesystem::last_write_time(File()), written);
}

TEST_F(IndexFiles, CorruptTruncatedOrForeignFilesAreRebuilt) {
  const ModelWindows w = FakeWindows(500, 1, 1);
  Open(w);
  std::string bytes;
  {
    std::ifstream in(File(), std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const auto rewrite = [&](const std::string& b) {
    std::ofstream(File(), std::ios::binary | std::ios::trunc) << b;
  };
  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x10;
  rewrite(flipped);
  std::string n = Joined(Open(w));
  EXPECT_NE(n.find("checksum mismatch"), std::string::npos) << n;
  EXPECT_NE(n.find("rebuilding"), std::string::npos) << n;
  EXPECT_TRUE(Open(w).empty());  // the rebuilt file is good again

  rewrite(bytes.substr(0, bytes.size() / 3));
  n = Joined(Open(w));
  EXPECT_NE(n.find("rebuilding"), std::string::npos) << n;

  rewrite("\x89PNG\r\n\x1a\n not an index at all");
  n = Joined(Open(w));
  EXPECT_NE(n.find("not a mocapdb index file"), std::string::npos) << n;
}

TEST_F(IndexFiles, ReplacedWindowsMakeItStale) {
  ModelWindows w = FakeWindows(500, 1, 1);
  Open(w);
  w.window_ids[10] = 9999;  // a take was replaced: its windows got new ids
  const std::string n = Joined(Open(w));
  EXPECT_NE(n.find("stale"), std::string::npos) << n;
}

TEST_F(IndexFiles, GrowthIsAppendedUntilTwiceTheBuildSize) {
  ModelWindows w = FakeWindows(400, 1, 1);
  Open(w);
  Append(&w, FakeWindows(300, 401, 2));  // 700 < 2 x 400: appended
  EXPECT_TRUE(Open(w).empty()) << Joined(Open(w));
  Append(&w, FakeWindows(200, 701, 3));  // 900 > 2 x 400: rebuilt
  const std::string n = Joined(Open(w));
  EXPECT_NE(n.find("grown from 400 to 900 windows"), std::string::npos) << n;
  EXPECT_TRUE(Open(w).empty());
}

// The codes space in a large library: an inverted file, kept like the
// FLANN ones; below the size threshold, the plain scan and no file.
TEST_F(IndexFiles, CodesSpaceUsesAnInvertedFilePastTheThreshold) {
  CodedSet set;
  ModelWindows w = FakeWindows(3000, 1, 1);
  w.keyframes = CodedSet::kKf;
  w.channels = CodedSet::kC;
  w.codes = set.Draw(3000);
  w.latents = set.Queries(w.codes);
  const auto open = [&](const IndexOptions& o, std::string* method) {
    std::vector<std::string> notes;
    auto index = OpenSpaceIndex(dir_ + "/lib.db", 3, Space::kCodes, w,
                                set.codebook, o, &notes);
    EXPECT_TRUE(index.ok()) << index.status().message();
    if (index.ok()) *method = (*index)->method();
    return Joined(notes);
  };
  const std::string file = IndexFile(dir_, 3, Space::kCodes, 120);
  std::string method;
  EXPECT_EQ(open(options_, &method), "");
  EXPECT_EQ(method, "adc");
  EXPECT_FALSE(std::filesystem::exists(file));

  IndexOptions large = options_;
  large.ivf_min_scan_codes = 20000;  // 3000 windows of >= 7 codes
  std::string n = open(large, &method);
  EXPECT_EQ(method, "ivf-adc");
  EXPECT_NE(n.find("building the codes index of model 3"), std::string::npos)
      << n;
  ASSERT_TRUE(std::filesystem::exists(file));
  EXPECT_EQ(open(large, &method), "");  // reused
  // A FLANN file of the same space is another method: rebuilt, not misread.
  IndexOptions flann = options_;
  flann.codes_method = CodesMethod::kFlann;
  n = open(flann, &method);
  EXPECT_EQ(method, "flann");
  EXPECT_NE(n.find("another model, space or method"), std::string::npos) << n;
  n = open(large, &method);
  EXPECT_NE(n.find("rebuilding"), std::string::npos) << n;
  // Damaged: rebuilt with the reason.
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  n = open(large, &method);
  EXPECT_NE(n.find("checksum mismatch"), std::string::npos) << n;
  EXPECT_EQ(method, "ivf-adc");
}

// DistancesFrom (the alignment stage's per-window distances) agrees with
// the exact distances in every index kind: latent FLANN, the codes' full
// scan and inverted file.
TEST_F(IndexFiles, DistancesFromEqualExactDistances) {
  CodedSet set;
  ModelWindows w = FakeWindows(3000, 1, 1);
  w.keyframes = CodedSet::kKf;
  w.channels = CodedSet::kC;
  w.codes = set.Draw(3000);
  w.latents = set.Queries(w.codes);
  const int dim = w.keyframes * w.channels;
  const std::vector<float> query = set.Queries(set.Draw(1));
  const std::vector<float> vectors =
      set.Scanner().Materialise(w.codes.data(), 3000);
  IndexOptions ivf = options_;
  ivf.ivf_min_scan_codes = 20000;
  for (const auto& [space, o] :
       std::vector<std::pair<Space, IndexOptions>>{{Space::kLatent, options_},
                                                   {Space::kCodes, options_},
                                                   {Space::kCodes, ivf}}) {
    std::vector<std::string> notes;
    auto index =
        OpenSpaceIndex(dir_ + "/lib.db", 3, space, w, set.codebook, o, &notes);
    ASSERT_TRUE(index.ok()) << index.status().message();
    const auto d = (*index)->DistancesFrom(query.data());
    const std::vector<float>& stored =
        space == Space::kLatent ? w.latents : vectors;
    for (std::int64_t p = 0; p < 3000; p += 37) {
      double sq = 0;
      for (int i = 0; i < dim; ++i) {
        const double x = stored[p * dim + i] - query[i];
        sq += x * x;
      }
      EXPECT_NEAR((*d)(p), std::sqrt(sq), 1e-3 * (1 + std::sqrt(sq)))
          << (*index)->method() << " point " << p;
    }
  }
}

// A reload's engine shares the index of the windows it had and indexes
// only the new ones (AppendedIndex over BuildAddedIndex): exact searches,
// the codes' full scan, SearchAmong and DistancesFrom answer as one index
// over all the windows would, and the shared index is left as it was.
TEST_F(IndexFiles, AnAppendedIndexAnswersAsOneOverAllWindows) {
  CodedSet set;
  ModelWindows w = FakeWindows(3500, 1, 1);
  w.keyframes = CodedSet::kKf;
  w.channels = CodedSet::kC;
  w.codes = set.Draw(3500);
  w.latents = set.Queries(w.codes);
  ModelWindows first = w;  // the 3000 windows the engine before had
  first.window_ids.resize(3000);
  first.take_ids.resize(3000);
  first.start_frames.resize(3000);
  first.latents.resize(3000 * CodedSet::kKf * CodedSet::kC);
  first.codes.resize(3000 * CodedSet::kKf);
  const std::vector<float> queries = set.Queries(set.Draw(20));
  const int dim = CodedSet::kKf * CodedSet::kC;
  IndexOptions whole_options = options_;
  whole_options.dir = dir_ + "/whole";
  for (Space space : {Space::kLatent, Space::kCodes}) {
    std::vector<std::string> notes;
    auto base = OpenSpaceIndex(dir_ + "/lib.db", 3, space, first, set.codebook,
                               options_, &notes);
    auto whole = OpenSpaceIndex(dir_ + "/lib.db", 3, space, w, set.codebook,
                                whole_options, &notes);
    ASSERT_TRUE(base.ok() && whole.ok());
    std::shared_ptr<const SpaceIndex> shared = std::move(*base);
    auto added = BuildAddedIndex(space, w, 3000, set.codebook, options_);
    ASSERT_TRUE(added.ok()) << added.status().message();
    EXPECT_EQ((*added)->method(), space == Space::kLatent ? "exact" : "adc");
    const std::unique_ptr<SpaceIndex> appended =
        AppendedIndex(shared, std::move(*added));
    ASSERT_EQ(appended->size(), 3500u);
    EXPECT_EQ(appended->method(), (*whole)->method());
    const std::vector<std::int64_t> among = {5, 700, 2999, 3000, 3001, 3499};
    for (int q = 0; q < 20; ++q) {
      const float* query = queries.data() + q * dim;
      const std::vector<SpaceHit> a = appended->SearchExact(query, 15);
      const std::vector<SpaceHit> b = (*whole)->SearchExact(query, 15);
      ASSERT_EQ(a.size(), b.size());
      for (std::size_t i = 0; i < a.size(); ++i) {
        EXPECT_EQ(a[i].point, b[i].point) << SpaceName(space) << " " << i;
        EXPECT_NEAR(a[i].distance, b[i].distance, 1e-3);
      }
      if (space == Space::kCodes) {  // the full scan is exact
        const std::vector<SpaceHit> sa = appended->Search(query, 15);
        const std::vector<SpaceHit> sb = (*whole)->Search(query, 15);
        ASSERT_EQ(sa.size(), sb.size());
        for (std::size_t i = 0; i < sa.size(); ++i)
          EXPECT_EQ(sa[i].point, sb[i].point) << i;
      }
      const std::vector<SpaceHit> ma = appended->SearchAmong(query, 4, among);
      const std::vector<SpaceHit> mb = (*whole)->SearchAmong(query, 4, among);
      ASSERT_EQ(ma.size(), 4u);
      ASSERT_EQ(ma.size(), mb.size());
      for (std::size_t i = 0; i < ma.size(); ++i)
        EXPECT_EQ(ma[i].point, mb[i].point) << i;
      const auto da = appended->DistancesFrom(query);
      const auto db = (*whole)->DistancesFrom(query);
      for (std::int64_t p : among)
        EXPECT_NEAR((*da)(p), (*db)(p), 1e-3) << SpaceName(space) << " " << p;
    }
    // An added window is found at its own place, first.
    const std::vector<SpaceHit> own =
        appended->Search(w.latents.data() + 3210 * dim, 5);
    if (space == Space::kLatent) {
      ASSERT_FALSE(own.empty());
      EXPECT_EQ(own[0].point, 3210);
      EXPECT_NEAR(own[0].distance, 0, 1e-3);
    }
    EXPECT_EQ(shared->size(), 3000u);
  }
}

// From kExactAddedWindows added windows on, the latent part is FLANN, tuned.
TEST_F(IndexFiles, ManyAddedWindowsGetAFlannIndex) {
  const ModelWindows w = FakeWindows(kExactAddedWindows + 500, 1, 1);
  auto added = BuildAddedIndex(Space::kLatent, w, 100, {}, options_);
  ASSERT_TRUE(added.ok()) << added.status().message();
  EXPECT_EQ((*added)->method(), "flann");
  EXPECT_EQ((*added)->size(), kExactAddedWindows + 400);
  // Window 140 of w is point 40 of the added index.
  const std::vector<SpaceHit> own =
      (*added)->Search(w.latents.data() + 140 * 32, 3);
  ASSERT_FALSE(own.empty());
  EXPECT_EQ(own[0].point, 40);
  EXPECT_NEAR(own[0].distance, 0, 1e-3);
}

TEST_F(IndexFiles, AnotherModelsFileIsNotUsed) {
  const ModelWindows w = FakeWindows(300, 1, 1);
  Open(w);
  std::filesystem::copy_file(File(), IndexFile(dir_, 4, Space::kLatent, 120));
  std::vector<std::string> notes;
  auto index = OpenSpaceIndex(dir_ + "/lib.db", 4, Space::kLatent, w, {},
                              options_, &notes);
  ASSERT_TRUE(index.ok());
  EXPECT_NE(Joined(notes).find("another model"), std::string::npos);
}

}  // namespace
}  // namespace mocapdb::search

namespace mocapdb {
namespace {

TEST(ScoreRanking, KnownAnswers) {
  const RankingScores s =
      ScoreRanking({true, false, true, false, false, false, false, false}, 2);
  EXPECT_DOUBLE_EQ(s.p1, 1.0);
  EXPECT_DOUBLE_EQ(s.p5, 0.4);
  EXPECT_DOUBLE_EQ(s.p10, 0.2);  // eight answers still count out of ten
  EXPECT_NEAR(s.ap, (1.0 / 1 + 2.0 / 3) / 2, 1e-12);
  EXPECT_DOUBLE_EQ(ScoreRanking({false, false}, 3).ap, 0.0);
  // More relevant answers than the depth: AP divides by the depth.
  EXPECT_DOUBLE_EQ(ScoreRanking(std::vector<bool>(10, true), 40).ap, 1.0);
}

}  // namespace
}  // namespace mocapdb
