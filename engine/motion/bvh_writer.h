// BVH writer: a Motion back to BVH text.
#pragma once

#include <optional>
#include <string>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

struct BvhWriteOptions {
  // Digits after the decimal point (trailing zeros are trimmed).
  int angle_decimals = 6;     // degrees
  int position_decimals = 6;  // dataset units
  // When set, every joint's rotation channels are written in this order
  // (all three axes); otherwise each joint keeps its own channel layout.
  std::optional<EulerOrder> euler_order;
};

// Joints whose translation varies but that have no position channel for it
// (e.g. a root moved by canonicalisation) gain X/Y/Z position channels, so
// nothing is lost.
std::string WriteBvh(const Motion& motion, const BvhWriteOptions& options = {});

Status WriteBvhFile(const Motion& motion, const std::string& path,
                    const BvhWriteOptions& options = {});

}  // namespace mocapdb
