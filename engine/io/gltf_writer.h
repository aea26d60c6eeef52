// glTF 2.0 binary (.glb) writer: a Motion as a skeleton of nodes, a skin and
// one animation, loadable by Blender's glTF importer and three.js's
// GLTFLoader (both make an armature of a skin's joints; neither needs a
// mesh).
//
// What is written: one node per joint, named exactly as the joint, its rest
// offset as the node's translation; a skin over all joints with inverse bind
// matrices of that rest pose; one animation with a LINEAR rotation channel
// on every joint and a translation channel on the root and on every joint
// whose translation moves (position channels). End sites are not written
// (glTF has no such thing; Blender's exporter writes none either).
// Units and axes: glTF is metres, Y up, so translations are scaled by the
// options' metres per unit and the root turned so that the take's up axis
// becomes +Y (a Z-up take as Blender's exporter turns it: +Z -> +Y, -Y ->
// +Z). The file's asset.extras say what was converted.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

struct GltfWriteOptions {
  // Metres per unit of the motion's translations (0.01 for cm); must be > 0.
  double meters_per_unit = 0;
  // World up of the motion: axis 0 = X, 1 = Y, 2 = Z, sign +1 or -1.
  int up_axis = 1, up_sign = 1;
  // How the units were decided ("cm", "canonical body (cm)", ...), for the
  // file's asset.extras.
  std::string units_note;
  // The animation's (and the skin's, which Blender names its armature by)
  // name; "take" when empty.
  std::string name = "take";
  // Empty: frame i is keyed at i / fps s. Else one time per frame, strictly
  // increasing seconds (a key-frame export keys its poses at their real
  // times; importers interpolate between them as the reconstruction does).
  std::vector<double> frame_times_s;
  // Written as strings into asset.extras (take, session, skeleton, ...).
  std::vector<std::pair<std::string, std::string>> extras;
};

// Units and up axis of `motion`: from `mapping` when given (made for the
// motion's take: leg length snapped to a common unit, up from its frames),
// else guessed from the motion (analysis.h). A motion whose units cannot be
// told is written as centimetres (the BVH norm) and the note says so.
GltfWriteOptions GltfOptionsForMotion(const Motion& motion,
                                      const SkeletonMapping* mapping);
// The canonical body (CanonicalSkeleton): centimetres, Y up.
GltfWriteOptions GltfOptionsForCanonicalBody();

// The world rotation the writer applies: the take's up axis to +Y (Z-up as
// Blender's exporter turns it, (x, y, z) -> (x, z, -y); X-up a quarter turn
// about Z; -Y a half turn about X). A point's glTF position is
// meters_per_unit * GltfUpRotation(...) * its position in the take.
Eigen::Matrix3d GltfUpRotation(int up_axis, int up_sign);

// The .glb bytes. A motion without joints or frames, a non-finite or
// out-of-bounds value (NaN rotation, |translation| past kMaxAbsPosition),
// bad frame times or a file past glTF's 4 GiB is kInvalidArgument naming
// the joint and frame.
Result<std::string> WriteGlb(const Motion& motion,
                             const GltfWriteOptions& options);

// WriteGlb into a file (its folder created); I/O errors name the path.
Status WriteGlbFile(const Motion& motion, const std::string& path,
                    const GltfWriteOptions& options);

}  // namespace mocapdb
