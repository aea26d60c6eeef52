// The skeleton conventions `mocapdb synth --skeleton NAME` writes, and the
// transfer of a synth take from the default skeleton onto one of them
// (internal to synth.cc and its tests).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/canonical_body.h"
#include "engine/motion/motion.h"

namespace mocapdb::synth_skeletons {

struct ConventionInfo {
  std::string name;
  std::string description;  // one line: what is reproduced
};

// Every convention other than "default", in a fixed order.
const std::vector<ConventionInfo>& Conventions();

// The convention's rest skeleton (names, hierarchy, offsets in its units
// and axes, channel layout and Euler orders, end sites).
Result<Skeleton> ConventionSkeleton(const std::string& name);

// The canonical part each joint of the convention stands for (-1: none, a
// joint the mapper should skip). Indexed like ConventionSkeleton's joints.
Result<std::vector<int>> ConventionParts(const std::string& name);

// The default-skeleton take `motion` (SynthSkeleton(): its 22 joints are
// the 22 canonical parts, in order) on the convention: the same world
// motion of the parts, up to the convention's proportions (scaled by leg
// length), units, up axis, rest pose and local joint axes; its soles on the
// ground where the default's stand. Bones point as the default's; joints
// that carry no part keep their rest pose under their parent; the pelvis
// and the chest turn by frames of their landmarks (as retarget.h's).
Result<Motion> Retarget(const Motion& motion, const std::string& name);

}  // namespace mocapdb::synth_skeletons
