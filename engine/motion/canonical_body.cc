#include "engine/motion/canonical_body.h"

namespace mocapdb {
namespace {

using P = BodyPart;

struct PartDef {
  std::string_view name;
  int parent;      // index, -1 for the pelvis
  double x, y, z;  // rest origin, metres
};

// Proportions of an adult of about 1.75 m: pelvis 1.0 m above the ground,
// shoulders at 1.43 m, head top near 1.75 m; thigh 0.43 m, shin 0.42 m,
// ankle 0.08 m above the ground, upper arm 0.28 m, forearm 0.26 m.
constexpr PartDef kParts[kNumBodyParts] = {
    {"pelvis", -1, 0, 0, 0},           {"spine_lower", 0, 0, 0.09, 0},
    {"spine_mid", 1, 0, 0.19, 0},      {"spine_upper", 2, 0, 0.30, 0},
    {"neck", 3, 0, 0.46, 0},           {"head", 4, 0, 0.56, 0},
    {"clavicle_l", 3, 0.03, 0.42, 0},  {"upper_arm_l", 6, 0.17, 0.43, 0},
    {"forearm_l", 7, 0.45, 0.43, 0},   {"hand_l", 8, 0.71, 0.43, 0},
    {"clavicle_r", 3, -0.03, 0.42, 0}, {"upper_arm_r", 10, -0.17, 0.43, 0},
    {"forearm_r", 11, -0.45, 0.43, 0}, {"hand_r", 12, -0.71, 0.43, 0},
    {"thigh_l", 0, 0.09, -0.07, 0},    {"shin_l", 14, 0.09, -0.50, 0},
    {"foot_l", 15, 0.09, -0.92, 0},    {"toe_l", 16, 0.09, -0.98, 0.13},
    {"thigh_r", 0, -0.09, -0.07, 0},   {"shin_r", 18, -0.09, -0.50, 0},
    {"foot_r", 19, -0.09, -0.92, 0},   {"toe_r", 20, -0.09, -0.98, 0.13},
};

constexpr std::array<BodyPart, kNumBodyParts> MakeAll() {
  std::array<BodyPart, kNumBodyParts> a{};
  for (int i = 0; i < kNumBodyParts; ++i) a[i] = static_cast<BodyPart>(i);
  return a;
}

}  // namespace

const std::array<BodyPart, kNumBodyParts>& AllBodyParts() {
  static constexpr std::array<BodyPart, kNumBodyParts> kAll = MakeAll();
  return kAll;
}

std::string_view BodyPartName(BodyPart part) {
  return kParts[PartIndex(part)].name;
}

std::optional<BodyPart> ParseBodyPart(std::string_view name) {
  for (int i = 0; i < kNumBodyParts; ++i) {
    if (kParts[i].name == name) return PartAt(i);
  }
  return std::nullopt;
}

std::optional<BodyPart> BodyPartParent(BodyPart part) {
  const int p = kParts[PartIndex(part)].parent;
  if (p < 0) return std::nullopt;
  return PartAt(p);
}

std::optional<BodyPart> BodyPartChainChild(BodyPart part) {
  switch (part) {
    case P::kPelvis:
      return P::kSpineLower;
    case P::kSpineUpper:
      return P::kNeck;
    case P::kHead:
    case P::kHandL:
    case P::kHandR:
    case P::kToeL:
    case P::kToeR:
      return std::nullopt;
    default:
      return PartAt(PartIndex(part) + 1);
  }
}

BodySide BodyPartSide(BodyPart part) {
  const double x = kParts[PartIndex(part)].x;
  return x > 0 ? BodySide::kLeft : x < 0 ? BodySide::kRight : BodySide::kCentre;
}

BodyPart MirrorPart(BodyPart part) {
  const int i = PartIndex(part);
  if (i >= PartIndex(P::kClavicleL) && i <= PartIndex(P::kHandL)) {
    return PartAt(i + 4);
  }
  if (i >= PartIndex(P::kClavicleR) && i <= PartIndex(P::kHandR)) {
    return PartAt(i - 4);
  }
  if (i >= PartIndex(P::kThighL) && i <= PartIndex(P::kToeL)) {
    return PartAt(i + 4);
  }
  if (i >= PartIndex(P::kThighR) && i <= PartIndex(P::kToeR)) {
    return PartAt(i - 4);
  }
  return part;
}

Eigen::Vector3d CanonicalRestPosition(BodyPart part) {
  const PartDef& d = kParts[PartIndex(part)];
  return {d.x, d.y, d.z};
}

bool MayBeInterpolated(BodyPart part) {
  return part == P::kSpineLower || part == P::kSpineMid || part == P::kNeck ||
         part == P::kClavicleL || part == P::kClavicleR;
}

double RestFractionBetween(BodyPart part, BodyPart from, BodyPart to) {
  const Eigen::Vector3d a = CanonicalRestPosition(from);
  const Eigen::Vector3d b = CanonicalRestPosition(to);
  const double len2 = (b - a).squaredNorm();
  if (len2 <= 0) return 0;
  return (CanonicalRestPosition(part) - a).dot(b - a) / len2;
}

}  // namespace mocapdb
