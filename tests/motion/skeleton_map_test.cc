#include "engine/motion/skeleton_map.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <map>
#include <random>
#include <sstream>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map_names.h"
#include "indexer/synth.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

// ---------------------------------------------------------------------------
// Helpers.

Motion Load(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion();
}

// The 22 part sources as text, in canonical order: a joint name, an end site
// as "Parent (end site)", a blend as "A+B".
std::vector<std::string> Describe(const Skeleton& s, const SkeletonMapping& m) {
  std::vector<std::string> out;
  for (const PartSource& p : m.parts) {
    std::string d = PointName(s, p.joint);
    if (p.blend_joint >= 0) {
      d += '+';
      d += PointName(s, p.blend_joint);
    }
    out.push_back(d);
  }
  return out;
}

// Splits "a b c" (one entry per part, canonical order) into its 22 names.
std::vector<std::string> Table(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  std::string w;
  while (in >> w) out.push_back(w);
  EXPECT_EQ(out.size(), static_cast<std::size_t>(kNumBodyParts)) << text;
  return out;
}

void ExpectTable(const Skeleton& s, const SkeletonMapping& m,
                 const std::vector<std::string>& want,
                 const std::string& what) {
  const std::vector<std::string> got = Describe(s, m);
  for (int i = 0; i < kNumBodyParts && i < static_cast<int>(want.size()); ++i) {
    const std::string part(BodyPartName(PartAt(i)));
    EXPECT_EQ(got[i], want[i])
        << what << ": " << part << " by " << m.parts[i].method;
  }
}

// "j<i>" (built in steps: GCC 12 warns, wrongly, on "j" + to_string).
std::string JointLabel(std::size_t i) {
  std::string s = "j";
  s += std::to_string(i);
  return s;
}

// The same skeleton and motion with every joint renamed j0..jN: only
// topology and geometry are left to map it.
Motion Renamed(const Motion& m) {
  Motion out = m;
  for (int j = 0; j < out.num_joints(); ++j) {
    out.skeleton.joints[j].name = JointLabel(j);
  }
  return out;
}

// The same skeleton with each joint's children listed in a shuffled order
// (the file order a different exporter might write). `old_of[new]` gives
// each new joint's old index.
Motion Shuffled(const Motion& m, unsigned seed, std::vector<int>* old_of_out) {
  const Skeleton& s = m.skeleton;
  std::vector<std::vector<int>> kids(s.num_joints());
  for (int j = 1; j < s.num_joints(); ++j)
    kids[s.joints[j].parent].push_back(j);
  std::mt19937 rng(seed);
  for (auto& k : kids) std::shuffle(k.begin(), k.end(), rng);
  std::vector<int> old_of, new_of(s.num_joints(), -1);
  std::function<void(int)> visit = [&](int j) {
    new_of[j] = static_cast<int>(old_of.size());
    old_of.push_back(j);
    for (int c : kids[j]) visit(c);
  };
  visit(0);
  Motion out;
  out.fps = m.fps;
  for (int nj = 0; nj < s.num_joints(); ++nj) {
    Joint joint = s.joints[old_of[nj]];
    if (joint.parent >= 0) joint.parent = new_of[joint.parent];
    out.skeleton.joints.push_back(joint);
  }
  std::vector<int> site_order(s.end_sites.size());
  for (std::size_t e = 0; e < site_order.size(); ++e)
    site_order[e] = static_cast<int>(e);
  std::stable_sort(site_order.begin(), site_order.end(), [&](int a, int b) {
    return new_of[s.end_sites[a].parent] < new_of[s.end_sites[b].parent];
  });
  for (int e : site_order) {
    EndSite site = s.end_sites[e];
    site.parent = new_of[site.parent];
    out.skeleton.end_sites.push_back(site);
  }
  out.Resize(m.num_frames);
  for (int f = 0; f < m.num_frames; ++f) {
    for (int nj = 0; nj < s.num_joints(); ++nj) {
      out.rotation(f, nj) = m.rotation(f, old_of[nj]);
      out.translation(f, nj) = m.translation(f, old_of[nj]);
    }
  }
  if (old_of_out != nullptr) *old_of_out = old_of;
  return out;
}

// Part positions of every frame in the body's own frame: origin at the
// pelvis, heading from the thighs' left-right axis (left = +X, up = +Y,
// forward = +Z), divided by leg length. Comparable across skeletons.
std::vector<std::array<Eigen::Vector3d, kNumBodyParts>> NormalisedParts(
    const Motion& m, const SkeletonMapping& map) {
  auto parts = ComputePartPositions(m, map);
  const Eigen::Vector3d up = map.up();
  for (auto& frame : parts) {
    const Eigen::Vector3d pelvis = frame[PartIndex(BodyPart::kPelvis)];
    Eigen::Vector3d left = frame[PartIndex(BodyPart::kThighL)] -
                           frame[PartIndex(BodyPart::kThighR)];
    left = (left - left.dot(up) * up).normalized();
    const Eigen::Vector3d fwd = left.cross(up);
    Eigen::Matrix3d to_body;
    to_body.row(0) = left;
    to_body.row(1) = up;
    to_body.row(2) = fwd;
    for (auto& p : frame) p = to_body * (p - pelvis) / map.leg_length;
  }
  return parts;
}

// ---------------------------------------------------------------------------
// Names.

TEST(SkeletonNamesTest, NormalisesNamespacesSidesAndCamelCase) {
  using skeleton_names::AnalyseName;
  using skeleton_names::Side;
  struct Case {
    const char* name;
    const char* base;
    Side side;
  };
  const Case cases[] = {
      {"mixamorig:LeftUpLeg", "upleg", Side::kLeft},
      {"Armature|RightForeArm", "forearm", Side::kRight},
      {"UpperArm_L", "upperarm", Side::kLeft},
      {"thigh.R", "thigh", Side::kRight},
      {"l_elbow", "elbow", Side::kLeft},
      {"right_collar", "collar", Side::kRight},
      {"LThigh", "thigh", Side::kLeft},
      {"LUArm", "uarm", Side::kLeft},
      {"RFArm", "farm", Side::kRight},
      {"lhand", "hand", Side::kLeft},
      {"lowerback", "lowerback", Side::kNone},
      {"calf_twist_01_r", "calftwist", Side::kRight},
      {"Spine1", "spine", Side::kNone},
      {"L5", "vertebra", Side::kNone},
  };
  for (const Case& c : cases) {
    const auto info = AnalyseName(c.name, "");
    EXPECT_EQ(info.base, c.base) << c.name;
    EXPECT_EQ(info.side, c.side) << c.name;
  }
  EXPECT_TRUE(AnalyseName("calf_twist_01_r", "").twist);
  EXPECT_TRUE(AnalyseName("LeftArmRoll", "").twist);
  EXPECT_TRUE(AnalyseName("HeadTop_End", "").end);
  EXPECT_TRUE(AnalyseName("LeftHandIndex1", "").finger);
  EXPECT_TRUE(AnalyseName("ik_foot_l", "").helper);
  // A prefix every joint shares comes off, and the bare prefix is a root.
  const auto bip = AnalyseName("Bip01 L Thigh", "bip01 ");
  EXPECT_EQ(bip.base, "thigh");
  EXPECT_EQ(bip.side, Side::kLeft);
  EXPECT_TRUE(AnalyseName("Bip01", "bip01 ").root_word);
  // The ambiguous words keep both readings for the chains to settle.
  const auto leg = AnalyseName("LeftLeg", "");
  EXPECT_GT(leg.role[skeleton_names::kRoleThigh], 0);
  EXPECT_GT(leg.role[skeleton_names::kRoleShin], 0);
  const auto shoulder = AnalyseName("LeftShoulder", "");
  EXPECT_GT(shoulder.role[skeleton_names::kRoleClavicle], 0);
  EXPECT_GT(shoulder.role[skeleton_names::kRoleUpperArm], 0);
}

// ---------------------------------------------------------------------------
// The shared takes: complete mappings, the joint expected for every part.

struct SharedCase {
  std::string file;        // under the data dir
  std::string convention;  // expected guess
  std::string table;       // 22 part sources, canonical order
};

const std::vector<SharedCase>& SharedCases() {
  static const std::vector<SharedCase> k = {
      {"cmu131/131_01.bvh", "cmu",
       "Hips Chest Chest+Chest2 Chest2 Neck Head "
       "LeftCollar LeftShoulder LeftElbow LeftWrist "
       "RightCollar RightShoulder RightElbow RightWrist "
       "LeftHip LeftKnee LeftAnkle LeftToe RightHip RightKnee RightAnkle "
       "RightToe"},
      {"skeletons/lafan1_aiming1_subject1_0.bvh", "lafan1",
       "Hips Spine Spine1 Spine2 Neck Head "
       "LeftShoulder LeftArm LeftForeArm LeftHand "
       "RightShoulder RightArm RightForeArm RightHand "
       "LeftUpLeg LeftLeg LeftFoot LeftToe RightUpLeg RightLeg RightFoot "
       "RightToe"},
      {"skeletons/pfnn_LocomotionFlat01_000_3.bvh", "pfnn",
       "Hips Spine Spine+Spine1 Spine1 Neck1 Head "
       "LeftShoulder LeftArm LeftForeArm LeftHand "
       "RightShoulder RightArm RightForeArm RightHand "
       "LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
       "RightToeBase"},
      {"skeletons/accad_Female1_A05_PickUpBox_0.bvh", "accad",
       "Hips ToSpine Spine Spine1 Neck Head "
       "LeftShoulder LeftArm LeftForeArm LeftHand "
       "RightShoulder RightArm RightForeArm RightHand "
       "LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
       "RightToeBase"},
      {"skeletons/sfu_0005_JumpRope001_0.bvh", "sfu",
       "Hips Spine Spine+Spine1 Spine1 Neck Head "
       "LeftShoulder LeftArm LeftForeArm LeftHand "
       "RightShoulder RightArm RightForeArm RightHand "
       "LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
       "RightToeBase"},
      {"skeletons/totalcapture_acting1_5.bvh", "totalcapture",
       "Hips Spine Spine1 Spine3 Neck Head "
       "LeftShoulder LeftArm LeftForeArm LeftHand "
       "RightShoulder RightArm RightForeArm RightHand "
       "LeftUpLeg LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
       "RightToeBase"},
  };
  return k;
}

const char* kBandaiTable =
    "Hips Spine Spine+Chest Chest Neck Head "
    "Shoulder_L UpperArm_L LowerArm_L Hand_L "
    "Shoulder_R UpperArm_R LowerArm_R Hand_R "
    "UpperLeg_L LowerLeg_L Foot_L Toes_L UpperLeg_R LowerLeg_R Foot_R Toes_R";

TEST(SkeletonMapTest, EverySharedTakeMapsCompletelyAsExpected) {
  std::vector<SharedCase> cases = SharedCases();
  for (const std::string& f : ::mocapdb::testing::CmuFiles()) {
    cases.push_back(
        {f.substr(f.find("cmu131/")), "cmu", SharedCases()[0].table});
  }
  for (const std::string& f : ::mocapdb::testing::BandaiFiles()) {
    cases.push_back({f.substr(f.find("bandai1/")), "bandai", kBandaiTable});
  }
  ASSERT_GE(cases.size(), 6u + 3 + 174);
  for (const SharedCase& c : cases) {
    SCOPED_TRACE(c.file);
    const Motion m = Load(::mocapdb::testing::SharedDataDir() + "/" + c.file);
    Result<SkeletonMapping> map = MapSkeleton(m);
    ASSERT_TRUE(map.ok()) << map.status().message();
    EXPECT_TRUE(map->complete());
    EXPECT_GE(map->confidence, 0.95);
    EXPECT_TRUE(map->warnings.empty()) << map->warnings.front();
    EXPECT_EQ(map->convention, c.convention);
    EXPECT_EQ(map->up_axis, 1);
    EXPECT_EQ(map->up_sign, 1);
    EXPECT_GT(map->units_to_m, 0);
    const double leg_m = map->leg_length * map->units_to_m;
    EXPECT_GT(leg_m, 0.7);
    EXPECT_LT(leg_m, 1.05);
    ExpectTable(m.skeleton, *map, Table(c.table), c.file);
  }
}

// Without frames a Bandai rest pose (every bone along local X) gives no
// geometry: the names still map it, with a warning and less confidence.
TEST(SkeletonMapTest, SkeletonAloneMapsByNamesWhenTheRestPoseDoesNotStand) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().at(0));
  Result<SkeletonMapping> map = MapSkeleton(m.skeleton);
  ASSERT_TRUE(map.ok()) << map.status().message();
  ExpectTable(m.skeleton, *map, Table(kBandaiTable), "bandai, no frames");
  bool said = false;
  for (const std::string& w : map->warnings) {
    said = said || w.find("no standing pose") != std::string::npos;
  }
  EXPECT_TRUE(said);
  EXPECT_LT(map->confidence, 0.95);
  EXPECT_GT(map->confidence, 0.8);
}

// A synth take as its file reads back (4 decimals, as `mocapdb synth`
// writes them).
Motion SynthFile(const std::string& content, const std::string& style,
                 double seconds, std::uint64_t seed,
                 const std::string& skeleton) {
  Result<Motion> m =
      SynthesizeTake(content, style, seconds, 30, seed, skeleton);
  EXPECT_TRUE(m.ok()) << m.status().message();
  if (!m.ok()) return Motion();
  BvhWriteOptions w;
  w.angle_decimals = 4;
  w.position_decimals = 4;
  Result<Motion> back = ParseBvh(WriteBvh(*m, w), skeleton + ".bvh");
  EXPECT_TRUE(back.ok()) << back.status().message();
  return back.ok() ? std::move(back).value() : Motion();
}

// ---------------------------------------------------------------------------
// Synth on every convention: each maps completely, to the joints written
// out here, with the convention, up axis and units it was written in.

struct ConventionCase {
  std::string name;
  int up_axis;
  double units_to_m;
  std::string table;
};

const std::vector<ConventionCase>& ConventionCases() {
  static const std::vector<ConventionCase> k = {
      {"default", 1, 0.01,
       "Hips Spine Spine1 Spine2 Neck Head LeftShoulder LeftArm LeftForeArm "
       "LeftHand RightShoulder RightArm RightForeArm RightHand LeftUpLeg "
       "LeftLeg LeftFoot LeftToeBase RightUpLeg RightLeg RightFoot "
       "RightToeBase"},
      {"bandai", 1, 0.01, kBandaiTable},
      {"cmu", 1, 0.0254 / 0.45, SharedCases()[0].table},
      {"lafan1", 1, 0.01, SharedCases()[1].table},
      {"pfnn", 1, 0.01, SharedCases()[2].table},
      {"mixamo", 1, 0.01,
       "mixamorig:Hips mixamorig:Spine mixamorig:Spine1 mixamorig:Spine2 "
       "mixamorig:Neck mixamorig:Head mixamorig:LeftShoulder "
       "mixamorig:LeftArm mixamorig:LeftForeArm mixamorig:LeftHand "
       "mixamorig:RightShoulder mixamorig:RightArm mixamorig:RightForeArm "
       "mixamorig:RightHand mixamorig:LeftUpLeg mixamorig:LeftLeg "
       "mixamorig:LeftFoot mixamorig:LeftToeBase mixamorig:RightUpLeg "
       "mixamorig:RightLeg mixamorig:RightFoot mixamorig:RightToeBase"},
      {"smpl", 1, 1.0,
       "pelvis spine1 spine2 spine3 neck head left_collar left_shoulder "
       "left_elbow left_wrist right_collar right_shoulder right_elbow "
       "right_wrist left_hip left_knee left_ankle left_foot right_hip "
       "right_knee right_ankle right_foot"},
      {"unreal", 2, 0.01,
       "pelvis spine_01 spine_02 spine_03 neck_01 head clavicle_l upperarm_l "
       "lowerarm_l hand_l clavicle_r upperarm_r lowerarm_r hand_r thigh_l "
       "calf_l foot_l ball_l thigh_r calf_r foot_r ball_r"},
      {"humanik", 1, 0.01,
       "Character1_Hips Character1_Spine Character1_Spine1 Character1_Spine2 "
       "Character1_Neck Character1_Head Character1_LeftShoulder "
       "Character1_LeftArm Character1_LeftForeArm Character1_LeftHand "
       "Character1_RightShoulder Character1_RightArm Character1_RightForeArm "
       "Character1_RightHand Character1_LeftUpLeg Character1_LeftLeg "
       "Character1_LeftFoot Character1_LeftToeBase Character1_RightUpLeg "
       "Character1_RightLeg Character1_RightFoot Character1_RightToeBase"},
      {"max", 2, 0.0254,
       "Hips Chest Chest+Chest2 Chest2 Neck Head LeftCollar LeftShoulder "
       "LeftElbow LeftWrist RightCollar RightShoulder RightElbow RightWrist "
       "LeftHip LeftKnee LeftAnkle LeftToe RightHip RightKnee RightAnkle "
       "RightToe"},
      {"rokoko", 1, 0.01,
       "Hips Spine1 Spine2 Spine4 Neck Head LeftShoulder LeftArm LeftForeArm "
       "LeftHand RightShoulder RightArm RightForeArm RightHand LeftThigh "
       "LeftShin LeftFoot LeftToe RightThigh RightShin RightFoot RightToe"},
      {"optitrack", 1, 0.01,
       "Skeleton_Hip Skeleton_Ab Skeleton_Ab+Skeleton_Chest Skeleton_Chest "
       "Skeleton_Neck Skeleton_Head Skeleton_LShoulder Skeleton_LUArm "
       "Skeleton_LFArm Skeleton_LHand Skeleton_RShoulder Skeleton_RUArm "
       "Skeleton_RFArm Skeleton_RHand Skeleton_LThigh Skeleton_LShin "
       "Skeleton_LFoot Skeleton_LToe Skeleton_RThigh Skeleton_RShin "
       "Skeleton_RFoot Skeleton_RToe"},
      {"xsens", 1, 0.01,
       "Hips Chest Chest2 Chest4 Neck Head LeftCollar LeftShoulder LeftElbow "
       "LeftWrist RightCollar RightShoulder RightElbow RightWrist LeftHip "
       "LeftKnee LeftAnkle LeftToe RightHip RightKnee RightAnkle RightToe"},
  };
  return k;
}

TEST(SkeletonMapTest, EverySynthConventionMapsCompletelyAsExpected) {
  ASSERT_EQ(ConventionCases().size(), SynthSkeletons().size());
  for (std::size_t i = 0; i < ConventionCases().size(); ++i) {
    const ConventionCase& c = ConventionCases()[i];
    SCOPED_TRACE(c.name);
    ASSERT_EQ(SynthSkeletons()[i].name, c.name);
    const Motion m = SynthFile("walk", "normal", 3, 5, c.name);
    Result<SkeletonMapping> map = MapSkeleton(m);
    ASSERT_TRUE(map.ok()) << map.status().message();
    EXPECT_TRUE(map->complete());
    EXPECT_GE(map->confidence, 0.95);
    EXPECT_TRUE(map->warnings.empty()) << map->warnings.front();
    EXPECT_EQ(map->convention, c.name == "default" ? "mocapdb" : c.name);
    EXPECT_EQ(map->up_axis, c.up_axis);
    EXPECT_EQ(map->up_sign, 1);
    EXPECT_NEAR(map->units_to_m, c.units_to_m, 1e-9);
    ExpectTable(m.skeleton, *map, Table(c.table), c.name);
    for (const PartSource& p : map->parts) {
      EXPECT_TRUE(p.method == "name" || p.method == "interpolated") << p.method;
    }
  }
}

// What each convention reproduces, checked on the written skeleton rather
// than taken on trust from the tables.
TEST(SkeletonMapTest, SynthConventionsCarryTheirConventionsTraits) {
  auto skel = [](const std::string& name) { return *SynthSkeleton(name); };
  // Bandai: a dummy root, 6 channels everywhere, bones along local X with
  // the right side negated.
  const Skeleton bandai = skel("bandai");
  EXPECT_EQ(bandai.joints[0].name, "joint_Root");
  for (const Joint& j : bandai.joints)
    EXPECT_EQ(j.channels.size(), 6u) << j.name;
  const Joint& lower_leg_r = bandai.joints[bandai.FindJoint("LowerLeg_R")];
  EXPECT_LT(lower_leg_r.offset.x(), -30);
  EXPECT_NEAR(lower_leg_r.offset.y(), 0, 1e-6);
  EXPECT_GT(bandai.joints[bandai.FindJoint("LowerLeg_L")].offset.x(), 30);
  // CMU: zero-offset pass-through joints, arms hanging down at rest, ZXY
  // arms under ZYX collars.
  const Skeleton cmu = skel("cmu");
  EXPECT_EQ(cmu.joints[cmu.FindJoint("LHipJoint")].offset.norm(), 0);
  EXPECT_EQ(cmu.joints[cmu.FindJoint("lowerback")].offset.norm(), 0);
  EXPECT_LT(cmu.joints[cmu.FindJoint("LeftElbow")].offset.y(), -4);
  EXPECT_EQ(cmu.joints[cmu.FindJoint("LeftElbow")].rotation_order,
            EulerOrder::kZXY);
  EXPECT_EQ(cmu.joints[cmu.FindJoint("LeftCollar")].rotation_order,
            EulerOrder::kZYX);
  // Unreal: Z-up with the arms in an A-pose (the hand below the shoulder
  // along Z in the rest pose), a root on the ground.
  const Skeleton ue = skel("unreal");
  Motion rest;
  rest.skeleton = ue;
  rest.Resize(1);
  const GlobalPositions gp = ComputeGlobalPositions(rest);
  const Eigen::Vector3d shoulder = gp.at(0, ue.FindJoint("upperarm_l"));
  const Eigen::Vector3d hand = gp.at(0, ue.FindJoint("hand_l"));
  EXPECT_EQ(ue.joints[0].name, "root");
  EXPECT_LT(hand.z() - shoulder.z(), -30);  // 45 degrees down over ~57 cm
  // SMPL in metres, 3ds Max in inches along Z.
  EXPECT_LT(
      skel("smpl").joints[skel("smpl").FindJoint("left_knee")].offset.norm(),
      0.5);
  EXPECT_LT(skel("max").joints[skel("max").FindJoint("LeftKnee")].offset.z(),
            -15);
  // Xsens lists the right side first.
  const Skeleton xsens = skel("xsens");
  EXPECT_LT(xsens.FindJoint("RightCollar"), xsens.FindJoint("LeftCollar"));
  EXPECT_LT(xsens.FindJoint("RightHip"), xsens.FindJoint("LeftHip"));
  EXPECT_FALSE(SynthSkeleton("nosuch").ok());
}

// ---------------------------------------------------------------------------
// The key invariant: the same synth motion on two conventions gives the
// same canonical part positions (pelvis heading frame, leg lengths) up to
// the conventions' proportions, and the same limb bone directions.

using PartTrack = std::vector<std::array<Eigen::Vector3d, kNumBodyParts>>;

// Largest distance between the same part on the same frame, leg lengths.
double MaxPartDistance(const PartTrack& a, const PartTrack& b) {
  double worst = 0;
  for (std::size_t f = 0; f < a.size() && f < b.size(); ++f) {
    for (int p = 0; p < kNumBodyParts; ++p) {
      worst = std::max(worst, (a[f][p] - b[f][p]).norm());
    }
  }
  return worst;
}

// Largest angle (degrees) between the same limb bone (upper arm, forearm,
// thigh, shin, foot, both sides) on the same frame.
double MaxLimbAngleDeg(const PartTrack& a, const PartTrack& b) {
  using P = BodyPart;
  const std::pair<P, P> bones[] = {
      {P::kUpperArmL, P::kForearmL}, {P::kForearmL, P::kHandL},
      {P::kUpperArmR, P::kForearmR}, {P::kForearmR, P::kHandR},
      {P::kThighL, P::kShinL},       {P::kShinL, P::kFootL},
      {P::kFootL, P::kToeL},         {P::kThighR, P::kShinR},
      {P::kShinR, P::kFootR},        {P::kFootR, P::kToeR}};
  double worst = 0;
  for (std::size_t f = 0; f < a.size() && f < b.size(); ++f) {
    for (const auto& [from, to] : bones) {
      const Eigen::Vector3d da =
          (a[f][PartIndex(to)] - a[f][PartIndex(from)]).normalized();
      const Eigen::Vector3d db =
          (b[f][PartIndex(to)] - b[f][PartIndex(from)]).normalized();
      worst = std::max(worst,
                       RadToDeg(std::atan2(da.cross(db).norm(), da.dot(db))));
    }
  }
  return worst;
}

// Measured maxima (leg lengths) over every content and style, seed 11, 4 s,
// rounded up by about 10%: the whole difference is proportions (the arm's
// length against the leg, where shoulders and neck sit), so CMU-derived
// skeletons (cmu, pfnn) are furthest from the rest and nearest each other.
// Order as SynthSkeletons(); upper triangle, row by row.
const std::vector<std::vector<double>>& PositionTolerance();

TEST(SkeletonMapTest,
     SameSynthMotionOnEveryConventionGivesTheSameCanonicalParts) {
  const auto& convs = SynthSkeletons();
  const std::size_t n = convs.size();
  std::vector<std::vector<double>> worst(n, std::vector<double>(n, 0));
  double worst_angle = 0;
  for (const std::string& content : SynthContents()) {
    for (const std::string& style : SynthStyles()) {
      std::vector<PartTrack> tracks;
      for (const auto& c : convs) {
        const Motion m = SynthFile(content, style, 4, 11, c.name);
        Result<SkeletonMapping> map = MapSkeleton(m);
        ASSERT_TRUE(map.ok()) << c.name << ": " << map.status().message();
        tracks.push_back(NormalisedParts(m, *map));
      }
      for (std::size_t a = 0; a < n; ++a) {
        for (std::size_t b = a + 1; b < n; ++b) {
          worst[a][b] =
              std::max(worst[a][b], MaxPartDistance(tracks[a], tracks[b]));
          worst_angle =
              std::max(worst_angle, MaxLimbAngleDeg(tracks[a], tracks[b]));
        }
      }
    }
  }
  const auto& tol = PositionTolerance();
  ASSERT_EQ(tol.size(), n);
  std::string table;
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t b = a + 1; b < n; ++b) {
      EXPECT_LE(worst[a][b], tol[a][b])
          << convs[a].name << " vs " << convs[b].name;
      char buf[32];
      std::snprintf(buf, sizeof buf, " %.3f", worst[a][b]);
      table += buf;
    }
    table += "\n";
  }
  // Limb bones point the same way to a fraction of a degree (BVH rounding):
  // a wrong joint or a left/right swap would be tens of degrees off.
  EXPECT_LT(worst_angle, 0.5);
  std::printf(
      "max part distance per pair (leg lengths):\n%s"
      "max limb bone angle %.3f deg\n",
      table.c_str(), worst_angle);
}

// ---------------------------------------------------------------------------
// Robustness: child order, names, spine lengths.

// One take of every kind: the shared conventions and every synth one.
std::vector<Motion> OneTakeOfEachConvention() {
  std::vector<Motion> takes;
  for (const SharedCase& c : SharedCases()) {
    takes.push_back(Load(::mocapdb::testing::SharedDataDir() + "/" + c.file));
  }
  takes.push_back(Load(::mocapdb::testing::BandaiFiles().at(0)));
  for (const auto& c : SynthSkeletons()) {
    takes.push_back(SynthFile("walk", "proud", 3, 9, c.name));
  }
  return takes;
}

TEST(SkeletonMapTest, ShuffledChildOrderMapsTheSameJoints) {
  unsigned seed = 1;
  for (const Motion& m : OneTakeOfEachConvention()) {
    SCOPED_TRACE(m.skeleton.joints[1].name);
    Result<SkeletonMapping> want = MapSkeleton(m);
    ASSERT_TRUE(want.ok()) << want.status().message();
    std::vector<int> same(m.num_joints());
    for (int j = 0; j < m.num_joints(); ++j) same[j] = j;
    for (int trial = 0; trial < 3; ++trial) {
      std::vector<int> old_of;
      Motion shuffled;
      do {  // a shuffle may leave the order as it was: draw again
        shuffled = Shuffled(m, ++seed, &old_of);
      } while (old_of == same);
      Result<SkeletonMapping> got = MapSkeleton(shuffled);
      ASSERT_TRUE(got.ok()) << got.status().message();
      EXPECT_EQ(Describe(shuffled.skeleton, *got), Describe(m.skeleton, *want));
      EXPECT_EQ(got->convention, want->convention);
      EXPECT_NEAR(got->confidence, want->confidence, 1e-9);
    }
  }
}

// Names j0..jN: topology and geometry alone must find the same joints,
// left and right included, with less confidence and a warning.
TEST(SkeletonMapTest, RenamedSkeletonsMapByTopologyAndGeometry) {
  for (const Motion& m : OneTakeOfEachConvention()) {
    SCOPED_TRACE(m.skeleton.joints[1].name);
    Result<SkeletonMapping> named = MapSkeleton(m);
    ASSERT_TRUE(named.ok());
    const Motion renamed = Renamed(m);
    Result<SkeletonMapping> map = MapSkeleton(renamed);
    ASSERT_TRUE(map.ok()) << map.status().message();
    for (int i = 0; i < kNumBodyParts; ++i) {
      const PartSource& a = named->parts[i];
      const PartSource& b = map->parts[i];
      const std::string part(BodyPartName(PartAt(i)));
      EXPECT_EQ(b.joint, a.joint) << part;
      EXPECT_EQ(b.blend_joint, a.blend_joint) << part;
      EXPECT_NE(b.method, "name") << part;
    }
    EXPECT_LT(map->confidence, 0.8);
    EXPECT_GT(map->confidence, 0.6);
    EXPECT_FALSE(map->warnings.empty());
    EXPECT_EQ(map->convention, "unknown");
  }
}

// A Bandai rest pose renamed, without frames: nothing tells left from
// right, and the mapper says so instead of guessing.
TEST(SkeletonMapTest, NoNamesAndNoStandingPoseIsAnErrorNotAGuess) {
  const Motion m = Renamed(Load(::mocapdb::testing::BandaiFiles().at(0)));
  Result<SkeletonMapping> map = MapSkeleton(m.skeleton);
  ASSERT_FALSE(map.ok());
  const std::string& msg = map.status().message();
  EXPECT_NE(msg.find("cannot tell the left legs from the right"),
            std::string::npos)
      << msg;
  EXPECT_NE(msg.find("hand_l"), std::string::npos) << msg;
  EXPECT_NE(msg.find("--skeleton-map"), std::string::npos) << msg;
}

// Builds a skeleton from (name, parent, offset) rows; end sites below the
// leaves, 10 units on along their bone.
Skeleton MakeSkeleton(
    const std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>>&
        rows) {
  Skeleton s;
  for (const auto& [name, parent, offset] : rows) {
    Joint j;
    j.name = name;
    j.parent = parent.empty() ? -1 : s.FindJoint(parent);
    EXPECT_TRUE(parent.empty() || j.parent >= 0) << parent;
    j.offset = offset;
    j.channels = {ChannelType::kZrotation, ChannelType::kXrotation,
                  ChannelType::kYrotation};
    s.joints.push_back(j);
  }
  for (int j = 0; j < s.num_joints(); ++j) {
    bool leaf = true;
    for (const Joint& k : s.joints) leaf = leaf && k.parent != j;
    if (leaf) s.end_sites.push_back({j, s.joints[j].offset.normalized() * 10});
  }
  return s;
}

// The default skeleton with its three spine joints replaced by n, named
// Spine, Spine1, ...; optionally without a neck.
Skeleton WithSpine(int n, bool neck) {
  const Skeleton base = SynthSkeleton();
  std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> rows;
  rows.push_back({"Hips", "", Eigen::Vector3d::Zero()});
  std::string top = "Hips";
  for (int i = 0; i < n; ++i) {
    const std::string name = i == 0 ? "Spine" : "Spine" + std::to_string(i);
    rows.push_back({name, top, Eigen::Vector3d(0, 34.0 / n, 0)});
    top = name;
  }
  if (neck) rows.push_back({"Neck", top, Eigen::Vector3d(0, 15, 0)});
  rows.push_back(
      {"Head", neck ? "Neck" : top, Eigen::Vector3d(0, neck ? 10 : 25, 0)});
  for (int j = 6; j < base.num_joints(); ++j) {  // arms and legs as they are
    const Joint& joint = base.joints[j];
    std::string parent = base.joints[joint.parent].name;
    if (parent == "Spine2") parent = top;
    rows.push_back({joint.name, parent, joint.offset});
  }
  return MakeSkeleton(rows);
}

TEST(SkeletonMapTest, SpinesOfOneToNineBones) {
  struct Want {
    int n;
    bool neck;
    const char* lower;  // "~" = interpolated
    const char* mid;
    const char* upper;
    const char* neck_part;
  };
  const Want cases[] = {
      {1, true, "~", "~", "Spine", "Neck"},
      {2, true, "Spine", "~", "Spine1", "Neck"},
      {3, true, "Spine", "Spine1", "Spine2", "Neck"},
      {4, true, "Spine", "Spine1", "Spine3", "Neck"},
      {5, true, "Spine", "Spine2", "Spine4", "Neck"},
      {9, true, "Spine", "Spine4", "Spine8", "Neck"},
      {2, false, "Spine", "~", "Spine1", "~"},
  };
  for (const Want& w : cases) {
    SCOPED_TRACE(std::to_string(w.n) +
                 (w.neck ? " spine bones" : " spine bones, no neck"));
    const Skeleton s = WithSpine(w.n, w.neck);
    Result<SkeletonMapping> map = MapSkeleton(s);
    ASSERT_TRUE(map.ok()) << map.status().message();
    auto name = [&](BodyPart p) {
      const PartSource& src = map->parts[PartIndex(p)];
      return src.method == "interpolated" ? std::string("~")
                                          : PointName(s, src.joint);
    };
    EXPECT_EQ(name(BodyPart::kSpineLower), w.lower);
    EXPECT_EQ(name(BodyPart::kSpineMid), w.mid);
    EXPECT_EQ(name(BodyPart::kSpineUpper), w.upper);
    EXPECT_EQ(name(BodyPart::kNeck), w.neck_part);
    EXPECT_EQ(name(BodyPart::kHead), "Head");
    EXPECT_EQ(name(BodyPart::kClavicleL), "LeftShoulder");
    // An interpolated part blends its two mapped neighbours.
    for (BodyPart p :
         {BodyPart::kSpineLower, BodyPart::kSpineMid, BodyPart::kNeck}) {
      const PartSource& src = map->parts[PartIndex(p)];
      if (src.method != "interpolated") continue;
      EXPECT_GE(src.joint, 0);
      EXPECT_GE(src.blend_joint, 0);
      EXPECT_GT(src.blend, 0.2);
      EXPECT_LT(src.blend, 0.8);
    }
    int skipped_spine = 0;
    for (const std::string& k : map->skipped) {
      skipped_spine +=
          k.find("spine joint between mapped parts") != std::string::npos;
    }
    EXPECT_EQ(skipped_spine, std::max(0, w.n - 3));
  }
}

// The default skeleton dressed up: an Entity root above the hips, a twist
// bone inside the upper arm, a sword in the right hand, eyes and a jaw, a
// tail. Each is skipped with its reason; the parts stay where they were.
TEST(SkeletonMapTest, ExtraRootsTwistBonesPropsFaceAndTailsAreSkipped) {
  using V = Eigen::Vector3d;
  const Skeleton base = SynthSkeleton();
  std::vector<std::tuple<std::string, std::string, V>> rows = {
      {"Entity", "", V(0, 0, 0)}};
  for (const Joint& j : base.joints) {
    std::string parent = j.parent < 0 ? "Entity" : base.joints[j.parent].name;
    V offset = j.offset;
    if (j.name == "LeftForeArm") {
      parent = "LeftArmTwist";
      offset = V(14, 0, 0);
    }
    rows.push_back({j.name, parent, j.parent < 0 ? V(0, 97, 0) : offset});
    if (j.name == "LeftArm")
      rows.push_back({"LeftArmTwist", "LeftArm", V(14, 0, 0)});
    if (j.name == "RightHand")
      rows.push_back({"Sword", "RightHand", V(-10, 0, 5)});
    if (j.name == "Head") {
      rows.push_back({"LeftEye", "Head", V(3, 5, 8)});
      rows.push_back({"Jaw", "Head", V(0, -2, 6)});
    }
    if (j.name == "Hips") {
      rows.push_back({"Tail1", "Hips", V(0, 0, -10)});
      rows.push_back({"Tail2", "Tail1", V(0, 5, -20)});
      rows.push_back({"Tail3", "Tail2", V(0, 10, -20)});
    }
  }
  // Children must follow their parents: the twist bone comes before the
  // forearm in the file.
  std::stable_partition(rows.begin(), rows.end(), [](const auto& r) {
    return std::get<0>(r) != "LeftForeArm" && std::get<0>(r) != "LeftHand";
  });
  const Skeleton s = MakeSkeleton(rows);
  Result<SkeletonMapping> map = MapSkeleton(s);
  ASSERT_TRUE(map.ok()) << map.status().message();
  ExpectTable(s, *map, Table(ConventionCases()[0].table), "dressed default");
  for (const char* want :
       {"Entity (extra root above the hips)", "LeftArmTwist (twist/roll bone)",
        "Sword (prop)", "LeftEye (face)", "Jaw (face)", "Tail1 (tail/cloth)"}) {
    EXPECT_NE(std::find(map->skipped.begin(), map->skipped.end(), want),
              map->skipped.end())
        << want << " in " << ::testing::PrintToString(map->skipped);
  }
  EXPECT_GE(map->confidence, 0.95);
  // Renamed, the tail is a third limb at the hips; the legs are the two
  // chains that end lowest.
  Motion rest;
  rest.skeleton = s;
  rest.Resize(1);
  const Motion renamed = Renamed(rest);
  Result<SkeletonMapping> unnamed = MapSkeleton(renamed.skeleton);
  ASSERT_TRUE(unnamed.ok()) << unnamed.status().message();
  for (BodyPart p : {BodyPart::kThighL, BodyPart::kToeR}) {
    EXPECT_EQ(unnamed->parts[PartIndex(p)].joint,
              map->parts[PartIndex(p)].joint);
  }
}

// ---------------------------------------------------------------------------
// Unmappable input: a clear error naming the missing parts.

std::string ErrorOf(const Skeleton& s) {
  Result<SkeletonMapping> map = MapSkeleton(s);
  EXPECT_FALSE(map.ok()) << "mapped: "
                         << ::testing::PrintToString(Describe(s, *map));
  return map.ok() ? "" : map.status().message();
}

std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> Quadruped(
    bool names) {
  using V = Eigen::Vector3d;
  std::vector<std::tuple<std::string, std::string, V>> rows = {
      {"Hips", "", V(0, 60, 0)},
      {"Spine", "Hips", V(0, 2, 25)},
      {"Chest", "Spine", V(0, 2, 25)},
      {"Neck", "Chest", V(0, 10, 15)},
      {"Head", "Neck", V(0, 5, 15)}};
  for (const char* side : {"Left", "Right"}) {
    const double x = side[0] == 'L' ? 10 : -10;
    for (const char* end : {"Front", "Hind"}) {
      const std::string b = std::string(side) + end;
      const std::string at = end[0] == 'F' ? "Chest" : "Hips";
      rows.push_back({b + "UpLeg", at, V(x, -5, 0)});
      rows.push_back({b + "Leg", b + "UpLeg", V(0, -25, 0)});
      rows.push_back({b + "Foot", b + "Leg", V(0, -25, 0)});
      rows.push_back({b + "Toe", b + "Foot", V(0, -4, 6)});
    }
  }
  if (!names) {
    for (std::size_t i = 0; i < rows.size(); ++i) {
      // Renaming needs the parents renamed alike.
      for (auto& r : rows) {
        if (std::get<1>(r) == std::get<0>(rows[i]))
          std::get<1>(r) = JointLabel(i);
      }
      std::get<0>(rows[i]) = JointLabel(i);
    }
  }
  return rows;
}

TEST(SkeletonMapTest, UnmappableSkeletonsAreClearErrors) {
  // A quadruped: its front legs are not arms, by name or by pose.
  for (bool names : {true, false}) {
    SCOPED_TRACE(names ? "named quadruped" : "renamed quadruped");
    const std::string msg = ErrorOf(MakeSkeleton(Quadruped(names)));
    EXPECT_NE(msg.find("missing parts"), std::string::npos) << msg;
    for (const char* part :
         {"upper_arm_l", "forearm_l", "hand_l", "upper_arm_r"}) {
      EXPECT_NE(msg.find(part), std::string::npos) << part << ": " << msg;
    }
  }
  // A single chain: no hips, nothing maps.
  std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> chain = {
      {"Root", "", Eigen::Vector3d::Zero()}};
  for (int i = 1; i < 12; ++i) {
    chain.push_back({"Bone" + std::to_string(i), std::get<0>(chain.back()),
                     Eigen::Vector3d(0, 10, 0)});
  }
  const std::string single = ErrorOf(MakeSkeleton(chain));
  EXPECT_NE(
      single.find("no joint from which two leg chains and a spine chain leave"),
      std::string::npos)
      << single;
  for (BodyPart p : AllBodyParts()) {
    EXPECT_NE(single.find(std::string(BodyPartName(p))), std::string::npos)
        << single;
  }
  // One leg: the other leg's parts, by side.
  Skeleton one_leg;
  {
    const Skeleton base = SynthSkeleton();
    std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> rows;
    for (const Joint& j : base.joints) {
      if (j.name.find("RightUpLeg") != std::string::npos ||
          j.name == "RightLeg" || j.name == "RightFoot" ||
          j.name == "RightToeBase") {
        continue;
      }
      rows.push_back(
          {j.name, j.parent < 0 ? "" : base.joints[j.parent].name, j.offset});
    }
    one_leg = MakeSkeleton(rows);
  }
  const std::string leg = ErrorOf(one_leg);
  EXPECT_NE(leg.find("only one leg chain leaves the hips ('Hips')"),
            std::string::npos)
      << leg;
  EXPECT_NE(leg.find("missing parts thigh_r, shin_r, foot_r, toe_r"),
            std::string::npos)
      << leg;
  EXPECT_EQ(leg.find("thigh_l"), std::string::npos) << leg;
  // No joints at all.
  EXPECT_FALSE(MapSkeleton(Skeleton()).ok());
}

// ---------------------------------------------------------------------------
// Override files.

TEST(SkeletonMapTest, OverrideWinsOverWhatItNamesAndTheRestMapsAsUsual) {
  const Motion m = Load(::mocapdb::testing::CmuFiles().at(0));
  const std::string path = ::mocapdb::testing::WriteTempFile(
      "cmu_map.json", R"({"hand_l": "lhand", "spine_mid": "Chest"})");
  Result<SkeletonMapOverride> o = ReadSkeletonMapFile(path);
  ASSERT_TRUE(o.ok()) << o.status().message();
  ASSERT_EQ(o->parts.size(), 2u);
  MapOptions opt;
  opt.override_map = *o;
  Result<SkeletonMapping> map = MapSkeleton(m, opt);
  ASSERT_TRUE(map.ok()) << map.status().message();
  const PartSource& hand = map->parts[PartIndex(BodyPart::kHandL)];
  EXPECT_EQ(PointName(m.skeleton, hand.joint), "lhand");
  EXPECT_EQ(hand.method, "override");
  const PartSource& mid = map->parts[PartIndex(BodyPart::kSpineMid)];
  EXPECT_EQ(PointName(m.skeleton, mid.joint), "Chest");
  EXPECT_EQ(mid.blend_joint, -1);
  EXPECT_EQ(mid.method, "override");
  // Chest was spine_lower's joint: the override takes it and spine_lower,
  // which may be interpolated, becomes a blend (said in a warning) rather
  // than sharing the joint silently.
  const PartSource& lower = map->parts[PartIndex(BodyPart::kSpineLower)];
  EXPECT_EQ(lower.method, "interpolated");
  EXPECT_EQ(PointName(m.skeleton, lower.joint), "Hips");
  EXPECT_EQ(PointName(m.skeleton, lower.blend_joint), "Chest2");
  bool warned = false;
  for (const std::string& w : map->warnings) {
    warned =
        warned || w.find("spine_lower gave 'Chest' up") != std::string::npos;
  }
  EXPECT_TRUE(warned);
  // The rest as usual.
  EXPECT_EQ(
      PointName(m.skeleton, map->parts[PartIndex(BodyPart::kHandR)].joint),
      "RightWrist");
  EXPECT_NE(std::find(map->skipped.begin(), map->skipped.end(),
                      "LeftWrist (replaced by the override)"),
            map->skipped.end());
  // An override that takes a required part's only joint is an error.
  Result<SkeletonMapOverride> bad =
      ParseSkeletonMap(R"({"neck": "Chest2"})", "bad.json");
  ASSERT_TRUE(bad.ok());
  opt.override_map = *bad;
  Result<SkeletonMapping> broken = MapSkeleton(m, opt);
  ASSERT_FALSE(broken.ok());
  EXPECT_NE(broken.status().message().find("spine_upper"), std::string::npos)
      << broken.status().message();
}

TEST(SkeletonMapTest, OverrideCompletesWhatGeometryCannot) {
  // Renamed Bandai without frames cannot tell left from right...
  const Motion m = Renamed(Load(::mocapdb::testing::BandaiFiles().at(0)));
  ASSERT_FALSE(MapSkeleton(m.skeleton).ok());
  // ... an override naming the limbs maps it.
  const Motion named = Load(::mocapdb::testing::BandaiFiles().at(0));
  const Skeleton& s = named.skeleton;
  std::string json = "{";
  for (const char* part :
       {"clavicle_l", "upper_arm_l", "forearm_l", "hand_l", "clavicle_r",
        "upper_arm_r", "forearm_r", "hand_r", "thigh_l", "shin_l", "foot_l",
        "toe_l", "thigh_r", "shin_r", "foot_r", "toe_r"}) {
    const std::string want =
        Table(kBandaiTable)[PartIndex(*ParseBodyPart(part))];
    json += std::string(json.size() > 1 ? ", " : "") + "\"" + part + "\": \"" +
            JointLabel(s.FindJoint(want)) + "\"";
  }
  json += "}";
  Result<SkeletonMapOverride> o = ParseSkeletonMap(json, "limbs.json");
  ASSERT_TRUE(o.ok()) << o.status().message();
  MapOptions opt;
  opt.override_map = *o;
  Result<SkeletonMapping> map = MapSkeleton(m.skeleton, opt);
  ASSERT_TRUE(map.ok()) << map.status().message();
  EXPECT_TRUE(map->complete());
  EXPECT_EQ(map->parts[PartIndex(BodyPart::kHead)].joint, s.FindJoint("Head"));
  EXPECT_EQ(map->parts[PartIndex(BodyPart::kToeR)].method, "override");
}

TEST(SkeletonMapTest, OverrideFilesAreStrict) {
  auto error = [](const std::string& text) {
    const std::string path =
        ::mocapdb::testing::WriteTempFile("bad_map.json", text);
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(path);
    EXPECT_FALSE(o.ok()) << text;
    const std::string msg = o.ok() ? "" : o.status().message();
    EXPECT_NE(msg.find("bad_map.json"), std::string::npos) << msg;
    return msg;
  };
  EXPECT_NE(
      error(R"({"hand_left": "LeftWrist"})").find("unknown part 'hand_left'"),
      std::string::npos);
  EXPECT_NE(error(R"({"hand_l": 3})").find("part 'hand_l' must name a joint"),
            std::string::npos);
  EXPECT_NE(error(R"({"hand_l": "A", "hand_l": "B"})").find("given twice"),
            std::string::npos);
  EXPECT_NE(error(R"({"hand_l": "LeftWrist")").find("malformed JSON"),
            std::string::npos);
  EXPECT_NE(error(R"(["hand_l"])").find("JSON object"), std::string::npos);
  EXPECT_FALSE(ReadSkeletonMapFile("/nonexistent/map.json").ok());
  // A joint the skeleton lacks: named with the file, at mapping time.
  Result<SkeletonMapOverride> o =
      ParseSkeletonMap(R"({"hand_l": "NoSuchJoint"})", "mine.json");
  ASSERT_TRUE(o.ok());
  MapOptions opt;
  opt.override_map = *o;
  Result<SkeletonMapping> map = MapSkeleton(SynthSkeleton(), opt);
  ASSERT_FALSE(map.ok());
  EXPECT_NE(
      map.status().message().find("mine.json: part 'hand_l' names joint "
                                  "'NoSuchJoint', which the skeleton does "
                                  "not have"),
      std::string::npos)
      << map.status().message();
}

// Whatever the tree, the mapper answers (a mapping or an error) and never
// crashes: inspect runs it on every file it reads.
TEST(SkeletonMapTest, RandomAndDegenerateTreesGetAnAnswer) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-30, 30);
  const char* words[] = {"Hips",      "Spine", "LeftArm",  "RightLeg",
                         "Head",      "x",     "LeftHand", "Neck",
                         "RightFoot", "Toe",   "j"};
  for (int trial = 0; trial < 300; ++trial) {
    const int n = 1 + static_cast<int>(rng() % 60);
    std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> rows;
    for (int i = 0; i < n; ++i) {
      const std::string name = std::string(words[rng() % 11]) + JointLabel(i);
      const std::string parent = i == 0 ? "" : std::get<0>(rows[rng() % i]);
      // Some zero offsets, some coincident subtrees.
      const Eigen::Vector3d o = rng() % 5 == 0
                                    ? Eigen::Vector3d::Zero()
                                    : Eigen::Vector3d(u(rng), u(rng), u(rng));
      rows.push_back({name, parent, o});
    }
    const Skeleton s = MakeSkeleton(rows);
    Result<SkeletonMapping> map = MapSkeleton(s);
    if (map.ok()) {
      EXPECT_TRUE(map->complete());
      for (const PartSource& p : map->parts) {
        EXPECT_LT(p.joint,
                  s.num_joints() + static_cast<int>(s.end_sites.size()));
      }
    } else {
      EXPECT_NE(map.status().message().find("missing parts"), std::string::npos)
          << map.status().message();
    }
  }
  // All offsets zero.
  Skeleton flat = SynthSkeleton();
  for (Joint& j : flat.joints) j.offset.setZero();
  for (EndSite& e : flat.end_sites) e.offset.setZero();
  EXPECT_FALSE(MapSkeleton(flat).ok());
  // A humanoid with a 3000-joint tail on its hand: answered quickly.
  std::vector<std::tuple<std::string, std::string, Eigen::Vector3d>> rows;
  for (const Joint& j : SynthSkeleton().joints) {
    rows.push_back({j.name,
                    j.parent < 0 ? "" : SynthSkeleton().joints[j.parent].name,
                    j.offset});
  }
  std::string last = "LeftHand";
  for (int i = 0; i < 3000; ++i) {
    rows.push_back({JointLabel(i), last, Eigen::Vector3d(0.5, 0, 0)});
    last = JointLabel(i);
  }
  const auto t0 = std::chrono::steady_clock::now();
  Result<SkeletonMapping> big = MapSkeleton(MakeSkeleton(rows));
  const double ms = std::chrono::duration<double, std::milli>(
                        std::chrono::steady_clock::now() - t0)
                        .count();
  EXPECT_TRUE(big.ok()) << big.status().message();
  EXPECT_LT(ms, 2000);
}

// ---------------------------------------------------------------------------
// Cost: per skeleton, not per frame.

TEST(SkeletonMapTest, MappingCostsMicrosecondsPerSkeleton) {
  const Motion cmu = Load(::mocapdb::testing::CmuFiles().at(0));
  const Motion bandai = Load(::mocapdb::testing::BandaiFiles().at(0));
  const Motion ue = SynthFile("walk", "normal", 2, 1, "unreal");
  for (const Motion* m : {&cmu, &bandai, &ue}) {
    constexpr int kRuns = 200;
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < kRuns; ++i) ASSERT_TRUE(MapSkeleton(*m).ok());
    const double us = std::chrono::duration<double, std::micro>(
                          std::chrono::steady_clock::now() - t0)
                          .count() /
                      kRuns;
    std::printf("MapSkeleton %s (%d joints): %.0f us\n",
                m->skeleton.joints[1].name.c_str(), m->num_joints(), us);
    // Generous: a mapping costs tens to hundreds of microseconds; this only
    // catches an accidental per-frame pass.
    EXPECT_LT(us, 20000);
  }
}

const std::vector<std::vector<double>>& PositionTolerance() {
  static const std::vector<std::vector<double>> kUpper = {
      /* default   */ {0.14, 0.30, 0.13, 0.29, 0.04, 0.10, 0.26, 0.05, 0.05,
                       0.06, 0.08, 0.09},
      /* bandai    */
      {0.26, 0.23, 0.29, 0.15, 0.18, 0.36, 0.16, 0.13, 0.16, 0.12, 0.20},
      /* cmu       */
      {0.41, 0.07, 0.29, 0.29, 0.54, 0.34, 0.30, 0.32, 0.27, 0.38},
      /* lafan1    */ {0.37, 0.16, 0.17, 0.18, 0.12, 0.15, 0.11, 0.18, 0.13},
      /* pfnn      */ {0.31, 0.30, 0.49, 0.33, 0.29, 0.34, 0.29, 0.34},
      /* mixamo    */ {0.10, 0.26, 0.06, 0.06, 0.08, 0.10, 0.12},
      /* smpl      */ {0.26, 0.10, 0.10, 0.11, 0.14, 0.16},
      /* unreal    */ {0.23, 0.26, 0.24, 0.31, 0.18},
      /* humanik   */ {0.06, 0.06, 0.10, 0.11},
      /* max       */ {0.11, 0.07, 0.14},
      /* rokoko    */ {0.14, 0.10},
      /* optitrack */ {0.17},
      /* xsens     */ {},
  };
  static const std::vector<std::vector<double>> k = [] {
    const std::size_t n = kUpper.size();
    std::vector<std::vector<double>> t(n, std::vector<double>(n, 0));
    for (std::size_t a = 0; a < n; ++a) {
      for (std::size_t b = a + 1; b < n; ++b)
        t[a][b] = t[b][a] = kUpper[a][b - a - 1];
    }
    return t;
  }();
  return k;
}

}  // namespace
}  // namespace mocapdb
