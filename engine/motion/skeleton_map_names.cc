#include "engine/motion/skeleton_map_names.h"

#include <algorithm>
#include <cctype>
#include <map>
#include <set>

#include "engine/base/text.h"

namespace mocapdb::skeleton_names {
namespace {

bool IsUpper(char c) { return std::isupper(static_cast<unsigned char>(c)); }
bool IsLower(char c) { return std::islower(static_cast<unsigned char>(c)); }
bool IsDigit(char c) { return std::isdigit(static_cast<unsigned char>(c)); }
bool IsSeparator(char c) {
  return c == ' ' || c == '_' || c == '-' || c == '.' || c == '\t';
}
// After the last namespace separator: "mixamorig:Hips" -> "Hips",
// "Armature|Hips" -> "Hips".
std::string_view StripNamespace(std::string_view name) {
  const std::size_t cut = name.find_last_of(":|");
  return cut == std::string_view::npos ? name : name.substr(cut + 1);
}

// Words a glued lowercase l/r prefix may stand before ("lhand", "rfoot").
const std::set<std::string>& GluedWords() {
  static const std::set<std::string> k = {
      "hand",     "foot",     "femur",    "tibia",    "humerus",  "radius",
      "wrist",    "toes",     "toe",      "clavicle", "fingers",  "finger",
      "thumb",    "thigh",    "shin",     "collar",   "shoulder", "elbow",
      "knee",     "ankle",    "hip",      "arm",      "leg",      "uparm",
      "forearm",  "upleg",    "calf",     "index",    "middle",   "pinky",
      "hipjoint", "upperarm", "lowerarm", "upperleg", "lowerleg"};
  return k;
}

struct RoleWord {
  Role role;
  float score;
};

// The vocabulary: a name's base (its words without side and numbers,
// concatenated) -> the roles it plays. Scores below 0.9 mark the ambiguous
// words whose meaning depends on the chain they sit in.
const std::map<std::string, std::vector<RoleWord>>& Vocabulary() {
  static const std::map<std::string, std::vector<RoleWord>> k = {
      {"hips", {{kRolePelvis, 1}}},
      {"pelvis", {{kRolePelvis, 1}}},
      {"pelv", {{kRolePelvis, 1}}},
      {"spine", {{kRoleSpine, 1}}},
      {"tospine", {{kRoleSpine, 1}}},
      {"chest", {{kRoleSpine, 1}}},
      {"upperchest", {{kRoleSpine, 1}}},
      {"back", {{kRoleSpine, 1}}},
      {"lowerback", {{kRoleSpine, 1}}},
      {"upperback", {{kRoleSpine, 1}}},
      {"midback", {{kRoleSpine, 1}}},
      {"torso", {{kRoleSpine, 1}}},
      {"abdomen", {{kRoleSpine, 1}}},
      {"ab", {{kRoleSpine, 1}}},
      {"abs", {{kRoleSpine, 1}}},
      {"waist", {{kRoleSpine, 1}}},
      {"belly", {{kRoleSpine, 1}}},
      {"thorax", {{kRoleSpine, 1}}},
      {"lumbar", {{kRoleSpine, 1}}},
      {"thoracic", {{kRoleSpine, 1}}},
      {"vertebra", {{kRoleSpine, 1}}},
      {"neck", {{kRoleNeck, 1}}},
      {"lowerneck", {{kRoleNeck, 1}}},
      {"upperneck", {{kRoleNeck, 1}}},
      {"cervical", {{kRoleNeck, 1}}},
      {"head", {{kRoleHead, 1}}},
      {"skull", {{kRoleHead, 1}}},
      {"clavicle", {{kRoleClavicle, 1}}},
      {"clav", {{kRoleClavicle, 1}}},
      {"collar", {{kRoleClavicle, 1}}},
      {"collarbone", {{kRoleClavicle, 1}}},
      {"scapula", {{kRoleClavicle, 1}}},
      {"shoulder", {{kRoleClavicle, 0.5f}, {kRoleUpperArm, 0.5f}}},
      {"arm", {{kRoleUpperArm, 1}}},
      {"upperarm", {{kRoleUpperArm, 1}}},
      {"uparm", {{kRoleUpperArm, 1}}},
      {"uarm", {{kRoleUpperArm, 1}}},
      {"armupper", {{kRoleUpperArm, 1}}},
      {"humerus", {{kRoleUpperArm, 1}}},
      {"forearm", {{kRoleForearm, 1}}},
      {"lowerarm", {{kRoleForearm, 1}}},
      {"lowarm", {{kRoleForearm, 1}}},
      {"armlower", {{kRoleForearm, 1}}},
      {"farm", {{kRoleForearm, 1}}},
      {"elbow", {{kRoleForearm, 1}}},
      {"radius", {{kRoleForearm, 1}}},
      {"ulna", {{kRoleForearm, 1}}},
      {"hand", {{kRoleHand, 1}}},
      {"wrist", {{kRoleHand, 1}}},
      {"upleg", {{kRoleThigh, 1}}},
      {"upperleg", {{kRoleThigh, 1}}},
      {"uleg", {{kRoleThigh, 1}}},
      {"legupper", {{kRoleThigh, 1}}},
      {"thigh", {{kRoleThigh, 1}}},
      {"femur", {{kRoleThigh, 1}}},
      {"leg", {{kRoleThigh, 0.5f}, {kRoleShin, 0.5f}}},
      {"lowerleg", {{kRoleShin, 1}}},
      {"lowleg", {{kRoleShin, 1}}},
      {"leglower", {{kRoleShin, 1}}},
      {"calf", {{kRoleShin, 1}}},
      {"shin", {{kRoleShin, 1}}},
      {"knee", {{kRoleShin, 1}}},
      {"tibia", {{kRoleShin, 1}}},
      {"shank", {{kRoleShin, 1}}},
      {"foot", {{kRoleFoot, 1}, {kRoleToe, 0.4f}}},
      {"ankle", {{kRoleFoot, 1}}},
      {"talus", {{kRoleFoot, 1}}},
      {"toe", {{kRoleToe, 1}}},
      {"toes", {{kRoleToe, 1}}},
      {"toebase", {{kRoleToe, 1}}},
      {"toesbase", {{kRoleToe, 1}}},
      {"ball", {{kRoleToe, 1}}},
      {"forefoot", {{kRoleToe, 1}}},
  };
  return k;
}

bool HasAny(const std::vector<std::string>& tokens,
            std::initializer_list<std::string_view> words) {
  for (const std::string& t : tokens) {
    for (std::string_view w : words) {
      if (t == w) return true;
    }
  }
  return false;
}

// Splits a name into words: separators, camelCase ("LeftUpLeg" -> Left Up
// Leg, "LUArm" -> LU Arm) and letter/digit boundaries ("Spine1").
std::vector<std::string> SplitWords(std::string_view name) {
  std::vector<std::string> words;
  std::string cur;
  auto flush = [&] {
    if (!cur.empty()) words.push_back(cur);
    cur.clear();
  };
  for (std::size_t i = 0; i < name.size(); ++i) {
    const char c = name[i];
    if (IsSeparator(c)) {
      flush();
      continue;
    }
    if (!cur.empty()) {
      const char p = cur.back();
      const bool next_lower = i + 1 < name.size() && IsLower(name[i + 1]);
      if ((IsLower(p) && IsUpper(c)) || (IsDigit(p) != IsDigit(c)) ||
          (IsUpper(p) && IsUpper(c) && next_lower)) {
        flush();
      }
    }
    cur += c;
  }
  flush();
  return words;
}

// A vertebra label such as L5, T12 or C7 (Xsens MVN's segment names).
bool IsVertebra(std::string_view w) {
  if (w.size() < 2 || w.size() > 3) return false;
  const char c =
      static_cast<char>(std::toupper(static_cast<unsigned char>(w[0])));
  if (c != 'L' && c != 'T' && c != 'C') return false;
  for (std::size_t i = 1; i < w.size(); ++i) {
    if (!IsDigit(w[i])) return false;
  }
  return true;
}

}  // namespace

bool NameInfo::any_role() const {
  for (float s : role) {
    if (s > 0) return true;
  }
  return false;
}

Role NameInfo::best_role(float* score) const {
  int best = 0;
  for (int r = 1; r < kNumRoles; ++r) {
    if (role[r] > role[best]) best = r;
  }
  *score = role[best];
  return static_cast<Role>(best);
}

const char* NameInfo::flag_reason() const {
  if (twist) return "twist/roll bone";
  if (finger) return "finger";
  if (face) return "face";
  if (prop) return "prop";
  if (helper) return "helper/IK bone";
  if (appendage) return "tail/cloth";
  if (end) return "end joint";
  return "";
}

std::string CommonPrefix(const Skeleton& skeleton) {
  const int n = skeleton.num_joints();
  if (n < 4) return "";
  std::map<std::string, int> counts;
  for (const Joint& j : skeleton.joints) {
    const std::string_view name = StripNamespace(j.name);
    std::set<std::string> seen;
    for (std::size_t i = 0; i < name.size(); ++i) {
      if (IsSeparator(name[i])) seen.insert(AsciiLower(name.substr(0, i + 1)));
    }
    for (const std::string& p : seen) ++counts[p];
  }
  std::string best;
  for (const auto& [prefix, count] : counts) {
    // All but at most one joint (the bare "Bip01" root of a Biped).
    if (count >= n - 1 && prefix.size() > best.size()) best = prefix;
  }
  return best;
}

NameInfo AnalyseName(std::string_view name, std::string_view prefix) {
  NameInfo info;
  info.raw = std::string(name);
  std::string_view s = StripNamespace(name);
  if (!prefix.empty() && s.size() >= prefix.size() &&
      AsciiLower(s.substr(0, prefix.size())) == prefix) {
    s.remove_prefix(prefix.size());
  } else if (!prefix.empty() &&
             AsciiLower(s) == AsciiLower(prefix.substr(0, prefix.size() - 1))) {
    s = "";  // the prefix itself: Biped's "Bip01" root
  }
  std::vector<std::string> words = SplitWords(s);
  int left = 0, right = 0;
  std::vector<std::string> tokens;
  for (std::size_t i = 0; i < words.size(); ++i) {
    const std::string& w = words[i];
    std::string lw = AsciiLower(w);
    // A split label only when it is the whole name: in "leg_joint_L_1"
    // (CesiumMan) the L is a side and the 1 a number.
    if (IsVertebra(w) ||
        (words.size() == 2 && i == 0 && w.size() == 1 &&
         IsVertebra(w + words[i + 1]) && (w == "L" || w == "T" || w == "C"))) {
      // "L5", "T12": a spine segment, not a side.
      tokens.push_back("vertebra");
      if (!IsVertebra(w)) ++i;  // the number was split off
      continue;
    }
    if (lw == "left" || lw == "l") {
      ++left;
      continue;
    }
    if (lw == "right" || lw == "r") {
      ++right;
      continue;
    }
    // OptiTrack's "LUArm", "RFArm": a capital side letter glued to an
    // abbreviation.
    if (w.size() == 2 && IsUpper(w[0]) && IsUpper(w[1]) &&
        (w[0] == 'L' || w[0] == 'R')) {
      (w[0] == 'L' ? left : right) += 1;
      tokens.push_back(AsciiLower(w.substr(1)));
      continue;
    }
    // CMU's "lhand", "rfoot": a lowercase side letter glued to a word.
    if (lw.size() > 2 && (lw[0] == 'l' || lw[0] == 'r') &&
        GluedWords().count(lw.substr(1))) {
      (lw[0] == 'l' ? left : right) += 1;
      tokens.push_back(lw.substr(1));
      continue;
    }
    tokens.push_back(lw);
  }
  if (left > 0 && right == 0) info.side = Side::kLeft;
  if (right > 0 && left == 0) info.side = Side::kRight;
  for (const std::string& t : tokens) {
    if (!t.empty() && !IsDigit(t[0])) info.base += t;
  }
  info.tokens = tokens;

  info.twist = HasAny(tokens, {"twist", "roll", "twst"}) ||
               info.base.find("twist") != std::string::npos;
  info.end = HasAny(tokens, {"end", "nub", "tip", "top", "site", "effector"});
  info.finger =
      HasAny(tokens, {"thumb", "index", "middle", "ring", "pinky", "little",
                      "finger", "fingers", "digit", "metacarpal", "carpal",
                      "knuckle", "fingerbase"});
  info.face =
      HasAny(tokens, {"eye", "eyes", "jaw", "tongue", "brow", "lip", "lips",
                      "ear", "nose", "cheek", "teeth", "eyelid", "hair",
                      "ponytail", "hat", "mouth", "chin", "face"});
  info.helper =
      HasAny(tokens, {"ik", "pole", "target", "ctrl", "control", "helper",
                      "hlp", "aux", "corrective", "jiggle", "bulge", "dummy",
                      "null", "locator", "marker", "adjust", "correct"}) ||
      info.base == "hipjoint";
  info.prop = HasAny(
      tokens, {"prop", "weapon", "gun", "sword", "item", "attach", "attachment",
               "socket", "camera", "cam", "shield", "tool"});
  info.appendage = HasAny(tokens, {"tail", "cape", "skirt", "cloth", "coat",
                                   "dress", "belt", "bag", "strap"});
  info.animal =
      HasAny(tokens, {"front", "hind", "rear", "paw", "hoof", "forelimb",
                      "hindlimb", "forepaw", "hindpaw", "wing"});
  info.root_word =
      info.base.empty() ||
      HasAny(tokens, {"reference", "root", "newton", "entity", "world", "scene",
                      "armature", "trajectory", "master", "origin", "character",
                      "skeleton", "rootnode"});
  if (!info.flagged()) {
    const auto it = Vocabulary().find(info.base);
    if (it != Vocabulary().end()) {
      for (const RoleWord& rw : it->second) info.role[rw.role] = rw.score;
    }
    // A centre "hip" is the pelvis (OptiTrack's Hip); a sided one the thigh
    // (CMU's LeftHip, Xsens' RightHip, SMPL's left_hip).
    if (info.base == "hip") {
      info.role[info.side == Side::kNone ? kRolePelvis : kRoleThigh] = 1;
    }
    if (info.base == "hips" && info.side != Side::kNone) {
      info.role[kRolePelvis] = 0;
      info.role[kRoleThigh] = 1;
    }
  }
  return info;
}

}  // namespace mocapdb::skeleton_names
