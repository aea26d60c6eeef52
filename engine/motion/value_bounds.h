// Bounds on the values a motion file may hold, shared by every reader (BVH,
// FBX, glTF). Past them a file is refused with its position and the reason:
// no capture or export produces such values, and accepting them would feed
// infinities and NaNs to forward kinematics, the model and the indexes.
#pragma once

namespace mocapdb {

// |angle| of one Euler channel, degrees: 1e5 degrees is ~278 turns, far past
// any unwrapped rotation an exporter writes (they stay within a few turns).
constexpr double kMaxAbsAngleDeg = 1e5;
// |coordinate| of a position channel or offset, in the file's units: 1e7 is
// 100 km in centimetres or 10,000 km in metres, past any capture volume.
constexpr double kMaxAbsPosition = 1e7;

}  // namespace mocapdb
