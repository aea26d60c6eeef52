// A format-neutral node tree with keyed channels, as the FBX and glTF
// adapters read it, and its sampling into clips of Motions. The adapters
// fill a SceneGraph from their parser (no third-party types here); this code
// picks the skeleton (the node tree above the bones), samples each channel
// at the clip's frame times and applies the value and size bounds.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"

namespace mocapdb {

enum class KeyInterpolation { kLinear, kStep, kCubicSpline };

// One keyed channel. times in seconds, ascending. values: xyz (translation,
// scale) or xyzw (rotation, x-y-z-w as glTF stores it); for kCubicSpline
// three per key: in-tangent, value, out-tangent.
struct KeyTrack {
  KeyInterpolation interpolation = KeyInterpolation::kLinear;
  std::vector<double> times;
  std::vector<Eigen::Vector4d> values;
  bool empty() const { return times.empty(); }
};

struct SceneNode {
  std::string name;
  int parent = -1;  // index into SceneGraph::nodes; parents precede children
  // Rest (bind) local transform: T * R * S.
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d scale = Eigen::Vector3d::Ones();
  bool is_bone = false;  // a skin joint or deformer (animated nodes count too)
  bool is_mesh = false;  // carries geometry only: never a joint by itself
  // false: the parent's scale does not reach this node (FBX eInheritRrs,
  // Maya's segment scale compensation); its translation is still scaled.
  bool inherits_scale = true;
  // >= 0: a helper node of that bone (Assimp's "<bone>_$AssimpFbx$_..."):
  // its transform is folded into the bone's, not a joint of its own.
  int helper_of = -1;
};

struct NodeTracks {
  int node = -1;
  KeyTrack translation, rotation, scale;
};

struct SceneClip {
  std::string name;  // may be empty: the clip is then named by its index
  std::vector<NodeTracks> tracks;
  // > 0: the take's own length from time 0 (an FBX stack's span, which may
  // run past its last key); 0: the keys' span.
  double duration_s = 0;
};

struct SceneGraph {
  std::vector<SceneNode> nodes;
  std::vector<SceneClip> clips;
  // Frames per second the file states (FBX); 0: derive from the keys, else
  // kDefaultSampleFps.
  double fps = 0;
  // Rotation taking the file's axes to Y up (identity when it is Y up).
  Eigen::Quaterniond to_y_up = Eigen::Quaterniond::Identity();
};

constexpr double kDefaultSampleFps = 30.0;
constexpr double kMinClipSeconds = 0.5;
// Sampled frames x joints past which a clip is refused before allocating:
// a few bytes of keys can state a take of years (56 bytes a joint-frame,
// so 2.8 GB at the bound; the longest shared take has 31 x 12k = 0.4M).
constexpr long long kMaxSampledJointFrames = 50'000'000;

// Validates every node and key against value_bounds.h (finite, |position| <=
// kMaxAbsPosition, non-zero quaternions) and the structure (parents precede
// children, tracks name existing nodes, times ascending, value counts).
Status ValidateSceneGraph(const SceneGraph& scene, std::string_view source);

// The joints of the skeleton: every bone and every node above one (pruned
// of meshes, helpers and an identity scene root), parents first. Empty when
// the file has no bones and no animated node.
std::vector<int> SkeletonNodes(const SceneGraph& scene);

// The rate a clip is sampled at: scene.fps when stated; else the median key
// interval when it is a plausible frame rate (12..480 fps), else 30.
double ClipSampleFps(const SceneGraph& scene, const SceneClip& clip);

// Samples every clip onto the skeleton; clips shorter than kMinClipSeconds
// or with one key are skipped with a note in file->notes. An error when no
// clip remains, naming why ("a skeleton of 22 joints and no animation").
Status SampleSceneClips(const SceneGraph& scene, std::string_view source,
                        MotionFile* file);

// Exposed for tests: a track's value at time t (seconds), clamped to its
// ends; rotations normalised, slerped on the near hemisphere. `cursor`
// (optional, start at 0) carries the key found to the next call, which is
// then O(1) when t moves forward by less than a few keys.
Eigen::Vector3d SampleVector(const KeyTrack& track, double t,
                             std::size_t* cursor = nullptr);
Eigen::Quaterniond SampleRotation(const KeyTrack& track, double t,
                                  std::size_t* cursor = nullptr);

}  // namespace mocapdb
