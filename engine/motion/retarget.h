// Retargeting: a take's motion on another skeleton (any that maps onto the
// canonical body), through the canonical body part by part.
//
// Each skeleton is first posed in the canonical T-pose (Y-up, facing +Z,
// arms out along X): every joint that carries a part turns, from its rest
// pose, so that its bone points at its next mapped part as the canonical
// rest pose does (the pelvis and the chest take the frame of their spine
// and left-right axis; a foot also takes the plane of its knee, ankle and
// toe, from the rest or, where the rest lines them up as bone-local rigs
// do, from the motion's frames). A part's motion is its world rotation relative
// to that T-pose: Q_p(t) = G_source(t) * T_source^-1, and the target joint for
// p gets Q_p(t) * T_target, so A-pose, T-pose, bone-along-X and Z-up rigs
// all meet in one pose. Where the two skeletons split a chain differently
// (two spine joints against three) the bone is swung onto the source's
// direction to the same part. Joints that carry no part (fingers, twist
// and helper bones, roots above the hips) keep their rest rotation.
//
// The hips' centre moves as the source's, scaled by the ratio of the leg
// bones (thigh + shin); with `plant_feet`, ankles in contact (the source's
// contacts) are pulled by two-bone IK onto the source's ankles scaled the
// same way, so a target with other leg proportions slides no more than the
// source; `match_ground` lifts the body by the difference in ankle height
// above the sole, so soles stand where the source's stand.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/canonical_body.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

// A skeleton prepared to give or receive motion.
struct RetargetRig {
  Skeleton skeleton;
  SkeletonMapping mapping;
  // Turns the skeleton's world axes into the canonical Y-up axes; when the
  // rest pose stands (head above the pelvis) it also turns the rest pose's
  // facing, snapped to a world axis, to +Z (a Z-up rig facing +Y and one
  // facing -Y then both walk forwards).
  Eigen::Quaterniond to_canonical = Eigen::Quaterniond::Identity();
  // Per part: the joint whose rotation stands for it (-1: none, the part is
  // interpolated or an end site), and the part its bone aims at (-1: none;
  // the pelvis and the chest aim at several).
  std::array<int, kNumBodyParts> carrier{};
  std::array<int, kNumBodyParts> aim{};
  // Per part with an aim: the vector from its carrier to the aimed part's
  // point in the carrier's own frame (the rest pose), skeleton units; for
  // the toes, to their tip (the first point below them), which the T-pose
  // levels forwards.
  std::array<Eigen::Vector3d, kNumBodyParts> aim_offset{};
  // The joint that moves the body: the pelvis when it has position channels
  // (a root above it then stays at rest), else the root.
  int mover = 0;
  // Per joint: the part it carries (-1: none) and its world rotation in the
  // canonical T-pose, canonical axes.
  std::vector<int> part_of_joint;
  // Per joint that carries no part but lies on the way to one (CMU's
  // LHipJoint, a spine helper): the first part below it, the part of the
  // nearest carrier above it (-1: none), and the rest vector from the joint
  // to that part's point, its own frame. Such a joint turns so that the
  // part lies where the source's lies, seen from the carrier's part.
  std::vector<int> path_aim, path_anchor;
  std::vector<Eigen::Vector3d> path_offset;
  // The 22 part positions in the T-pose, canonical axes, skeleton units,
  // the root at the origin.
  std::array<Eigen::Vector3d, kNumBodyParts> tpose_parts{};
  std::vector<Eigen::Quaterniond> tpose_world;
  // Thigh + shin bone lengths (mean of both sides), skeleton units.
  double leg_units = 0;
  // Per foot (left, right): the foot part's point (the ankle), then the
  // points its sole may be (toe, joints and end sites below the foot): the
  // lowest of them, frame by frame.
  std::array<std::vector<int>, 2> sole;
  // Joints that carry no part and keep their rest rotation, by name.
  std::vector<std::string> kept_at_rest;
};

// Prepares `skeleton` with `mapping` (made for it; complete). An incomplete
// mapping is an error naming the missing parts.
Result<RetargetRig> MakeRetargetRig(const Skeleton& skeleton,
                                    const SkeletonMapping& mapping);
// Maps motion.skeleton (its frames give the geometry: sides, up axis) and
// prepares it; `what` ("target", "source") prefixes errors.
Result<RetargetRig> MakeRetargetRig(const Motion& motion,
                                    const std::string& what,
                                    const MapOptions& options = {});

struct RetargetOptions {
  bool plant_feet = true;
  bool match_ground = true;
};

// Foot contact figures over the take, per foot averaged; lengths in leg
// lengths (of the skeleton they are measured on), so source and output are
// comparable.
struct FootFigures {
  double slide = 0;   // horizontal ankle travel in contact, leg lengths / s
  double height = 0;  // mean ankle height above the ground in contact, leg
                      // lengths, minus the skeleton's ankle height
};
struct RetargetReport {
  int contact_frames = 0;  // frames with a foot in contact (either foot)
  FootFigures source, output;
  double scale = 1;  // target units per source unit (leg bones' ratio)
  std::vector<std::string> kept_at_rest;  // target joints at rest
};

// `source` (on source.skeleton, prepared as `from`) on the target skeleton
// `onto`: its names, hierarchy, rest offsets and channels; the source's
// frame count and rate.
Result<Motion> Retarget(const Motion& source, const RetargetRig& from,
                        const RetargetRig& onto,
                        const RetargetOptions& options = {},
                        RetargetReport* report = nullptr);

// The foot figures of any motion on a rig, with contacts from `contacts`
// (per foot, [foot][frame]; left then right) or detected on the motion
// itself when empty.
FootFigures MeasureFeet(const Motion& motion, const RetargetRig& rig,
                        const std::array<std::vector<bool>, 2>& contacts);

// Per foot contacts of a motion on its rig (DetectContacts on the ankles,
// in leg lengths).
std::array<std::vector<bool>, 2> FootContacts(const Motion& motion,
                                              const RetargetRig& rig);

// Mean distance between the world positions of the 22 parts of two
// motions on the rig's skeleton (frames paired in order; the shorter count),
// in leg lengths (thigh + shin) of the rig. What the retarget tests and
// benchmark measure.
double MeanPartDistance(const Motion& a, const Motion& b,
                        const RetargetRig& rig);

}  // namespace mocapdb
