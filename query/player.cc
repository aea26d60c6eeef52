#include "query/player.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>

#include "engine/base/text.h"
#include "engine/motion/analysis.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"

namespace mocapdb {

std::vector<BodySide> JointSides(const Skeleton& skeleton) {
  const std::vector<int> partner = FindMirrorPartners(skeleton);
  std::vector<BodySide> out(skeleton.num_joints(), BodySide::kCentre);
  for (int j = 0; j < skeleton.num_joints(); ++j) {
    if (partner[j] == j) continue;
    const std::string n = AsciiLower(skeleton.joints[j].name);
    const bool left = n.find("left") != std::string::npos ||
                      (n.find("right") == std::string::npos &&
                       (n[0] == 'l' || n.find("_l") != std::string::npos ||
                        n.find(".l") != std::string::npos));
    out[j] = left ? BodySide::kLeft : BodySide::kRight;
  }
  return out;
}

std::vector<StickBone> StickBones(const Skeleton& s,
                                  const std::vector<BodySide>& sides) {
  std::vector<StickBone> out;
  const bool marker_root = FindReferenceJoint(s) != 0;
  for (int j = 1; j < s.num_joints(); ++j) {
    if (marker_root && s.joints[j].parent == 0) continue;
    out.push_back({s.joints[j].parent, j, sides[j]});
  }
  for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
    const int p = s.end_sites[e].parent;
    out.push_back({p, s.num_joints() + static_cast<int>(e), sides[p]});
  }
  return out;
}

PlayerSkeleton MakePlayerSkeleton(const Skeleton& skeleton) {
  PlayerSkeleton out;
  for (const Joint& j : skeleton.joints) out.names.push_back(j.name);
  for (const EndSite& e : skeleton.end_sites)
    out.names.push_back(skeleton.joints[e.parent].name + " end");
  out.bones = StickBones(skeleton, JointSides(skeleton));
  out.reference = std::max(FindReferenceJoint(skeleton), 0);
  return out;
}

PlayerMotion MakePlayerMotion(const Motion& motion, const Eigen::Vector3d& up) {
  const GlobalPositions g = ComputeGlobalPositions(motion, true);
  const Eigen::Matrix3d to_y = Eigen::Quaterniond::FromTwoVectors(
                                   up.normalized(), Eigen::Vector3d::UnitY())
                                   .toRotationMatrix();
  PlayerMotion out;
  out.fps = motion.fps;
  out.num_frames = g.num_frames;
  out.points = g.points_per_frame;
  out.xyz.reserve(g.xyz.size() * 3);
  for (const Eigen::Vector3d& p : g.xyz) {
    const Eigen::Vector3d q = to_y * p;
    out.xyz.push_back(static_cast<float>(q.x()));
    out.xyz.push_back(static_cast<float>(q.y()));
    out.xyz.push_back(static_cast<float>(q.z()));
  }
  return out;
}

}  // namespace mocapdb
