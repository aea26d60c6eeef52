#include "engine/search/ann_index.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <deque>
#include <flann/flann.hpp>
#include <random>

#include "engine/search/byte_io.h"
#include "engine/search/pca.h"

namespace mocapdb::search {

namespace {

using RowMatrix = RowMatrixF;
using Tree = flann::KDTreeIndex<flann::L2<float>>;

constexpr char kAnnMagic[4] = {'A', 'N', 'N', '1'};

// Vectors appended together: FLANN points into `searched`, which must not
// move, so a chunk is never resized after it is made.
struct Chunk {
  std::vector<float> full;
  std::vector<float> reduced;  // empty when FLANN searches the full vectors
  std::size_t rows = 0;
};

}  // namespace

struct AnnIndex::Impl {
  AnnParams params;
  AnnTuning tuning;
  int dim = 0;
  std::deque<Chunk> chunks;
  std::vector<const float*> rows;  // full vector of each point
  Eigen::VectorXf mean;            // PCA, when params.reduced_dim > 0
  RowMatrix basis;                 // dim x reduced_dim
  std::unique_ptr<Tree> tree;
  std::size_t built = 0;  // points when the trees were last built

  int searched_dim() const {
    return params.reduced_dim > 0 ? params.reduced_dim : dim;
  }

  // Copies (and projects) vectors into a new chunk; returns FLANN's view.
  flann::Matrix<float> Append(const float* vectors, std::size_t n) {
    Chunk& c = chunks.emplace_back();
    c.rows = n;
    c.full.assign(vectors, vectors + n * dim);
    for (std::size_t i = 0; i < n; ++i) rows.push_back(c.full.data() + i * dim);
    if (params.reduced_dim > 0) {
      const Eigen::Map<const RowMatrix> x(c.full.data(), n, dim);
      RowMatrix y = (x.rowwise() - mean.transpose()) * basis;
      c.reduced.assign(y.data(), y.data() + y.size());
      return flann::Matrix<float>(c.reduced.data(), n, params.reduced_dim);
    }
    return flann::Matrix<float>(c.full.data(), n, dim);
  }

  void FitProjection(const float* vectors, std::size_t n) {
    PcaProjection p = FitPca([&](std::size_t i) { return vectors + i * dim; },
                             n, dim, params.reduced_dim);
    mean = std::move(p.mean);
    basis = std::move(p.basis);
  }

  std::vector<Neighbor> Rerank(const float* query, const std::size_t* ids,
                               std::size_t count, int k) const {
    TopK top(k);
    const Eigen::Map<const Eigen::VectorXf> q(query, dim);
    for (std::size_t i = 0; i < count; ++i) {
      if (ids[i] >= rows.size()) continue;  // FLANN pads short answers
      const float d = (Eigen::Map<const Eigen::VectorXf>(rows[ids[i]], dim) - q)
                          .squaredNorm();
      top.Push(static_cast<std::int64_t>(ids[i]), d);
    }
    return top.Take();
  }
};

AnnIndex::AnnIndex(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
AnnIndex::~AnnIndex() = default;

Result<std::unique_ptr<AnnIndex>> AnnIndex::Build(const float* vectors,
                                                  std::size_t n, int dim,
                                                  const AnnParams& params,
                                                  std::uint64_t seed) {
  if (n == 0 || dim <= 0) {
    return InvalidArgument("an index needs at least one vector");
  }
  auto impl = std::make_unique<Impl>();
  impl->params = params;
  impl->dim = dim;
  if (impl->params.reduced_dim >= dim) impl->params.reduced_dim = 0;
  try {
    if (impl->params.reduced_dim > 0) impl->FitProjection(vectors, n);
    flann::Matrix<float> m = impl->Append(vectors, n);
    flann::seed_random(static_cast<unsigned>(seed));
    impl->tree =
        std::make_unique<Tree>(m, flann::KDTreeIndexParams(impl->params.trees));
    impl->tree->buildIndex();
    impl->built = n;
  } catch (const std::exception& e) {
    return Status(StatusCode::kInternal,
                  std::string("building the FLANN index: ") + e.what());
  }
  return std::unique_ptr<AnnIndex>(new AnnIndex(std::move(impl)));
}

Status AnnIndex::Add(const float* vectors, std::size_t n) {
  if (n == 0) return Status::Ok();
  try {
    flann::Matrix<float> m = impl_->Append(vectors, n);
    impl_->tree->addPoints(m, /*rebuild_threshold=*/0);  // we decide rebuilds
  } catch (const std::exception& e) {
    return Status(StatusCode::kInternal,
                  std::string("adding to the FLANN index: ") + e.what());
  }
  return Status::Ok();
}

std::vector<Neighbor> AnnIndex::Search(const float* query, int k) const {
  const Impl& m = *impl_;
  const int candidates = std::max(k, k * m.params.rerank);
  const std::size_t want = std::min<std::size_t>(candidates, m.rows.size());
  if (want == 0) return {};
  Eigen::VectorXf reduced;
  const float* searched = query;
  if (m.params.reduced_dim > 0) {
    reduced = m.basis.transpose() *
              (Eigen::Map<const Eigen::VectorXf>(query, m.dim) - m.mean);
    searched = reduced.data();
  }
  std::vector<std::size_t> ids(want, static_cast<std::size_t>(-1));
  std::vector<float> dists(want);
  flann::Matrix<float> q(const_cast<float*>(searched), 1, m.searched_dim());
  flann::Matrix<std::size_t> id_m(ids.data(), 1, want);
  flann::Matrix<float> dist_m(dists.data(), 1, want);
  flann::SearchParams sp(m.params.checks);
  sp.cores = 1;
  m.tree->knnSearch(q, id_m, dist_m, want, sp);
  return m.Rerank(query, ids.data(), want, k);
}

std::vector<Neighbor> AnnIndex::SearchExact(const float* query, int k) const {
  TopK top(k);
  std::int64_t base = 0;
  for (const Chunk& c : impl_->chunks) {
    const std::vector<float> norms =
        SquaredNorms(c.full.data(), c.rows, impl_->dim);
    const std::vector<std::vector<Neighbor>> found =
        ExactKnn(c.full.data(), norms.data(), c.rows, impl_->dim, query, 1, k);
    for (const Neighbor& n : found[0]) {
      top.Push(base + n.point, n.distance_sq);
    }
    base += static_cast<std::int64_t>(c.rows);
  }
  return top.Take();
}

std::vector<Neighbor> AnnIndex::SearchAmong(
    const float* query, int k, const std::vector<std::int64_t>& points) const {
  TopK top(k);
  const Eigen::Map<const Eigen::VectorXf> q(query, impl_->dim);
  for (std::int64_t p : points) {
    top.Push(p,
             (Eigen::Map<const Eigen::VectorXf>(impl_->rows[p], impl_->dim) - q)
                 .squaredNorm());
  }
  return top.Take();
}

Result<AnnTuning> AnnIndex::Tune(int k, double target, int samples,
                                 std::uint64_t seed) {
  const std::size_t n = size();
  AnnTuning t;
  t.k = k;
  t.target_recall = target;
  const std::vector<std::size_t> picks = SampleQueryPoints(n, samples, seed);
  t.sample_queries = static_cast<int>(picks.size());
  // The exact answers once; each query's own point left out of both.
  std::vector<std::vector<Neighbor>> exact;
  for (std::size_t p : picks) {
    exact.push_back(WithoutPoint(SearchExact(vector(p), k + 1), p, k));
  }
  for (int checks = 16;; checks *= 2) {
    impl_->params.checks = checks;
    double sum = 0;
    for (std::size_t i = 0; i < picks.size(); ++i) {
      sum += RecallAtK(
          exact[i], WithoutPoint(Search(vector(picks[i]), k + 1), picks[i], k));
    }
    t.recall = picks.empty() ? 1 : sum / picks.size();
    if (t.recall >= target || static_cast<std::size_t>(checks) >= 2 * n ||
        checks >= (1 << 16)) {
      break;
    }
  }
  impl_->tuning = t;
  return t;
}

std::size_t AnnIndex::size() const { return impl_->rows.size(); }
int AnnIndex::dim() const { return impl_->dim; }
std::size_t AnnIndex::size_at_build() const { return impl_->built; }
const AnnParams& AnnIndex::params() const { return impl_->params; }
void AnnIndex::set_checks(int checks) { impl_->params.checks = checks; }
const AnnTuning& AnnIndex::tuning() const { return impl_->tuning; }
void AnnIndex::set_tuning(const AnnTuning& t) { impl_->tuning = t; }
const float* AnnIndex::vector(std::size_t point) const {
  return impl_->rows[point];
}

std::size_t AnnIndex::memory_bytes() const {
  std::size_t bytes = 0;
  for (const Chunk& c : impl_->chunks) {
    bytes += (c.full.size() + c.reduced.size()) * sizeof(float);
  }
  bytes += impl_->rows.size() * sizeof(float*);
  bytes += impl_->basis.size() * sizeof(float);
  if (impl_->tree) bytes += impl_->tree->usedMemory();
  return bytes;
}

Result<std::string> AnnIndex::Serialize() const {
  const Impl& m = *impl_;
  ByteWriter w;
  w.out.append(kAnnMagic, 4);
  w.Put<std::int32_t>(m.dim);
  w.Put<std::int32_t>(m.params.reduced_dim);
  w.Put<std::int32_t>(m.params.trees);
  w.Put<std::int32_t>(m.params.checks);
  w.Put<std::int32_t>(m.params.rerank);
  w.Put<std::int32_t>(m.tuning.k);
  w.Put<std::int32_t>(m.tuning.sample_queries);
  w.Put<double>(m.tuning.target_recall);
  w.Put<double>(m.tuning.recall);
  w.Put<std::uint64_t>(m.rows.size());
  w.Put<std::uint64_t>(m.built);
  w.PutArray(std::vector<float>(m.mean.data(), m.mean.data() + m.mean.size()));
  w.PutArray(
      std::vector<float>(m.basis.data(), m.basis.data() + m.basis.size()));
  char* buffer = nullptr;
  std::size_t length = 0;
  FILE* f = open_memstream(&buffer, &length);
  if (f == nullptr) return IoError("serialising the FLANN index: no memory");
  try {
    m.tree->saveIndex(f);
  } catch (const std::exception& e) {
    std::fclose(f);
    std::free(buffer);
    return Status(StatusCode::kInternal,
                  std::string("serialising the FLANN index: ") + e.what());
  }
  std::fclose(f);
  w.out.append(buffer, length);
  std::free(buffer);
  return std::move(w.out);
}

Result<std::unique_ptr<AnnIndex>> AnnIndex::Deserialize(std::string_view bytes,
                                                        const float* vectors,
                                                        std::size_t n,
                                                        int dim) {
  const auto corrupt = [](const std::string& why) {
    return Status(StatusCode::kCorrupt, "the FLANN index " + why);
  };
  if (bytes.size() < 4 || std::memcmp(bytes.data(), kAnnMagic, 4) != 0) {
    return corrupt("does not start with its magic");
  }
  ByteReader r(bytes.substr(4));
  auto impl = std::make_unique<Impl>();
  std::int32_t d, reduced, trees, checks, rerank, k, samples;
  std::uint64_t indexed, built;
  std::vector<float> mean, basis;
  if (!r.Get(&d) || !r.Get(&reduced) || !r.Get(&trees) || !r.Get(&checks) ||
      !r.Get(&rerank) || !r.Get(&k) || !r.Get(&samples) ||
      !r.Get(&impl->tuning.target_recall) || !r.Get(&impl->tuning.recall) ||
      !r.Get(&indexed) || !r.Get(&built) || !r.GetArray(&mean) ||
      !r.GetArray(&basis)) {
    return corrupt("is truncated");
  }
  if (d != dim) {
    return corrupt("is over " + std::to_string(d) +
                   "-dimensional vectors, not " + std::to_string(dim));
  }
  if (indexed == 0 || indexed > n) {
    return corrupt("covers " + std::to_string(indexed) + " points but " +
                   std::to_string(n) + " are given");
  }
  if (reduced < 0 || reduced >= dim || trees < 1 || trees > 64 || checks < 1 ||
      rerank < 1 ||
      mean.size() != static_cast<std::size_t>(reduced > 0 ? dim : 0) ||
      basis.size() != static_cast<std::size_t>(reduced) * dim) {
    return corrupt("has inconsistent parameters");
  }
  impl->dim = dim;
  impl->built = std::min<std::uint64_t>(built, indexed);
  impl->params = AnnParams{reduced, trees, checks, rerank};
  impl->tuning.k = k;
  impl->tuning.sample_queries = samples;
  if (reduced > 0) {
    impl->mean = Eigen::Map<Eigen::VectorXf>(mean.data(), dim);
    impl->basis = Eigen::Map<RowMatrix>(basis.data(), dim, reduced);
  }
  const std::string_view tree_bytes = r.Rest();
  try {
    flann::Matrix<float> m = impl->Append(vectors, indexed);
    impl->tree = std::make_unique<Tree>(m, flann::KDTreeIndexParams(trees));
    FILE* f =
        fmemopen(const_cast<char*>(tree_bytes.data()), tree_bytes.size(), "rb");
    if (f == nullptr) return corrupt("could not be read");
    try {
      impl->tree->loadIndex(f);
    } catch (...) {
      std::fclose(f);
      throw;
    }
    std::fclose(f);
    if (impl->tree->size() != indexed) return corrupt("has the wrong size");
  } catch (const std::exception& e) {
    return corrupt(std::string("could not be loaded: ") + e.what());
  }
  std::unique_ptr<AnnIndex> index(new AnnIndex(std::move(impl)));
  if (Status s = index->Add(vectors + indexed * dim, n - indexed); !s.ok())
    return s;
  return index;
}

}  // namespace mocapdb::search
