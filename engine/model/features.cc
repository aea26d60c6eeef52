#include "engine/model/features.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/rotations.h"

namespace mocapdb {

int WindowSpec::frames() const {
  return static_cast<int>(std::lround(window_s * fps));
}
int WindowSpec::keyframes() const {
  return std::max(2, static_cast<int>(std::lround(window_s * keyframes_per_s)));
}

std::string SkeletonSignature(const Skeleton& s) {
  std::uint64_t h = 1469598103934665603ull;  // FNV-1a 64
  auto mix = [&h](const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  };
  for (const Joint& j : s.joints) {
    mix(j.name.data(), j.name.size());
    const std::int32_t parent = j.parent;
    mix(&parent, sizeof parent);
  }
  char buf[64];
  std::snprintf(buf, sizeof buf, "J:%d:%016llx", s.num_joints(),
                static_cast<unsigned long long>(h));
  return buf;
}

PreparedTake PrepareTake(const Motion& m, const FeatureLayout& layout) {
  PreparedTake t;
  t.num_frames = m.num_frames;
  t.layout = layout;
  const int nj = m.num_joints();
  t.local_6d.resize(static_cast<std::size_t>(m.num_frames) * nj * 6);
  t.root_rotation.resize(m.num_frames);
  t.reference_position.resize(m.num_frames);
  t.reference_heading.resize(m.num_frames);
  std::vector<Eigen::Vector3d> pos(nj);
  std::vector<Eigen::Quaterniond> rot(nj);
  for (int f = 0; f < m.num_frames; ++f) {
    ForwardKinematicsFrame(m.skeleton, &m.rotations[m.index(f, 0)],
                           &m.translations[m.index(f, 0)], pos.data(),
                           rot.data());
    float* out = &t.local_6d[static_cast<std::size_t>(f) * nj * 6];
    for (int j = 0; j < nj; ++j) {
      const Eigen::Matrix3d r = m.rotation(f, j).toRotationMatrix();
      for (int k = 0; k < 3; ++k) {
        out[6 * j + k] = static_cast<float>(r(k, 0));
        out[6 * j + 3 + k] = static_cast<float>(r(k, 1));
      }
    }
    t.root_rotation[f] = m.rotation(f, 0);
    t.reference_position[f] = pos[layout.reference_joint];
    t.reference_heading[f] = HeadingRad(rot[layout.reference_joint], layout.up);
  }
  return t;
}

void ExtractWindow(const PreparedTake& t, int start, int num_frames,
                   float* out) {
  const FeatureLayout& L = t.layout;
  const int nj = L.num_joints, dim = L.dim();
  const Eigen::Vector3d& up = L.up;
  // Canonical frame of this window (as Canonicalize computes it).
  const Eigen::Matrix3d undo_yaw =
      YawQuaternion(-t.reference_heading[start], up).toRotationMatrix();
  const Eigen::Vector3d& p0 = t.reference_position[start];
  const Eigen::Vector3d ground = p0 - up * up.dot(p0);
  for (int i = 0; i < num_frames; ++i) {
    const int f = start + i;
    float* row = out + static_cast<std::size_t>(i) * dim;
    std::copy_n(&t.local_6d[static_cast<std::size_t>(f) * nj * 6], nj * 6, row);
    const Eigen::Matrix3d root =
        undo_yaw * t.root_rotation[f].toRotationMatrix();
    for (int k = 0; k < 3; ++k) {
      row[k] = static_cast<float>(root(k, 0));
      row[3 + k] = static_cast<float>(root(k, 1));
    }
    const Eigen::Vector3d p = undo_yaw * (t.reference_position[f] - ground);
    for (int k = 0; k < 3; ++k) {
      row[L.position_offset() + k] = static_cast<float>(p[k]);
    }
  }
}

std::vector<int> WindowStarts(int take_frames, int window_frames, int stride) {
  std::vector<int> starts;
  if (take_frames < window_frames || window_frames <= 0 || stride <= 0) {
    return starts;
  }
  const int last = take_frames - window_frames;
  for (int s = 0; s <= last; s += stride) starts.push_back(s);
  if (starts.back() != last) starts.push_back(last);
  return starts;
}

Motion MotionFromFeatures(const Skeleton& skeleton, const FeatureLayout& L,
                          double fps, const float* features, int num_frames,
                          const Eigen::Vector3d& root_translation) {
  Motion m;
  m.skeleton = skeleton;
  m.fps = fps;
  m.Resize(num_frames);
  const int nj = L.num_joints, dim = L.dim(), ref = L.reference_joint;
  std::vector<Eigen::Vector3d> pos(nj);
  std::vector<Eigen::Quaterniond> rot(nj);
  for (int f = 0; f < num_frames; ++f) {
    const float* row = features + static_cast<std::size_t>(f) * dim;
    for (int j = 0; j < nj; ++j) {
      Rotation6d v;
      for (int k = 0; k < 6; ++k) v[k] = row[6 * j + k];
      m.rotation(f, j) = Eigen::Quaterniond(MatrixFrom6d(v)).normalized();
    }
    const Eigen::Vector3d p(row[L.position_offset()],
                            row[L.position_offset() + 1],
                            row[L.position_offset() + 2]);
    if (ref == 0) {
      m.translation(f, 0) = p;
      continue;
    }
    m.translation(f, 0) = root_translation;
    // Place the reference joint: its parent's world transform with the root
    // where it was given, then solve for its local translation.
    ForwardKinematicsFrame(m.skeleton, &m.rotations[m.index(f, 0)],
                           &m.translations[m.index(f, 0)], pos.data(),
                           rot.data());
    const int parent = skeleton.joints[ref].parent;
    m.translation(f, ref) = rot[parent].inverse() * (p - pos[parent]);
  }
  return m;
}

FeatureStats ComputeFeatureStats(const float* x, std::int64_t rows, int dim) {
  FeatureStats s;
  std::vector<double> sum(dim, 0.0), sq(dim, 0.0);
  for (std::int64_t r = 0; r < rows; ++r) {
    const float* row = x + r * dim;
    for (int d = 0; d < dim; ++d) {
      sum[d] += row[d];
      sq[d] += static_cast<double>(row[d]) * row[d];
    }
  }
  s.mean.resize(dim);
  s.std.resize(dim);
  for (int d = 0; d < dim; ++d) {
    const double n = std::max<std::int64_t>(rows, 1);
    const double mean = sum[d] / n;
    const double var = std::max(0.0, sq[d] / n - mean * mean);
    s.mean[d] = static_cast<float>(mean);
    s.std[d] = static_cast<float>(std::max(std::sqrt(var), 1e-3));
  }
  return s;
}

}  // namespace mocapdb
