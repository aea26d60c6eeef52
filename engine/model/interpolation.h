// Key-frame interpolation on Eigen (browse, export, eval). The LibTorch path
// used in training computes the same thing batched and must agree to 1e-5.
//
// Times are normalised: key-frame i sits at times[i], times[0] = 0,
// times[KF-1] = 1, non-decreasing. Output frame n of T sits at n / (T - 1).
// Its left key-frame is the last i <= KF - 2 with times[i] <= tau (binary
// search); alpha = (tau - t_i) / (t_{i+1} - t_i). Joint rotations are SLERPed
// between the key poses' 6D rotations (Gram–Schmidt, then quaternions); the
// reference position is lerped.
#pragma once

#include <algorithm>
#include <vector>

#include "engine/model/features.h"
#include "engine/motion/rotations.h"

namespace mocapdb {

inline std::vector<float> UniformKeyframeTimes(int keyframes) {
  std::vector<float> t(keyframes);
  for (int i = 0; i < keyframes; ++i) {
    t[i] = static_cast<float>(i) / static_cast<float>(keyframes - 1);
  }
  return t;
}

// key_poses: KF x D raw features; out: T x D raw features.
inline void InterpolateKeyframes(const FeatureLayout& layout,
                                 const float* key_poses, const float* times,
                                 int keyframes, int frames, float* out) {
  const int nj = layout.num_joints, dim = layout.dim();
  // Key-frame rotations as quaternions, once.
  std::vector<Eigen::Quaterniond> keys(static_cast<std::size_t>(keyframes) *
                                       nj);
  for (int i = 0; i < keyframes; ++i) {
    for (int j = 0; j < nj; ++j) {
      Rotation6d v;
      for (int k = 0; k < 6; ++k) v[k] = key_poses[i * dim + 6 * j + k];
      keys[i * nj + j] = Eigen::Quaterniond(MatrixFrom6d(v));
    }
  }
  for (int n = 0; n < frames; ++n) {
    const double tau = frames > 1 ? static_cast<double>(n) / (frames - 1) : 0.0;
    // Last i in [0, KF-2] with times[i] <= tau.
    const float* upper = std::upper_bound(times + 1, times + keyframes - 1,
                                          static_cast<float>(tau));
    const int i = static_cast<int>(upper - times) - 1;
    const double span = static_cast<double>(times[i + 1]) - times[i];
    const double alpha =
        span > 1e-6 ? std::clamp((tau - times[i]) / span, 0.0, 1.0) : 0.0;
    float* row = out + static_cast<std::size_t>(n) * dim;
    for (int j = 0; j < nj; ++j) {
      const Eigen::Matrix3d r =
          Slerp(keys[i * nj + j], keys[(i + 1) * nj + j], alpha)
              .toRotationMatrix();
      for (int k = 0; k < 3; ++k) {
        row[6 * j + k] = static_cast<float>(r(k, 0));
        row[6 * j + 3 + k] = static_cast<float>(r(k, 1));
      }
    }
    for (int k = 0; k < 3; ++k) {
      const int c = layout.position_offset() + k;
      row[c] = static_cast<float>((1 - alpha) * key_poses[i * dim + c] +
                                  alpha * key_poses[(i + 1) * dim + c]);
    }
  }
}

}  // namespace mocapdb
