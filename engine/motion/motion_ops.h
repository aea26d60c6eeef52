// Operations on whole motions: resampling, trimming, world transforms,
// canonicalisation of windows, and left/right mirroring.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

// Resamples to target_fps: output frame i lies at i / target_fps seconds; the
// last output frame is the last one at or before the source's final frame.
// Rotations are SLERPed and translations lerped between the two neighbouring
// source frames; where an output time coincides with a source frame (within
// 1e-9 frames) that frame is copied exactly.
Result<Motion> Resample(const Motion& motion, double target_fps);

// The motion through key poses, as animation tools interpolate key-frames:
// output frame key_frames[i] is key pose i (frame i of key_poses) exactly;
// between two keys every joint's local rotation is SLERPed and every local
// translation lerped, linearly in frames. key_frames (at `fps`) must start
// at 0 and increase strictly; the output has key_frames.back() + 1 frames.
Result<Motion> InterpolateKeyPoses(const Motion& key_poses,
                                   const std::vector<int>& key_frames,
                                   double fps);

// Frames [begin, end) as a new Motion.
Result<Motion> TrimFrames(const Motion& motion, int begin, int end);

// Seconds [begin_s, end_s): frames round(begin_s*fps) to round(end_s*fps),
// end exclusive; the range must lie within [0, num_frames / fps].
Result<Motion> TrimSeconds(const Motion& motion, double begin_s, double end_s);

// Applies a rigid world transform x -> rotation * x + translation to the whole
// motion (through the root joint).
Motion TransformWorld(const Motion& motion, const Eigen::Quaterniond& rotation,
                      const Eigen::Vector3d& translation);

// What canonicalisation removed: the reference joint's heading (radians about
// up) and ground-plane position (dataset units) at the first frame.
struct CanonicalFrame {
  double heading_rad = 0;
  Eigen::Vector3d ground_position = Eigen::Vector3d::Zero();
};

// Makes a window heading- and translation-invariant: moves the world so that
// at frame 0 the reference joint stands at the origin of the ground plane
// (its height is kept) with zero heading about `up` (unit vector).
Motion Canonicalize(const Motion& window, const Eigen::Vector3d& up,
                    int reference_joint, CanonicalFrame* removed = nullptr);

// Left/right joint pairs by name: Left/Right anywhere, _L/_R .L/.R -L/-R
// suffixes, or an L/R (l/r) prefix. partner[j] == j for
// centre joints; pairs whose parents are not partners are dropped.
std::vector<int> FindMirrorPartners(const Skeleton& skeleton);

// How to mirror a skeleton's motion. The world is reflected through the plane
// normal to world_axis (a horizontal axis); each joint j of the mirrored take
// is joint partner[j] of the original, reflected. Because left and right
// local frames need not be reflections of each other (Maya-style "behaviour"
// rigs negate the bone axis on one side), each joint has its own reflection
// S_j = -P_j, P_j a proper rotation (identity or 180 deg about one axis),
// chosen so that S_j maps its children's rest offsets onto the partner's.
// Mirrored local rotation: L'_j = P_parent * L_partner * P_j.
struct MirrorMap {
  std::vector<int> partner;
  std::vector<int> end_site_partner;
  // -1: P_j = identity (S_j = -I); 0/1/2: P_j = 180 deg about X/Y/Z.
  std::vector<int> flip_axis;
  int world_axis = 0;  // normal of the world mirror plane
  int num_pairs = 0;
};

// Builds the map for a take: partners by name, world_axis horizontal w.r.t.
// `up_axis` (0/1/2), per-joint reflections from the rest offsets; where the
// offsets allow several (a bone along one axis leaves its twist open), the
// one whose mirrored rotations best match the other side's is taken.
MirrorMap BuildMirrorMap(const Motion& motion, int up_axis);

// S v = -P v for the joint reflection with this flip_axis (see MirrorMap).
Eigen::Vector3d ApplyMirrorReflection(int flip_axis, const Eigen::Vector3d& v);

// Reflects the motion and swaps left and right. Only sign changes, so
// Mirror(Mirror(m)) == m exactly, except that a quaternion may come back
// negated (the same rotation: P * P = -1 for a half turn). Joints without
// position channels keep their own offset.
Motion Mirror(const Motion& motion, const MirrorMap& map);

}  // namespace mocapdb
