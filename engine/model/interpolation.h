// Key-frame interpolation on Eigen (eval, references, tests). The LibTorch
// path used in training computes the same thing batched and must agree to
// 1e-5.
//
// Times are normalised: key-frame i sits at times[i], times[0] = 0,
// times[KF-1] = 1, non-decreasing. Output frame n of T sits at n / (T - 1).
// Its left key-frame is the last i <= KF - 2 with times[i] <= tau (binary
// search); alpha = (tau - t_i) / (t_{i+1} - t_i). Bone directions are
// SLERPed on the sphere; height, velocity and turning rate are lerped.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/model/features.h"

namespace mocapdb {

inline std::vector<float> UniformKeyframeTimes(int keyframes) {
  std::vector<float> t(keyframes);
  for (int i = 0; i < keyframes; ++i) {
    t[i] = static_cast<float>(i) / static_cast<float>(keyframes - 1);
  }
  return t;
}

// SLERP of unit vectors a to b by alpha; normalised lerp when they are
// (nearly) parallel or opposite, as the LibTorch path does.
inline Eigen::Vector3d SlerpDirection(const Eigen::Vector3d& a,
                                      const Eigen::Vector3d& b, double alpha) {
  const double dot = std::clamp(a.dot(b), -1.0, 1.0);
  if (dot > 1 - 1e-5 || dot < -1 + 1e-5) {
    const Eigen::Vector3d v = (1 - alpha) * a + alpha * b;
    const double n = v.norm();
    return n > 1e-9 ? Eigen::Vector3d(v / n) : a;
  }
  const double theta = std::acos(dot), s = std::sin(theta);
  const Eigen::Vector3d v = (std::sin((1 - alpha) * theta) / s) * a +
                            (std::sin(alpha * theta) / s) * b;
  return v.normalized();
}

// key_poses: KF x kFeatureDim raw rows; out: frames x kFeatureDim raw rows.
inline void InterpolateKeyframes(const float* key_poses, const float* times,
                                 int keyframes, int frames, float* out) {
  const int d = kFeatureDim;
  auto direction = [&](int key, int bone) {
    const float* p = key_poses + static_cast<std::size_t>(key) * d +
                     kFeatureBones + 3 * bone;
    Eigen::Vector3d v(p[0], p[1], p[2]);
    const double n = v.norm();
    return n > 1e-9 ? Eigen::Vector3d(v / n) : Eigen::Vector3d::UnitY();
  };
  for (int n = 0; n < frames; ++n) {
    const double tau = frames > 1 ? static_cast<double>(n) / (frames - 1) : 0.0;
    // Last i in [0, KF-2] with times[i] <= tau.
    const float* upper = std::upper_bound(times + 1, times + keyframes - 1,
                                          static_cast<float>(tau));
    const int i = static_cast<int>(upper - times) - 1;
    const double span = static_cast<double>(times[i + 1]) - times[i];
    const double alpha =
        span > 1e-6 ? std::clamp((tau - times[i]) / span, 0.0, 1.0) : 0.0;
    float* row = out + static_cast<std::size_t>(n) * d;
    const float* k0 = key_poses + static_cast<std::size_t>(i) * d;
    const float* k1 = k0 + d;
    for (int c = 0; c < kFeatureBones; ++c) {
      row[c] = static_cast<float>((1 - alpha) * k0[c] + alpha * k1[c]);
    }
    for (int b = 0; b < kNumBones; ++b) {
      const Eigen::Vector3d v =
          SlerpDirection(direction(i, b), direction(i + 1, b), alpha);
      for (int k = 0; k < 3; ++k) {
        row[kFeatureBones + 3 * b + k] = static_cast<float>(v[k]);
      }
    }
  }
}

}  // namespace mocapdb
