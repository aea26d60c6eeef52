// `mocapdb inspect`: what a BVH file holds, for people (text) and tools (JSON).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/analysis.h"
#include "engine/motion/motion.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

struct InspectReport {
  std::string path;
  std::uint64_t file_bytes = 0;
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
Result<InspectReport> InspectBvhFile(
    const std::string& path, const SkeletonMapOverride* skeleton_map = nullptr);

std::string FormatInspectText(const InspectReport& report);
std::string FormatInspectJson(const InspectReport& report);  // one object

}  // namespace mocapdb
