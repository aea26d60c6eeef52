#include "engine/motion/motion_ops.h"

#include <gtest/gtest.h>

#include <cstring>

#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "tests/motion/motion_compare.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::CompareMotions;

Motion Load(const std::string& path) {
  Result<Motion> m = ReadBvhFile(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? std::move(m).value() : Motion{};
}

// Exactly equal, allowing a quaternion to be negated (the same rotation).
bool IdenticalUpToQuaternionSign(const Motion& a, const Motion& b) {
  if (a.rotations.size() != b.rotations.size()) return false;
  for (std::size_t i = 0; i < a.rotations.size(); ++i) {
    const auto& qa = a.rotations[i].coeffs();
    const auto& qb = b.rotations[i].coeffs();
    if ((qa != qb && qa != -qb) || a.translations[i] != b.translations[i]) {
      return false;
    }
  }
  return true;
}

bool BitIdentical(const Motion& a, const Motion& b) {
  if (a.rotations.size() != b.rotations.size()) return false;
  for (std::size_t i = 0; i < a.rotations.size(); ++i) {
    if (std::memcmp(a.rotations[i].coeffs().data(),
                    b.rotations[i].coeffs().data(), 4 * sizeof(double)) != 0 ||
        std::memcmp(a.translations[i].data(), b.translations[i].data(),
                    3 * sizeof(double)) != 0) {
      return false;
    }
  }
  return true;
}

TEST(ResampleTest, SameRateIsACopy) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().at(3));
  Result<Motion> r = Resample(m, m.fps);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(BitIdentical(m, *r));
}

TEST(ResampleTest, CoincidentFramesAreExactBothWays) {
  const Motion m = Load(::mocapdb::testing::CmuFiles().at(0));
  Result<Motion> down = Resample(m, 30);
  ASSERT_TRUE(down.ok());
  EXPECT_EQ(down->fps, 30);
  EXPECT_EQ(down->num_frames, (m.num_frames - 1) / 4 + 1);
  for (int i = 0; i < down->num_frames; ++i) {
    for (int j = 0; j < m.num_joints(); ++j) {
      ASSERT_EQ(down->rotation(i, j).coeffs(), m.rotation(4 * i, j).coeffs());
      ASSERT_EQ(down->translation(i, j), m.translation(4 * i, j));
    }
  }
  Result<Motion> up = Resample(*down, 120);
  ASSERT_TRUE(up.ok());
  EXPECT_EQ(up->num_frames, 4 * (down->num_frames - 1) + 1);
  for (int i = 0; i < down->num_frames; ++i) {
    ASSERT_EQ(up->rotation(4 * i, 5).coeffs(), down->rotation(i, 5).coeffs());
  }
  // In between, the rotation lies on the arc between its neighbours.
  const Eigen::Quaterniond a = down->rotation(10, 3), b = down->rotation(11, 3);
  const Eigen::Quaterniond mid = up->rotation(42, 3);
  EXPECT_NEAR(QuaternionAngleBetween(a, mid) + QuaternionAngleBetween(mid, b),
              QuaternionAngleBetween(a, b), 1e-9);
}

// 120 -> 30 -> 120 Hz drops the motion's content above 15 Hz. On the CMU
// takes (a stylised walk with hops) the joint position error measures
// 0.05-0.06 cm mean and 2.4-2.7 cm worst (at the fastest hand and toe
// motion); the bound is 0.15 cm mean and 4 cm worst.
TEST(ResampleTest, DownAndUpStaysWithinStatedBound) {
  for (const std::string& path : ::mocapdb::testing::CmuFiles()) {
    const Motion m = Load(path);
    const UnitsGuess units = GuessUnits(m, DetectUpAxis(m));
    ASSERT_EQ(units.unit, "cmu");
    Result<Motion> down = Resample(m, 30);
    ASSERT_TRUE(down.ok());
    Result<Motion> up = Resample(*down, 120);
    ASSERT_TRUE(up.ok());
    const GlobalPositions a = ComputeGlobalPositions(m);
    const GlobalPositions b = ComputeGlobalPositions(*up);
    double sum = 0, worst = 0;
    long long n = 0;
    for (int f = 0; f < up->num_frames; ++f) {
      for (int j = 0; j < m.num_joints(); ++j) {
        const double e =
            (a.at(f, j) - b.at(f, j)).norm() * units.meters_per_unit;
        sum += e;
        worst = std::max(worst, e);
        ++n;
      }
    }
    const double mean_cm = 100 * sum / n, worst_cm = 100 * worst;
    std::printf(
        "%s: 120->30->120 Hz position error mean %.3f cm, max %.3f cm\n",
        path.c_str(), mean_cm, worst_cm);
    EXPECT_LT(mean_cm, 0.15) << path;
    EXPECT_LT(worst_cm, 4.0) << path;
  }
}

TEST(ResampleTest, RejectsBadRates) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().at(0));
  for (double fps : {0.0, -30.0, std::nan(""), 1e300}) {
    EXPECT_FALSE(Resample(m, fps).ok()) << fps;
  }
}

TEST(TrimTest, FramesAndSeconds) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().at(0));
  Result<Motion> t = TrimFrames(m, 10, 40);
  ASSERT_TRUE(t.ok());
  EXPECT_EQ(t->num_frames, 30);
  EXPECT_EQ(t->rotation(0, 4).coeffs(), m.rotation(10, 4).coeffs());
  EXPECT_EQ(t->translation(29, 1), m.translation(39, 1));
  Result<Motion> s = TrimSeconds(m, 1.0, 2.0);  // frames 30..59 at 30 fps
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->num_frames, 30);
  EXPECT_EQ(s->rotation(0, 2).coeffs(), m.rotation(30, 2).coeffs());
  // Errors say what was wrong.
  Result<Motion> bad = TrimFrames(m, 50, 40);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("[50, 40) is empty or outside"),
            std::string::npos);
  Result<Motion> late = TrimSeconds(m, 1.0, 100.0);
  ASSERT_FALSE(late.ok());
  EXPECT_NE(late.status().message().find("is outside the take (0–4.267 s)"),
            std::string::npos)
      << late.status().message();
  EXPECT_FALSE(TrimSeconds(m, 2.0, 1.0).ok());
  EXPECT_FALSE(TrimSeconds(m, 1.0, 1.01).ok());  // under one frame
}

// The canonical form of a window must not depend on where in the world, or
// facing which way, the take was captured.
TEST(CanonicalizeTest, InvariantToYawAndGroundTranslation) {
  for (const std::string& path : {::mocapdb::testing::BandaiFiles().at(40),
                                  ::mocapdb::testing::BandaiFiles().at(150),
                                  ::mocapdb::testing::CmuFiles().at(2)}) {
    const Motion m = Load(path);
    const UpAxis up = DetectUpAxis(m);
    const UnitsGuess units = GuessUnits(m, up);
    ASSERT_GT(units.meters_per_unit, 0) << path;
    const int ref = FindReferenceJoint(m.skeleton);
    // 90 degrees about up, 3 m along each ground axis.
    Eigen::Vector3d shift =
        Eigen::Vector3d::Constant(3.0 / units.meters_per_unit);
    shift -= up.up * up.up.dot(shift);
    const Motion moved =
        TransformWorld(m, YawQuaternion(kPi / 2, up.up), shift);
    const int window = static_cast<int>(2 * m.fps);
    const int stride = static_cast<int>(0.5 * m.fps);
    int windows = 0;
    for (int start = 0; start + window <= m.num_frames; start += stride) {
      Result<Motion> a = TrimFrames(m, start, start + window);
      Result<Motion> b = TrimFrames(moved, start, start + window);
      ASSERT_TRUE(a.ok() && b.ok());
      CanonicalFrame frame_a, frame_b;
      const Motion ca = Canonicalize(*a, up.up, ref, &frame_a);
      const Motion cb = Canonicalize(*b, up.up, ref, &frame_b);
      const auto diff = CompareMotions(ca, cb);
      ASSERT_LE(DegToRad(diff.max_angle_deg), 1e-4) << path << " @" << start;
      ASSERT_LE(diff.max_translation, 1e-4) << path << " @" << start;
      EXPECT_NEAR(
          std::remainder(frame_b.heading_rad - frame_a.heading_rad, 2 * kPi),
          kPi / 2, 1e-9);
      // The reference joint starts on the up axis, with zero heading.
      std::vector<Eigen::Vector3d> pos(ca.num_joints());
      std::vector<Eigen::Quaterniond> rot(ca.num_joints());
      ForwardKinematicsFrame(ca.skeleton, ca.rotations.data(),
                             ca.translations.data(), pos.data(), rot.data());
      EXPECT_LT((pos[ref] - up.up * up.up.dot(pos[ref])).norm(), 1e-9);
      EXPECT_NEAR(HeadingRad(rot[ref], up.up), 0.0, 1e-9);
      ++windows;
    }
    EXPECT_GT(windows, 3) << path;
  }
}

TEST(MirrorTest, FindsPartnersByName) {
  const Motion cmu = Load(::mocapdb::testing::CmuFiles().at(0));
  const auto p = FindMirrorPartners(cmu.skeleton);
  auto partner_of = [&](const char* name) {
    return cmu.skeleton.joints[p[cmu.skeleton.FindJoint(name)]].name;
  };
  EXPECT_EQ(partner_of("LeftHip"), "RightHip");
  EXPECT_EQ(partner_of("LHipJoint"), "RHipJoint");
  EXPECT_EQ(partner_of("lhand"), "rhand");
  EXPECT_EQ(partner_of("RThumb"), "LThumb");
  EXPECT_EQ(partner_of("lowerback"), "lowerback");
  EXPECT_EQ(partner_of("Head"), "Head");
  const Motion bandai = Load(::mocapdb::testing::BandaiFiles().at(0));
  const auto q = FindMirrorPartners(bandai.skeleton);
  EXPECT_EQ(bandai.skeleton.joints[q[bandai.skeleton.FindJoint("Hand_L")]].name,
            "Hand_R");
}

TEST(MirrorTest, TwiceIsTheIdentityOnEveryFile) {
  for (const std::string& path : ::mocapdb::testing::AllSharedBvhFiles()) {
    const Motion m = Load(path);
    const MirrorMap map = BuildMirrorMap(m, DetectUpAxis(m).axis);
    ASSERT_GT(map.num_pairs, 7) << path;
    const Motion once = Mirror(m, map);
    EXPECT_GT(CompareMotions(m, once).max_angle_deg, 1.0) << path;
    EXPECT_TRUE(IdenticalUpToQuaternionSign(m, Mirror(once, map))) << path;
  }
}

// Mirrored joint positions are the world reflection of the partner joint's,
// up to the skeleton's own left/right asymmetry: rotations keep lengths, so a
// joint can be off by at most the sum, along its chain, of how far each rest
// offset is from the reflection of its partner's.
TEST(MirrorTest, PositionsAreReflectedPartnersWithinSkeletonAsymmetry) {
  for (const std::string& path : {::mocapdb::testing::BandaiFiles().at(100),
                                  ::mocapdb::testing::CmuFiles().at(1)}) {
    const Motion m = Load(path);
    const Skeleton& s = m.skeleton;
    const UpAxis up = DetectUpAxis(m);
    const MirrorMap map = BuildMirrorMap(m, up.axis);
    const int nj = m.num_joints();
    std::vector<double> bound(nj, 0.0);
    for (int j = 1; j < nj; ++j) {
      const Joint& joint = s.joints[j];
      double mismatch = 0;
      if (joint.num_position_channels() == 0) {
        mismatch = (joint.offset -
                    ApplyMirrorReflection(map.flip_axis[joint.parent],
                                          s.joints[map.partner[j]].offset))
                       .norm();
      }
      bound[j] = bound[joint.parent] + mismatch;
    }
    const Motion mirrored = Mirror(m, map);
    const GlobalPositions a = ComputeGlobalPositions(m);
    const GlobalPositions b = ComputeGlobalPositions(mirrored);
    double worst_excess = -1e300, worst_error = 0;
    for (int f = 0; f < m.num_frames; ++f) {
      for (int j = 0; j < nj; ++j) {
        Eigen::Vector3d want = a.at(f, map.partner[j]);
        want[map.world_axis] = -want[map.world_axis];
        const double error = (b.at(f, j) - want).norm();
        worst_error = std::max(worst_error, error);
        worst_excess = std::max(worst_excess, error - bound[j]);
      }
    }
    std::printf(
        "%s: mirrored positions within %.4f units of the reflected "
        "partners (largest asymmetry bound %.4f)\n",
        path.c_str(), worst_error,
        *std::max_element(bound.begin(), bound.end()));
    EXPECT_LE(worst_excess, 1e-9) << path;
  }
}

// On a walk, each side moves like the other half a cycle later, so the
// mirrored local rotations should look like the original ones of the same
// joint: a twist flipped by 180 degrees would show up as a huge mean angle.
TEST(MirrorTest, MirroredRotationsResembleTheOtherSide) {
  std::string walk;
  for (const auto& f : ::mocapdb::testing::BandaiFiles()) {
    if (f.find("walk_normal") != std::string::npos) walk = f;
  }
  ASSERT_FALSE(walk.empty());
  const Motion m = Load(walk);
  const MirrorMap map = BuildMirrorMap(m, DetectUpAxis(m).axis);
  const Motion mirrored = Mirror(m, map);
  for (int j = 0; j < m.num_joints(); ++j) {
    if (map.partner[j] == j) continue;
    double sum = 0;
    for (int f = 0; f < m.num_frames; ++f) {
      sum += QuaternionAngleBetween(mirrored.rotation(f, j), m.rotation(f, j));
    }
    EXPECT_LT(RadToDeg(sum / m.num_frames), 45.0) << m.skeleton.joints[j].name;
  }
}

// Key poses every `step` frames of a real take (and its last frame).
Motion KeyPosesOf(const Motion& m, int step, std::vector<int>* frames) {
  for (int f = 0; f < m.num_frames; f += step) frames->push_back(f);
  if (frames->back() != m.num_frames - 1) frames->push_back(m.num_frames - 1);
  Motion keys;
  keys.skeleton = m.skeleton;
  keys.fps = m.fps;
  keys.Resize(static_cast<int>(frames->size()));
  for (std::size_t i = 0; i < frames->size(); ++i) {
    for (int j = 0; j < m.num_joints(); ++j) {
      keys.rotation(static_cast<int>(i), j) = m.rotation((*frames)[i], j);
      keys.translation(static_cast<int>(i), j) = m.translation((*frames)[i], j);
    }
  }
  return keys;
}

TEST(InterpolateKeyPosesTest, KeysExactlyAndSlerpBetween) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().front());
  std::vector<int> frames;
  const Motion keys = KeyPosesOf(m, 8, &frames);
  Result<Motion> r = InterpolateKeyPoses(keys, frames, m.fps);
  ASSERT_TRUE(r.ok()) << r.status().message();
  ASSERT_EQ(r->num_frames, m.num_frames);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    for (int j = 0; j < m.num_joints(); ++j) {
      EXPECT_EQ(r->rotation(frames[i], j).coeffs(),
                keys.rotation(static_cast<int>(i), j).coeffs());
      EXPECT_EQ(r->translation(frames[i], j),
                keys.translation(static_cast<int>(i), j));
    }
  }
  // Frame 2 of 8 between keys 0 and 1: SLERP at 0.25, lerp at 0.25.
  for (int j = 0; j < m.num_joints(); ++j) {
    const Eigen::Quaterniond want =
        Slerp(keys.rotation(0, j), keys.rotation(1, j), 0.25);
    EXPECT_LT(QuaternionAngleBetween(r->rotation(2, j), want), 1e-9);
    EXPECT_LT((r->translation(2, j) -
               (0.75 * keys.translation(0, j) + 0.25 * keys.translation(1, j)))
                  .norm(),
              1e-9);
  }
  // Keys at every frame give the take back.
  frames.clear();
  const Motion all = KeyPosesOf(m, 1, &frames);
  Result<Motion> same = InterpolateKeyPoses(all, frames, m.fps);
  ASSERT_TRUE(same.ok());
  EXPECT_TRUE(IdenticalUpToQuaternionSign(*same, m));
}

TEST(InterpolateKeyPosesTest, RejectsBadKeyFrames) {
  const Motion m = Load(::mocapdb::testing::BandaiFiles().front());
  std::vector<int> frames;
  const Motion keys = KeyPosesOf(m, 10, &frames);
  std::vector<int> late = frames;
  late[0] = 1;
  EXPECT_NE(
      InterpolateKeyPoses(keys, late, 30).status().message().find("frame 0"),
      std::string::npos);
  std::vector<int> back = frames;
  back[2] = back[1];
  EXPECT_NE(InterpolateKeyPoses(keys, back, 30)
                .status()
                .message()
                .find("does not come after"),
            std::string::npos);
  frames.pop_back();
  EXPECT_EQ(InterpolateKeyPoses(keys, frames, 30).status().code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mocapdb
