// The skeleton mapper on game-engine rigs as the glTF reader gives them
// (open/ files of the shared interchange data): a rig whose legs end at the
// shin maps what it has and names the rest, a skinned humanoid maps with its
// doubts named and is encodable, a quadruped is refused as not a humanoid.
#include <gtest/gtest.h>

#include <map>

#include "engine/io/motion_file.h"
#include "engine/model/features.h"
#include "engine/motion/skeleton_map.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

const Motion& FirstClip(const std::string& file) {
  static std::map<std::string, MotionFile> cache;
  auto it = cache.find(file);
  if (it == cache.end()) {
    MotionReadOptions o;
    o.isolate = false;
    Result<MotionFile> f = ReadMotionFile(
        testing::SharedDataDir() + "/interchange/open/" + file, o);
    EXPECT_TRUE(f.ok()) << f.status().message();
    it =
        cache.emplace(file, f.ok() ? std::move(f).value() : MotionFile{}).first;
  }
  static const Motion kEmpty;
  return it->second.clips.empty() ? kEmpty : it->second.clips[0].motion;
}

std::string Joint(const Motion& m, const SkeletonMapping& map, BodyPart p) {
  return PointName(m.skeleton, map.parts[PartIndex(p)].joint);
}

bool Contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

std::string Joined(const std::vector<std::string>& v) {
  std::string out;
  for (const std::string& s : v) out.append(s).append("\n");
  return out;
}

// RobotExpressive: UpperLeg -> LowerLeg leave 'Body', beside 'Hips' (the
// spine's root); its feet 'Foot.L/R' are IK controls under the root 'Bone'.
TEST(GameRigMapping, RobotExpressiveMapsWhatItHasAndNamesTheRest) {
  const Motion& m = FirstClip("RobotExpressive.glb");
  ASSERT_GT(m.num_frames, 0);
  Result<SkeletonMapping> strict = MapSkeleton(m);
  ASSERT_FALSE(strict.ok());
  const std::string msg = strict.status().message();
  EXPECT_TRUE(Contains(msg, "missing parts foot_l, toe_l, foot_r, toe_r;"))
      << msg;
  EXPECT_TRUE(Contains(msg,
                       "the leg 'UpperLeg.L' ends at the shin "
                       "('LowerLeg.L')"))
      << msg;
  EXPECT_TRUE(Contains(msg, "18 of 22 parts map")) << msg;

  MapOptions o;
  o.allow_partial = true;
  Result<SkeletonMapping> map = MapSkeleton(m, o);
  ASSERT_TRUE(map.ok()) << map.status().message();
  EXPECT_FALSE(map->complete());
  const std::pair<BodyPart, const char*> expected[] = {
      {BodyPart::kPelvis, "Hips"},
      {BodyPart::kSpineLower, "Abdomen"},
      {BodyPart::kSpineUpper, "Torso"},
      {BodyPart::kNeck, "Neck"},
      {BodyPart::kHead, "Head"},
      {BodyPart::kClavicleL, "Shoulder.L"},
      {BodyPart::kUpperArmL, "UpperArm.L"},
      {BodyPart::kForearmL, "LowerArm.L"},
      {BodyPart::kUpperArmR, "UpperArm.R"},
      {BodyPart::kForearmR, "LowerArm.R"},
      {BodyPart::kThighL, "UpperLeg.L"},
      {BodyPart::kShinL, "LowerLeg.L"},
      {BodyPart::kThighR, "UpperLeg.R"},
      {BodyPart::kShinR, "LowerLeg.R"},
  };
  for (const auto& [part, joint] : expected)
    EXPECT_EQ(Joint(m, *map, part), joint) << BodyPartName(part);
  EXPECT_TRUE(Contains(Joint(m, *map, BodyPart::kHandL), ".L"));
  ASSERT_EQ(map->missing.size(), 4u) << Joined(map->missing);
  EXPECT_EQ(map->missing[0],
            "foot_l (the leg 'UpperLeg.L' ends at the shin ('LowerLeg.L'))");
  EXPECT_EQ(map->missing[3],
            "toe_r (the leg 'UpperLeg.R' ends at the shin ('LowerLeg.R'))");
  for (BodyPart p :
       {BodyPart::kFootL, BodyPart::kToeL, BodyPart::kFootR, BodyPart::kToeR})
    EXPECT_LT(map->parts[PartIndex(p)].joint, 0) << BodyPartName(p);
  // Measured 0.71: 18 of 22 parts (the ceiling is 0.82), times 0.9 for no
  // standing pose; bounds with a margin for other CPUs' float order.
  EXPECT_GT(map->confidence, 0.6);
  EXPECT_LT(map->confidence, 0.8);
  // Not encodable: the features need every part.
  Result<BodyTrack> track = MakeBodyTrack(m, *map);
  EXPECT_FALSE(track.ok());
}

// CesiumMan: names say the limb and the side ("leg_joint_L_2",
// "Skeleton_arm_joint_R__3_") but not the part, so every part comes from
// topology; the rest pose (offsets under identity rotations: glTF's rest
// rotations are in the frames) crosses the legs, so the sides disagree
// with the names there, each disagreement a x0.8 in the confidence.
TEST(GameRigMapping, CesiumManMapsWithItsDoubtsNamed) {
  const Motion& m = FirstClip("CesiumMan.glb");
  ASSERT_GT(m.num_frames, 0);
  Result<SkeletonMapping> map = MapSkeleton(m);
  ASSERT_TRUE(map.ok()) << map.status().message();
  EXPECT_TRUE(map->complete());
  const std::pair<BodyPart, const char*> expected[] = {
      {BodyPart::kPelvis, "Skeleton_torso_joint_1"},
      {BodyPart::kSpineUpper, "torso_joint_3"},
      {BodyPart::kHead, "Skeleton_neck_joint_2"},
      {BodyPart::kUpperArmL, "Skeleton_arm_joint_L__4_"},
      {BodyPart::kHandL, "Skeleton_arm_joint_L__2_"},
      {BodyPart::kUpperArmR, "Skeleton_arm_joint_R"},
      {BodyPart::kHandR, "Skeleton_arm_joint_R__3_"},
      {BodyPart::kThighL, "leg_joint_L_1"},
      {BodyPart::kFootL, "leg_joint_L_3"},
      {BodyPart::kToeL, "leg_joint_L_5"},
      {BodyPart::kThighR, "leg_joint_R_1"},
      {BodyPart::kShinR, "leg_joint_R_2"},
  };
  for (const auto& [part, joint] : expected)
    EXPECT_EQ(Joint(m, *map, part), joint) << BodyPartName(part);
  EXPECT_EQ(map->parts[PartIndex(BodyPart::kClavicleL)].method, "interpolated");
  const std::string w = Joined(map->warnings);
  EXPECT_TRUE(Contains(w, "the legs named left sits on the right")) << w;
  EXPECT_TRUE(Contains(w, "the arms named left sits on the right")) << w;
  EXPECT_TRUE(Contains(w, "mapped by topology and geometry alone")) << w;
  // Measured 0.516: topology 0.8 and interpolation 0.85 per part, times
  // 0.8 twice for the sides.
  EXPECT_GT(map->confidence, 0.45);
  EXPECT_LT(map->confidence, 0.6);
  // Encodable: the canonical body track and the model's features.
  Result<PreparedTake> prepared = PrepareMotion(m, 30, &*map);
  ASSERT_TRUE(prepared.ok()) << prepared.status().message();
  EXPECT_GT(prepared->num_frames, 50);  // 1.96 s at 30 fps
}

// Fox: its front legs are named arms (b_LeftUpperArm_09 ...), so only the
// pose tells: a horizontal spine and four limbs of similar length down.
TEST(GameRigMapping, FoxIsNotAHumanoid) {
  const Motion& m = FirstClip("Fox.glb");
  ASSERT_GT(m.num_frames, 0);
  for (bool partial : {false, true}) {
    MapOptions o;
    o.allow_partial = partial;
    Result<SkeletonMapping> map = MapSkeleton(m, o);
    ASSERT_FALSE(map.ok()) << "partial " << partial;
    const std::string msg = map.status().message();
    EXPECT_TRUE(Contains(msg,
                         "cannot map the skeleton onto the canonical "
                         "body: not a humanoid: four limbs of similar "
                         "length (front 42.4, hind 52.7 file units)"))
        << msg;
    EXPECT_TRUE(Contains(msg, "in 16 of 16 frames sampled: a quadruped"))
        << msg;
    EXPECT_FALSE(Contains(msg, "no arm chains")) << msg;
  }
}

TEST(GameRigMapping, MannequinyMapsByName) {
  const Motion& m = FirstClip("mannequiny.glb");
  Result<SkeletonMapping> map = MapSkeleton(m);
  ASSERT_TRUE(map.ok()) << map.status().message();
  EXPECT_EQ(Joint(m, *map, BodyPart::kToeL), "ball.l");
  EXPECT_EQ(Joint(m, *map, BodyPart::kShinR), "calf.r");
  EXPECT_GT(map->confidence, 0.98);  // measured 0.993
}

}  // namespace
}  // namespace mocapdb
