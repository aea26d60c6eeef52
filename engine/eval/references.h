// Non-learned key-frame references on ground-truth windows (thesis ch. 4):
// uniform subsampling, and the best placement of KF true poses found by
// dynamic programming, the ceiling of any key-frame representation with
// this interpolator. Both place key-frames on whole frames; times are
// frame / (T - 1). Reconstructions are measured as the model's are: the
// true key rows interpolated (interpolation.h), positions rebuilt from them
// (PositionsFromFeatures), against the true part positions. Header-only
// value code.
#pragma once

#include <Eigen/Core>
#include <array>
#include <limits>
#include <vector>

#include "engine/eval/metrics.h"
#include "engine/model/features.h"
#include "engine/model/interpolation.h"

namespace mocapdb {

struct KeyframePlacement {
  std::vector<int> frames;   // increasing, first 0, last T - 1
  std::vector<float> times;  // frames[i] / (T - 1)
  double mpjpe = 0;          // world, the positions' units (leg lengths)
  // What the DP minimises: the summed segment errors (internal::
  // SegmentError); the key frames themselves add only the bone-length
  // spread.
  double objective = 0;
};

// A true window: its feature rows, the take's bone lengths and its true part
// positions in the window's frame (WindowTruth).
struct TrueWindow {
  const float* rows = nullptr;
  int frames = 0;
  double fps = 30;
  std::array<double, kNumBones> bone_lengths{};
  const Eigen::Vector3d* truth = nullptr;  // frames * kNumBodyParts
};

// The window rebuilt from its true rows at the given key frames.
inline std::vector<Eigen::Vector3d> ReconstructFromKeys(
    const TrueWindow& w, const std::vector<int>& at) {
  const int kf = static_cast<int>(at.size());
  std::vector<float> keys(static_cast<std::size_t>(kf) * kFeatureDim);
  std::vector<float> times(kf);
  for (int i = 0; i < kf; ++i) {
    std::copy_n(w.rows + static_cast<std::size_t>(at[i]) * kFeatureDim,
                kFeatureDim,
                keys.data() + static_cast<std::size_t>(i) * kFeatureDim);
    times[i] = static_cast<float>(at[i]) / (w.frames - 1);
  }
  std::vector<float> rows(static_cast<std::size_t>(w.frames) * kFeatureDim);
  InterpolateKeyframes(keys.data(), times.data(), kf, w.frames, rows.data());
  std::vector<Eigen::Vector3d> p(static_cast<std::size_t>(w.frames) *
                                 kNumBodyParts);
  PositionsFromFeatures(rows.data(), w.frames, w.fps, w.bone_lengths, p.data());
  return p;
}

namespace internal {

// Sum over the frames strictly between a and b, and over parts, of the
// position error of the interpolation between true rows a and b. Rows carry
// the trajectory in the window's frame, so segments' errors are independent
// and add up to the whole placement's.
inline double SegmentError(const TrueWindow& w, int a, int b) {
  if (b - a < 2) return 0.0;
  const int n = b - a + 1;
  std::vector<float> keys(2 * kFeatureDim),
      rows(static_cast<std::size_t>(n) * kFeatureDim);
  std::copy_n(w.rows + static_cast<std::size_t>(a) * kFeatureDim, kFeatureDim,
              keys.data());
  std::copy_n(w.rows + static_cast<std::size_t>(b) * kFeatureDim, kFeatureDim,
              keys.data() + kFeatureDim);
  const float times[2] = {0.0f, 1.0f};
  InterpolateKeyframes(keys.data(), times, 2, n, rows.data());
  std::vector<Eigen::Vector3d> p(static_cast<std::size_t>(n) * kNumBodyParts);
  PositionsFromFeatures(rows.data(), n, w.fps, w.bone_lengths, p.data());
  double err = 0;
  for (int k = 1; k + 1 < n; ++k) {
    for (int j = 0; j < kNumBodyParts; ++j) {
      err += (p[static_cast<std::size_t>(k) * kNumBodyParts + j] -
              w.truth[static_cast<std::size_t>(a + k) * kNumBodyParts + j])
                 .norm();
    }
  }
  return err;
}

inline KeyframePlacement Finish(const TrueWindow& w, std::vector<int> at) {
  KeyframePlacement p;
  const auto rec = ReconstructFromKeys(w, at);
  p.mpjpe =
      BodyPositionErrors(w.truth, rec.data(), w.frames, kNumBodyParts).mpjpe;
  for (std::size_t i = 0; i + 1 < at.size(); ++i)
    p.objective += SegmentError(w, at[i], at[i + 1]);
  for (int f : at) p.times.push_back(static_cast<float>(f) / (w.frames - 1));
  p.frames = std::move(at);
  return p;
}

}  // namespace internal

// Key-frames at the frames nearest to i * (T - 1) / (KF - 1).
inline KeyframePlacement UniformPlacement(const TrueWindow& w, int keyframes) {
  std::vector<int> at;
  for (int i = 0; i < keyframes; ++i) {
    at.push_back(static_cast<int>(std::lround(
        static_cast<double>(i) * (w.frames - 1) / (keyframes - 1))));
  }
  return internal::Finish(w, at);
}

// Minimises the summed segment errors (internal::SegmentError) over all
// placements of KF key-frames on whole frames (first and last frame fixed),
// by dynamic programming over segments: O(KF * T * max_gap) segment costs,
// each computed once. A segment may span at most max_gap frames (0: no
// limit).
inline KeyframePlacement OptimalPlacement(const TrueWindow& w, int keyframes,
                                          int max_gap = 0) {
  const int t = w.frames;
  if (max_gap <= 0) max_gap = t;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<std::vector<double>> cost(t, std::vector<double>(t, inf));
  for (int a = 0; a < t; ++a) {
    for (int b = a + 1; b < t && b - a <= max_gap; ++b) {
      cost[a][b] = internal::SegmentError(w, a, b);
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
  return internal::Finish(w, at);
}

}  // namespace mocapdb
