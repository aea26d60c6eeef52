// Model input features: what the key-framing network sees of a window.
// Torch-free, so ingest, search and eval share it.
//
// Per frame, D = 6 * J + 3 floats:
//  - the 6D rotation (first two matrix columns) of every joint's local
//    rotation, joints in skeleton order; the root's is relative to the
//    window's canonical frame;
//  - the reference joint's position (dataset units) in the canonical frame:
//    the world moved so that at the window's first frame the reference joint
//    is above the origin with zero heading (see Canonicalize).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

// What windows a model works on.
struct WindowSpec {
  double fps = 30;             // model frame rate F
  double window_s = 4;         // window length W
  double keyframes_per_s = 4;  // kf/s
  int frames() const;          // T = round(W * F)
  int keyframes() const;       // KF = round(W * kf/s), at least 2
};

struct FeatureLayout {
  int num_joints = 0;
  int reference_joint = 0;
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();
  int dim() const { return 6 * num_joints + 3; }
  int position_offset() const { return 6 * num_joints; }
};

// Identifies a skeleton's joint names and hierarchy, so a model refuses
// takes whose features would not line up. Format: "J:<count>:<fnv1a64 hex>".
std::string SkeletonSignature(const Skeleton& skeleton);

// A take at the model's frame rate, prepared once so that any window can be
// cut from it in O(T * D) without redoing forward kinematics.
struct PreparedTake {
  int num_frames = 0;
  FeatureLayout layout;
  std::vector<float> local_6d;                      // [frame][joint][6]
  std::vector<Eigen::Quaterniond> root_rotation;    // world rotation of joint 0
  std::vector<Eigen::Vector3d> reference_position;  // world
  std::vector<double> reference_heading;            // radians about up
};

// `motion` must already be at the model's frame rate.
PreparedTake PrepareTake(const Motion& motion, const FeatureLayout& layout);

// Writes the canonicalised features of frames [start, start + num_frames)
// into out (num_frames * layout.dim() floats, frame-major).
void ExtractWindow(const PreparedTake& take, int start, int num_frames,
                   float* out);

// Start frames of the windows of a take: every `stride` frames, plus a last
// window flush with the take's end when the stride does not land there.
// Empty when the take is shorter than the window.
std::vector<int> WindowStarts(int take_frames, int window_frames, int stride);

// Back from features to a motion on `skeleton` (in the features' frame):
// rotations by Gram–Schmidt from 6D, the reference joint placed at the
// feature position, the root at `root_translation` (dataset units) when it
// is not the reference, other joints at their rest offsets.
Motion MotionFromFeatures(
    const Skeleton& skeleton, const FeatureLayout& layout, double fps,
    const float* features, int num_frames,
    const Eigen::Vector3d& root_translation = Eigen::Vector3d::Zero());

// Per-channel statistics for normalisation (std floored so that constant
// channels stay finite).
struct FeatureStats {
  std::vector<float> mean, std;
};
FeatureStats ComputeFeatureStats(const float* windows, std::int64_t num_rows,
                                 int dim);

}  // namespace mocapdb
