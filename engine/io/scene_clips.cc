#include "engine/io/scene_clips.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/rotations.h"
#include "engine/motion/value_bounds.h"

namespace mocapdb {
namespace {

// Times past 1e7 s (115 days) are no take's; they would overflow the frame
// count long before the frame bound.
constexpr double kMaxAbsKeyTime = 1e7;

std::string Seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f s", s);
  return buf;
}

bool FiniteVec(const Eigen::Vector4d& v) { return v.allFinite(); }

Status CheckTrack(const KeyTrack& track, int width, bool is_rotation,
                  const std::string& where) {
  if (track.empty()) return Status::Ok();
  const std::size_t per_key =
      track.interpolation == KeyInterpolation::kCubicSpline ? 3 : 1;
  if (track.values.size() != track.times.size() * per_key) {
    return ParseError(where + ": " + std::to_string(track.times.size()) +
                      " key times but " + std::to_string(track.values.size()) +
                      " values");
  }
  for (std::size_t k = 0; k < track.times.size(); ++k) {
    const double t = track.times[k];
    if (!std::isfinite(t) || std::abs(t) > kMaxAbsKeyTime)
      return ParseError(where + ": key " + std::to_string(k) +
                        " has an invalid time (" + std::to_string(t) + ")");
    if (k > 0 && t < track.times[k - 1])
      return ParseError(where + ": key times go backwards at key " +
                        std::to_string(k));
  }
  for (std::size_t k = 0; k < track.values.size(); ++k) {
    const Eigen::Vector4d& v = track.values[k];
    if (!FiniteVec(v))
      return ParseError(where + ": value " + std::to_string(k) +
                        " is not a finite number");
    if (!is_rotation && v.head(width).cwiseAbs().maxCoeff() > kMaxAbsPosition)
      return ParseError(
          where + ": value " + std::to_string(k) + " exceeds " +
          std::to_string(static_cast<long long>(kMaxAbsPosition)) +
          " in magnitude");
    // A cubic rotation's tangents may be zero; its values may not.
    const bool is_value = per_key == 1 || k % 3 == 1;
    if (is_rotation && is_value && v.norm() < 1e-12)
      return ParseError(where + ": key " + std::to_string(k / per_key) +
                        " is a zero quaternion");
  }
  return Status::Ok();
}

// Hermite basis on one key interval; tangents scaled by its length.
template <typename V>
V Hermite(const V& p0, const V& m0, const V& p1, const V& m1, double s,
          double dt) {
  const double s2 = s * s, s3 = s2 * s;
  return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * dt * m0 +
         (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * dt * m1;
}

// Index k of the interval [times[k], times[k+1]] holding t and its fraction;
// clamped: k = -1 before the first key, k = n-1 after the last. `cursor`
// (may be null) is the last k found: clips are sampled forward in time, so
// the next k is usually the same or a step on, without a binary search.
std::pair<long, double> Locate(const std::vector<double>& times, double t,
                               std::size_t* cursor) {
  const auto n = static_cast<long>(times.size());
  if (t <= times.front()) return {-1, 0.0};
  if (t >= times.back()) return {n - 1, 0.0};
  long k = -1;
  if (cursor != nullptr && *cursor + 1 < times.size() && times[*cursor] <= t) {
    k = static_cast<long>(*cursor);
    for (int step = 0; step < 4 && times[k + 1] <= t; ++step) ++k;
    if (times[k + 1] <= t) k = -1;  // far ahead: search
  }
  if (k < 0) {
    const auto it = std::upper_bound(times.begin(), times.end(), t);
    k = static_cast<long>(it - times.begin()) - 1;
  }
  if (cursor != nullptr) *cursor = static_cast<std::size_t>(k);
  const double dt = times[k + 1] - times[k];
  return {k, dt > 0 ? (t - times[k]) / dt : 0.0};
}

Eigen::Quaterniond ToQuat(const Eigen::Vector4d& xyzw) {
  Eigen::Quaterniond q(xyzw.w(), xyzw.x(), xyzw.y(), xyzw.z());
  q.normalize();
  return q;
}

struct Trs {
  Eigen::Vector3d t;
  Eigen::Quaterniond r;
  Eigen::Vector3d s;
};

Eigen::Affine3d ToAffine(const Trs& x) {
  Eigen::Affine3d m = Eigen::Affine3d::Identity();
  m.translate(x.t);
  m.rotate(x.r);
  m.scale(x.s);
  return m;
}

// Rotation and scale of an affine transform's linear part (polar by column
// norms: exact for T*R*S chains with uniform scales).
Trs FromAffine(const Eigen::Affine3d& m) {
  Trs out;
  out.t = m.translation();
  Eigen::Matrix3d lin = m.linear();
  for (int c = 0; c < 3; ++c) {
    out.s[c] = lin.col(c).norm();
    if (out.s[c] > 1e-12) lin.col(c) /= out.s[c];
  }
  if (lin.determinant() < 0) {  // a mirror: keep it in the scale
    out.s[0] = -out.s[0];
    lin.col(0) = -lin.col(0);
  }
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(
      lin, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
  if (r.determinant() < 0) r = -r;
  out.r = Eigen::Quaterniond(r).normalized();
  return out;
}

// One skeleton joint: the scene nodes composed into it (helpers first).
struct JointPlan {
  std::vector<int> chain;
  int parent = -1;  // joint index
};

struct Plan {
  std::vector<int> nodes;  // the joint's own node
  std::vector<JointPlan> joints;
};

Plan MakePlan(const SceneGraph& scene, const std::vector<int>& nodes) {
  Plan plan;
  plan.nodes = nodes;
  std::map<int, int> joint_of;
  for (std::size_t j = 0; j < nodes.size(); ++j)
    joint_of[nodes[j]] = static_cast<int>(j);
  for (int node : nodes) {
    JointPlan jp;
    int p = scene.nodes[node].parent;
    std::vector<int> helpers;
    while (p >= 0 && !joint_of.count(p)) {
      if (scene.nodes[p].helper_of == node) helpers.push_back(p);
      p = scene.nodes[p].parent;
    }
    std::reverse(helpers.begin(), helpers.end());
    jp.chain = helpers;
    jp.chain.push_back(node);
    jp.parent = p >= 0 ? joint_of[p] : -1;
    plan.joints.push_back(std::move(jp));
  }
  return plan;
}

// A node's tracks in one clip, with a cursor per track.
struct NodeSampler {
  const NodeTracks* tracks = nullptr;
  std::size_t cursor[3] = {0, 0, 0};
};

Trs NodeAt(const SceneNode& node, NodeSampler* sampler, double t) {
  Trs x{node.translation, node.rotation, node.scale};
  const NodeTracks* tracks = sampler ? sampler->tracks : nullptr;
  if (tracks != nullptr) {
    if (!tracks->translation.empty())
      x.t = SampleVector(tracks->translation, t, &sampler->cursor[0]);
    if (!tracks->rotation.empty())
      x.r = SampleRotation(tracks->rotation, t, &sampler->cursor[1]);
    if (!tracks->scale.empty())
      x.s = SampleVector(tracks->scale, t, &sampler->cursor[2]);
  }
  return x;
}

// The joint's local transform at t (samplers null: the rest pose).
Trs JointAt(const SceneGraph& scene, const JointPlan& jp,
            std::vector<NodeSampler>* samplers, double t) {
  auto node_at = [&](int n) {
    return NodeAt(scene.nodes[n], samplers ? &(*samplers)[n] : nullptr, t);
  };
  if (jp.chain.size() == 1) return node_at(jp.chain[0]);
  Eigen::Affine3d m = Eigen::Affine3d::Identity();
  for (int n : jp.chain) m = m * ToAffine(node_at(n));
  return FromAffine(m);
}

// Poses every joint at t: rotations and translations with the ancestors'
// scales folded into the translations (a Motion has no scale).
void PoseAt(const SceneGraph& scene, const Plan& plan,
            std::vector<NodeSampler>* samplers, double t,
            std::vector<Eigen::Vector3d>* cum_scale, Eigen::Quaterniond* rot,
            Eigen::Vector3d* trans) {
  const std::size_t nj = plan.joints.size();
  cum_scale->resize(nj);
  for (std::size_t j = 0; j < nj; ++j) {
    const JointPlan& jp = plan.joints[j];
    const Trs x = JointAt(scene, jp, samplers, t);
    if (jp.parent < 0) {
      rot[j] = scene.to_y_up * x.r;
      trans[j] = scene.to_y_up * x.t;
      (*cum_scale)[j] = x.s;
    } else {
      rot[j] = x.r;
      trans[j] = (*cum_scale)[jp.parent].cwiseProduct(x.t);
      const SceneNode& node = scene.nodes[jp.chain.back()];
      (*cum_scale)[j] =
          node.inherits_scale
              ? Eigen::Vector3d((*cum_scale)[jp.parent].cwiseProduct(x.s))
              : x.s;
    }
  }
}

std::string UniqueName(std::string name, int node,
                       std::set<std::string>* used) {
  if (name.empty()) name = "node" + std::to_string(node);
  std::string out = name;
  for (int k = 2; used->count(out); ++k) out = name + "_" + std::to_string(k);
  used->insert(out);
  return out;
}

}  // namespace

Eigen::Vector3d SampleVector(const KeyTrack& track, double t,
                             std::size_t* cursor) {
  const bool cubic = track.interpolation == KeyInterpolation::kCubicSpline;
  auto value = [&](long k) -> Eigen::Vector3d {
    return track.values[cubic ? 3 * k + 1 : k].head<3>();
  };
  const auto [k, s] = Locate(track.times, t, cursor);
  const long n = static_cast<long>(track.times.size());
  if (k < 0) return value(0);
  if (k >= n - 1) return value(n - 1);
  switch (track.interpolation) {
    case KeyInterpolation::kStep:
      return value(k);
    case KeyInterpolation::kLinear:
      return (1 - s) * value(k) + s * value(k + 1);
    case KeyInterpolation::kCubicSpline: {
      const double dt = track.times[k + 1] - track.times[k];
      const Eigen::Vector3d out_tan = track.values[3 * k + 2].head<3>();
      const Eigen::Vector3d in_tan = track.values[3 * (k + 1)].head<3>();
      return Hermite(value(k), out_tan, value(k + 1), in_tan, s, dt);
    }
  }
  return value(k);
}

Eigen::Quaterniond SampleRotation(const KeyTrack& track, double t,
                                  std::size_t* cursor) {
  const bool cubic = track.interpolation == KeyInterpolation::kCubicSpline;
  auto value = [&](long k) -> const Eigen::Vector4d& {
    return track.values[cubic ? 3 * k + 1 : k];
  };
  const auto [k, s] = Locate(track.times, t, cursor);
  const long n = static_cast<long>(track.times.size());
  if (k < 0) return ToQuat(value(0));
  if (k >= n - 1) return ToQuat(value(n - 1));
  switch (track.interpolation) {
    case KeyInterpolation::kStep:
      return ToQuat(value(k));
    case KeyInterpolation::kLinear:
      return Slerp(ToQuat(value(k)), ToQuat(value(k + 1)), s);
    case KeyInterpolation::kCubicSpline: {
      const double dt = track.times[k + 1] - track.times[k];
      const Eigen::Vector4d v = Hermite<Eigen::Vector4d>(
          value(k), track.values[3 * k + 2], value(k + 1),
          track.values[3 * (k + 1)], s, dt);
      if (v.norm() < 1e-12) return ToQuat(value(k));
      return ToQuat(v);
    }
  }
  return ToQuat(value(k));
}

Status ValidateSceneGraph(const SceneGraph& scene, std::string_view source) {
  const std::string src(source);
  const int n = static_cast<int>(scene.nodes.size());
  for (int i = 0; i < n; ++i) {
    const SceneNode& node = scene.nodes[i];
    const std::string where = src + ": node '" + node.name + "'";
    if (node.parent >= i || node.parent < -1)
      return ParseError(where + " comes before its parent");
    if (node.helper_of >= n || node.helper_of < -1)
      return ParseError(where + " is a helper of a missing node");
    if (!node.translation.allFinite() || !node.scale.allFinite() ||
        !node.rotation.coeffs().allFinite())
      return ParseError(where + " has a transform that is not finite");
    if (node.translation.cwiseAbs().maxCoeff() > kMaxAbsPosition ||
        node.scale.cwiseAbs().maxCoeff() > kMaxAbsPosition)
      return ParseError(
          where + " has a translation or scale past " +
          std::to_string(static_cast<long long>(kMaxAbsPosition)));
    if (node.rotation.norm() < 1e-12)
      return ParseError(where + " has a zero rotation quaternion");
  }
  for (std::size_t c = 0; c < scene.clips.size(); ++c) {
    const SceneClip& clip = scene.clips[c];
    for (const NodeTracks& tr : clip.tracks) {
      if (tr.node < 0 || tr.node >= n)
        return ParseError(src + ": animation '" + clip.name +
                          "' targets a missing node");
      const std::string where = src + ": animation '" + clip.name +
                                "', node '" + scene.nodes[tr.node].name + "'";
      if (Status s =
              CheckTrack(tr.translation, 3, false, where + " translation");
          !s.ok())
        return s;
      if (Status s = CheckTrack(tr.rotation, 4, true, where + " rotation");
          !s.ok())
        return s;
      if (Status s = CheckTrack(tr.scale, 3, false, where + " scale"); !s.ok())
        return s;
    }
  }
  return Status::Ok();
}

std::vector<int> SkeletonNodes(const SceneGraph& scene) {
  const int n = static_cast<int>(scene.nodes.size());
  std::vector<char> keep(n, 0), bone(n, 0), animated(n, 0);
  auto owner = [&](int i) {
    const int h = scene.nodes[i].helper_of;
    return h >= 0 ? h : i;
  };
  for (int i = 0; i < n; ++i)
    if (scene.nodes[i].is_bone) bone[owner(i)] = 1;
  for (const SceneClip& clip : scene.clips)
    for (const NodeTracks& tr : clip.tracks) animated[owner(tr.node)] = 1;
  for (int i = 0; i < n; ++i) {
    if (!bone[i] && !(animated[i] && !scene.nodes[i].is_mesh)) continue;
    for (int p = i; p >= 0 && !keep[p]; p = scene.nodes[p].parent) keep[p] = 1;
  }
  for (int i = 0; i < n; ++i)
    if (scene.nodes[i].helper_of >= 0 && keep[scene.nodes[i].helper_of])
      keep[i] = 0;
  // Several trees (glTF scenes have several roots): the one with most bones.
  std::vector<int> root_of(n, -1), count(n, 0);
  for (int i = 0; i < n; ++i) {
    const int p = scene.nodes[i].parent;
    root_of[i] = p < 0 ? i : root_of[p];
    if (keep[i] && (bone[i] || animated[i])) ++count[root_of[i]];
  }
  int best = -1;
  for (int i = 0; i < n; ++i)
    if (scene.nodes[i].parent < 0 && count[i] > 0 &&
        (best < 0 || count[i] > count[best]))
      best = i;
  std::vector<int> out;
  if (best < 0) return out;
  for (int i = 0; i < n; ++i)
    if (keep[i] && root_of[i] == best) out.push_back(i);
  // An identity, unanimated root above a single child (Assimp's "RootNode"):
  // dropped, so the skeleton starts at the first node that says something.
  while (out.size() > 1) {
    const int r = out[0];
    const SceneNode& node = scene.nodes[r];
    int children = 0;
    for (int i : out)
      if (i != r && scene.nodes[i].parent == r) ++children;
    const bool identity = node.translation.norm() < 1e-12 &&
                          node.rotation.vec().norm() < 1e-12 &&
                          (node.scale - Eigen::Vector3d::Ones()).norm() < 1e-12;
    if (children != 1 || !identity || bone[r] || animated[r]) break;
    out.erase(out.begin());
  }
  return out;
}

double ClipSampleFps(const SceneGraph& scene, const SceneClip& clip) {
  if (scene.fps > 0) return scene.fps;
  const KeyTrack* longest = nullptr;
  for (const NodeTracks& tr : clip.tracks)
    for (const KeyTrack* k : {&tr.translation, &tr.rotation, &tr.scale})
      if (k->times.size() >= 2 &&
          (!longest || k->times.size() > longest->times.size()))
        longest = k;
  if (!longest) return kDefaultSampleFps;
  const std::vector<double>& t = longest->times;
  const double span = t.back() - t.front();
  if (!(span > 0)) return kDefaultSampleFps;
  const double mean_dt = span / static_cast<double>(t.size() - 1);
  // Keys on a grid: every interval within 25% of the mean.
  for (std::size_t k = 1; k < t.size(); ++k)
    if (std::abs((t[k] - t[k - 1]) - mean_dt) > 0.25 * mean_dt)
      return kDefaultSampleFps;
  double fps = FpsFromFrameTime(mean_dt);
  if (std::abs(fps - std::round(fps)) < 0.005 * fps) fps = std::round(fps);
  if (fps < 12 || fps > 480) return kDefaultSampleFps;
  return fps;
}

namespace {

struct ClipSpan {
  double t0 = 0, t1 = 0;
  std::size_t max_keys = 0;
};

ClipSpan SpanOf(const SceneClip& clip) {
  ClipSpan span;
  bool any = false;
  for (const NodeTracks& tr : clip.tracks)
    for (const KeyTrack* k : {&tr.translation, &tr.rotation, &tr.scale}) {
      if (k->empty()) continue;
      span.t0 = any ? std::min(span.t0, k->times.front()) : k->times.front();
      span.t1 = any ? std::max(span.t1, k->times.back()) : k->times.back();
      span.max_keys = std::max(span.max_keys, k->times.size());
      any = true;
    }
  if (any && clip.duration_s > 0) {
    span.t0 = std::min(span.t0, 0.0);
    span.t1 = std::max(span.t1, clip.duration_s);
  }
  return span;
}

// Skeleton joints: names (unique), parents, rest offsets; channels are
// filled once the clip is sampled.
Skeleton MakeSkeleton(const SceneGraph& scene, const Plan& plan,
                      std::vector<Eigen::Quaterniond>* rest_rot) {
  Skeleton sk;
  std::set<std::string> used;
  const std::size_t nj = plan.joints.size();
  std::vector<Eigen::Vector3d> rest_t(nj), cum;
  rest_rot->assign(nj, Eigen::Quaterniond::Identity());
  PoseAt(scene, plan, nullptr, 0, &cum, rest_rot->data(), rest_t.data());
  for (std::size_t j = 0; j < nj; ++j) {
    Joint joint;
    joint.name =
        UniqueName(scene.nodes[plan.nodes[j]].name, plan.nodes[j], &used);
    joint.parent = plan.joints[j].parent;
    joint.offset = rest_t[j];
    joint.rotation_order = EulerOrder::kZXY;
    sk.joints.push_back(std::move(joint));
  }
  return sk;
}

}  // namespace

Status SampleSceneClips(const SceneGraph& scene, std::string_view source,
                        MotionFile* file) {
  const std::string src(source);
  if (Status s = ValidateSceneGraph(scene, source); !s.ok()) return s;
  const std::vector<int> nodes = SkeletonNodes(scene);
  if (nodes.empty()) {
    return Unsupported(src +
                       ": no skeleton: the file has no bones and no "
                       "animated node (" +
                       std::to_string(scene.nodes.size()) + " nodes)");
  }
  if (nodes.size() > static_cast<std::size_t>(kBvhMaxJoints)) {
    return ParseError(src + ": the skeleton has " +
                      std::to_string(nodes.size()) + " joints, more than the " +
                      std::to_string(kBvhMaxJoints) + " mocapdb reads");
  }
  const Plan plan = MakePlan(scene, nodes);
  std::vector<Eigen::Quaterniond> rest_rot;
  const Skeleton skeleton = MakeSkeleton(scene, plan, &rest_rot);
  const int nj = skeleton.num_joints();

  bool nonuniform_warned = false;
  for (std::size_t c = 0; c < scene.clips.size(); ++c) {
    const SceneClip& clip = scene.clips[c];
    const std::string name = clip.name.empty() ? std::to_string(c) : clip.name;
    const ClipSpan span = SpanOf(clip);
    if (span.max_keys == 0) {
      file->notes.push_back("'" + name + "': no keys (skipped)");
      continue;
    }
    if (span.max_keys == 1) {
      file->notes.push_back("'" + name + "': one key, a pose (skipped)");
      continue;
    }
    const double duration = span.t1 - span.t0;
    if (duration < kMinClipSeconds - 1e-9) {
      file->notes.push_back("'" + name + "': " + Seconds(duration) +
                            ", shorter than 0.5 s (skipped)");
      continue;
    }
    const double fps = ClipSampleFps(scene, clip);
    // Key times are float32: 993 / 120 s is stored as 8.27499962, one part in
    // 1e7 short of a whole frame, so the tolerance is relative.
    const double frames_d = std::floor(duration * fps * (1 + 1e-6) + 1e-6) + 1;
    if (!(frames_d <= static_cast<double>(kBvhMaxFrames)) ||
        frames_d * nj > static_cast<double>(kMaxSampledJointFrames)) {
      return ParseError(src + ": animation '" + name + "' lasts " +
                        Seconds(duration) + " at " + std::to_string(fps) +
                        " fps on " + std::to_string(nj) + " joints, past the " +
                        std::to_string(kMaxSampledJointFrames) +
                        " joint-frames mocapdb samples");
    }
    const int frames = static_cast<int>(frames_d);
    std::vector<NodeSampler> samplers(scene.nodes.size());
    for (const NodeTracks& tr : clip.tracks) samplers[tr.node].tracks = &tr;

    Motion m;
    m.skeleton = skeleton;
    m.fps = fps;
    m.Resize(frames);
    std::vector<Eigen::Vector3d> cum;
    std::vector<char> moves(nj, 0);
    std::vector<double> move_tol2(nj);  // squared: no root per joint-frame
    for (int j = 0; j < nj; ++j) {
      const double tol = 1e-6 * std::max(1.0, skeleton.joints[j].offset.norm());
      move_tol2[j] = tol * tol;
    }
    for (int f = 0; f < frames; ++f) {
      const double t = span.t0 + f / fps;
      PoseAt(scene, plan, &samplers, t, &cum, &m.rotations[m.index(f, 0)],
             &m.translations[m.index(f, 0)]);
      for (int j = 0; j < nj; ++j) {
        const Eigen::Vector3d& off = skeleton.joints[j].offset;
        if (!moves[j] &&
            (m.translation(f, j) - off).squaredNorm() > move_tol2[j])
          moves[j] = 1;
        if (!nonuniform_warned &&
            (cum[j].cwiseAbs().maxCoeff() - cum[j].cwiseAbs().minCoeff()) >
                1e-3 * cum[j].cwiseAbs().maxCoeff()) {
          nonuniform_warned = true;
          file->warnings.push_back(
              "'" + name + "': joint '" + skeleton.joints[j].name +
              "' is scaled unevenly; its children's offsets are scaled per "
              "axis, which is approximate");
        }
      }
    }
    for (int j = 0; j < nj; ++j) {
      std::vector<ChannelType>& ch = m.skeleton.joints[j].channels;
      if (j == 0 || moves[j])
        ch = {ChannelType::kXposition, ChannelType::kYposition,
              ChannelType::kZposition};
      ch.insert(ch.end(), {ChannelType::kZrotation, ChannelType::kXrotation,
                           ChannelType::kYrotation});
    }
    file->clips.push_back(MotionClip{name, std::move(m)});
  }
  if (file->clips.empty()) {
    std::string why = scene.clips.empty()
                          ? "no animation"
                          : "no animation with keys over 0.5 s or more";
    std::string notes;
    for (const std::string& n : file->notes) notes += "; " + n;
    return Unsupported(src + ": a skeleton of " + std::to_string(nj) +
                       " joints and " + why + notes);
  }
  return Status::Ok();
}

}  // namespace mocapdb
