// `mocapdb inspect`: what a motion file (BVH, FBX, glTF) holds, for people
// (text) and tools (JSON): its format, its clips, and one clip in detail.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"
#include "engine/motion/analysis.h"
#include "engine/motion/motion.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

struct InspectReport {
  std::string path;
  std::uint64_t file_bytes = 0;
  MotionFormat format = MotionFormat::kBvh;
  std::string format_detail;   // "BVH", "FBX 7400 binary", ...
  double meters_per_unit = 0;  // what the file states; 0: nothing
  struct Clip {
    std::string name;  // '' for a BVH
    int frames = 0;
    double fps = 0, duration_s = 0;
  };
  std::vector<Clip> clips;         // file order
  std::string clip;                // the clip described below
  std::vector<std::string> notes;  // clips skipped and why
  Motion motion;
  UpAxis up;
  UnitsGuess units;
  BoundingBox bounds;
  int reference_joint = -1;
  MirrorMap mirror;
  // The skeleton on the canonical body; when it cannot be mapped, why.
  std::optional<SkeletonMapping> mapping;
  std::string mapping_error;
  std::vector<std::string> warnings;
};

// Reads and analyses one file; parse errors carry file:line:column. The
// mapping uses `skeleton_map` (an override) when given; a skeleton that
// cannot be mapped is reported in the report, not as an error.
// `path` may name a clip ("a.fbx#run"); else `clip` chooses one, and an empty
// one the first of the file.
Result<InspectReport> InspectMotionFile(
    const std::string& path, const std::string& clip = "",
    const SkeletonMapOverride* skeleton_map = nullptr,
    const MotionReadOptions& read_options = {});
// The same, for callers from before FBX and glTF.
Result<InspectReport> InspectBvhFile(
    const std::string& path, const SkeletonMapOverride* skeleton_map = nullptr);

std::string FormatInspectText(const InspectReport& report);
std::string FormatInspectJson(const InspectReport& report);  // one object

}  // namespace mocapdb
