// Model input features (version 3): what the key-framing network sees of a
// window, on the canonical body, whatever the take's skeleton. Torch-free,
// so ingest, search and eval share it.
//
// A take is first mapped onto the canonical body (skeleton_map.h) and turned
// into a BodyTrack: the 22 part positions per frame, rotated so that the
// take's up axis is +Y and scaled to leg lengths (the thigh and shin bones'
// length, times the canonical leg's 0.93 / 0.85 for the ankle). Version 3
// (against 2): that scale, and the head along the skeleton's neck bone
// (CanonicaliseParts). Per frame f of a window, D = 4 + 3 * 21
// floats:
//  [0]     pelvis height above the ground plane y = 0, leg lengths;
//  [1, 2]  pelvis ground position (x, z) relative to the window's first
//          frame, in that frame's heading frame, leg lengths;
//  [3]     heading relative to the window's first frame, radians (about +Y,
//          unwrapped);
//  [4..]   for each part but the pelvis, in canonical order, the unit
//          direction from its parent part to it, in the frame's own heading
//          frame (Y-up, facing +Z, the body's left at +X).
// The heading is the facing direction of the hips and shoulders (their
// left-minus-right axis, crossed with up). A window starts at the origin
// facing +Z whatever the take's place in the world, and its part positions
// follow from its rows alone (PositionsFromFeatures), so key-frames carry
// the trajectory and interpolating them cannot drift. (Measured on bandai1:
// per-frame velocities integrated instead put the uniform key-frame
// reference at 8.7 cm world MPJPE against 1.2 cm for the pose alone.)
// Twist about a bone is not represented.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/canonical_body.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

inline constexpr int kFeatureVersion = 3;
inline constexpr int kNumBones = kNumBodyParts - 1;  // part p > 0: parent -> p
inline constexpr int kFeatureHeight = 0;
inline constexpr int kFeatureGround = 1;  // 2 floats: x, z
inline constexpr int kFeatureHeading = 3;
inline constexpr int kFeatureBones = 4;  // 3 floats per bone
inline constexpr int kFeatureDim = kFeatureBones + 3 * kNumBones;  // 67

// Bone b (0..20) ends at part b + 1 and starts at its parent.
inline int BoneChildPart(int bone) { return bone + 1; }
int BoneParentPart(int bone);

// What windows a model works on. A model reads windows of any length from
// min_frames() to frames(); the library and queries use a few fixed lengths
// (ClassFrames), so that windows of one length are compared with each other.
struct WindowSpec {
  double fps = 30;             // model frame rate F
  double window_s = 4;         // longest window W
  double keyframes_per_s = 4;  // kf/s
  double min_window_s = 0.5;   // shortest window
  int frames() const;          // T = round(W * F)
  int keyframes() const;       // KF = round(W * kf/s), at least 2
  int min_frames() const;      // round(min_window_s * F), at least 3
  // Key-frames of a window of n frames: round(n / F * kf/s), clamped to
  // [2, keyframes()] and below n.
  int KeyframesFor(int frames) const;
  // Window lengths the library stores, longest first: T, T/2, T/4, ... down
  // to min_frames() (4, 2, 1 and 0.5 s by default).
  std::vector<int> ClassFrames() const;
  // The longest class that fits in a clip of n frames; 0 when none does.
  int ClassFor(int clip_frames) const;
};

// Where parts sit is partly a convention of each skeleton: the pelvis joint
// above or at the hips, the neck and the clavicles' origins anywhere along
// their segment, the head joint at the skull's base or further up (measured
// on the same synth motion on 13 conventions: up to 29 degrees between
// their bone directions, the limbs within 0.4). So the pelvis is put at the
// middle of the thighs, the spine and clavicles on the lines from there to
// the shoulders and on to the upper arms, the neck on the spine's line, and
// the head along the skeleton's own neck -> head bone, at the canonical
// rest pose's fractions, in every track and in the rest pose the bone
// lengths come from. `parts`: one frame, in place.
void CanonicaliseParts(Eigen::Vector3d* parts);

// The canonical rest pose (CanonicalRestPosition, metres), canonicalised
// like every track.
const std::array<Eigen::Vector3d, kNumBodyParts>& CanonicalisedRestParts();

// A take on the canonical body: [frame][part] positions, canonical axes (the
// take's up axis turned to +Y), in leg lengths, canonicalised. units_per_leg
// converts back to the take's own units (cm for Bandai) for reporting.
struct BodyTrack {
  double fps = 30;
  int num_frames = 0;
  std::vector<Eigen::Vector3d> parts;  // [frame * kNumBodyParts + part]
  double units_per_leg = 1;
  // Centimetres per leg length: from the mapping's units guess, else the
  // canonical body's 93 cm leg (unknown units are reported as if adult).
  double cm_per_leg = 93;
  const Eigen::Vector3d& at(int frame, int part) const {
    return parts[static_cast<std::size_t>(frame) * kNumBodyParts + part];
  }
};

// `motion` on the canonical body by `mapping` (which must be complete and
// made for motion.skeleton). The motion's frame rate is kept.
Result<BodyTrack> MakeBodyTrack(const Motion& motion,
                                const SkeletonMapping& mapping);

// A take's per-frame features, computed once; windows are cut from it
// (ExtractWindow fills in the trajectory relative to the window's start).
struct PreparedTake {
  int num_frames = 0;
  double fps = 30;
  // [frame][kFeatureDim]: height and bone directions; the trajectory
  // channels hold the frame's world ground position and heading.
  std::vector<float> rows;
  std::vector<double> heading;  // radians about +Y, unwrapped
  // Mean length of each bone over the take, leg lengths: rebuilds the
  // take's own proportions from directions.
  std::array<double, kNumBones> bone_lengths{};
  BodyTrack track;  // the positions the rows were made from
  const float* row(int frame) const {
    return rows.data() + static_cast<std::size_t>(frame) * kFeatureDim;
  }
};

PreparedTake PrepareTake(const BodyTrack& track);

// A take as a model reads it: resampled to `fps`, mapped onto the canonical
// body (by `mapping`, made for motion.skeleton; or, when null, by
// MapSkeleton with `options`), prepared. An unmappable skeleton is an error
// that names the missing parts.
Result<PreparedTake> PrepareMotion(const Motion& motion, double fps,
                                   const SkeletonMapping* mapping = nullptr,
                                   const MapOptions& options = {});

// The window of frames [start, start + num_frames) into out (num_frames *
// kFeatureDim floats), its trajectory relative to frame `start`.
void ExtractWindow(const PreparedTake& take, int start, int num_frames,
                   float* out);

// Start frames of the windows of `window_frames` frames of a take: every
// `stride` frames, plus a last window flush with the take's end when the
// stride does not land there. Empty when the take is shorter than the
// window.
std::vector<int> WindowStarts(int take_frames, int window_frames, int stride);

// The 22 part positions of each frame rebuilt from a window's rows: the
// pelvis at its ground position and height, each bone `bone_lengths` long
// along its direction turned by the frame's heading. out: num_frames *
// kNumBodyParts, leg lengths, in the window's frame (what WindowTruth gives
// for the true positions).
void PositionsFromFeatures(const float* rows, int num_frames, double fps,
                           const std::array<double, kNumBones>& bone_lengths,
                           Eigen::Vector3d* out);

// The take's true part positions of frames [start, start + n) in the
// window's frame: the first frame's heading turned to 0 and its pelvis
// moved above the origin.
std::vector<Eigen::Vector3d> WindowTruth(const PreparedTake& take, int start,
                                         int num_frames);

// Pose relative to the pelvis, each frame in its own heading frame: from
// feature rows (directions times bone_lengths, no trajectory), and the
// take's true one. out / result: num_frames * kNumBodyParts, leg lengths.
void PoseFromFeatures(const float* rows, int num_frames,
                      const std::array<double, kNumBones>& bone_lengths,
                      Eigen::Vector3d* out);
std::vector<Eigen::Vector3d> PoseTruth(const PreparedTake& take, int start,
                                       int num_frames);

// Left/right mirror image of a window's rows, in place: sides swapped, every
// direction's and the ground position's x negated, the heading negated.
void MirrorFeatureRows(float* rows, int num_frames);
// The same for a whole prepared take: its rows and its heading track (which
// ExtractWindow turns the trajectory by), and its bone lengths swapped. The
// positions in `track` are left as they were.
void MirrorPreparedTake(PreparedTake* take);

// Canonical bone lengths (the rest pose's), leg lengths.
const std::array<double, kNumBones>& CanonicalBoneLengths();

// Per-channel statistics for normalisation; std is floored (kStdFloor) so
// that nearly constant channels (a spine that stays upright) do not blow
// up small differences.
inline constexpr float kStdFloor = 0.05f;
struct FeatureStats {
  std::vector<float> mean, std;
};
FeatureStats ComputeFeatureStats(const float* rows, std::int64_t num_rows,
                                 int dim);

}  // namespace mocapdb
