#include "engine/search/ivf_adc.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>
#include <thread>

#include "engine/search/byte_io.h"
#include "engine/search/pca.h"

namespace mocapdb::search {

namespace {

constexpr char kIvfMagic[4] = {'I', 'V', 'F', '1'};
constexpr std::size_t kBlock = 4096;  // rows per projection / assignment GEMM
constexpr int kMaxLists = 65536;

int DefaultLists(std::size_t n) {
  int lists = 16;
  while (lists < 4096 && static_cast<double>(lists) * lists < n) lists *= 2;
  return lists;
}

// Index of the nearest centroid for each row of x (rows x r).
void NearestCentroids(const RowMatrixF& x, const RowMatrixF& centroids,
                      const Eigen::VectorXf& centroid_sq, std::uint32_t* out) {
  const RowMatrixF dots = x * centroids.transpose();  // rows x lists
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    Eigen::Index best = 0;
    (centroid_sq.transpose() - 2 * dots.row(i)).minCoeff(&best);
    out[i] = static_cast<std::uint32_t>(best);
  }
}

}  // namespace

struct IvfAdcIndex::Impl {
  explicit Impl(PqScanner s) : scanner(std::move(s)) {}

  PqScanner scanner;
  IvfParams params;
  AnnTuning tuning;
  int kf = 0, channels = 0, cb = 0;
  std::vector<std::uint16_t> codes;  // n x kf, in point order
  PcaProjection pca;                 // over kf * channels dimensions
  // [kf][cb][r]: code c at key-frame k contributes code_proj[k][c] to a
  // window's projection, so projecting a window is kf row additions.
  std::vector<float> code_proj;
  Eigen::VectorXf offset;  // mean . basis
  RowMatrixF centroids;    // lists x r
  Eigen::VectorXf centroid_sq;
  std::vector<std::uint32_t> assignment;  // list of each window
  std::vector<std::vector<std::uint16_t>> list_codes;
  std::vector<std::vector<std::uint32_t>> list_points;
  std::size_t built = 0;

  int dim() const { return kf * channels; }
  int r() const { return static_cast<int>(pca.basis.cols()); }
  int lists() const { return static_cast<int>(centroids.rows()); }

  void PrepareProjection() {
    const int rr = r();
    code_proj.assign(static_cast<std::size_t>(kf) * cb * rr, 0.0f);
    const Eigen::Map<const RowMatrixF> book(scanner.codebook(), cb, channels);
    for (int k = 0; k < kf; ++k) {
      const RowMatrixF part =
          book * pca.basis.middleRows(k * channels, channels);
      std::copy(part.data(), part.data() + part.size(),
                code_proj.data() + static_cast<std::size_t>(k) * cb * rr);
    }
    offset = pca.basis.transpose() * pca.mean;
  }

  // Rows [begin, end) of `c` (windows' codes) projected: (end-begin) x r.
  RowMatrixF Project(const std::uint16_t* c, std::size_t begin,
                     std::size_t end) const {
    const int rr = r();
    RowMatrixF y(static_cast<Eigen::Index>(end - begin), rr);
    for (std::size_t i = begin; i < end; ++i) {
      Eigen::Map<Eigen::VectorXf> row(y.row(i - begin).data(), rr);
      row = -offset;
      for (int k = 0; k < kf; ++k) {
        const std::size_t at =
            (static_cast<std::size_t>(k) * cb + c[i * kf + k]) * rr;
        row += Eigen::Map<const Eigen::VectorXf>(code_proj.data() + at, rr);
      }
    }
    return y;
  }

  // The list of each of n windows, on two threads.
  std::vector<std::uint32_t> Assign(const std::uint16_t* c,
                                    std::size_t n) const {
    std::vector<std::uint32_t> out(n);
    const auto work = [&](std::size_t from, std::size_t to) {
      for (std::size_t b = from; b < to; b += kBlock) {
        const std::size_t e = std::min(to, b + kBlock);
        NearestCentroids(Project(c, b, e), centroids, centroid_sq,
                         out.data() + b);
      }
    };
    const std::size_t half = n < 2 * kBlock ? n : (n / 2 / kBlock) * kBlock;
    std::thread second;
    if (half < n) second = std::thread(work, half, n);
    work(0, half);
    if (second.joinable()) second.join();
    return out;
  }

  void Append(const std::uint16_t* c, std::size_t n) {
    if (n == 0) return;
    const std::vector<std::uint32_t> lists_of = Assign(c, n);
    const std::size_t first = assignment.size();
    codes.insert(codes.end(), c, c + n * kf);
    assignment.insert(assignment.end(), lists_of.begin(), lists_of.end());
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint32_t l = lists_of[i];
      list_codes[l].insert(list_codes[l].end(), c + i * kf, c + (i + 1) * kf);
      list_points[l].push_back(static_cast<std::uint32_t>(first + i));
    }
  }

  void SetCentroids(RowMatrixF c) {
    centroids = std::move(c);
    centroid_sq = centroids.rowwise().squaredNorm();
    list_codes.assign(centroids.rows(), {});
    list_points.assign(centroids.rows(), {});
  }

  // Lloyd's k-means on a sample of the n windows (codes), projected.
  RowMatrixF KMeans(const std::uint16_t* codes, std::size_t n, int lists,
                    std::uint64_t seed) const {
    std::mt19937_64 rng(seed);
    const std::size_t sample_n =
        std::min<std::size_t>(n, static_cast<std::size_t>(lists) * 64);
    std::vector<std::size_t> picks(n);
    std::iota(picks.begin(), picks.end(), 0);
    std::shuffle(picks.begin(), picks.end(), rng);
    picks.resize(sample_n);
    std::vector<std::uint16_t> sample_codes(sample_n * kf);
    for (std::size_t i = 0; i < sample_n; ++i) {
      std::copy(codes + picks[i] * kf, codes + (picks[i] + 1) * kf,
                sample_codes.begin() + i * kf);
    }
    const RowMatrixF x = Project(sample_codes.data(), 0, sample_n);
    RowMatrixF c(lists, r());
    for (int l = 0; l < lists; ++l) c.row(l) = x.row(l % sample_n);
    std::vector<std::uint32_t> label(sample_n);
    for (int it = 0; it < params.kmeans_iterations; ++it) {
      const Eigen::VectorXf c_sq = c.rowwise().squaredNorm();
      for (std::size_t b = 0; b < sample_n; b += kBlock) {
        const std::size_t e = std::min(sample_n, b + kBlock);
        NearestCentroids(x.middleRows(b, e - b), c, c_sq, label.data() + b);
      }
      RowMatrixF sum = RowMatrixF::Zero(lists, r());
      std::vector<std::size_t> count(lists, 0);
      for (std::size_t i = 0; i < sample_n; ++i) {
        sum.row(label[i]) += x.row(i);
        ++count[label[i]];
      }
      for (int l = 0; l < lists; ++l) {
        // An empty list restarts at a random sample point.
        c.row(l) = count[l] > 0 ? RowMatrixF(sum.row(l) / count[l])
                                : RowMatrixF(x.row(rng() % sample_n));
      }
    }
    return c;
  }

  std::vector<int> NearestLists(const float* query, int probes) const {
    const Eigen::VectorXf y =
        pca.basis.transpose() *
        (Eigen::Map<const Eigen::VectorXf>(query, dim()) - pca.mean);
    const Eigen::VectorXf d = centroid_sq - 2 * centroids * y;
    std::vector<int> order(lists());
    std::iota(order.begin(), order.end(), 0);
    probes = std::clamp(probes, 1, lists());
    std::partial_sort(order.begin(), order.begin() + probes, order.end(),
                      [&](int a, int b) { return d[a] < d[b]; });
    order.resize(probes);
    return order;
  }

  std::vector<Neighbor> Search(const float* query, int k, int probes) const {
    const std::vector<float> lut = scanner.LookupTable(query);
    TopK top(k);
    float bound = top.bound();
    for (int l : NearestLists(query, probes)) {
      const std::uint16_t* c = list_codes[l].data();
      const std::vector<std::uint32_t>& points = list_points[l];
      for (std::size_t i = 0; i < points.size(); ++i, c += kf) {
        const float d = scanner.Distance(lut.data(), c);
        if (d <= bound) {
          top.Push(points[i], d);
          bound = top.bound();
        }
      }
    }
    return top.Take();
  }
};

IvfAdcIndex::IvfAdcIndex(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
IvfAdcIndex::~IvfAdcIndex() = default;

Result<std::unique_ptr<IvfAdcIndex>> IvfAdcIndex::Build(
    PqScanner scanner, const std::uint16_t* codes, std::size_t n,
    const IvfParams& params, std::uint64_t seed) {
  if (n == 0) return InvalidArgument("an index needs at least one window");
  if (n >= (std::size_t{1} << 32)) {
    return InvalidArgument("the inverted file holds fewer than 2^32 windows");
  }
  auto impl = std::make_unique<Impl>(std::move(scanner));
  Impl& m = *impl;
  m.params = params;
  m.kf = m.scanner.keyframes();
  m.channels = m.scanner.channels();
  m.cb = m.scanner.codebook_size();
  const int dim = m.dim();
  const int r =
      std::clamp(params.reduced_dim > 0 ? params.reduced_dim : dim, 1, dim);
  m.params.reduced_dim = r;
  const int lists = static_cast<int>(std::min<std::size_t>(
      n,
      params.lists > 0 ? std::min(params.lists, kMaxLists) : DefaultLists(n)));
  m.params.lists = lists;
  std::vector<float> row;  // FitPca reads each row before asking the next
  m.pca = FitPca(
      [&](std::size_t i) {
        row = m.scanner.Materialise(codes + i * m.kf, 1);
        return row.data();
      },
      n, dim, r);
  m.PrepareProjection();
  m.SetCentroids(m.KMeans(codes, n, lists, seed));
  m.Append(codes, n);
  m.built = n;
  return std::unique_ptr<IvfAdcIndex>(new IvfAdcIndex(std::move(impl)));
}

void IvfAdcIndex::Add(const std::uint16_t* codes, std::size_t n) {
  impl_->Append(codes, n);
}

AnnTuning IvfAdcIndex::Tune(int k, double target, int samples,
                            std::uint64_t seed, const float* latents) {
  Impl& m = *impl_;
  const std::size_t n = size();
  const int dim = m.dim();
  AnnTuning t;
  t.k = k;
  t.target_recall = target;
  const std::vector<std::size_t> picks = SampleQueryPoints(n, samples, seed);
  t.sample_queries = static_cast<int>(picks.size());
  std::vector<float> q(picks.size() * dim);
  for (std::size_t i = 0; i < picks.size(); ++i) {
    std::copy(latents + picks[i] * dim, latents + (picks[i] + 1) * dim,
              q.begin() + i * dim);
  }
  std::vector<std::vector<Neighbor>> exact;
  for (std::size_t i = 0; i < picks.size(); ++i) {
    exact.push_back(
        WithoutPoint(SearchFull(q.data() + i * dim, k + 1), picks[i], k));
  }
  const auto recall = [&](int probes) {
    double sum = 0;
    for (std::size_t i = 0; i < picks.size(); ++i) {
      sum += RecallAtK(exact[i],
                       WithoutPoint(m.Search(q.data() + i * dim, k + 1, probes),
                                    picks[i], k));
    }
    return picks.empty() ? 1.0 : sum / picks.size();
  };
  // Recall only grows with the lists probed (a superset of candidates, each
  // scored exactly): bisect for the smallest count that reaches the target.
  int lo = 1, hi = m.lists();
  double hi_recall = recall(hi);
  while (lo < hi) {
    const int mid = lo + (hi - lo) / 2;
    const double rm = recall(mid);
    if (rm >= target) {
      hi = mid;
      hi_recall = rm;
    } else {
      lo = mid + 1;
    }
  }
  m.params.probes = hi;
  t.recall = hi_recall;
  m.tuning = t;
  return t;
}

std::vector<Neighbor> IvfAdcIndex::Search(const float* query, int k) const {
  return impl_->Search(query, k, impl_->params.probes);
}

std::vector<Neighbor> IvfAdcIndex::SearchFull(const float* query, int k) const {
  const Impl& m = *impl_;
  return m.scanner.Scan(m.scanner.LookupTable(query), m.codes.data(), size(), k,
                        2);
}

std::vector<Neighbor> IvfAdcIndex::SearchExact(const float* query,
                                               int k) const {
  return ExactOverCodebookVectors(impl_->scanner, impl_->codes.data(), size(),
                                  query, k);
}

std::vector<Neighbor> IvfAdcIndex::SearchAmong(
    const float* query, int k, const std::vector<std::int64_t>& points) const {
  const Impl& m = *impl_;
  return m.scanner.ScanAmong(m.scanner.LookupTable(query), m.codes.data(),
                             points, k);
}

std::size_t IvfAdcIndex::size() const { return impl_->assignment.size(); }
std::size_t IvfAdcIndex::size_at_build() const { return impl_->built; }
const PqScanner& IvfAdcIndex::scanner() const { return impl_->scanner; }
const std::uint16_t* IvfAdcIndex::codes(std::size_t point) const {
  return impl_->codes.data() + point * impl_->kf;
}
const IvfParams& IvfAdcIndex::params() const { return impl_->params; }
const AnnTuning& IvfAdcIndex::tuning() const { return impl_->tuning; }

std::size_t IvfAdcIndex::largest_list() const {
  std::size_t most = 0;
  for (const auto& p : impl_->list_points) most = std::max(most, p.size());
  return most;
}

std::size_t IvfAdcIndex::memory_bytes() const {
  const Impl& m = *impl_;
  const std::size_t n = size();
  return n * m.kf * sizeof(std::uint16_t) * 2 +  // point order and lists
         n * sizeof(std::uint32_t) * 2 +         // assignment, list points
         (m.code_proj.size() + m.centroids.size() + m.pca.basis.size()) *
             sizeof(float) +
         static_cast<std::size_t>(m.cb) * m.channels * sizeof(float);
}

Result<std::string> IvfAdcIndex::Serialize() const {
  const Impl& m = *impl_;
  ByteWriter w;
  w.out.append(kIvfMagic, 4);
  for (int v :
       {m.kf, m.channels, m.cb, m.r(), m.lists(), m.params.probes,
        m.params.kmeans_iterations, m.tuning.k, m.tuning.sample_queries}) {
    w.Put<std::int32_t>(v);
  }
  w.Put<double>(m.tuning.target_recall);
  w.Put<double>(m.tuning.recall);
  w.Put<std::uint64_t>(size());
  w.Put<std::uint64_t>(m.built);
  const auto floats = [](const auto& e) {
    return std::vector<float>(e.data(), e.data() + e.size());
  };
  w.PutArray(floats(m.pca.mean));
  w.PutArray(floats(m.pca.basis));
  w.PutArray(floats(m.centroids));
  w.PutArray(m.assignment);
  return std::move(w.out);
}

Result<std::unique_ptr<IvfAdcIndex>> IvfAdcIndex::Deserialize(
    std::string_view bytes, PqScanner scanner, const std::uint16_t* codes,
    std::size_t n) {
  const auto corrupt = [](const std::string& why) {
    return Status(StatusCode::kCorrupt, "the inverted file " + why);
  };
  if (bytes.size() < 4 || std::memcmp(bytes.data(), kIvfMagic, 4) != 0) {
    return corrupt("does not start with its magic");
  }
  ByteReader in(bytes.substr(4));
  std::int32_t kf, channels, cb, r, lists, probes, iterations, k, samples;
  double target, recall;
  std::uint64_t indexed, built;
  std::vector<float> mean, basis, centroids;
  std::vector<std::uint32_t> assignment;
  if (!in.Get(&kf) || !in.Get(&channels) || !in.Get(&cb) || !in.Get(&r) ||
      !in.Get(&lists) || !in.Get(&probes) || !in.Get(&iterations) ||
      !in.Get(&k) || !in.Get(&samples) || !in.Get(&target) ||
      !in.Get(&recall) || !in.Get(&indexed) || !in.Get(&built) ||
      !in.GetArray(&mean) || !in.GetArray(&basis) || !in.GetArray(&centroids) ||
      !in.GetArray(&assignment) || !in.Rest().empty()) {
    return corrupt("is truncated or has trailing bytes");
  }
  if (kf != scanner.keyframes() || channels != scanner.channels() ||
      cb != scanner.codebook_size()) {
    return corrupt("was built for another code layout");
  }
  const std::size_t dim = static_cast<std::size_t>(kf) * channels;
  if (indexed == 0 || indexed > n || assignment.size() != indexed) {
    return corrupt("covers " + std::to_string(indexed) + " windows but " +
                   std::to_string(n) + " are given");
  }
  if (r < 1 || static_cast<std::size_t>(r) > dim || lists < 1 ||
      lists > kMaxLists || probes < 1 || probes > lists || mean.size() != dim ||
      basis.size() != dim * r ||
      centroids.size() != static_cast<std::size_t>(lists) * r) {
    return corrupt("has inconsistent parameters");
  }
  for (std::uint32_t a : assignment) {
    if (a >= static_cast<std::uint32_t>(lists)) {
      return corrupt("assigns a window to a list it does not have");
    }
  }
  auto impl = std::make_unique<Impl>(std::move(scanner));
  Impl& m = *impl;
  m.kf = kf;
  m.channels = channels;
  m.cb = cb;
  m.params = IvfParams{lists, r, probes, iterations};
  m.tuning = AnnTuning{samples, target, recall, k};
  m.pca.mean = Eigen::Map<const Eigen::VectorXf>(mean.data(), dim);
  m.pca.basis = Eigen::Map<const RowMatrixF>(basis.data(), dim, r);
  m.PrepareProjection();
  m.SetCentroids(Eigen::Map<const RowMatrixF>(centroids.data(), lists, r));
  m.codes.assign(codes, codes + indexed * kf);
  m.assignment = std::move(assignment);
  for (std::size_t i = 0; i < indexed; ++i) {
    const std::uint32_t l = m.assignment[i];
    m.list_codes[l].insert(m.list_codes[l].end(), codes + i * kf,
                           codes + (i + 1) * kf);
    m.list_points[l].push_back(static_cast<std::uint32_t>(i));
  }
  m.built = std::min<std::uint64_t>(built, indexed);
  m.Append(codes + indexed * kf, n - indexed);
  return std::unique_ptr<IvfAdcIndex>(new IvfAdcIndex(std::move(impl)));
}

}  // namespace mocapdb::search
