// Forward kinematics: global joint positions and rotations from a Motion's
// local transforms. Header-only value code; positions are in dataset units.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "engine/motion/motion.h"
#include "engine/motion/skeleton.h"

namespace mocapdb {

// One frame. local_* have num_joints entries; global_rotations may be null.
// Relies on parents preceding children (Skeleton's invariant).
inline void ForwardKinematicsFrame(const Skeleton& skeleton,
                                   const Eigen::Quaterniond* local_rotations,
                                   const Eigen::Vector3d* local_translations,
                                   Eigen::Vector3d* global_positions,
                                   Eigen::Quaterniond* global_rotations) {
  const int nj = skeleton.num_joints();
  std::vector<Eigen::Quaterniond> scratch;
  if (global_rotations == nullptr) {
    scratch.resize(nj);
    global_rotations = scratch.data();
  }
  for (int j = 0; j < nj; ++j) {
    const int p = skeleton.joints[j].parent;
    if (p < 0) {
      global_rotations[j] = local_rotations[j];
      global_positions[j] = local_translations[j];
    } else {
      global_rotations[j] = global_rotations[p] * local_rotations[j];
      global_positions[j] =
          global_positions[p] + global_rotations[p] * local_translations[j];
    }
  }
}

// One frame including end sites: positions has J + E entries (joints, then
// end sites in skeleton order); rotations has J entries.
inline void ForwardKinematicsFrameWithEndSites(
    const Skeleton& skeleton, const Eigen::Quaterniond* local_rotations,
    const Eigen::Vector3d* local_translations, Eigen::Vector3d* positions,
    Eigen::Quaterniond* rotations) {
  ForwardKinematicsFrame(skeleton, local_rotations, local_translations,
                         positions, rotations);
  const int nj = skeleton.num_joints();
  for (std::size_t e = 0; e < skeleton.end_sites.size(); ++e) {
    const EndSite& site = skeleton.end_sites[e];
    positions[nj + e] =
        positions[site.parent] + rotations[site.parent] * site.offset;
  }
}

// Global positions of every frame. With include_end_sites, each frame holds
// the joints followed by the end sites (points_per_frame = J + E).
struct GlobalPositions {
  int num_frames = 0;
  int points_per_frame = 0;
  std::vector<Eigen::Vector3d> xyz;  // [frame * points_per_frame + point]
  const Eigen::Vector3d& at(int frame, int point) const {
    return xyz[static_cast<std::size_t>(frame) * points_per_frame + point];
  }
};

inline GlobalPositions ComputeGlobalPositions(
    const Motion& m, bool include_end_sites = false,
    std::vector<Eigen::Quaterniond>* global_rotations_out = nullptr) {
  const Skeleton& s = m.skeleton;
  const int nj = s.num_joints();
  const int ne = include_end_sites ? static_cast<int>(s.end_sites.size()) : 0;
  GlobalPositions out;
  out.num_frames = m.num_frames;
  out.points_per_frame = nj + ne;
  out.xyz.resize(static_cast<std::size_t>(m.num_frames) * (nj + ne));
  std::vector<Eigen::Quaterniond> rotations(nj);
  if (global_rotations_out != nullptr) {
    global_rotations_out->resize(static_cast<std::size_t>(m.num_frames) * nj);
  }
  for (int f = 0; f < m.num_frames; ++f) {
    Eigen::Vector3d* pos = &out.xyz[static_cast<std::size_t>(f) * (nj + ne)];
    Eigen::Quaterniond* rot =
        global_rotations_out != nullptr
            ? &(*global_rotations_out)[static_cast<std::size_t>(f) * nj]
            : rotations.data();
    if (include_end_sites) {
      ForwardKinematicsFrameWithEndSites(s, &m.rotations[m.index(f, 0)],
                                         &m.translations[m.index(f, 0)], pos,
                                         rot);
    } else {
      ForwardKinematicsFrame(s, &m.rotations[m.index(f, 0)],
                             &m.translations[m.index(f, 0)], pos, rot);
    }
  }
  return out;
}

}  // namespace mocapdb
