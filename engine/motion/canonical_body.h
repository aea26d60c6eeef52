// The canonical humanoid body every skeleton is mapped onto: 22 named parts
// in a fixed order (the model's feature layout indexes them), a tree, and a
// rest pose. Pure value code on Eigen, no I/O.
//
// Rest pose: T-pose, Y-up, facing +Z, the body's left side at +X; part
// origins in metres with the pelvis at the origin and the ground at
// y = -1.0 m (an adult of about 1.75 m). Leg length (thigh -> shin -> foot
// -> ground) is kCanonicalLegLengthM = 0.93 m.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

namespace mocapdb {

// Bumped whenever a part, its order or the rest pose changes: models record
// which canonical body their features were built on.
inline constexpr int kCanonicalBodyVersion = 1;

enum class BodyPart : std::uint8_t {
  kPelvis,
  kSpineLower,
  kSpineMid,
  kSpineUpper,
  kNeck,
  kHead,
  kClavicleL,
  kUpperArmL,
  kForearmL,
  kHandL,
  kClavicleR,
  kUpperArmR,
  kForearmR,
  kHandR,
  kThighL,
  kShinL,
  kFootL,
  kToeL,
  kThighR,
  kShinR,
  kFootR,
  kToeR,
};
inline constexpr int kNumBodyParts = 22;

constexpr int PartIndex(BodyPart p) { return static_cast<int>(p); }
constexpr BodyPart PartAt(int index) { return static_cast<BodyPart>(index); }

// Every part in canonical order.
const std::array<BodyPart, kNumBodyParts>& AllBodyParts();

// "pelvis", "spine_lower", ..., "toe_r" (the names the override files use).
std::string_view BodyPartName(BodyPart part);
// The part with exactly this name (case-sensitive), if any.
std::optional<BodyPart> ParseBodyPart(std::string_view name);

// Parent in the canonical tree: pelvis is the root (nullopt); the spine
// chain runs pelvis -> spine_lower -> spine_mid -> spine_upper -> neck ->
// head; clavicles hang from spine_upper, thighs from the pelvis.
std::optional<BodyPart> BodyPartParent(BodyPart part);

// The part's only child along its limb or the spine (nullopt for head,
// hands, toes; spine_upper continues to the neck).
std::optional<BodyPart> BodyPartChainChild(BodyPart part);

enum class BodySide : std::uint8_t { kCentre, kLeft, kRight };
BodySide BodyPartSide(BodyPart part);

// The same part on the other side (centre parts map to themselves).
BodyPart MirrorPart(BodyPart part);

// Rest-pose origin of the part, metres (see the file comment).
Eigen::Vector3d CanonicalRestPosition(BodyPart part);

inline constexpr double kCanonicalLegLengthM = 0.93;
inline constexpr double kCanonicalGroundY = -1.0;  // metres, rest pose

// Parts a mapping may fill by interpolation when the skeleton has no joint
// for them, because they have mapped neighbours on both sides in the tree:
// spine_lower (between pelvis and spine_upper), spine_mid, neck, clavicles.
// Every other part needs a joint (or, for hand/head/toe, an end site).
bool MayBeInterpolated(BodyPart part);

// Where `part` sits between two other parts in the rest pose: the fraction
// t of the way from `from` to `to` (projection onto the segment), so an
// interpolated part is (1 - t) * p(from) + t * p(to).
double RestFractionBetween(BodyPart part, BodyPart from, BodyPart to);

}  // namespace mocapdb
