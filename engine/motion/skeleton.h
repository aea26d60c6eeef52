// Skeleton: the joint hierarchy of a take, as declared in its BVH header.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "engine/motion/rotations.h"

namespace mocapdb {

enum class ChannelType : std::uint8_t {
  kXposition,
  kYposition,
  kZposition,
  kXrotation,
  kYrotation,
  kZrotation
};

constexpr bool IsPosition(ChannelType c) {
  return c <= ChannelType::kZposition;
}
// Coordinate axis (0 = X, 1 = Y, 2 = Z) a channel acts on.
constexpr int ChannelAxis(ChannelType c) { return static_cast<int>(c) % 3; }
constexpr std::string_view ChannelName(ChannelType c) {
  constexpr std::string_view kNames[] = {"Xposition", "Yposition", "Zposition",
                                         "Xrotation", "Yrotation", "Zrotation"};
  return kNames[static_cast<int>(c)];
}

struct Joint {
  std::string name;
  int parent = -1;  // index into Skeleton::joints; -1 only for the root
  // Rest translation from the parent, in the parent's frame (dataset units).
  // Position channels, where present, replace the matching components.
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  std::vector<ChannelType> channels;  // file order, each type at most once
  // Order of this joint's rotation channels as listed; axes without a
  // channel are appended in X, Y, Z order (their angle is always 0).
  EulerOrder rotation_order = EulerOrder::kZXY;

  int num_rotation_channels() const {
    int n = 0;
    for (ChannelType c : channels) n += IsPosition(c) ? 0 : 1;
    return n;
  }
  int num_position_channels() const {
    return static_cast<int>(channels.size()) - num_rotation_channels();
  }
};

// A BVH "End Site": a leaf point with no channels.
struct EndSite {
  int parent = -1;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
};

struct Skeleton {
  // Depth-first in file order: a parent always precedes its children, and
  // joints[0] is the root.
  std::vector<Joint> joints;
  std::vector<EndSite> end_sites;

  int num_joints() const { return static_cast<int>(joints.size()); }
  int num_channels() const {
    int n = 0;
    for (const Joint& j : joints) n += static_cast<int>(j.channels.size());
    return n;
  }
  // Index of the joint with exactly this name, or -1.
  int FindJoint(std::string_view name) const {
    for (int i = 0; i < num_joints(); ++i) {
      if (joints[i].name == name) return i;
    }
    return -1;
  }
  int Depth(int joint) const {
    int d = 0;
    for (int p = joints[joint].parent; p >= 0; p = joints[p].parent) ++d;
    return d;
  }
};

}  // namespace mocapdb
