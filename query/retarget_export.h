// Retargeting for the CLI and the server: where the motion and the
// character come from (a library take, a motion file, uploaded bytes) and
// a take range retargeted onto a character (engine/motion/retarget.h).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/motion/retarget.h"
#include "engine/store/library.h"
#include "query/browse.h"

namespace mocapdb {

// A motion and where it came from.
struct MotionRef {
  Motion motion;
  std::string name;          // the take's "session/name", or the file (#clip)
  std::int64_t take_id = 0;  // 0: not a library take
};

// `ref` is a motion file (FILE, or FILE#CLIP for FBX/glTF) when such a
// file exists; else a take of `lib` (id, session/name or name) when a
// library is given. Neither is an error naming both.
Result<MotionRef> LoadMotionRef(const Library* lib, const std::string& ref);

// The same for a command line's --onto: a file, else a take of the library
// at `db_path` (opened read-only only when needed).
Result<MotionRef> LoadCharacter(const std::string& db_path,
                                const std::string& ref);

// A character from bytes (an upload): a BVH (a hierarchy alone is enough;
// its MOTION section may be left out), or FBX/glTF through the motion file
// readers. Errors name `source_name`.
Result<Motion> CharacterFromBytes(std::string_view bytes,
                                  std::string_view source_name);

// Seconds [start_s, end_s) of `motion` (end_s <= 0: to its end) on the
// character's skeleton. `mapping` is the motion's own when known (a library
// take's stored mapping), else the motion is mapped here. Errors say which
// side (source or target) did not map and which parts it misses.
struct RetargetRangeOptions {
  double start_s = 0, end_s = 0;
  const SkeletonMapping* mapping = nullptr;
  RetargetOptions retarget;
};
Result<Motion> RetargetRange(const Motion& motion, const RetargetRig& onto,
                             const RetargetRangeOptions& options,
                             RetargetReport* report = nullptr);

// A take's key-frame summary moved onto a character (`browse --onto`): the
// truth retargeted (by the take's `mapping`), then the key poses and the
// reconstruction taken from it again; times, frames and codes unchanged.
Status MoveSummaryOnto(const SkeletonMapping& mapping, const RetargetRig& onto,
                       TakeSummary* s);

}  // namespace mocapdb
