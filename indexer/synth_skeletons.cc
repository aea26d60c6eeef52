#include "indexer/synth_skeletons.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <cctype>
#include <cmath>
#include <map>
#include <optional>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/retarget_math.h"
#include "engine/motion/rotations.h"

namespace mocapdb::synth_skeletons {
namespace {

using Vec = Eigen::Vector3d;
using Mat = Eigen::Matrix3d;

// Canonical part indices, short for the tables.
constexpr int kNo = -1;
constexpr int PEL = 0, SPL = 1, SPM = 2, SPU = 3, NEK = 4, HED = 5, CLA = 6,
              UAR = 7, FAR = 8, HAN = 9, THI = 14, SHI = 15, FOO = 16, TOE = 17;

// One joint: its parent, the canonical part it stands for, and its offset
// from the parent in the T-pose, in canonical axes (left +X, up +Y, forward
// +Z) and the table's units. Left-side limbs only: the right side is
// mirrored (see Sided).
struct J {
  std::string name, parent;
  int part;
  double x, y, z;
};
struct E {
  std::string parent;
  double x, y, z;
};

enum class Frames {
  kWorld,  // local axes = the file's world axes at rest (most BVH exports)
  kBoneX,  // local +X along the bone (Bandai, LAFAN1, UE, Biped rigs)
  kBoneY,  // local +Y along the bone (Maya-style rigs)
};
enum class RootMotion {
  kPelvis,  // the root is the pelvis
  kFixed,   // a root above the pelvis stays at the origin
  kGround,  // ... follows the pelvis on the ground with its heading (UE)
};

struct Def {
  std::string name, description;
  double table_cm = 1;  // cm per table unit
  double file_cm = 1;   // cm per file unit
  // Where the canonical up and forward point in the file's axes.
  int up_axis = 1, fwd_axis = 2, fwd_sign = 1;
  Frames frames = Frames::kWorld;
  bool mirror_right_axis = false;  // right-side bone axis points to the parent
  Vec hint = Vec::UnitZ();         // canonical direction for local Z
  Vec pelvis_hint = Vec::UnitZ();
  double a_pose_deg = 0;  // arms below the T-pose at rest
  EulerOrder root_order = EulerOrder::kZXY, order = EulerOrder::kZXY;
  EulerOrder arm_order = EulerOrder::kZXY;  // upper arm and below
  bool arm_order_set = false;
  bool all_six = false;  // position channels on every joint (Bandai)
  RootMotion root = RootMotion::kPelvis;
  std::vector<J> joints;
  std::vector<E> ends;
};

// Right-side name of a left-side joint: Left/Right, left_/right_, _L/_R and
// _l/_r suffixes, " L " (Biped), and glued L/l prefixes (LHipJoint, lhand,
// Skeleton_LThigh).
std::string MirrorName(const std::string& n) {
  std::string s = n;
  auto replace = [&](const std::string& from, const std::string& to) {
    const std::size_t at = s.find(from);
    if (at == std::string::npos) return false;
    s.replace(at, from.size(), to);
    return true;
  };
  if (replace("Left", "Right") || replace("left", "right")) return s;
  const std::size_t len = s.size();
  if (len >= 2 && (s[len - 2] == '_' || s[len - 2] == '.') &&
      (s[len - 1] == 'L' || s[len - 1] == 'l')) {
    s[len - 1] = s[len - 1] == 'L' ? 'R' : 'r';
    return s;
  }
  if (replace(" L ", " R ")) return s;
  for (std::size_t i = 0; i + 1 < len; ++i) {
    const bool start = i == 0 || s[i - 1] == '_';
    if (!start) continue;
    if (s[i] == 'L' && std::isupper(static_cast<unsigned char>(s[i + 1]))) {
      s[i] = 'R';
      return s;
    }
    if (s[i] == 'l' && std::islower(static_cast<unsigned char>(s[i + 1])) &&
        i == 0) {
      s[i] = 'r';
      return s;
    }
  }
  return s;
}

int MirrorPartIndex(int part) {
  return part < 0 ? part : PartIndex(MirrorPart(PartAt(part)));
}

// Appends a left limb's joints and end sites, then the mirrored right limb.
void Sided(Def* d, const std::vector<J>& left, const std::vector<E>& ends) {
  std::map<std::string, bool> in_limb;
  for (const J& j : left) in_limb[j.name] = true;
  for (const J& j : left) d->joints.push_back(j);
  for (const E& e : ends) d->ends.push_back(e);
  for (const J& j : left) {
    d->joints.push_back(
        {MirrorName(j.name),
         in_limb.count(j.parent) ? MirrorName(j.parent) : j.parent,
         MirrorPartIndex(j.part), -j.x, j.y, j.z});
  }
  for (const E& e : ends)
    d->ends.push_back({MirrorName(e.parent), -e.x, e.y, e.z});
}

// A finger of `n` bones from `hand`: first bone at (x, y, z), then bones of
// the given lengths along +X, and an end site.
void Finger(std::vector<J>* js, std::vector<E>* es, const std::string& hand,
            const std::vector<std::string>& names, Vec first,
            const std::vector<double>& lengths, double tip) {
  std::string parent = hand;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const Vec o = i == 0 ? first : Vec(lengths[i - 1], 0, 0);
    js->push_back({names[i], parent, kNo, o.x(), o.y(), o.z()});
    parent = names[i];
  }
  es->push_back({parent, tip, 0, 0});
}

// ---------------------------------------------------------------------------
// The conventions. Offsets come from the shared takes where there is one
// (bandai1, cmu131, LAFAN1, PFNN, Xsens MVN's published layout), otherwise
// plausible adult proportions in the exporter's units.

Def Bandai() {
  Def d;
  d.name = "bandai";
  d.description =
      "Bandai Namco motion dataset: joint_Root above Hips, 6 channels on "
      "every joint, ZXY, cm, bones along local X (right side mirrored)";
  d.frames = Frames::kBoneX;
  d.mirror_right_axis = true;
  d.hint = Vec::UnitX();  // local Z toward the body's left
  d.pelvis_hint = Vec::UnitZ();
  d.all_six = true;
  d.root = RootMotion::kFixed;
  d.joints = {{"joint_Root", "", kNo, 0, 0, 0},
              {"Hips", "joint_Root", PEL, 0, 94.0, 0},
              {"Spine", "Hips", SPL, 0, 15.74, 0},
              {"Chest", "Spine", SPU, 0, 8.98, -0.41},
              {"Neck", "Chest", NEK, 0, 16.38, 0},
              {"Head", "Neck", HED, 0, 6.46, 0}};
  d.ends = {{"Head", 0, 0, 0}};
  Sided(&d,
        {{"Shoulder_L", "Chest", CLA, 4.98, 12.99, -0.24},
         {"UpperArm_L", "Shoulder_L", UAR, 5.35, 0, 0},
         {"LowerArm_L", "UpperArm_L", FAR, 24.33, 0, 0},
         {"Hand_L", "LowerArm_L", HAN, 22.29, 0, 0}},
        {{"Hand_L", 0, 0, 0}});
  Sided(&d,
        {{"UpperLeg_L", "Hips", THI, 6.47, -2.19, 0},
         {"LowerLeg_L", "UpperLeg_L", SHI, 0, -39.08, 0},
         {"Foot_L", "LowerLeg_L", FOO, 0, -40.99, 0},
         {"Toes_L", "Foot_L", TOE, 0, -5.9, 10.16}},
        {{"Toes_L", 0, 0, 0}});
  return d;
}

Def Cmu() {
  Def d;
  d.name = "cmu";
  d.description =
      "CMU mocap BVH (as cmu131): zero-offset LHipJoint/lowerback/lowerneck/"
      "LeftCollar, LeftShoulder = upper arm, fingers and thumb, arms down at "
      "rest, ZYX (arms ZXY), CMU units (1/0.45 in)";
  d.table_cm = d.file_cm = 0.0254 / 0.45 * 100;
  d.a_pose_deg = 90;
  d.root_order = d.order = EulerOrder::kZYX;
  d.arm_order = EulerOrder::kZXY;
  d.arm_order_set = true;
  d.joints = {{"Hips", "", PEL, 0, 0, 0}};
  Sided(&d,
        {{"LHipJoint", "Hips", kNo, 0, 0, 0},
         {"LeftHip", "LHipJoint", THI, 1.24777, -1.64261, 0.71711},
         {"LeftKnee", "LeftHip", SHI, 2.49329, -6.85026, 0},
         {"LeftAnkle", "LeftKnee", FOO, 2.3677, -6.5052, 0},
         {"LeftToe", "LeftAnkle", TOE, 0.1482, -0.40718, 2.21395}},
        {{"LeftToe", 0, 0, 1.13491}});
  d.joints.push_back({"lowerback", "Hips", kNo, 0, 0, 0});
  d.joints.push_back({"Chest", "lowerback", SPL, -0.02305, 1.9866, 0.00319});
  d.joints.push_back({"Chest2", "Chest", SPU, -0.00718, 1.99033, -0.00533});
  d.joints.push_back({"lowerneck", "Chest2", kNo, 0, 0, 0});
  d.joints.push_back({"Neck", "lowerneck", NEK, 0.00095, 1.61015, 0.10698});
  d.joints.push_back({"Head", "Neck", HED, -0.0106, 1.59924, 0.01317});
  d.ends.push_back({"Head", -0.00458, 1.63304, -0.00592});
  // T-pose offsets; the rest pose hangs the arms down (a_pose_deg 90).
  Sided(&d,
        {{"LeftCollar", "Chest2", CLA, 0, 0, 0},
         {"LeftShoulder", "LeftCollar", UAR, 3.05381, 1.47088, -0.01697},
         {"LeftElbow", "LeftShoulder", FAR, 4.25106, 0, 0},
         {"LeftWrist", "LeftElbow", HAN, 3.27592, 0, 0},
         {"lhand", "LeftWrist", kNo, 0, 0, 0},
         {"LFingers", "lhand", kNo, 0.65781, 0, 0},
         {"LThumb", "lhand", kNo, 0, 0, 0}},
        {{"LFingers", 0.53034, 0, 0}, {"LThumb", 0.53844, 0, 0.53844}});
  return d;
}

Def Lafan1() {
  Def d;
  d.name = "lafan1";
  d.description =
      "Ubisoft LAFAN1: Hips root, LeftToe, bones along local X (not "
      "mirrored), zero end sites, ZYX, cm";
  d.frames = Frames::kBoneX;
  d.hint = Vec::UnitX();
  d.pelvis_hint = Vec::UnitX();
  d.root_order = d.order = EulerOrder::kZYX;
  d.joints = {{"Hips", "", PEL, 0, 0, 0}};
  Sided(&d,
        {{"LeftUpLeg", "Hips", THI, 10.55, 0.10, 1.86},
         {"LeftLeg", "LeftUpLeg", SHI, 0, -43.5, 0},
         {"LeftFoot", "LeftLeg", FOO, 0, -42.37, 0},
         {"LeftToe", "LeftFoot", TOE, 0, -8.0, 15.34}},
        {{"LeftToe", 0, 0, 0}});
  d.joints.push_back({"Spine", "Hips", SPL, 0, 6.90, -2.60});
  d.joints.push_back({"Spine1", "Spine", SPM, 0, 12.59, 0});
  d.joints.push_back({"Spine2", "Spine1", SPU, 0, 12.34, 0});
  d.joints.push_back({"Neck", "Spine2", NEK, 0, 25.83, 0});
  d.joints.push_back({"Head", "Neck", HED, 0, 11.77, 0});
  d.ends.push_back({"Head", 0, 0, 0});
  Sided(&d,
        {{"LeftShoulder", "Spine2", CLA, 6.0, 19.75, -1.48},
         {"LeftArm", "LeftShoulder", UAR, 11.28, 0, 0},
         {"LeftForeArm", "LeftArm", FAR, 33.0, 0, 0},
         {"LeftHand", "LeftForeArm", HAN, 25.2, 0, 0}},
        {{"LeftHand", 0, 0, 0}});
  return d;
}

Def Pfnn() {
  Def d;
  d.name = "pfnn";
  d.description =
      "PFNN / CMU-derived BVH: zero-offset LHipJoint, LowerBack, Neck and "
      "LeftShoulder, Neck1, LeftToeBase, ZYX";
  d.root_order = d.order = EulerOrder::kZYX;
  d.joints = {{"Hips", "", PEL, 0, 0, 0}};
  Sided(&d,
        {{"LHipJoint", "Hips", kNo, 0, 0, 0},
         {"LeftUpLeg", "LHipJoint", THI, 7.49683, -9.870465, 4.616095},
         {"LeftLeg", "LeftUpLeg", SHI, 13.464605, -36.993715, 0},
         {"LeftFoot", "LeftLeg", FOO, 14.0921, -38.717745, 0},
         {"LeftToeBase", "LeftFoot", TOE, 0.86702, -2.382105, 12.774025}},
        {{"LeftToeBase", 0, 0, 0}});
  d.joints.push_back({"LowerBack", "Hips", kNo, 0, 0, 0});
  d.joints.push_back(
      {"Spine", "LowerBack", SPL, 0.155485, 11.195745, -1.06359});
  d.joints.push_back({"Spine1", "Spine", SPU, 0.31196, 11.268675, -0.235125});
  d.joints.push_back({"Neck", "Spine1", kNo, 0, 0, 0});
  d.joints.push_back({"Neck1", "Neck", NEK, -0.297935, 9.60432, 0.94611});
  d.joints.push_back({"Head", "Neck1", HED, 0.572385, 9.68748, -0.681835});
  d.ends.push_back({"Head", 0, 0, 0});
  Sided(&d,
        {{"LeftShoulder", "Spine1", CLA, 0, 0, 0},
         {"LeftArm", "LeftShoulder", UAR, 18.493255, 6.604895, -1.711655},
         {"LeftForeArm", "LeftArm", FAR, 27.4065, 0, 0},
         {"LeftHand", "LeftForeArm", HAN, 19.15958, 0, 0}},
        {{"LeftHand", 0, 0, 0}});
  return d;
}

Def Mixamo() {
  Def d;
  d.name = "mixamo";
  d.description =
      "Mixamo (FBX -> BVH): mixamorig: namespace, HeadTop_End and "
      "LeftToe_End joints, four-bone fingers, T-pose, ZXY, cm";
  const std::string m = "mixamorig:";
  d.joints = {{m + "Hips", "", PEL, 0, 0, 0},
              {m + "Spine", m + "Hips", SPL, 0, 10.0, -0.5},
              {m + "Spine1", m + "Spine", SPM, 0, 11.7, 0},
              {m + "Spine2", m + "Spine1", SPU, 0, 13.4, 0},
              {m + "Neck", m + "Spine2", NEK, 0, 15.0, 1.0},
              {m + "Head", m + "Neck", HED, 0, 10.3, 3.0},
              {m + "HeadTop_End", m + "Head", kNo, 0, 18.5, 6.6}};
  d.ends = {{m + "HeadTop_End", 0, 3.0, 0}};
  std::vector<J> arm = {{m + "LeftShoulder", m + "Spine2", CLA, 6.1, 9.1, 0.8},
                        {m + "LeftArm", m + "LeftShoulder", UAR, 12.9, 0, 0},
                        {m + "LeftForeArm", m + "LeftArm", FAR, 27.4, 0, 0},
                        {m + "LeftHand", m + "LeftForeArm", HAN, 27.6, 0, 0}};
  std::vector<E> arm_ends;
  const std::string hand = m + "LeftHand";
  struct F {
    const char* name;
    Vec first;
    std::vector<double> len;
  };
  const F fingers[] = {{"Thumb", {2.8, -0.9, 3.0}, {2.9, 2.9, 2.5}},
                       {"Index", {9.5, 0.3, 2.6}, {3.9, 2.6, 2.2}},
                       {"Middle", {9.6, 0.3, 0.4}, {4.1, 2.9, 2.4}},
                       {"Ring", {9.0, 0.1, -1.6}, {3.6, 2.7, 2.3}},
                       {"Pinky", {8.2, -0.2, -3.4}, {2.9, 2.0, 2.0}}};
  for (const F& f : fingers) {
    std::vector<std::string> names;
    for (int i = 1; i <= 4; ++i)
      names.push_back(m + "LeftHand" + f.name + std::to_string(i));
    Finger(&arm, &arm_ends, hand, names, f.first, f.len, 1.0);
  }
  Sided(&d, arm, arm_ends);
  Sided(&d,
        {{m + "LeftUpLeg", m + "Hips", THI, 9.1, -6.6, 0},
         {m + "LeftLeg", m + "LeftUpLeg", SHI, 0, -44.6, 0},
         {m + "LeftFoot", m + "LeftLeg", FOO, 0, -42.6, 0},
         {m + "LeftToeBase", m + "LeftFoot", TOE, 0, -7.5, 13.6},
         {m + "LeftToe_End", m + "LeftToeBase", kNo, 0, 0, 8.3}},
        {{m + "LeftToe_End", 0, 0, 0}});
  return d;
}

Def Smpl() {
  Def d;
  d.name = "smpl";
  d.description =
      "SMPL / AMASS joint names (left_hip, left_collar, left_foot = toe, "
      "left_hand past the wrist), T-pose, ZYX, metres";
  d.table_cm = d.file_cm = 100;
  d.root_order = d.order = EulerOrder::kZYX;
  d.joints = {{"pelvis", "", PEL, 0, 0, 0}};
  Sided(&d,
        {{"left_hip", "pelvis", THI, 0.059, -0.086, -0.016},
         {"left_knee", "left_hip", SHI, 0.043, -0.386, 0.004},
         {"left_ankle", "left_knee", FOO, -0.015, -0.427, -0.037},
         {"left_foot", "left_ankle", TOE, 0.041, -0.060, 0.122}},
        {{"left_foot", 0, -0.02, 0.05}});
  d.joints.push_back({"spine1", "pelvis", SPL, 0, 0.109, -0.027});
  d.joints.push_back({"spine2", "spine1", SPM, 0, 0.135, 0.003});
  d.joints.push_back({"spine3", "spine2", SPU, 0, 0.053, 0.003});
  d.joints.push_back({"neck", "spine3", NEK, 0, 0.214, -0.033});
  d.joints.push_back({"head", "neck", HED, 0, 0.065, 0.051});
  d.ends.push_back({"head", 0, 0.10, 0});
  Sided(&d,
        {{"left_collar", "spine3", CLA, 0.071, 0.114, -0.019},
         {"left_shoulder", "left_collar", UAR, 0.122, 0.045, -0.019},
         {"left_elbow", "left_shoulder", FAR, 0.255, -0.016, -0.022},
         {"left_wrist", "left_elbow", HAN, 0.254, 0.009, -0.002},
         {"left_hand", "left_wrist", kNo, 0.084, -0.008, -0.015}},
        {{"left_hand", 0.08, 0, 0}});
  return d;
}

Def Unreal() {
  Def d;
  d.name = "unreal";
  d.description =
      "Unreal Engine 4 mannequin (as a DCC's BVH export writes it): root on "
      "the ground under pelvis, spine_01-03, twist bones, ik_* helpers, "
      "three-bone fingers, A-pose rest, Z-up facing +Y, XYZ, cm";
  d.up_axis = 2;
  d.fwd_axis = 1;
  d.fwd_sign = 1;
  d.a_pose_deg = 45;
  d.root_order = d.order = EulerOrder::kXYZ;
  d.root = RootMotion::kGround;
  d.joints = {{"root", "", kNo, 0, 0, 0},
              {"pelvis", "root", PEL, 0, 96.8, 0},
              {"spine_01", "pelvis", SPL, 0, 10.8, -0.9},
              {"spine_02", "spine_01", SPM, 0, 18.9, 3.8},
              {"spine_03", "spine_02", SPU, 0, 13.5, 2.0}};
  std::vector<J> arm = {{"clavicle_l", "spine_03", CLA, 3.8, 11.9, 2.2},
                        {"upperarm_l", "clavicle_l", UAR, 15.8, 0, 0},
                        {"lowerarm_l", "upperarm_l", FAR, 30.3, 0, 0},
                        {"hand_l", "lowerarm_l", HAN, 26.98, 0, 0}};
  std::vector<E> arm_ends;
  struct F {
    const char* name;
    Vec first;
    std::vector<double> len;
  };
  const F fingers[] = {{"index", {12.1, 0.3, 2.5}, {4.3, 3.3}},
                       {"middle", {12.2, 0.3, 0.3}, {4.6, 3.6}},
                       {"pinky", {10.1, -0.6, -3.0}, {3.6, 2.0}},
                       {"ring", {11.5, 0, -1.5}, {4.3, 3.1}},
                       {"thumb", {4.8, -2.0, 3.0}, {3.8, 3.3}}};
  for (const F& f : fingers) {
    std::vector<std::string> names;
    for (int i = 1; i <= 3; ++i) {
      names.push_back(std::string(f.name) + "_0" + std::to_string(i) + "_l");
    }
    Finger(&arm, &arm_ends, "hand_l", names, f.first, f.len, 2.5);
  }
  arm.push_back({"lowerarm_twist_01_l", "lowerarm_l", kNo, 14.0, 0, 0});
  arm_ends.push_back({"lowerarm_twist_01_l", 5, 0, 0});
  arm.push_back({"upperarm_twist_01_l", "upperarm_l", kNo, 5.0, 0, 0});
  arm_ends.push_back({"upperarm_twist_01_l", 5, 0, 0});
  Sided(&d, arm, arm_ends);
  d.joints.push_back({"neck_01", "spine_03", NEK, 0, 16.6, -2.0});
  d.joints.push_back({"head", "neck_01", HED, 0, 9.3, 1.5});
  d.ends.push_back({"head", 0, 18.0, 0});
  Sided(&d,
        {{"thigh_l", "pelvis", THI, 9.0, -1.5, 0.5},
         {"calf_l", "thigh_l", SHI, 0, -42.6, 0},
         {"foot_l", "calf_l", FOO, 0, -40.2, 0},
         {"ball_l", "foot_l", TOE, 0, -5.7, 13.8},
         {"calf_twist_01_l", "calf_l", kNo, 0, -20.5, 0},
         {"thigh_twist_01_l", "thigh_l", kNo, 0, -22.0, 0}},
        {{"ball_l", 0, 0, 5.0},
         {"calf_twist_01_l", 0, -5, 0},
         {"thigh_twist_01_l", 0, -5, 0}});
  d.joints.push_back({"ik_foot_root", "root", kNo, 0, 0, 0});
  Sided(&d, {{"ik_foot_l", "ik_foot_root", kNo, 9.0, 8.0, 0}},
        {{"ik_foot_l", 0, 0, 5}});
  d.joints.push_back({"ik_hand_root", "root", kNo, 0, 0, 0});
  d.joints.push_back({"ik_hand_gun", "ik_hand_root", kNo, -80, 140, 0});
  Sided(&d, {{"ik_hand_l", "ik_hand_gun", kNo, 160, 0, 0}},
        {{"ik_hand_l", 0, 0, 5}});
  return d;
}

Def HumanIk() {
  Def d;
  d.name = "humanik";
  d.description =
      "Autodesk HumanIK (MotionBuilder/Maya): Character1_ prefix, "
      "Reference root, roll bones beside the limbs, four-bone fingers, "
      "T-pose, ZXY, cm";
  d.root = RootMotion::kFixed;
  const std::string c = "Character1_";
  d.joints = {{c + "Reference", "", kNo, 0, 0, 0},
              {c + "Hips", c + "Reference", PEL, 0, 98.0, 0}};
  Sided(&d,
        {{c + "LeftUpLeg", c + "Hips", THI, 9.0, -6.0, 0},
         {c + "LeftLeg", c + "LeftUpLeg", SHI, 0, -43.5, 0},
         {c + "LeftFoot", c + "LeftLeg", FOO, 0, -42.5, 0},
         {c + "LeftToeBase", c + "LeftFoot", TOE, 0, -6.5, 13.5},
         {c + "LeftLegRoll", c + "LeftLeg", kNo, 0, -21.7, 0},
         {c + "LeftUpLegRoll", c + "LeftUpLeg", kNo, 0, -21.7, 0}},
        {{c + "LeftToeBase", 0, 0, 6.0},
         {c + "LeftLegRoll", 0, -5, 0},
         {c + "LeftUpLegRoll", 0, -5, 0}});
  d.joints.push_back({c + "Spine", c + "Hips", SPL, 0, 10.5, 0});
  d.joints.push_back({c + "Spine1", c + "Spine", SPM, 0, 12.0, 0});
  d.joints.push_back({c + "Spine2", c + "Spine1", SPU, 0, 12.0, 0});
  d.joints.push_back({c + "Neck", c + "Spine2", NEK, 0, 16.0, 0});
  d.joints.push_back({c + "Head", c + "Neck", HED, 0, 10.0, 0.5});
  d.ends.push_back({c + "Head", 0, 18.0, 0});
  std::vector<J> arm = {{c + "LeftShoulder", c + "Spine2", CLA, 4.0, 12.0, 0},
                        {c + "LeftArm", c + "LeftShoulder", UAR, 13.0, 0, 0},
                        {c + "LeftForeArm", c + "LeftArm", FAR, 28.0, 0, 0},
                        {c + "LeftHand", c + "LeftForeArm", HAN, 26.0, 0, 0}};
  std::vector<E> arm_ends;
  struct F {
    const char* name;
    Vec first;
    std::vector<double> len;
  };
  const F fingers[] = {{"Thumb", {2.5, -1.0, 3.0}, {3.0, 2.8, 2.3}},
                       {"Index", {9.5, 0.2, 2.5}, {4.0, 2.6, 2.2}},
                       {"Middle", {9.7, 0.2, 0.5}, {4.2, 2.9, 2.4}},
                       {"Ring", {9.2, 0, -1.5}, {3.8, 2.7, 2.3}},
                       {"Pinky", {8.4, -0.3, -3.3}, {3.0, 2.1, 2.0}}};
  for (const F& f : fingers) {
    std::vector<std::string> names;
    for (int i = 1; i <= 4; ++i)
      names.push_back(c + "LeftHand" + f.name + std::to_string(i));
    Finger(&arm, &arm_ends, c + "LeftHand", names, f.first, f.len, 1.0);
  }
  arm.push_back({c + "LeftForeArmRoll", c + "LeftForeArm", kNo, 13.0, 0, 0});
  arm_ends.push_back({c + "LeftForeArmRoll", 5, 0, 0});
  arm.push_back({c + "LeftArmRoll", c + "LeftArm", kNo, 14.0, 0, 0});
  arm_ends.push_back({c + "LeftArmRoll", 5, 0, 0});
  Sided(&d, arm, arm_ends);
  return d;
}

Def Max() {
  Def d;
  d.name = "max";
  d.description =
      "3ds Max Biped BVH: Biovision names (LeftHip, LeftCollar, LeftShoulder "
      "= upper arm, LeftElbow, LeftWrist), Z-up facing -Y, ZXY, inches";
  d.file_cm = 2.54;
  d.up_axis = 2;
  d.fwd_axis = 1;
  d.fwd_sign = -1;
  d.joints = {{"Hips", "", PEL, 0, 0, 0}};
  Sided(&d,
        {{"LeftHip", "Hips", THI, 9.2, -5.0, 0},
         {"LeftKnee", "LeftHip", SHI, 0, -43.0, 0},
         {"LeftAnkle", "LeftKnee", FOO, 0, -42.0, 0},
         {"LeftToe", "LeftAnkle", TOE, 0, -6.6, 13.2}},
        {{"LeftToe", 0, 0, 6.4}});
  d.joints.push_back({"Chest", "Hips", SPL, 0, 10.2, 0});
  d.joints.push_back({"Chest2", "Chest", SPU, 0, 20.0, 0});
  d.joints.push_back({"Neck", "Chest2", NEK, 0, 16.5, 0});
  d.joints.push_back({"Head", "Neck", HED, 0, 10.2, 1.0});
  d.ends.push_back({"Head", 0, 17.8, 0});
  Sided(&d,
        {{"LeftCollar", "Chest2", CLA, 3.8, 12.7, 0},
         {"LeftShoulder", "LeftCollar", UAR, 12.7, 0, 0},
         {"LeftElbow", "LeftShoulder", FAR, 28.0, 0, 0},
         {"LeftWrist", "LeftElbow", HAN, 25.4, 0, 0}},
        {{"LeftWrist", 8.9, 0, 0}});
  return d;
}

Def Rokoko() {
  Def d;
  d.name = "rokoko";
  d.description =
      "Rokoko Studio: newton actor root above Hips, Spine1-4, LeftThigh/"
      "LeftShin, LeftToe_End, Finger1-5 Metacarpal/Proximal/Medial/Distal, "
      "bones along local Y, ZXY, cm";
  d.frames = Frames::kBoneY;
  d.hint = Vec::UnitZ();
  d.pelvis_hint = Vec::UnitZ();
  d.root = RootMotion::kFixed;
  d.joints = {{"newton", "", kNo, 0, 0, 0},
              {"Hips", "newton", PEL, 0, 96.0, 0}};
  Sided(&d,
        {{"LeftThigh", "Hips", THI, 9.0, -5.5, 0},
         {"LeftShin", "LeftThigh", SHI, 0, -43.0, 0},
         {"LeftFoot", "LeftShin", FOO, 0, -42.0, 0},
         {"LeftToe", "LeftFoot", TOE, 0, -6.5, 12.5},
         {"LeftToe_End", "LeftToe", kNo, 0, 0, 7.5}},
        {{"LeftToe_End", 0, 0, 0}});
  d.joints.push_back({"Spine1", "Hips", SPL, 0, 10.0, 0});
  d.joints.push_back({"Spine2", "Spine1", SPM, 0, 9.5, 0});
  d.joints.push_back({"Spine3", "Spine2", kNo, 0, 9.5, 0});
  d.joints.push_back({"Spine4", "Spine3", SPU, 0, 9.5, 0});
  d.joints.push_back({"Neck", "Spine4", NEK, 0, 13.0, 0});
  d.joints.push_back({"Head", "Neck", HED, 0, 10.0, 0.5});
  d.ends.push_back({"Head", 0, 18.0, 0});
  std::vector<J> arm = {{"LeftShoulder", "Spine4", CLA, 3.0, 8.5, 0},
                        {"LeftArm", "LeftShoulder", UAR, 14.0, 0, 0},
                        {"LeftForeArm", "LeftArm", FAR, 27.0, 0, 0},
                        {"LeftHand", "LeftForeArm", HAN, 25.0, 0, 0}};
  std::vector<E> arm_ends;
  Finger(&arm, &arm_ends, "LeftHand",
         {"LeftFinger1Metacarpal", "LeftFinger1Proximal", "LeftFinger1Distal"},
         {2.5, -1.0, 2.5}, {3.0, 2.5}, 2.0);
  const double zs[] = {2.4, 0.6, -1.2, -3.0};
  for (int f = 2; f <= 5; ++f) {
    const std::string b = "LeftFinger" + std::to_string(f);
    Finger(&arm, &arm_ends, "LeftHand",
           {b + "Metacarpal", b + "Proximal", b + "Medial", b + "Distal"},
           {3.0, 0, zs[f - 2] * 0.5}, {6.0, 3.0, 2.2}, 1.8);
  }
  Sided(&d, arm, arm_ends);
  return d;
}

Def OptiTrack() {
  Def d;
  d.name = "optitrack";
  d.description =
      "OptiTrack Motive (Motive bone names): Skeleton_ asset prefix, Hip, "
      "Ab, Chest, LShoulder, LUArm, LFArm, LThigh, LShin, LToe, ZXY, cm";
  const std::string s = "Skeleton_";
  d.joints = {{s + "Hip", "", PEL, 0, 0, 0},
              {s + "Ab", s + "Hip", SPL, 0, 10.0, 0},
              {s + "Chest", s + "Ab", SPU, 0, 20.76, 0},
              {s + "Neck", s + "Chest", NEK, 0, 17.35, 0},
              {s + "Head", s + "Neck", HED, 0, 11.76, 1.95}};
  d.ends = {{s + "Head", 0, 19.51, 0}};
  Sided(&d,
        {{s + "LShoulder", s + "Chest", CLA, 3.9, 16.01, -0.09},
         {s + "LUArm", s + "LShoulder", UAR, 17.72, 0, 0},
         {s + "LFArm", s + "LUArm", FAR, 27.84, 0, 0},
         {s + "LHand", s + "LFArm", HAN, 26.99, 0, 0}},
        {{s + "LHand", 8.3, 0, 0}});
  Sided(&d,
        {{s + "LThigh", s + "Hip", THI, 9.76, 0, 0},
         {s + "LShin", s + "LThigh", SHI, 0, -47.92, 0},
         {s + "LFoot", s + "LShin", FOO, 0, -47.27, 0},
         {s + "LToe", s + "LFoot", TOE, 0, -6.34, 14.63}},
        {{s + "LToe", 0, 0, 3.9}});
  return d;
}

Def Xsens() {
  Def d;
  d.name = "xsens";
  d.description =
      "Xsens MVN BVH: Hips, Chest-Chest4, RightCollar/RightShoulder (= upper "
      "arm)/RightElbow/RightWrist, RightHip/RightKnee/RightAnkle/RightToe, "
      "right side first, YXZ, cm";
  d.root_order = d.order = EulerOrder::kYXZ;
  d.joints = {{"Hips", "", PEL, 0, 0, 0},
              {"Chest", "Hips", SPL, 0, 9.817, -1.091},
              {"Chest2", "Chest", SPM, 0, 10.878, 0},
              {"Chest3", "Chest2", kNo, 0, 9.932, -0.002},
              {"Chest4", "Chest3", SPU, 0, 9.921, -0.002},
              {"Neck", "Chest4", NEK, 0, 13.897, 0},
              {"Head", "Neck", HED, 0, 9.237, 0.005}};
  d.ends = {{"Head", 0, 17.156, 0.001}};
  // MVN lists the right side first: mirror a right-side table.
  std::vector<J> right_arm = {
      {"RightCollar", "Chest4", CLA + 4, -3.028, 7.792, 0},
      {"RightShoulder", "RightCollar", UAR + 4, -14.178, 0, 0},
      {"RightElbow", "RightShoulder", FAR + 4, -30.364, 0, 0},
      {"RightWrist", "RightElbow", HAN + 4, -24.821, 0, 0}};
  std::vector<J> right_leg = {
      {"RightHip", "Hips", THI + 4, -8.081, 0.007, -0.001},
      {"RightKnee", "RightHip", SHI + 4, 0, -41.932, -0.001},
      {"RightAnkle", "RightKnee", FOO + 4, 0, -40.920, -0.001},
      {"RightToe", "RightAnkle", TOE + 4, 0, -7.124, 16.180}};
  auto add = [&](const std::vector<J>& r, const E& end) {
    for (const J& j : r) d.joints.push_back(j);
    d.ends.push_back(end);
    for (const J& j : r) {
      std::string name = j.name, parent = j.parent;
      name.replace(0, 5, "Left");
      if (parent.rfind("Right", 0) == 0) parent.replace(0, 5, "Left");
      d.joints.push_back({name, parent, j.part - 4, -j.x, j.y, j.z});
    }
    std::string p = end.parent;
    p.replace(0, 5, "Left");
    d.ends.push_back({p, -end.x, end.y, end.z});
  };
  add(right_arm, {"RightWrist", -18.531, 0, 0});
  add(right_leg, {"RightToe", 0, -1.572, 6.816});
  return d;
}

const std::vector<Def>& Defs() {
  static const std::vector<Def> k = {Bandai(), Cmu(),    Lafan1(),    Pfnn(),
                                     Mixamo(), Smpl(),   Unreal(),    HumanIk(),
                                     Max(),    Rokoko(), OptiTrack(), Xsens()};
  return k;
}

const Def* FindDef(const std::string& name) {
  for (const Def& d : Defs()) {
    if (d.name == name) return &d;
  }
  return nullptr;
}

Status UnknownConvention(const std::string& name) {
  std::string names = "default";
  for (const Def& d : Defs()) names += ", " + d.name;
  return InvalidArgument("synth: unknown skeleton '" + name +
                         "' (known: " + names + ")");
}

// ---------------------------------------------------------------------------
// A convention built: the skeleton, and per joint what the motion transfer
// needs.
struct Built {
  Skeleton skeleton;
  std::vector<int> part;    // canonical part or -1
  std::vector<int> anchor;  // the part whose motion the joint follows, or -1
  std::vector<Mat> tpose_frame;  // joint frame in the T-pose, canonical axes
  std::vector<Vec> tpose_pos;    // T-pose positions, canonical axes, cm
  // Per joint: unit T-pose vectors to the parts below it, and those parts.
  std::vector<std::vector<std::pair<Vec, int>>> targets;
  // Per joint: for the pelvis and the chest, the turn of their landmark
  // frame in the T-pose (see CentreFrame); the identity elsewhere.
  std::vector<Mat> landmark;
  // Per toe joint: the T-pose direction to its tip (the first point below
  // it), canonical axes; zero elsewhere or without a tip.
  std::vector<Vec> tip;
  Mat to_file;  // canonical axes -> the file's axes
  double file_cm = 1;
  double leg_bones_cm = 0;  // thigh -> shin -> foot, T-pose
  RootMotion root = RootMotion::kPelvis;
  int pelvis = -1;
  std::array<int, 2> thigh{-1, -1};  // left, right; below the pelvis
  std::array<int, 2> foot{-1, -1};   // left, right
};

Mat Rz(double deg) {
  return Eigen::AngleAxisd(DegToRad(deg), Vec::UnitZ()).toRotationMatrix();
}

// Local axes (columns, canonical coordinates) of a bone-aligned joint: the
// primary axis along `dir`, local Z as close to `hint` as it can be.
Mat BoneFrame(Frames frames, const Vec& dir, const Vec& hint) {
  const Vec p = dir.normalized();
  Vec h = hint - hint.dot(p) * p;
  if (h.norm() < 1e-3) {
    const Vec alt = std::abs(p.y()) < 0.9 ? Vec::UnitY() : Vec::UnitZ();
    h = alt - alt.dot(p) * p;
  }
  const Vec z = h.normalized();
  Mat f;
  if (frames == Frames::kBoneX) {
    f.col(0) = p;
    f.col(2) = z;
    f.col(1) = z.cross(p);
  } else {
    f.col(1) = p;
    f.col(2) = z;
    f.col(0) = p.cross(z);
  }
  return f;
}

// The table resolved: the tree, the T-pose, and the rest (bind) pose with
// the arms lowered by a_pose_deg.
struct Layout {
  int n = 0;
  std::map<std::string, int> index;
  std::vector<int> parent;
  std::vector<std::vector<int>> kids;
  std::vector<Vec> bind;         // rest positions, canonical axes, cm
  std::vector<Mat> lower;        // per joint: the arm's turn from the T-pose
  std::vector<int> arm_root;     // the upper arm a joint hangs from, or -1
  std::vector<char> part_below;  // the joint or one below it is a part
  std::vector<int> end_parent;   // per end site of the table
  std::vector<Vec> end_tpose, end_bind;
};

Result<Layout> ResolveTree(const Def& d, Built* b) {
  Layout l;
  l.n = static_cast<int>(d.joints.size());
  l.parent.assign(l.n, -1);
  l.kids.resize(l.n);
  for (int i = 0; i < l.n; ++i) {
    l.index[d.joints[i].name] = i;
    if (i > 0) {
      const auto it = l.index.find(d.joints[i].parent);
      if (it == l.index.end() || it->second >= i) {
        return Status(StatusCode::kInternal, "synth skeleton " + d.name +
                                                 ": joint " + d.joints[i].name +
                                                 " listed before its parent");
      }
      l.parent[i] = it->second;
      l.kids[it->second].push_back(i);
    }
    b->part.push_back(d.joints[i].part);
    if (d.joints[i].part == PEL) b->pelvis = i;
    if (d.joints[i].part == THI) b->thigh[0] = i;
    if (d.joints[i].part == THI + 4) b->thigh[1] = i;
    if (d.joints[i].part == FOO) b->foot[0] = i;
    if (d.joints[i].part == FOO + 4) b->foot[1] = i;
  }
  for (const E& e : d.ends) {
    const auto it = l.index.find(e.parent);
    if (it == l.index.end()) {
      return Status(
          StatusCode::kInternal,
          "synth skeleton " + d.name + ": end site under unknown " + e.parent);
    }
    l.end_parent.push_back(it->second);
  }
  for (int thigh : b->thigh) {
    int j = thigh;
    while (j >= 0 && j != b->pelvis) j = l.parent[j];
    if (thigh < 0 || j < 0) {
      return Status(StatusCode::kInternal, "synth skeleton " + d.name +
                                               ": a thigh is not below the "
                                               "pelvis");
    }
  }
  l.part_below.assign(l.n, 0);
  for (int i = l.n - 1; i >= 0; --i) {
    if (b->part[i] >= 0) l.part_below[i] = 1;
    if (l.part_below[i] && l.parent[i] >= 0) l.part_below[l.parent[i]] = 1;
  }
  // The part whose motion a joint follows: its own, else its nearest mapped
  // ancestor's; -1 above the pelvis (dummy roots, UE's ik_* bones).
  b->anchor.assign(l.n, -1);
  for (int i = 0; i < l.n; ++i) {
    b->anchor[i] = b->part[i] >= 0    ? b->part[i]
                   : l.parent[i] >= 0 ? b->anchor[l.parent[i]]
                                      : -1;
  }
  return l;
}

// T-pose positions from the table; the rest pose turns each arm, from the
// shoulder joint down, by a_pose_deg about the forward axis.
void PlaceRest(const Def& d, Layout* l, Built* b) {
  b->tpose_pos.resize(l->n);
  l->arm_root.assign(l->n, -1);
  for (int i = 0; i < l->n; ++i) {
    const J& j = d.joints[i];
    const Vec o = Vec(j.x, j.y, j.z) * d.table_cm;
    const int p = l->parent[i];
    b->tpose_pos[i] = p < 0 ? o : b->tpose_pos[p] + o;
    if (b->part[i] == UAR || b->part[i] == UAR + 4) {
      l->arm_root[i] = i;
    } else if (p >= 0) {
      l->arm_root[i] = l->arm_root[p];
    }
  }
  auto lowered = [&](int joint, const Vec& t) {
    const int root = l->arm_root[joint];
    if (root < 0 || d.a_pose_deg == 0) return t;
    const Vec pivot = b->tpose_pos[root];
    return Vec(pivot + l->lower[joint] * (t - pivot));
  };
  l->lower.assign(l->n, Mat::Identity());
  l->bind.resize(l->n);
  for (int i = 0; i < l->n; ++i) {
    if (l->arm_root[i] >= 0) {
      const double sign = b->part[l->arm_root[i]] == UAR ? -1 : 1;  // left: -Z
      l->lower[i] = Rz(sign * d.a_pose_deg);
    }
    l->bind[i] = lowered(i, b->tpose_pos[i]);
  }
  for (std::size_t e = 0; e < d.ends.size(); ++e) {
    const int p = l->end_parent[e];
    const Vec t = b->tpose_pos[p] +
                  Vec(d.ends[e].x, d.ends[e].y, d.ends[e].z) * d.table_cm;
    l->end_tpose.push_back(t);
    l->end_bind.push_back(lowered(p, t));
  }
}

// Each joint's local axes in the rest pose (columns, canonical axes): the
// file's world axes for world-aligned conventions and for joints above the
// pelvis; else the bone axis toward the joint that continues the chain.
std::vector<Mat> RestFrames(const Def& d, const Layout& l, const Built& b) {
  std::vector<Mat> frame(l.n);
  std::vector<Vec> bone_dir(l.n, Vec::UnitY());
  for (int i = 0; i < l.n; ++i) {
    // Where the bone points: to the part that continues the chain, else to
    // a child leading to parts, an end site, any child, or on as the
    // parent's bone did.
    int next = -1;
    if (b.part[i] >= 0) {
      const auto chain = BodyPartChainChild(PartAt(b.part[i]));
      for (int c : l.kids[i]) {
        if (chain && b.part[c] == PartIndex(*chain)) next = c;
      }
    }
    for (int c : l.kids[i]) {
      if (next < 0 && l.part_below[c] &&
          (l.bind[c] - l.bind[i]).norm() > 1e-6) {
        next = c;
      }
    }
    Vec dir = next >= 0 ? Vec(l.bind[next] - l.bind[i]) : Vec::Zero();
    for (std::size_t e = 0; e < d.ends.size() && dir.norm() == 0; ++e) {
      if (l.end_parent[e] == i) dir = l.end_bind[e] - l.bind[i];
    }
    for (int c : l.kids[i]) {
      if (dir.norm() == 0) dir = l.bind[c] - l.bind[i];
    }
    if (dir.norm() < 1e-6) {
      dir = l.parent[i] >= 0 ? bone_dir[l.parent[i]] : Vec::UnitY();
    }
    bone_dir[i] = dir.normalized();
    if (d.frames == Frames::kWorld || b.anchor[i] < 0) {
      frame[i] = b.to_file.transpose();
      continue;
    }
    const bool right = BodyPartSide(PartAt(b.anchor[i])) == BodySide::kRight;
    const Vec axis =
        d.mirror_right_axis && right ? Vec(-bone_dir[i]) : bone_dir[i];
    frame[i] =
        BoneFrame(d.frames, axis, i == b.pelvis ? d.pelvis_hint : d.hint);
  }
  return frame;
}

// The BVH skeleton: offsets in the parent's local axes and the file's
// units, channels and Euler orders.
void WriteSkeleton(const Def& d, const Layout& l, const std::vector<Mat>& frame,
                   Built* b) {
  auto clean = [](Vec v) {
    for (int k = 0; k < 3; ++k) {
      if (std::abs(v[k]) < 1e-9) v[k] = 0;
    }
    return v;
  };
  for (int i = 0; i < l.n; ++i) {
    const int p = l.parent[i];
    Joint j;
    j.name = d.joints[i].name;
    j.parent = p;
    j.offset =
        clean((p < 0 ? Vec(b->to_file * l.bind[i])
                     : Vec(frame[p].transpose() * (l.bind[i] - l.bind[p]))) /
              d.file_cm);
    const bool arm = l.arm_root[i] >= 0;
    j.rotation_order = p < 0                      ? d.root_order
                       : (arm && d.arm_order_set) ? d.arm_order
                                                  : d.order;
    if (p < 0 || d.all_six || i == b->pelvis) {
      j.channels = {ChannelType::kXposition, ChannelType::kYposition,
                    ChannelType::kZposition};
    }
    for (int axis : EulerAxes(j.rotation_order)) {
      j.channels.push_back(static_cast<ChannelType>(3 + axis));
    }
    b->skeleton.joints.push_back(j);
  }
  for (std::size_t e = 0; e < d.ends.size(); ++e) {
    const int p = l.end_parent[e];
    b->skeleton.end_sites.push_back(
        {p, clean(frame[p].transpose() * (l.end_bind[e] - l.bind[p]) /
                  d.file_cm)});
  }
  // End sites in the depth-first order of their joints, as a reader lists
  // them.
  std::stable_sort(
      b->skeleton.end_sites.begin(), b->skeleton.end_sites.end(),
      [](const EndSite& x, const EndSite& y) { return x.parent < y.parent; });
}

// Per joint: unit T-pose vectors to the first part in each child's subtree
// (children at the joint's own position skipped), and those parts.
void TransferTargets(const Layout& l, Built* b) {
  b->targets.resize(l.n);
  for (int i = 0; i < l.n; ++i) {
    for (int c : l.kids[i]) {
      if ((b->tpose_pos[c] - b->tpose_pos[i]).norm() < 1e-9) continue;
      std::vector<int> queue = {c};  // breadth first
      int found = -1;
      for (std::size_t q = 0; q < queue.size() && found < 0; ++q) {
        if (b->part[queue[q]] >= 0) found = queue[q];
        for (int g : l.kids[queue[q]]) queue.push_back(g);
      }
      if (found < 0) continue;
      const Vec v = b->tpose_pos[found] - b->tpose_pos[i];
      if (v.norm() >= 1e-6)
        b->targets[i].push_back({v.normalized(), b->part[found]});
    }
  }
}

// The pelvis' and the chest's frame from landmarks, as the retargeter
// (engine/motion/retarget.cc) calibrates them: the pelvis' up from the
// hips' centre to the first spine point above it, the chest's from its own
// point to the clavicles' middle (the upper arms' where the clavicles sit
// on the chest's point), left from the right thigh (upper arm) to the left.
// `at` holds the parts' T-pose points (canonical axes), empty for a part
// without a joint. The turn taking that frame to the canonical axes.
Mat CentreFrame(int part,
                const std::array<std::optional<Vec>, kNumBodyParts>& at) {
  const Vec own = *at[part];
  auto next_point = [&](int p) -> std::optional<Vec> {
    for (std::optional<BodyPart> c = BodyPartChainChild(PartAt(p)); c;
         c = BodyPartChainChild(*c)) {
      const auto& v = at[PartIndex(*c)];
      if (v && (*v - own).norm() > 1e-9) return v;
    }
    return std::nullopt;
  };
  Vec up, left;
  if (part == PEL) {
    const Vec hips = 0.5 * (*at[THI] + *at[THI + 4]);
    up = next_point(PEL).value_or(own) - hips;
    left = *at[THI] - *at[THI + 4];
  } else {
    Vec mid = 0.5 * (*at[UAR] + *at[UAR + 4]);
    if (at[CLA] && at[CLA + 4]) {
      const Vec c = 0.5 * (*at[CLA] + *at[CLA + 4]);
      if ((c - own).norm() > 1e-6 * (*at[CLA] - *at[CLA + 4]).norm()) mid = c;
    }
    up = mid - own;
    left = *at[UAR] - *at[UAR + 4];
  }
  return FrameToCanonical(up, left).toRotationMatrix();
}

// Built::tip from the T-pose.
void ToeTips(const Layout& l, Built* b) {
  b->tip.assign(l.n, Vec::Zero());
  for (int i = 0; i < l.n; ++i) {
    if (b->part[i] != TOE && b->part[i] != TOE + 4) continue;
    std::vector<int> queue = {i};  // breadth first: joints, then end sites
    for (std::size_t q = 0; q < queue.size() && b->tip[i].norm() == 0; ++q) {
      const int j = queue[q];
      for (int c : l.kids[j]) queue.push_back(c);
      for (std::size_t e = 0; e < l.end_parent.size(); ++e) {
        const Vec v = l.end_tpose[e] - b->tpose_pos[i];
        if (l.end_parent[e] == j && v.norm() > 1e-9 && j == i)
          b->tip[i] = v.normalized();
      }
      if (j != i && (b->tpose_pos[j] - b->tpose_pos[i]).norm() > 1e-9)
        b->tip[i] = (b->tpose_pos[j] - b->tpose_pos[i]).normalized();
    }
  }
}

// Built::landmark from the T-pose.
void LandmarkFrames(const Layout& l, Built* b) {
  std::array<std::optional<Vec>, kNumBodyParts> at;
  for (int i = 0; i < l.n; ++i) {
    if (b->part[i] >= 0 && !at[b->part[i]]) at[b->part[i]] = b->tpose_pos[i];
  }
  b->landmark.assign(l.n, Mat::Identity());
  for (int i = 0; i < l.n; ++i) {
    if (b->part[i] == PEL || b->part[i] == SPU)
      b->landmark[i] = CentreFrame(b->part[i], at);
  }
}

// The leg's bones in the T-pose: thigh -> shin -> foot, cm.
Result<double> LegBonesLength(const Def& d, const Layout& l, const Built& b) {
  int thigh = -1, shin = -1, foot = -1;
  for (int i = 0; i < l.n; ++i) {
    if (b.part[i] == THI) thigh = i;
    if (b.part[i] == SHI) shin = i;
    if (b.part[i] == FOO) foot = i;
  }
  if (thigh < 0 || shin < 0 || foot < 0 || b.pelvis < 0) {
    return Status(StatusCode::kInternal,
                  "synth skeleton " + d.name + " has no pelvis or left leg");
  }
  return (b.tpose_pos[shin] - b.tpose_pos[thigh]).norm() +
         (b.tpose_pos[foot] - b.tpose_pos[shin]).norm();
}

Result<Built> Build(const Def& d) {
  Built b;
  b.file_cm = d.file_cm;
  b.root = d.root;
  // Canonical -> file axes: up and forward as the convention writes them,
  // left = up x forward.
  const Vec up = Vec::Unit(d.up_axis);
  const Vec fwd = Vec::Unit(d.fwd_axis) * d.fwd_sign;
  b.to_file.col(0) = up.cross(fwd);
  b.to_file.col(1) = up;
  b.to_file.col(2) = fwd;
  Result<Layout> layout = ResolveTree(d, &b);
  if (!layout.ok()) return layout.status();
  Layout& l = *layout;
  PlaceRest(d, &l, &b);
  const std::vector<Mat> frame = RestFrames(d, l, b);
  WriteSkeleton(d, l, frame, &b);
  b.tpose_frame.resize(l.n);
  for (int i = 0; i < l.n; ++i)
    b.tpose_frame[i] = l.lower[i].transpose() * frame[i];
  TransferTargets(l, &b);
  LandmarkFrames(l, &b);
  ToeTips(l, &b);
  Result<double> leg = LegBonesLength(d, l, b);
  if (!leg.ok()) return leg.status();
  b.leg_bones_cm = *leg;
  return b;
}

// The points (joints, then end sites, as ForwardKinematicsFrameWithEndSites
// lists them) at or below `joint`: a foot's sole is the lowest of them.
std::vector<int> SubtreePoints(const Skeleton& s, int joint) {
  const int nj = s.num_joints();
  std::vector<char> below(nj, 0);
  std::vector<int> out;
  for (int j = joint; j < nj; ++j) {
    below[j] =
        j == joint || (s.joints[j].parent >= 0 && below[s.joints[j].parent]);
    if (below[j]) out.push_back(j);
  }
  for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
    if (below[s.end_sites[e].parent]) out.push_back(nj + static_cast<int>(e));
  }
  return out;
}

// How high a foot's point stands above its sole (the lowest point below it),
// canonical up.
double AboveSole(const std::vector<Vec>& pts, const std::vector<int>& sole) {
  double low = pts[sole[0]].y();
  for (int i : sole) low = std::min(low, pts[i].y());
  return pts[sole[0]].y() - low;
}

}  // namespace

const std::vector<ConventionInfo>& Conventions() {
  static const std::vector<ConventionInfo> k = [] {
    std::vector<ConventionInfo> out;
    for (const Def& d : Defs()) out.push_back({d.name, d.description});
    return out;
  }();
  return k;
}

Result<Skeleton> ConventionSkeleton(const std::string& name) {
  const Def* d = FindDef(name);
  if (d == nullptr) return UnknownConvention(name);
  Result<Built> b = Build(*d);
  if (!b.ok()) return b.status();
  return b->skeleton;
}

Result<std::vector<int>> ConventionParts(const std::string& name) {
  const Def* d = FindDef(name);
  if (d == nullptr) return UnknownConvention(name);
  Result<Built> b = Build(*d);
  if (!b.ok()) return b.status();
  return b->part;
}

Result<Motion> Retarget(const Motion& src, const std::string& name) {
  const Def* d = FindDef(name);
  if (d == nullptr) return UnknownConvention(name);
  if (src.num_joints() != kNumBodyParts) {
    return InvalidArgument(
        "synth: retargeting needs a take on the default skeleton");
  }
  Result<Built> built = Build(*d);
  if (!built.ok()) return built.status();
  const Built& b = *built;
  const int n = b.skeleton.num_joints();
  // The default skeleton's thigh and shin bones, 42 + 42 cm: the scale of
  // the motion (the soles are then put on the ground, below).
  constexpr double kDefaultLegBonesCm = 84.0;
  const double k = b.leg_bones_cm / kDefaultLegBonesCm;

  // The default skeleton's landmark frames (its rest is its T-pose).
  std::array<std::optional<Vec>, kNumBodyParts> rest;
  for (int p = 0; p < kNumBodyParts; ++p) {
    const int parent = src.skeleton.joints[p].parent;
    rest[p] = src.skeleton.joints[p].offset +
              (parent < 0 ? Vec::Zero() : *rest[parent]);
  }
  // The default's toe tip (its end site; the same on both sides).
  Vec default_tip = Vec::Zero();
  for (const EndSite& e : src.skeleton.end_sites) {
    if (e.parent == TOE && e.offset.norm() > 1e-9)
      default_tip = e.offset.normalized();
  }
  std::array<Mat, kNumBodyParts> default_landmark;
  default_landmark[PEL] = CentreFrame(PEL, rest);
  default_landmark[SPU] = CentreFrame(SPU, rest);

  Motion out;
  out.skeleton = b.skeleton;
  out.fps = src.fps;
  out.Resize(src.num_frames);
  std::vector<Vec> x(kNumBodyParts + src.skeleton.end_sites.size());
  std::vector<Eigen::Quaterniond> g(kNumBodyParts);
  std::vector<Mat> world(n);
  std::vector<Vec> pts(n + b.skeleton.end_sites.size());  // pelvis-relative
  // Per frame: the pelvis joint without the ground lift, its parent's turn,
  // and per foot (left, right) the default's ankle (its leg lengths) and
  // both ankles' heights above their soles.
  std::vector<Vec> pelvis_at(src.num_frames);
  std::vector<Mat> parent_world(src.num_frames, Mat::Identity());
  std::array<std::vector<Vec>, 2> ankle;
  std::array<std::vector<double>, 2> above_default, above_here;
  const std::array<std::vector<int>, 2> sole_default = {
      SubtreePoints(src.skeleton, FOO), SubtreePoints(src.skeleton, FOO + 4)};
  const std::array<std::vector<int>, 2> sole_here = {
      SubtreePoints(b.skeleton, b.foot[0]),
      SubtreePoints(b.skeleton, b.foot[1])};
  for (int f = 0; f < src.num_frames; ++f) {
    ForwardKinematicsFrameWithEndSites(
        src.skeleton, &src.rotations[src.index(f, 0)],
        &src.translations[src.index(f, 0)], x.data(), g.data());
    for (int i = 0; i < n; ++i) {
      const int a = b.anchor[i];
      const int parent = b.skeleton.joints[i].parent;
      Mat r;
      if (a < 0) {
        // Above the pelvis (or hanging from such a joint): still, or (UE's
        // root) turning with the pelvis' heading.
        if (parent < 0 && b.root == RootMotion::kGround) {
          const double heading = HeadingRad(g[PEL], Vec::UnitY());
          r = Eigen::AngleAxisd(heading, Vec::UnitY()).toRotationMatrix();
        } else {
          r = parent < 0
                  ? Mat::Identity()
                  : Mat(world[parent] * b.tpose_frame[parent].transpose());
        }
      } else if (b.part[i] < 0) {
        // A helper, twist or finger joint below a part keeps its rest pose
        // under its parent: every segment from a part to the next is one
        // rigid bone of the default skeleton (CMU's LHipJoint sits on the
        // pelvis' bone to the thigh), so aiming it there would bend a bone
        // that does not bend.
        r = world[parent] * b.tpose_frame[parent].transpose();
      } else if (b.part[i] == PEL || b.part[i] == SPU) {
        // The pelvis and the chest turn as the default's do, from frames
        // of their landmarks (hips and spine; neck and shoulders).
        r = g[a].toRotationMatrix() * default_landmark[b.part[i]].transpose() *
            b.landmark[i];
      } else {
        const Mat ga = g[a].toRotationMatrix();
        const auto& t = b.targets[i];
        if (b.tip[i].norm() > 0 && default_tip.norm() > 0) {
          // A toe's tip points as the default's (the sole is under it).
          r = Eigen::Quaterniond::FromTwoVectors(ga * b.tip[i],
                                                 g[a] * default_tip)
                  .toRotationMatrix() *
              ga;
        } else if (t.empty()) {
          r = ga;
        } else if (t.size() == 1) {
          const Vec want = (x[t[0].second] - x[a]).normalized();
          const Vec have = ga * t[0].first;
          r = Eigen::Quaterniond::FromTwoVectors(have, want)
                  .toRotationMatrix() *
              ga;
        } else {
          std::vector<Vec> from, to;
          for (const auto& [v, part] : t) {
            from.push_back(v);
            to.push_back((x[part] - x[a]).normalized());
          }
          r = BestFitRotation(from, to);
        }
      }
      world[i] = r * b.tpose_frame[i];
      const Mat local = parent < 0 ? Mat(b.to_file * world[i])
                                   : Mat(world[parent].transpose() * world[i]);
      out.rotation(f, i) = Eigen::Quaterniond(local).normalized();
    }
    // The pelvis joint sits where the convention's hip centre (the middle of
    // its thighs) lands on the default's, scaled: the hip joints are
    // anatomical, the pelvis joint above or between them is a convention
    // (placing the pelvis joint itself floated LAFAN1's feet 5 cm).
    Vec hip_offset = Vec::Zero();  // pelvis joint -> thigh middle, cm
    for (int thigh : {b.thigh[0], b.thigh[1]}) {
      for (int j = thigh; j != b.pelvis; j = b.skeleton.joints[j].parent) {
        const int p = b.skeleton.joints[j].parent;
        const Mat turn = world[p] * b.tpose_frame[p].transpose();
        hip_offset += 0.5 * turn * (b.tpose_pos[j] - b.tpose_pos[p]);
      }
    }
    pelvis_at[f] = k * 0.5 * (x[THI] + x[THI + 4]) - hip_offset;
    // The pelvis' parent chain is the root alone in every convention.
    if (b.pelvis > 0)
      parent_world[f] = world[b.skeleton.joints[b.pelvis].parent];
    // The feet: the convention's points from its joint turns (any origin).
    for (int i = 0; i < n; ++i) {
      const int p = b.skeleton.joints[i].parent;
      pts[i] = p < 0 ? Vec::Zero()
                     : Vec(pts[p] +
                           world[p] * b.skeleton.joints[i].offset * b.file_cm);
    }
    for (std::size_t e = 0; e < b.skeleton.end_sites.size(); ++e) {
      const EndSite& site = b.skeleton.end_sites[e];
      pts[n + e] =
          pts[site.parent] + world[site.parent] * site.offset * b.file_cm;
    }
    for (int side = 0; side < 2; ++side) {
      ankle[side].push_back(x[FOO + 4 * side] / kDefaultLegBonesCm);
      above_default[side].push_back(AboveSole(x, sole_default[side]));
      above_here[side].push_back(AboveSole(pts, sole_here[side]));
    }
  }
  // Soles on the ground: lift the body by how much higher the convention's
  // ankles stand above their soles than the default's (scaled), on average
  // over the frames the default's feet stand (retarget.cc lifts a retarget
  // by the same rule; scaling alone sank CMU's tiptoes 7 cm).
  double lift = 0;
  for (int pass = 0, count = 0; pass < 2 && count == 0; ++pass) {
    for (int side = 0; side < 2; ++side) {
      const std::vector<bool> contact = DetectContacts(ankle[side], src.fps);
      for (int f = 0; f < src.num_frames; ++f) {
        if (pass == 0 && !contact[f]) continue;  // pass 1: every frame
        lift += above_here[side][f] - k * above_default[side][f];
        ++count;
      }
    }
    if (count > 0) lift /= count;
  }
  // Translations: the root, and the pelvis under a root above it.
  for (int f = 0; f < src.num_frames; ++f) {
    const Vec pelvis = pelvis_at[f] + Vec(0, lift, 0);
    Vec root_pos = Vec::Zero();
    if (b.root == RootMotion::kGround)
      root_pos = Vec(pelvis.x(), 0, pelvis.z());
    if (b.pelvis == 0) {
      out.translation(f, 0) = b.to_file * pelvis / b.file_cm;
    } else {
      out.translation(f, 0) = b.to_file * root_pos / b.file_cm;
      out.translation(f, b.pelvis) =
          parent_world[f].transpose() * (pelvis - root_pos) / b.file_cm;
    }
  }
  return out;
}

}  // namespace mocapdb::synth_skeletons
