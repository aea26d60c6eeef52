// Mapping any BVH skeleton onto the canonical body (canonical_body.h):
// which joint (or end site) stands for each of the 22 parts.
//
// Names first: each joint name is normalised (namespaces such as
// "mixamorig:", "Armature|", a prefix every joint shares such as "Bip01 " or
// "Skeleton1_", camelCase, side tokens Left/Right, glued L/R, _L/_R, .L/.R,
// l_/r_, left_/right_) and scored against a vocabulary per part. Topology
// and geometry come second, as tie-breakers and as the fallback when names
// say nothing: the hips are where two leg chains and a spine chain leave;
// arms and legs are told apart by where their chains end (feet lowest);
// left and right come from the side of the body in a standing pose after
// forward kinematics, relative to the facing direction from the feet.
//
// Parts that may be interpolated (a blend of their two mapped neighbours):
// spine_lower, spine_mid, neck, clavicle_l/r. Required (a joint, or an end
// site for hand, head and toe): everything else. A skeleton missing a
// required part is an error naming the parts; low-confidence decisions are
// warnings, never silent.
//
// Cost: one call walks the hierarchy a few times and, when a Motion is
// given, runs forward kinematics on 16 sampled frames twice (pose, up
// axis): 50-250 us for 22-68 joints (Release, one core); it is done per
// skeleton, not per frame, so a library can map each distinct hierarchy
// once.
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <utility>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/canonical_body.h"
#include "engine/motion/motion.h"

namespace mocapdb {

// Point indices: 0..num_joints-1 are joints; num_joints + i is end_sites[i].
struct PartSource {
  int joint = -1;  // source point; -1: unmapped
  int blend_joint =
      -1;  // >= 0: the part sits at (1-blend)*p(joint) + blend*p(blend_joint)
  double blend = 0;
  // "name", "topology", "geometry", "override", "interpolated".
  std::string method;
  double confidence = 0;  // 0..1, this part's term in the overall confidence
};

struct SkeletonMapping {
  std::array<PartSource, kNumBodyParts> parts;
  // 0..1. Mean over the 22 parts of their confidence (override or an
  // unambiguous name 1.0; a name read through a known trap 0.95;
  // interpolated 0.85; topology 0.8; an end site standing in for a joint
  // 0.75; geometry 0.7), times 0.8 for each failed consistency check (names
  // against geometry on sides, left/right limb lengths, feet below the
  // hips) and for each problem an override had to make up for, times 0.9
  // when no standing pose was available for geometry.
  double confidence = 0;
  // Best guess: "bandai", "cmu", "lafan1", "pfnn", "mixamo", "smpl",
  // "unreal", "humanik", "max", "rokoko", "optitrack", "xsens", "accad",
  // "sfu", "totalcapture", "mocapdb" (the synth default), or "unknown".
  std::string convention = "unknown";
  // Parts with no source (only with MapOptions::allow_partial), each with
  // why, e.g. "foot_l (the leg 'UpperLeg.L' ends at the shin)".
  std::vector<std::string> missing;
  std::vector<std::string>
      skipped;  // source joints not used, each "name (reason)"
  std::vector<std::string> warnings;
  int up_axis = 1, up_sign = 1;  // world up of the source (frames when given)
  double leg_length = 0;  // source units, thigh->shin->foot->ground, standing
  double units_to_m = 0;  // best guess from leg length; 0 = unknown
  int num_joints = 0;  // of the skeleton mapped: points >= this are end sites

  // Every part has a source.
  bool complete() const;
  Eigen::Vector3d up() const {
    return Eigen::Vector3d::Unit(up_axis) * static_cast<double>(up_sign);
  }
};

// A user's part -> joint assignment, from --skeleton-map FILE.json.
struct SkeletonMapOverride {
  std::string source;  // the file it came from, for messages
  std::vector<std::pair<BodyPart, std::string>> parts;  // joint names
  bool empty() const { return parts.empty(); }
};

// Reads {"pelvis": "Hips", "hand_l": "LeftWrist", ...}. Strict: a part
// name that is not one of the 22, a value that is not a string, a part
// given twice or malformed JSON is an error naming the file and the key.
// Joint names are checked against a skeleton by MapSkeleton.
Result<SkeletonMapOverride> ReadSkeletonMapFile(const std::string& path);
// The same from JSON text; `source` prefixes messages.
Result<SkeletonMapOverride> ParseSkeletonMap(const std::string& json_text,
                                             const std::string& source);

struct MapOptions {
  // Wins over everything it names; the rest is mapped as usual. A joint it
  // names that the skeleton lacks is an error naming the file and joint.
  SkeletonMapOverride override_map;
  // Frames to take geometry from (sides, up axis, leg length) when the rest
  // pose is not a standing pose (Bandai's and LAFAN1's offsets all point
  // along local X); must be a motion on the skeleton being mapped. Also
  // gives the world up axis of the take.
  const Motion* motion = nullptr;
  // Return what maps when parts are missing (a game rig whose legs end at
  // the shin) instead of an error: complete() is false, `missing` names the
  // rest and each missing part counts 0 in the confidence. Such a mapping
  // cannot be encoded (the features need every part); `inspect` shows it.
  // A skeleton that is not a humanoid (a quadruped) is an error either way.
  bool allow_partial = false;
};

Result<SkeletonMapping> MapSkeleton(const Skeleton& skeleton,
                                    const MapOptions& options = {});
// Maps motion.skeleton with the motion's frames for geometry.
Result<SkeletonMapping> MapSkeleton(const Motion& motion,
                                    MapOptions options = {});

// Display name of a point: the joint's name, or "Parent (end site)".
std::string PointName(const Skeleton& skeleton, int point);

// World positions of the 22 parts from one frame's points (J joints then E
// end sites, as ForwardKinematicsFrameWithEndSites gives them). Unmapped
// parts are left at zero.
std::array<Eigen::Vector3d, kNumBodyParts> PartPositions(
    const SkeletonMapping& mapping, const Eigen::Vector3d* points);

// All frames: [frame][part], in the take's units and world.
std::vector<std::array<Eigen::Vector3d, kNumBodyParts>> ComputePartPositions(
    const Motion& motion, const SkeletonMapping& mapping);

}  // namespace mocapdb
