#include "engine/motion/skeleton_map.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <map>
#include <random>
#include <sstream>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map_names.h"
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

std::string SkeletonsDir() {
  return ::mocapdb::testing::SharedDataDir() + "/skeletons/";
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

// The same skeleton and motion with every joint renamed j0..jN: only
// topology and geometry are left to map it.
Motion Renamed(const Motion& m) {
  Motion out = m;
  for (int j = 0; j < out.num_joints(); ++j) {
    out.skeleton.joints[j].name = "j" + std::to_string(j);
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

}  // namespace
}  // namespace mocapdb
