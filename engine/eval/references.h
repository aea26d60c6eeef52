// Non-learned key-frame references on ground-truth windows (thesis ch. 4):
// uniform subsampling, and the best placement of KF true poses found by
// dynamic programming, the ceiling of any key-frame representation with this
// interpolator. Both place key-frames on whole frames; times are
// frame / (T - 1). Header-only value code.
#pragma once

#include <limits>
#include <vector>

#include "engine/model/features.h"
#include "engine/model/interpolation.h"
#include "engine/motion/forward_kinematics.h"

namespace mocapdb {

struct KeyframePlacement {
  std::vector<int> frames;   // increasing, first 0, last T - 1
  std::vector<float> times;  // frames[i] / (T - 1)
  double mpjpe = 0;          // of the SLERP reconstruction, data units
};

namespace internal {

// Global joint positions of each feature row (skeleton joints only).
inline std::vector<Eigen::Vector3d> RowPositions(const Skeleton& s,
                                                 const FeatureLayout& l,
                                                 const float* rows, int n) {
  const Motion m = MotionFromFeatures(s, l, 30, rows, n);
  const GlobalPositions g = ComputeGlobalPositions(m);
  return g.xyz;
}

// Sum over the frames strictly between a and b, and over joints, of the
// position error of the SLERP between true poses a and b.
inline double SegmentError(const Skeleton& s, const FeatureLayout& l,
                           const float* window,
                           const std::vector<Eigen::Vector3d>& truth, int a,
                           int b) {
  if (b - a < 2) return 0.0;
  const int dim = l.dim(), nj = l.num_joints, n = b - a + 1;
  std::vector<float> keys(2 * dim), out(static_cast<std::size_t>(n) * dim);
  std::copy_n(window + static_cast<std::size_t>(a) * dim, dim, keys.data());
  std::copy_n(window + static_cast<std::size_t>(b) * dim, dim,
              keys.data() + dim);
  const float times[2] = {0.0f, 1.0f};
  InterpolateKeyframes(l, keys.data(), times, 2, n, out.data());
  const auto p = RowPositions(s, l, out.data(), n);
  double err = 0;
  for (int k = 1; k + 1 < n; ++k) {
    for (int j = 0; j < nj; ++j) {
      err += (p[static_cast<std::size_t>(k) * nj + j] -
              truth[static_cast<std::size_t>(a + k) * nj + j])
                 .norm();
    }
  }
  return err;
}

inline KeyframePlacement Finish(const Skeleton& s, const FeatureLayout& l,
                                const float* window, int frames,
                                std::vector<int> at,
                                const std::vector<Eigen::Vector3d>& truth) {
  KeyframePlacement p;
  p.frames = std::move(at);
  double total = 0;
  for (std::size_t i = 0; i + 1 < p.frames.size(); ++i) {
    total += SegmentError(s, l, window, truth, p.frames[i], p.frames[i + 1]);
  }
  for (int f : p.frames)
    p.times.push_back(static_cast<float>(f) / (frames - 1));
  p.mpjpe = total / (static_cast<double>(frames) * l.num_joints);
  return p;
}

}  // namespace internal

// Key-frames at the frames nearest to i * (T - 1) / (KF - 1).
inline KeyframePlacement UniformPlacement(const Skeleton& s,
                                          const FeatureLayout& l,
                                          const float* window, int frames,
                                          int keyframes) {
  std::vector<int> at;
  for (int i = 0; i < keyframes; ++i) {
    at.push_back(static_cast<int>(
        std::lround(static_cast<double>(i) * (frames - 1) / (keyframes - 1))));
  }
  return internal::Finish(s, l, window, frames, at,
                          internal::RowPositions(s, l, window, frames));
}

// Minimises the MPJPE of the SLERP reconstruction over all placements of
// KF key-frames on whole frames (first and last frame fixed), by dynamic
// programming over segments: O(KF * T^2) segment costs, each computed once.
// A segment may span at most max_gap frames (0: no limit) to bound the cost.
inline KeyframePlacement OptimalPlacement(const Skeleton& s,
                                          const FeatureLayout& l,
                                          const float* window, int frames,
                                          int keyframes, int max_gap = 0) {
  const auto truth = internal::RowPositions(s, l, window, frames);
  const int t = frames;
  if (max_gap <= 0) max_gap = t;
  const double inf = std::numeric_limits<double>::infinity();
  // cost[a][b] for b - a <= max_gap.
  std::vector<std::vector<double>> cost(t, std::vector<double>(t, inf));
  for (int a = 0; a < t; ++a) {
    for (int b = a + 1; b < t && b - a <= max_gap; ++b) {
      cost[a][b] = internal::SegmentError(s, l, window, truth, a, b);
    }
  }
  // best[m][f]: least error with key-frame m at frame f; from[m][f]: previous.
  std::vector<std::vector<double>> best(keyframes, std::vector<double>(t, inf));
  std::vector<std::vector<int>> from(keyframes, std::vector<int>(t, -1));
  best[0][0] = 0;
  for (int m = 1; m < keyframes; ++m) {
    for (int f = m; f < t; ++f) {
      for (int p = std::max(m - 1, f - max_gap); p < f; ++p) {
        if (best[m - 1][p] == inf || cost[p][f] == inf) continue;
        const double v = best[m - 1][p] + cost[p][f];
        if (v < best[m][f]) {
          best[m][f] = v;
          from[m][f] = p;
        }
      }
    }
  }
  std::vector<int> at(keyframes);
  at[keyframes - 1] = t - 1;
  for (int m = keyframes - 1; m > 0; --m) at[m - 1] = from[m][at[m]];
  return internal::Finish(s, l, window, frames, at, truth);
}

}  // namespace mocapdb
