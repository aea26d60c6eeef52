// `mocapdb inspect`: what a BVH file holds, for people (text) and tools (JSON).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/analysis.h"
#include "engine/motion/motion.h"
#include "engine/motion/motion_ops.h"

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
  std::vector<std::string> warnings;
};

// Reads and analyses one file; parse errors carry file:line:column.
Result<InspectReport> InspectBvhFile(const std::string& path);

std::string FormatInspectText(const InspectReport& report);
std::string FormatInspectJson(const InspectReport& report);  // one object

}  // namespace mocapdb
