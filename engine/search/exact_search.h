// Exact k-nearest-neighbour search by squared L2 distance: the reference
// every approximate structure in engine/search is measured against. Pure
// Eigen, no I/O, no global state.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <queue>
#include <random>
#include <vector>

namespace mocapdb::search {

struct Neighbor {
  std::int64_t point = 0;  // row in the searched set
  float distance_sq = 0;   // squared L2
  bool operator<(const Neighbor& o) const {
    return distance_sq != o.distance_sq ? distance_sq < o.distance_sq
                                        : point < o.point;
  }
};

// Keeps the k smallest neighbours seen; Take() returns them ascending.
class TopK {
 public:
  explicit TopK(int k) : k_(std::max(k, 0)) {}
  // The distance a candidate must beat to enter (infinity until full).
  float bound() const {
    return static_cast<int>(heap_.size()) < k_
               ? std::numeric_limits<float>::infinity()
               : heap_.top().distance_sq;
  }
  void Push(std::int64_t point, float distance_sq) {
    if (k_ == 0) return;
    const Neighbor n{point, distance_sq};
    if (static_cast<int>(heap_.size()) < k_) {
      heap_.push(n);
    } else if (n < heap_.top()) {
      heap_.pop();
      heap_.push(n);
    }
  }
  std::vector<Neighbor> Take() {
    std::vector<Neighbor> out(heap_.size());
    for (std::size_t i = out.size(); i-- > 0;) {
      out[i] = heap_.top();
      heap_.pop();
    }
    return out;
  }

 private:
  int k_;
  std::priority_queue<Neighbor> heap_;  // max-heap: the worst kept on top
};

// Squared norms of n row-major vectors of `dim` floats.
inline std::vector<float> SquaredNorms(const float* rows, std::size_t n,
                                       int dim) {
  std::vector<float> out(n);
  for (std::size_t i = 0; i < n; ++i) {
    out[i] =
        Eigen::Map<const Eigen::VectorXf>(rows + i * dim, dim).squaredNorm();
  }
  return out;
}

// The k nearest rows of `base` (n x dim, row-major) to each of the nq
// queries (nq x dim, row-major), by |x|^2 - 2 x.q + |q|^2 in blocks of
// rows (one GEMM per block), clamped at 0. base_sq_norms: SquaredNorms(base).
inline std::vector<std::vector<Neighbor>> ExactKnn(const float* base,
                                                   const float* base_sq_norms,
                                                   std::size_t n, int dim,
                                                   const float* queries, int nq,
                                                   int k) {
  using RowMatrix =
      Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMatrix> q(queries, nq, dim);
  const Eigen::VectorXf q_sq = q.rowwise().squaredNorm();
  std::vector<TopK> best(nq, TopK(k));
  constexpr std::size_t kBlock = 4096;
  RowMatrix dots;
  for (std::size_t b = 0; b < n; b += kBlock) {
    const std::size_t rows = std::min(kBlock, n - b);
    const Eigen::Map<const RowMatrix> x(base + b * dim, rows, dim);
    dots.noalias() = x * q.transpose();  // rows x nq
    for (int j = 0; j < nq; ++j) {
      TopK& t = best[j];
      for (std::size_t i = 0; i < rows; ++i) {
        const float d =
            std::max(0.0f, base_sq_norms[b + i] - 2 * dots(i, j) + q_sq[j]);
        if (d <= t.bound()) t.Push(static_cast<std::int64_t>(b + i), d);
      }
    }
  }
  std::vector<std::vector<Neighbor>> out;
  out.reserve(nq);
  for (TopK& t : best) out.push_back(t.Take());
  return out;
}

// Tuning a structure queries it with its own points: up to `samples` of n
// drawn by `seed` (repeats allowed; none when n < 2), and each answer read
// without the query's own point, cut to k.
inline std::vector<std::size_t> SampleQueryPoints(std::size_t n, int samples,
                                                  std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::size_t> picks;
  for (int i = 0; i < samples && n > 1; ++i) picks.push_back(rng() % n);
  return picks;
}
inline std::vector<Neighbor> WithoutPoint(std::vector<Neighbor> answer,
                                          std::size_t self, int k) {
  std::erase_if(answer, [&](const Neighbor& nb) {
    return nb.point == static_cast<std::int64_t>(self);
  });
  answer.resize(std::min<std::size_t>(answer.size(), k));
  return answer;
}

// Fraction of the exact top-k found by an approximate answer (recall@k).
// An answer at a distance tied with the exact k-th counts as found, so that
// equal vectors (windows with the same codes) do not read as misses.
inline double RecallAtK(const std::vector<Neighbor>& exact,
                        const std::vector<Neighbor>& approx) {
  if (exact.empty()) return 1;
  const float kth = exact.back().distance_sq;
  const float tolerance = 1e-4f * kth + 1e-12f;
  std::size_t found = 0;
  for (std::size_t i = 0; i < approx.size() && i < exact.size(); ++i) {
    if (approx[i].distance_sq <= kth + tolerance) ++found;
  }
  return static_cast<double>(found) / exact.size();
}

}  // namespace mocapdb::search
