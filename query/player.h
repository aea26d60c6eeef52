// What a player needs to draw a take: the points of its skeleton (joints,
// then end sites) with their bones and body sides, and their world
// positions after forward kinematics, turned so that up is +Y. The server's
// motion and key-frame routes, and the offline page of `browse --html`,
// send these to the browser UI.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/canonical_body.h"  // BodySide
#include "engine/motion/motion.h"

namespace mocapdb {

// Left or right by name, for joints that have a mirror partner.
std::vector<BodySide> JointSides(const Skeleton& skeleton);

// A stick figure's bones between points (joint indices, then end sites as
// num_joints() + e). A root that is not the reference joint (Bandai's
// joint_Root on the floor) is a placement marker, not a body part: no bones
// from it.
struct StickBone {
  int from = 0, to = 0;
  BodySide side = BodySide::kCentre;
};
std::vector<StickBone> StickBones(const Skeleton& skeleton,
                                  const std::vector<BodySide>& sides);

struct PlayerSkeleton {
  std::vector<std::string> names;  // per point; end sites "<parent> end"
  std::vector<StickBone> bones;
  int reference = 0;  // the point that carries the body (the hips)
};
PlayerSkeleton MakePlayerSkeleton(const Skeleton& skeleton);

struct PlayerMotion {
  double fps = 0;
  int num_frames = 0, points = 0;
  std::vector<float> xyz;  // [frame][point][3], Y-up, the data's units
};

// Forward kinematics of every frame, end sites included, rotated so that
// `up` (a unit vector in the motion's world) becomes +Y.
PlayerMotion MakePlayerMotion(const Motion& motion, const Eigen::Vector3d& up);

}  // namespace mocapdb
