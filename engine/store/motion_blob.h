// The compact float32 form in which the library keeps a take's motion.
//
// Layout (little-endian): "MCMB", version (u32), frames (u32), joints (u32),
// translated joints (u32: the root and every joint with position channels);
// per translated joint a flag (u8: 1 animated, 0 constant), then for each
// constant one its translation (3 x f32); then per frame every joint's local
// rotation as a w-first quaternion (4 x f32) followed by the local
// translation (3 x f32, dataset units) of each animated joint, in joint
// order; then XXH64 of everything before it (u64). Constant translations
// (Bandai gives every joint position channels that never move) are stored
// once, which halves such takes.
#pragma once

#include <string>
#include <string_view>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

constexpr char kMotionBlobMagic[4] = {'M', 'C', 'M', 'B'};
constexpr std::uint32_t kMotionBlobVersion = 1;

std::string EncodeMotionBlob(const Motion& motion);

// Rebuilds the motion on `skeleton` (which must be the one it was encoded
// with: joint and translated-joint counts are checked) at `fps`. A blob that
// fails its magic, version, size or checksum is kCorrupt.
Result<Motion> DecodeMotionBlob(std::string_view blob, const Skeleton& skeleton,
                                double fps);

}  // namespace mocapdb
