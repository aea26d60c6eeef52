#include "engine/motion/analysis.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <vector>

#include "engine/base/text.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"

namespace mocapdb {
namespace {

int FindCentreJointNamed(const Skeleton& skeleton,
                         std::initializer_list<const char*> needles) {
  const std::vector<int> partner = FindMirrorPartners(skeleton);
  for (const char* needle : needles) {
    for (int j = 0; j < skeleton.num_joints(); ++j) {
      if (partner[j] != j) continue;
      if (AsciiLower(skeleton.joints[j].name).find(needle) != std::string::npos) {
        return j;
      }
    }
  }
  return -1;
}

std::vector<Eigen::Vector3d> FramePoints(const Motion& m, int frame) {
  const Skeleton& s = m.skeleton;
  std::vector<Eigen::Vector3d> pos(s.num_joints() + s.end_sites.size());
  std::vector<Eigen::Quaterniond> rot(s.num_joints());
  ForwardKinematicsFrameWithEndSites(s, &m.rotations[m.index(frame, 0)],
                                     &m.translations[m.index(frame, 0)],
                                     pos.data(), rot.data());
  return pos;
}

}  // namespace

int FindReferenceJoint(const Skeleton& skeleton) {
  if (skeleton.num_joints() == 0) return -1;
  const int j = FindCentreJointNamed(skeleton, {"hips", "pelvis", "hip"});
  return j >= 0 ? j : 0;
}

int FindHeadJoint(const Skeleton& skeleton) {
  return FindCentreJointNamed(skeleton, {"head"});
}

UpAxis DetectUpAxis(const Motion& m) {
  UpAxis result;
  result.method = "default: Y-up (the BVH convention)";
  const int head = FindHeadJoint(m.skeleton);
  const int ref = FindReferenceJoint(m.skeleton);
  if (head < 0 || ref < 0 || head == ref || m.num_frames == 0) return result;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (int f : SampleFrameIndices(m.num_frames, 64)) {
    const auto pos = FramePoints(m, f);
    sum += pos[head] - pos[ref];
  }
  if (sum.norm() < 1e-9) return result;
  int axis = 0;
  sum.cwiseAbs().maxCoeff(&axis);
  result.axis = axis;
  result.sign = sum[axis] >= 0 ? 1 : -1;
  result.up = Eigen::Vector3d::Unit(axis) * result.sign;
  result.confidence = std::abs(sum[axis]) / sum.norm();
  result.method = "mean direction from '" + m.skeleton.joints[ref].name +
                  "' to '" + m.skeleton.joints[head].name + "'";
  return result;
}

UnitsGuess GuessUnits(const Motion& m, const UpAxis& up) {
  UnitsGuess g;
  g.unit = "unknown";
  std::vector<double> extents;
  for (int f : SampleFrameIndices(m.num_frames, 64)) {
    const auto pos = FramePoints(m, f);
    double lo = 1e300, hi = -1e300;
    for (const auto& p : pos) {
      const double h = p.dot(up.up);
      lo = std::min(lo, h);
      hi = std::max(hi, h);
    }
    extents.push_back(hi - lo);
  }
  if (extents.empty()) return g;
  std::nth_element(extents.begin(), extents.begin() + extents.size() / 2,
                   extents.end());
  g.stature = extents[extents.size() / 2];
  // Plausible human heights (about 1.0-2.5 m, allowing for crouches and
  // children) in each unit.
  struct Range {
    double lo, hi;
    const char* unit;
    double meters;
  };
  // "cmu" is the CMU ASF length unit (1/0.45 inch) that CMU BVH conversions
  // keep. Where inch and cm ranges overlap (80-98), cm wins: it is the first.
  static const Range kRanges[] = {{0.8, 2.5, "m", 1.0},
                                  {14.0, 38.0, "cmu", 0.0254 / 0.45},
                                  {80.0, 250.0, "cm", 0.01},
                                  {38.0, 98.0, "in", 0.0254},
                                  {800.0, 2500.0, "mm", 0.001}};
  for (const Range& r : kRanges) {
    if (g.stature >= r.lo && g.stature <= r.hi) {
      g.unit = r.unit;
      g.meters_per_unit = r.meters;
      break;
    }
  }
  return g;
}

BoundingBox ComputeBoundingBox(const Motion& m) {
  BoundingBox box;
  if (m.num_frames == 0) return box;
  const GlobalPositions gp = ComputeGlobalPositions(m, true);
  box.min = Eigen::Vector3d::Constant(1e300);
  box.max = Eigen::Vector3d::Constant(-1e300);
  for (const auto& p : gp.xyz) {
    box.min = box.min.cwiseMin(p);
    box.max = box.max.cwiseMax(p);
  }
  return box;
}

}  // namespace mocapdb
