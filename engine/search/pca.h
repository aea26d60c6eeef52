// Principal directions of row-major float vectors: what the search
// structures project onto before searching. Pure Eigen, no I/O.
#pragma once

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cstddef>

namespace mocapdb::search {

using RowMatrixF =
    Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct PcaProjection {
  Eigen::VectorXf mean;  // dim
  RowMatrixF basis;      // dim x r, columns by decreasing variance
};

// The r leading directions of n vectors of `dim` floats (row i at
// row(i)), estimated from an even sample of at most max_sample of them;
// plenty for the directions, and it bounds the cost. 0 < r <= dim.
template <typename RowFn>
PcaProjection FitPca(RowFn row, std::size_t n, int dim, int r,
                     std::size_t max_sample = 50000) {
  const std::size_t sample = std::min<std::size_t>(n, max_sample);
  const std::size_t step =
      std::max<std::size_t>(1, n / std::max<std::size_t>(sample, 1));
  Eigen::VectorXd m = Eigen::VectorXd::Zero(dim);
  std::size_t used = 0;
  for (std::size_t i = 0; i < n; i += step, ++used) {
    m += Eigen::Map<const Eigen::VectorXf>(row(i), dim).cast<double>();
  }
  m /= static_cast<double>(std::max<std::size_t>(used, 1));
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(dim, dim);
  for (std::size_t i = 0; i < n; i += step) {
    const Eigen::VectorXd d =
        Eigen::Map<const Eigen::VectorXf>(row(i), dim).cast<double>() - m;
    cov.selfadjointView<Eigen::Lower>().rankUpdate(d);
  }
  cov = cov.selfadjointView<Eigen::Lower>();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(cov);
  // Eigenvalues ascending: the last columns span the most variance.
  PcaProjection p;
  p.mean = m.cast<float>();
  p.basis = eig.eigenvectors().rightCols(r).rowwise().reverse().cast<float>();
  return p;
}

}  // namespace mocapdb::search
