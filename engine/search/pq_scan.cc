#include "engine/search/pq_scan.h"

#include <Eigen/Core>
#include <algorithm>
#include <cstring>
#include <functional>
#include <thread>

namespace mocapdb::search {

PqScanner::PqScanner(std::vector<float> codebook, int codebook_size,
                     int channels, int keyframes)
    : codebook_(std::move(codebook)),
      codebook_size_(codebook_size),
      channels_(channels),
      keyframes_(keyframes) {}

std::vector<float> PqScanner::LookupTable(const float* query) const {
  using RowMatrix =
      Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMatrix> cb(codebook_.data(), codebook_size_,
                                       channels_);
  const Eigen::Map<const RowMatrix> q(query, keyframes_, channels_);
  const Eigen::VectorXf cb_sq = cb.rowwise().squaredNorm();
  RowMatrix lut = (-2 * q * cb.transpose()).rowwise() + cb_sq.transpose();
  lut.colwise() += q.rowwise().squaredNorm();
  lut = lut.cwiseMax(0.0f);
  return std::vector<float>(lut.data(), lut.data() + lut.size());
}

namespace {

constexpr std::size_t kExactBlock = 4096;  // rows materialised at a time

void ScanRange(const PqScanner& pq, const float* lut,
               const std::uint16_t* codes, std::size_t begin, std::size_t end,
               TopK* top) {
  float bound = top->bound();
  for (std::size_t i = begin; i < end; ++i) {
    const float d = pq.Distance(lut, codes + i * pq.keyframes());
    if (d <= bound) {
      top->Push(static_cast<std::int64_t>(i), d);
      bound = top->bound();
    }
  }
}

}  // namespace

std::vector<Neighbor> PqScanner::Scan(const std::vector<float>& lut,
                                      const std::uint16_t* codes, std::size_t n,
                                      int k, int threads) const {
  // Codes come from our own windows table, validated on load to be below
  // the codebook size, so the lookups stay inside the table.
  threads =
      std::max(1, std::min<int>(threads, static_cast<int>(n / 65536) + 1));
  std::vector<TopK> partial(threads, TopK(k));
  const std::size_t per = (n + threads - 1) / threads;
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) {
    pool.emplace_back(ScanRange, std::cref(*this), lut.data(), codes,
                      std::min(n, t * per), std::min(n, (t + 1) * per),
                      &partial[t]);
  }
  ScanRange(*this, lut.data(), codes, 0, std::min(n, per), &partial[0]);
  for (std::thread& t : pool) t.join();
  TopK merged(k);
  for (TopK& p : partial) {
    for (const Neighbor& nb : p.Take()) merged.Push(nb.point, nb.distance_sq);
  }
  return merged.Take();
}

std::vector<Neighbor> PqScanner::ScanAmong(
    const std::vector<float>& lut, const std::uint16_t* codes,
    const std::vector<std::int64_t>& points, int k) const {
  TopK top(k);
  for (std::int64_t p : points)
    top.Push(p, Distance(lut.data(), codes + p * keyframes_));
  return top.Take();
}

std::vector<float> PqScanner::Materialise(const std::uint16_t* codes,
                                          std::size_t n) const {
  std::vector<float> out(n * keyframes_ * channels_);
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < keyframes_; ++k) {
      std::memcpy(
          out.data() + (i * keyframes_ + k) * channels_,
          codebook_.data() +
              static_cast<std::size_t>(codes[i * keyframes_ + k]) * channels_,
          channels_ * sizeof(float));
    }
  }
  return out;
}

std::vector<Neighbor> ExactOverCodebookVectors(const PqScanner& scanner,
                                               const std::uint16_t* codes,
                                               std::size_t n,
                                               const float* query, int k) {
  const int kf = scanner.keyframes(), dim = kf * scanner.channels();
  TopK top(k);
  for (std::size_t b = 0; b < n; b += kExactBlock) {
    const std::size_t rows = std::min(kExactBlock, n - b);
    const std::vector<float> v = scanner.Materialise(codes + b * kf, rows);
    const std::vector<float> norms = SquaredNorms(v.data(), rows, dim);
    const std::vector<std::vector<Neighbor>> found =
        ExactKnn(v.data(), norms.data(), rows, dim, query, 1, k);
    for (const Neighbor& nb : found[0]) {
      top.Push(static_cast<std::int64_t>(b) + nb.point, nb.distance_sq);
    }
  }
  return top.Take();
}

}  // namespace mocapdb::search
