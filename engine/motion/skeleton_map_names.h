// Joint-name analysis for the skeleton mapper (internal to skeleton_map.cc
// and its tests): normalisation, side tokens, flags, and the vocabulary of
// roles a name can play.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "engine/motion/skeleton.h"

namespace mocapdb::skeleton_names {

enum class Side { kNone, kLeft, kRight };

// What a name can stand for. Several at once for the ambiguous words
// ("Leg": thigh or shin; "Shoulder": clavicle or upper arm; "foot": foot or,
// under an ankle, toe); chain labelling picks one.
enum Role {
  kRolePelvis,
  kRoleSpine,
  kRoleNeck,
  kRoleHead,
  kRoleClavicle,
  kRoleUpperArm,
  kRoleForearm,
  kRoleHand,
  kRoleThigh,
  kRoleShin,
  kRoleFoot,
  kRoleToe,
  kNumRoles
};

struct NameInfo {
  std::string raw;
  std::vector<std::string> tokens;  // lowercase, side tokens removed
  std::string base;                 // non-numeric tokens concatenated
  Side side = Side::kNone;
  // Why a joint is not a body part even if a role word appears in it.
  bool twist = false, helper = false, end = false, finger = false, face = false,
       prop = false, appendage = false, root_word = false;
  // An animal's limb (front/hind leg, paw, hoof): seen as a limb, refused.
  bool animal = false;
  float role[kNumRoles] = {};  // 0 = the name says nothing about the role

  bool flagged() const {
    return twist || helper || end || finger || face || prop || appendage;
  }
  bool any_role() const;
  // The strongest role and its score (score 0: none).
  Role best_role(float* score) const;
  // Short reason for a flagged joint, for the skipped list.
  const char* flag_reason() const;
};

// The prefix every joint (or all but one, such as Biped's "Bip01" root)
// shares up to a separator, e.g. "Bip01 ", "Skeleton1_", "Character1_";
// empty when there is none. Namespaces ("ns:", "Armature|") are removed
// before, per name.
std::string CommonPrefix(const Skeleton& skeleton);

// Analyses one name; `prefix` (from CommonPrefix) is removed first.
NameInfo AnalyseName(std::string_view name, std::string_view prefix);

}  // namespace mocapdb::skeleton_names
