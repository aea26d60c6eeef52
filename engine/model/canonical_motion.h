// A take retargeted onto the canonical body as a Motion that a BVH file can
// hold (`--canonical` exports): the 22 canonical parts as joints, named as
// in override files (pelvis, spine_lower, ..., toe_r), on the canonical rest
// pose's proportions, Y-up, centimetres.
//
// Rotations come from the positions of the take's BodyTrack: each part's
// world rotation turns its rest bone onto the bone it has in the frame (the
// smallest such turn from its parent's rotation); the pelvis and
// spine_upper, which carry three bones each, take the rotation that fits
// theirs best. Twist about a bone is not recovered (the features have
// none), and hands, head and toes keep their parent's rotation.
#pragma once

#include "engine/base/status.h"
#include "engine/model/features.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

// The canonical body as a BVH skeleton: rest offsets in cm from
// CanonicalRestPosition (canonicalised: the spine straight from the hips'
// middle to the shoulders' middle); the pelvis with position and rotation
// channels, every other part with rotations, ZXY; end sites above the head,
// past the hands and in front of the toes.
Skeleton CanonicalSkeleton();

// `track` on CanonicalSkeleton(): the pelvis at the track's pelvis (leg
// lengths turned into the canonical leg's cm), every bone along the track's
// bone. Same frame count and rate as the track.
Motion CanonicalMotionFromTrack(const BodyTrack& track);

// `motion` (mapped by `mapping`, made for its skeleton) on the canonical
// body. An incomplete mapping is an error.
Result<Motion> CanonicalMotion(const Motion& motion,
                               const SkeletonMapping& mapping);

}  // namespace mocapdb
