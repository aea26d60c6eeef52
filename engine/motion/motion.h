// Motion: a skeleton plus per-frame local joint transforms.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/motion/skeleton.h"

namespace mocapdb {

struct Motion {
  Skeleton skeleton;
  // Frames per second. Readers snap 1/FrameTime to a nearby round rate
  // (1/0.0333333 -> 30) so that resampling between common rates is exact.
  double fps = 30.0;
  int num_frames = 0;
  // Frame-major, [frame * num_joints + joint]. Local rotation of each joint
  // relative to its parent (unit quaternions).
  std::vector<Eigen::Quaterniond> rotations;
  // Local translation of each joint in its parent's frame, dataset units:
  // the offset, with position channels substituted where the joint has them.
  // The root's entry is its position in the world.
  std::vector<Eigen::Vector3d> translations;

  int num_joints() const { return skeleton.num_joints(); }
  double duration_s() const {
    return num_frames > 1 ? (num_frames - 1) / fps : 0.0;
  }
  std::size_t index(int frame, int joint) const {
    return static_cast<std::size_t>(frame) * num_joints() + joint;
  }
  Eigen::Quaterniond& rotation(int frame, int joint) {
    return rotations[index(frame, joint)];
  }
  const Eigen::Quaterniond& rotation(int frame, int joint) const {
    return rotations[index(frame, joint)];
  }
  Eigen::Vector3d& translation(int frame, int joint) {
    return translations[index(frame, joint)];
  }
  const Eigen::Vector3d& translation(int frame, int joint) const {
    return translations[index(frame, joint)];
  }
  // Sizes the frame arrays for n frames (new entries are identity/offset).
  void Resize(int n) {
    num_frames = n;
    const std::size_t total = static_cast<std::size_t>(n) * num_joints();
    rotations.resize(total, Eigen::Quaterniond::Identity());
    const std::size_t old = translations.size();
    translations.resize(total);
    for (std::size_t i = old; i < total; ++i) {
      translations[i] = skeleton.joints[i % num_joints()].offset;
    }
  }
};

// Up to max_samples frame indices spread evenly over [0, num_frames), first
// and last included; analyses use it to look at long takes cheaply.
inline std::vector<int> SampleFrameIndices(int num_frames, int max_samples) {
  std::vector<int> out;
  const int n = std::min(num_frames, max_samples);
  for (int i = 0; i < n; ++i) {
    out.push_back(n == 1 ? 0
                         : static_cast<int>(static_cast<long long>(i) *
                                            (num_frames - 1) / (n - 1)));
  }
  return out;
}

// Frames per second from a BVH Frame Time, snapped to the nearest multiple of
// 1/1000 fps when within 1e-4 relative (1/0.0083333 -> 120).
inline double FpsFromFrameTime(double frame_time_s) {
  const double fps = 1.0 / frame_time_s;
  const double snapped = std::round(fps * 1000.0) / 1000.0;
  const double rounded_int = std::round(fps);
  if (std::abs(rounded_int - fps) <= 1e-4 * fps) return rounded_int;
  if (std::abs(snapped - fps) <= 1e-6 * fps) return snapped;
  return fps;
}

}  // namespace mocapdb
