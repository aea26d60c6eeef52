// Posing a .glb in tests without mocapdb's reader: tinygltf parses it, and
// the node tree is posed here by glTF's rules (node TRS, the one
// animation's LINEAR channels: lerp of translations, slerp of rotations).
// Link mocapdb_tinygltf.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "engine/io/tinygltf_config.h"

namespace mocapdb::testing {

struct GlbTake {
  std::vector<std::string> names;  // node order
  std::vector<int> parent;         // -1 for a scene root
  std::vector<float> times;        // the animation's keys, seconds
  int skin_joints = 0;
  std::string animation_name;
  std::vector<Eigen::Vector3d> rest_t;
  std::vector<Eigen::Quaterniond> rest_q;
  // Per node, key-major; empty where the node has no such channel.
  std::vector<std::vector<float>> tr, ro;
  tinygltf::Model model;

  int num_keys() const { return static_cast<int>(times.size()); }
  double duration() const { return times.empty() ? 0 : times.back(); }

  // World positions of every node (glTF metres) at key k.
  std::vector<Eigen::Vector3d> PoseAtKey(int k) const {
    return Pose([&](int i, Eigen::Vector3d* t, Eigen::Quaterniond* q) {
      if (!tr[i].empty())
        *t = {tr[i][3 * k], tr[i][3 * k + 1], tr[i][3 * k + 2]};
      if (!ro[i].empty()) *q = Key(ro[i], k);
    });
  }
  // ... at time t (clamped), interpolated as glTF's LINEAR says.
  std::vector<Eigen::Vector3d> PoseAtTime(double t) const {
    const int n = num_keys();
    int k = static_cast<int>(std::upper_bound(times.begin(), times.end(),
                                              static_cast<float>(t)) -
                             times.begin()) -
            1;
    k = std::clamp(k, 0, n - 1);
    const int k1 = std::min(k + 1, n - 1);
    const double a =
        k1 == k ? 0
                : std::clamp((t - times[k]) / (times[k1] - times[k]), 0.0, 1.0);
    return Pose([&](int i, Eigen::Vector3d* tt, Eigen::Quaterniond* q) {
      if (!tr[i].empty()) {
        const Eigen::Vector3d p0(tr[i][3 * k], tr[i][3 * k + 1],
                                 tr[i][3 * k + 2]);
        const Eigen::Vector3d p1(tr[i][3 * k1], tr[i][3 * k1 + 1],
                                 tr[i][3 * k1 + 2]);
        *tt = (1 - a) * p0 + a * p1;
      }
      if (!ro[i].empty()) *q = Key(ro[i], k).slerp(a, Key(ro[i], k1));
    });
  }

 private:
  static Eigen::Quaterniond Key(const std::vector<float>& v, int k) {
    return Eigen::Quaterniond(v[4 * k + 3], v[4 * k], v[4 * k + 1],
                              v[4 * k + 2])
        .normalized();
  }
  template <typename Animate>
  std::vector<Eigen::Vector3d> Pose(Animate animate) const {
    const int nn = static_cast<int>(names.size());
    std::vector<Eigen::Vector3d> pos(nn);
    std::vector<Eigen::Quaterniond> rot(nn);
    for (int i = 0; i < nn; ++i) {  // parents first: checked by LoadGlb
      Eigen::Vector3d t = rest_t[i];
      Eigen::Quaterniond q = rest_q[i];
      animate(i, &t, &q);
      if (parent[i] < 0) {
        pos[i] = t;
        rot[i] = q;
      } else {
        pos[i] = pos[parent[i]] + rot[parent[i]] * t;
        rot[i] = rot[parent[i]] * q;
      }
    }
    return pos;
  }
};

inline std::vector<float> GlbFloats(const tinygltf::Model& m, int accessor) {
  const tinygltf::Accessor& a = m.accessors.at(accessor);
  const tinygltf::BufferView& v = m.bufferViews.at(a.bufferView);
  const tinygltf::Buffer& b = m.buffers.at(v.buffer);
  EXPECT_EQ(a.componentType, TINYGLTF_COMPONENT_TYPE_FLOAT);
  const std::size_t n =
      a.count * tinygltf::GetNumComponentsInType(static_cast<uint32_t>(a.type));
  std::vector<float> out(n);
  const std::size_t at = v.byteOffset + a.byteOffset;
  if (at + n * 4 > b.data.size()) {
    ADD_FAILURE() << "accessor " << accessor << " runs past its buffer";
    return {};
  }
  std::memcpy(out.data(), b.data.data() + at, n * 4);
  return out;
}

// Parses .glb bytes; false (with the reason in *why) when tinygltf refuses
// them or they are not one animation over a parents-first node tree.
inline bool LoadGlb(const std::string& bytes, GlbTake* out, std::string* why) {
  tinygltf::TinyGLTF loader;
  std::string warn;
  tinygltf::Model& m = out->model;
  if (!loader.LoadBinaryFromMemory(
          &m, why, &warn, reinterpret_cast<const unsigned char*>(bytes.data()),
          static_cast<unsigned int>(bytes.size())))
    return false;
  const int nn = static_cast<int>(m.nodes.size());
  out->names.clear();
  out->parent.assign(nn, -1);
  out->rest_t.assign(nn, Eigen::Vector3d::Zero());
  out->rest_q.assign(nn, Eigen::Quaterniond::Identity());
  out->tr.assign(nn, {});
  out->ro.assign(nn, {});
  for (int i = 0; i < nn; ++i) {
    const tinygltf::Node& node = m.nodes[i];
    out->names.push_back(node.name);
    for (int c : node.children) {
      if (c <= i) {
        *why = "node " + std::to_string(c) + " comes before its parent";
        return false;
      }
      out->parent.at(c) = i;
    }
    if (node.translation.size() == 3)
      out->rest_t[i] = {node.translation[0], node.translation[1],
                        node.translation[2]};
    if (node.rotation.size() == 4)
      out->rest_q[i] = Eigen::Quaterniond(node.rotation[3], node.rotation[0],
                                          node.rotation[1], node.rotation[2]);
  }
  if (m.animations.size() != 1 || m.skins.size() != 1) {
    *why = "not one animation and one skin";
    return false;
  }
  out->skin_joints = static_cast<int>(m.skins[0].joints.size());
  const tinygltf::Animation& anim = m.animations[0];
  out->animation_name = anim.name;
  out->times = GlbFloats(m, anim.samplers.at(0).input);
  for (const tinygltf::AnimationChannel& c : anim.channels) {
    const tinygltf::AnimationSampler& s = anim.samplers.at(c.sampler);
    if (s.interpolation != "LINEAR" || GlbFloats(m, s.input) != out->times) {
      *why = "a sampler that is not LINEAR on the shared key times";
      return false;
    }
    (c.target_path == "rotation" ? out->ro : out->tr).at(c.target_node) =
        GlbFloats(m, s.output);
  }
  return true;
}

}  // namespace mocapdb::testing
