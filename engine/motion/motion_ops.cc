#include "engine/motion/motion_ops.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/rotations.h"

namespace mocapdb {
namespace {

Motion EmptyLike(const Motion& m) {
  Motion out;
  out.skeleton = m.skeleton;
  out.fps = m.fps;
  return out;
}

std::string Fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f", v);
  return buf;
}

}  // namespace

Result<Motion> Resample(const Motion& m, double target_fps) {
  if (!(target_fps > 0) || !std::isfinite(target_fps)) {
    return InvalidArgument("target fps must be positive, got " +
                           Fmt(target_fps));
  }
  Motion out = EmptyLike(m);
  out.fps = target_fps;
  if (m.num_frames == 0) return out;
  const double ratio = m.fps / target_fps;  // source frames per output frame
  const double last = m.num_frames - 1;
  const double frames_out = std::floor(last / ratio + 1e-9) + 1;
  if (!(frames_out <= 100'000'000)) {
    return InvalidArgument("resampling to " + Fmt(target_fps) +
                           " fps would make more than 1e8 frames");
  }
  const long long n_out = static_cast<long long>(frames_out);
  const int nj = m.num_joints();
  out.rotations.resize(static_cast<std::size_t>(n_out) * nj);
  out.translations.resize(static_cast<std::size_t>(n_out) * nj);
  out.num_frames = static_cast<int>(n_out);
  for (int i = 0; i < out.num_frames; ++i) {
    double s = i * ratio;
    const double nearest = std::round(s);
    if (std::abs(s - nearest) < 1e-9) s = nearest;
    int i0 = static_cast<int>(std::floor(s));
    if (i0 > m.num_frames - 1) i0 = m.num_frames - 1;
    const double t = s - i0;
    for (int j = 0; j < nj; ++j) {
      if (t == 0.0 || i0 + 1 >= m.num_frames) {
        out.rotation(i, j) = m.rotation(i0, j);
        out.translation(i, j) = m.translation(i0, j);
      } else {
        out.rotation(i, j) = Slerp(m.rotation(i0, j), m.rotation(i0 + 1, j), t);
        out.translation(i, j) =
            (1 - t) * m.translation(i0, j) + t * m.translation(i0 + 1, j);
      }
    }
  }
  return out;
}

Result<Motion> InterpolateKeyPoses(const Motion& keys,
                                   const std::vector<int>& key_frames,
                                   double fps) {
  if (key_frames.empty() ||
      static_cast<int>(key_frames.size()) != keys.num_frames) {
    return InvalidArgument("key poses: " + std::to_string(keys.num_frames) +
                           " poses for " + std::to_string(key_frames.size()) +
                           " key-frame times");
  }
  if (key_frames.front() != 0)
    return InvalidArgument("key poses: the first key-frame must be frame 0");
  for (std::size_t i = 1; i < key_frames.size(); ++i) {
    if (key_frames[i] <= key_frames[i - 1])
      return InvalidArgument("key poses: key-frame " + std::to_string(i) +
                             " (frame " + std::to_string(key_frames[i]) +
                             ") does not come after the one before it");
  }
  if (!(fps > 0)) return InvalidArgument("key poses: fps must be positive");
  Motion out;
  out.skeleton = keys.skeleton;
  out.fps = fps;
  out.Resize(key_frames.back() + 1);
  const int nj = keys.num_joints();
  std::size_t k = 0;
  for (int f = 0; f < out.num_frames; ++f) {
    while (k + 2 < key_frames.size() && key_frames[k + 1] <= f) ++k;
    const int a = static_cast<int>(k), b = key_frames.size() > 1 ? a + 1 : a;
    const double span = key_frames[b] - key_frames[a];
    const double t = span > 0 ? (f - key_frames[a]) / span : 0.0;
    for (int j = 0; j < nj; ++j) {
      if (t == 0.0 || t == 1.0) {
        const int src = t == 0.0 ? a : b;
        out.rotation(f, j) = keys.rotation(src, j);
        out.translation(f, j) = keys.translation(src, j);
        continue;
      }
      out.rotation(f, j) = Slerp(keys.rotation(a, j), keys.rotation(b, j), t);
      out.translation(f, j) =
          (1 - t) * keys.translation(a, j) + t * keys.translation(b, j);
    }
  }
  return out;
}

Result<Motion> TrimFrames(const Motion& m, int begin, int end) {
  if (begin < 0 || end > m.num_frames || begin >= end) {
    return InvalidArgument("frame range [" + std::to_string(begin) + ", " +
                           std::to_string(end) +
                           ") is empty or outside the take's " +
                           std::to_string(m.num_frames) + " frames");
  }
  Motion out = EmptyLike(m);
  out.num_frames = end - begin;
  out.rotations.assign(m.rotations.begin() + m.index(begin, 0),
                       m.rotations.begin() + m.index(end, 0));
  out.translations.assign(m.translations.begin() + m.index(begin, 0),
                          m.translations.begin() + m.index(end, 0));
  return out;
}

Result<Motion> TrimSeconds(const Motion& m, double begin_s, double end_s) {
  if (!std::isfinite(begin_s) || !std::isfinite(end_s) || begin_s < 0 ||
      end_s <= begin_s) {
    return InvalidArgument("time range " + Fmt(begin_s) + "–" + Fmt(end_s) +
                           " s is empty or negative");
  }
  const double max_s = m.num_frames / m.fps;
  const int begin = static_cast<int>(std::lround(begin_s * m.fps));
  const int end = static_cast<int>(std::lround(end_s * m.fps));
  if (end > m.num_frames || begin >= m.num_frames) {
    return InvalidArgument("time range " + Fmt(begin_s) + "–" + Fmt(end_s) +
                           " s is outside the take (0–" + Fmt(max_s) + " s)");
  }
  if (begin >= end) {
    return InvalidArgument("time range " + Fmt(begin_s) + "–" + Fmt(end_s) +
                           " s is shorter than one frame");
  }
  return TrimFrames(m, begin, end);
}

Motion TransformWorld(const Motion& m, const Eigen::Quaterniond& rotation,
                      const Eigen::Vector3d& translation) {
  Motion out = m;
  if (m.num_joints() == 0) return out;
  for (int f = 0; f < m.num_frames; ++f) {
    out.rotation(f, 0) = (rotation * m.rotation(f, 0)).normalized();
    out.translation(f, 0) = rotation * m.translation(f, 0) + translation;
  }
  return out;
}

Motion Canonicalize(const Motion& window, const Eigen::Vector3d& up,
                    int reference_joint, CanonicalFrame* removed) {
  if (window.num_frames == 0 || window.num_joints() == 0) return window;
  const int nj = window.num_joints();
  std::vector<Eigen::Vector3d> positions(nj);
  std::vector<Eigen::Quaterniond> rotations(nj);
  ForwardKinematicsFrame(window.skeleton, &window.rotations[0],
                         &window.translations[0], positions.data(),
                         rotations.data());
  const double heading = HeadingRad(rotations[reference_joint], up);
  const Eigen::Vector3d& p = positions[reference_joint];
  const Eigen::Vector3d ground = p - up * up.dot(p);
  const Eigen::Quaterniond undo_yaw = YawQuaternion(-heading, up);
  if (removed != nullptr) {
    removed->heading_rad = heading;
    removed->ground_position = ground;
  }
  return TransformWorld(window, undo_yaw, -(undo_yaw * ground));
}

namespace {

// Candidate names of the mirror partner, most specific rule first.
std::vector<std::string> PartnerCandidates(const std::string& name) {
  std::vector<std::string> out;
  static const std::pair<const char*, const char*> kWords[] = {
      {"Left", "Right"}, {"left", "right"}, {"LEFT", "RIGHT"}};
  for (auto [a, b] : kWords) {
    for (auto [from, to] : {std::pair{a, b}, std::pair{b, a}}) {
      const std::size_t at = name.find(from);
      if (at != std::string::npos) {
        std::string s = name;
        s.replace(at, std::string(from).size(), to);
        out.push_back(s);
      }
    }
  }
  static const std::pair<const char*, const char*> kSuffixes[] = {
      {"_L", "_R"}, {"_l", "_r"}, {".L", ".R"}, {".l", ".r"}, {"-L", "-R"}};
  for (auto [a, b] : kSuffixes) {
    for (auto [from, to] : {std::pair{a, b}, std::pair{b, a}}) {
      const std::string f(from);
      if (name.size() > f.size() &&
          name.compare(name.size() - f.size(), f.size(), f) == 0) {
        out.push_back(name.substr(0, name.size() - f.size()) + to);
      }
    }
  }
  // Any single-letter prefix ("LHipJoint", "lhand"): a candidate counts only
  // if the skeleton has it, so "lowerback" -> "rowerback" is harmless.
  if (name.size() >= 2) {
    const char swaps[][2] = {{'L', 'R'}, {'R', 'L'}, {'l', 'r'}, {'r', 'l'}};
    for (auto& s : swaps) {
      if (name[0] == s[0]) out.push_back(std::string(1, s[1]) + name.substr(1));
    }
  }
  return out;
}

// The proper rotation P (identity, or 180 deg about one axis) as a quaternion.
Eigen::Quaterniond FlipQuaternion(int axis) {
  Eigen::Quaterniond q(axis < 0 ? 1.0 : 0.0, 0, 0, 0);
  if (axis >= 0) q.coeffs()[axis] = 1.0;
  return q;
}

// Rotation part of the world reflection through the plane normal to `axis`.
int WorldFlip(int axis) { return axis; }

}  // namespace

Eigen::Vector3d ApplyMirrorReflection(int flip_axis, const Eigen::Vector3d& v) {
  Eigen::Vector3d r = -v;
  if (flip_axis >= 0) {
    for (int a = 0; a < 3; ++a) {
      if (a != flip_axis) r[a] = v[a];
    }
  }
  return r;
}

std::vector<int> FindMirrorPartners(const Skeleton& skeleton) {
  const int nj = skeleton.num_joints();
  std::vector<int> partner(nj);
  for (int j = 0; j < nj; ++j) {
    partner[j] = j;
    for (const std::string& candidate :
         PartnerCandidates(skeleton.joints[j].name)) {
      const int k = skeleton.FindJoint(candidate);
      if (k >= 0 && k != j) {
        partner[j] = k;
        break;
      }
    }
  }
  // Pairs must be mutual, and a pair's parents must be partners too (parents
  // precede children, so one forward pass settles this).
  for (int j = 0; j < nj; ++j) {
    const int k = partner[j];
    if (partner[k] != j) partner[j] = j;
  }
  for (int j = 0; j < nj; ++j) {
    const int k = partner[j];
    if (k == j) continue;
    const int pj = skeleton.joints[j].parent, pk = skeleton.joints[k].parent;
    const bool parents_match =
        (pj < 0 && pk < 0) || (pj >= 0 && pk >= 0 && partner[pj] == pk);
    if (!parents_match) {
      partner[j] = j;
      partner[k] = k;
    }
  }
  return partner;
}

MirrorMap BuildMirrorMap(const Motion& m, int up_axis) {
  const Skeleton& s = m.skeleton;
  const int nj = s.num_joints();
  MirrorMap map;
  map.partner = FindMirrorPartners(s);
  map.world_axis = up_axis == 0 ? 2 : 0;
  map.flip_axis.assign(nj, -1);
  for (int j = 0; j < nj; ++j) {
    if (map.partner[j] > j) ++map.num_pairs;
  }
  // End sites pair in order of appearance under partnered joints.
  std::vector<std::vector<int>> sites(nj);
  for (int e = 0; e < static_cast<int>(s.end_sites.size()); ++e) {
    sites[s.end_sites[e].parent].push_back(e);
  }
  map.end_site_partner.resize(s.end_sites.size());
  for (int e = 0; e < static_cast<int>(s.end_sites.size()); ++e) {
    map.end_site_partner[e] = e;
    const int j = s.end_sites[e].parent;
    const auto& mine = sites[j];
    const auto& theirs = sites[map.partner[j]];
    const std::size_t idx =
        std::find(mine.begin(), mine.end(), e) - mine.begin();
    if (mine.size() == theirs.size()) map.end_site_partner[e] = theirs[idx];
  }
  // Rest offsets that constrain each joint's reflection: children without
  // position channels, and end sites.
  std::vector<std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>>>
      constraints(nj);
  for (int c = 0; c < nj; ++c) {
    const Joint& child = s.joints[c];
    if (child.parent < 0 || child.num_position_channels() > 0) continue;
    constraints[child.parent].push_back(
        {child.offset, s.joints[map.partner[c]].offset});
  }
  for (int e = 0; e < static_cast<int>(s.end_sites.size()); ++e) {
    constraints[s.end_sites[e].parent].push_back(
        {s.end_sites[e].offset, s.end_sites[map.end_site_partner[e]].offset});
  }
  const std::vector<int> samples = SampleFrameIndices(m.num_frames, 64);
  std::vector<bool> done(nj, false);
  for (int j = 0; j < nj; ++j) {
    if (done[j]) continue;
    const int k = map.partner[j];
    const int parent = s.joints[j].parent;
    const int parent_flip =
        parent < 0 ? WorldFlip(map.world_axis) : map.flip_axis[parent];
    // Offset mismatch of each candidate, over both joints of the pair.
    double mismatch[4] = {0, 0, 0, 0};
    double scale = 0;
    for (int cand = 0; cand < 4; ++cand) {
      for (int joint : {j, k}) {
        for (const auto& [mine, theirs] : constraints[joint]) {
          mismatch[cand] +=
              (ApplyMirrorReflection(cand - 1, mine) - theirs).norm();
          if (cand == 0) scale += mine.norm();
        }
        if (k == j) break;
      }
    }
    const double best = *std::min_element(mismatch, mismatch + 4);
    const double tolerance = best + 0.01 * scale + 1e-9;
    // Among the candidates the offsets allow, prefer the one whose mirrored
    // rotations best resemble the originals of the same joint; without
    // frames, prefer the parent's reflection.
    int chosen = -2;
    double chosen_cost = 1e300;
    for (int cand = 0; cand < 4; ++cand) {
      if (mismatch[cand] > tolerance) continue;
      const int flip = cand - 1;
      double cost = flip == parent_flip ? -1e-9 : 0.0;
      const Eigen::Quaterniond pp = FlipQuaternion(parent_flip);
      const Eigen::Quaterniond pj = FlipQuaternion(flip);
      for (int f : samples) {
        cost += QuaternionAngleBetween(pp * m.rotation(f, k) * pj,
                                       m.rotation(f, j));
        if (k != j) {
          cost += QuaternionAngleBetween(pp * m.rotation(f, j) * pj,
                                         m.rotation(f, k));
        }
      }
      if (cost < chosen_cost) {
        chosen_cost = cost;
        chosen = flip;
      }
    }
    map.flip_axis[j] = map.flip_axis[k] = chosen;
    done[j] = done[k] = true;
  }
  return map;
}

Motion Mirror(const Motion& m, const MirrorMap& map) {
  Motion out = m;
  const Skeleton& s = m.skeleton;
  const int nj = m.num_joints();
  std::vector<Eigen::Quaterniond> own(nj), parent(nj);
  std::vector<int> parent_flip(nj);
  std::vector<bool> has_position(nj);
  for (int j = 0; j < nj; ++j) {
    own[j] = FlipQuaternion(map.flip_axis[j]);
    const int p = s.joints[j].parent;
    parent_flip[j] = p < 0 ? WorldFlip(map.world_axis) : map.flip_axis[p];
    parent[j] = FlipQuaternion(parent_flip[j]);
    has_position[j] = p < 0 || s.joints[j].num_position_channels() > 0;
  }
  for (int f = 0; f < m.num_frames; ++f) {
    for (int j = 0; j < nj; ++j) {
      const int src = map.partner[j];
      out.rotation(f, j) = parent[j] * m.rotation(f, src) * own[j];
      out.translation(f, j) =
          has_position[j]
              ? ApplyMirrorReflection(parent_flip[j], m.translation(f, src))
              : s.joints[j].offset;
    }
  }
  return out;
}

}  // namespace mocapdb
