// The FBX and glTF readers on the shared interchange files: the CMU takes in
// three formats hold the same world joint positions; Blender's own readings
// of the open/ files agree with mocapdb's; the negative files get their
// messages. Reads in-process unless a test is about isolation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <map>
#include <set>

#include "engine/io/isolated_reader.h"
#include "engine/io/motion_file.h"
#include "engine/io/scene_clips.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/rotations.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

std::string Interchange(const std::string& rel) {
  return testing::SharedDataDir() + "/interchange/" + rel;
}

MotionReadOptions InProcess() {
  MotionReadOptions o;
  o.isolate = false;
  return o;
}

MotionFile MustRead(const std::string& path,
                    const MotionReadOptions& o = InProcess()) {
  Result<MotionFile> f = ReadMotionFile(path, o);
  EXPECT_TRUE(f.ok()) << f.status().message();
  return f.ok() ? std::move(f).value() : MotionFile{};
}

// Largest distance (in the BVH's units) between same-named joints of two
// motions, frame by frame, after scaling b's positions by b_scale.
struct Diff {
  double max = 0;
  int joints = 0, frames = 0;
  std::string worst;
};
Diff CompareByName(const Motion& a, const Motion& b, double b_scale,
                   int b_offset = 0) {
  const GlobalPositions pa = ComputeGlobalPositions(a),
                        pb = ComputeGlobalPositions(b);
  Diff d;
  d.frames = std::min(a.num_frames, b.num_frames - b_offset);
  for (int ja = 0; ja < a.num_joints(); ++ja) {
    const int jb = b.skeleton.FindJoint(a.skeleton.joints[ja].name);
    if (jb < 0) continue;
    ++d.joints;
    for (int f = 0; f < d.frames; ++f) {
      const double e =
          (pa.at(f, ja) - b_scale * pb.at(f + b_offset, jb)).norm();
      if (e > d.max) {
        d.max = e;
        d.worst = a.skeleton.joints[ja].name + " frame " + std::to_string(f);
      }
    }
  }
  return d;
}

class CmuInterchange : public ::testing::TestWithParam<std::string> {};

// Blender read the BVH at scale 1 (one BVH unit = one metre) and wrote FBX
// in centimetres (UnitScaleFactor 1) and glTF in metres: after each file's
// stated unit the GLB's joints sit where the BVH's do, within 1 mm, every
// frame (measured: 0.03-0.06 mm).
//
// The FBX files do not, and the writer is the reason (checked twice):
// - Every key of every AnimationCurve in the three files has KeyAttrFlags
//   0x6104: interpolation LINEAR (0x4; the 0x100/0x2000/0x4000 tangent bits
//   mean nothing for linear keys) and zero slopes in KeyAttrDataFloat, so
//   lerping the keys, as Assimp does, is FBX's own evaluation.
// - Blender's exporter simplifies its baked curves (factor 1.0): it drops a
//   sample within 0.1% of (|value| + |last key|) of the last kept key
//   (fbx_utils.py, simplify). 131_01's Hips sit ~29 BVH units from the origin,
//   so a 0.047 rise is dropped: its Y curve keeps frames 463 and 479 only, and
//   the lerp misses the BVH by 8.75 cm at frame 471.
// - Blender 3.4.1's own FBX importer reads the same: 8.745 cm off the BVH
//   there (mocapdb 8.746), worst 10.78/10.16/22.55 cm over all joints and
//   frames (mocapdb 10.77/10.17/22.52); Blender and mocapdb agree within
//   0.9 mm at that frame, within 8.6 mm anywhere (Blender drifts late in
//   131_01; mocapdb equals the file's keys on keyed frames).
// So the bounds below are the measured worst per take with a 5% margin,
// and the Hips case pins the reader to the file's own value.
TEST_P(CmuInterchange, SameWorldPositionsAsTheBvh) {
  const std::string take = GetParam();
  Result<Motion> bvh =
      ReadBvhFile(testing::SharedDataDir() + "/cmu131/" + take + ".bvh");
  ASSERT_TRUE(bvh.ok()) << bvh.status().message();
  for (const std::string ext : {".fbx", ".glb"}) {
    const std::string path = Interchange("cmu/cmu_" + take + ext);
    const MotionFile f = MustRead(path);
    ASSERT_EQ(f.clips.size(), 1u) << path;
    const Motion& m = f.clips[0].motion;
    EXPECT_EQ(f.up_axis, 1) << path;
    EXPECT_EQ(m.fps, 120.0) << path;
    EXPECT_NEAR(m.num_frames, bvh->num_frames, 1) << path;
    const Diff d = CompareByName(*bvh, m, f.meters_per_unit);
    EXPECT_EQ(d.joints, bvh->num_joints()) << path;
    EXPECT_GE(d.frames, bvh->num_frames - 1) << path;
    const std::map<std::string, double> fbx_bound = {
        {"131_01", 0.113}, {"131_02", 0.107}, {"131_03", 0.237}};
    EXPECT_LT(d.max, ext == ".glb" ? 1e-3 : fbx_bound.at(take))
        << path << ": worst " << d.worst;
    if (ext == ".fbx" && take == "131_01") {
      const GlobalPositions pb = ComputeGlobalPositions(*bvh);
      const GlobalPositions pf = ComputeGlobalPositions(m);
      const int hips = m.skeleton.FindJoint("Hips");
      ASSERT_GE(hips, 0);
      EXPECT_NEAR((pb.at(471, 0) - f.meters_per_unit * pf.at(471, hips)).norm(),
                  0.08746, 0.0005);
    }
    std::printf("%s: %s, %d frames, max %.3g m (%s)\n", path.c_str(),
                f.format_detail.c_str(), m.num_frames, d.max, d.worst.c_str());
  }
}

INSTANTIATE_TEST_SUITE_P(Takes, CmuInterchange,
                         ::testing::Values("131_01", "131_02", "131_03"));

// Ten animations: six of 0.58-1.5 s are clips, four of 0.21-0.46 s are
// skipped with a note each (the 0.5 s floor every take and query has). The
// issue's "ingests as 10 takes" contradicts that floor: Blender 3.4.1's
// importer sees the same spans (actions over frames 0.8-5.8 and 0.8-11.8
// at 24 fps: 5 and 11 intervals), and even counting frames inclusively the
// two 6-key clips last 0.25 s. No frame is lost: the floor wins.
TEST(GltfReader, MannequinyHoldsTenNamedClips) {
  const MotionFile f = MustRead(Interchange("open/mannequiny.glb"));
  ASSERT_EQ(f.clips.size(), 6u);
  ASSERT_EQ(f.notes.size(), 4u);
  std::string notes;
  for (const std::string& note : f.notes) {
    EXPECT_NE(note.find("shorter than 0.5 s (skipped)"), std::string::npos)
        << note;
    notes += note + "\n";
  }
  for (const char* n :
       {"'air_jump_root.001': 0.21 s",
        "'air_jump_anticipation_root.001': 0.21 s",
        "'fight_punch_root.001': 0.46 s", "'idle_to_fight_root.001': 0.46 s"})
    EXPECT_NE(notes.find(n), std::string::npos) << n << " in " << notes;
  std::set<std::string> names;
  for (const MotionClip& c : f.clips) {
    EXPECT_FALSE(c.name.empty());
    names.insert(c.name);
    EXPECT_GE(c.motion.duration_s(), 0.5 - 1e-9) << c.name;
  }
  EXPECT_EQ(names.size(), 6u);
  EXPECT_TRUE(names.count("idle_root.001") && names.count("run_root.001"))
      << ::testing::PrintToString(names);
  EXPECT_EQ(f.clips[0].motion.fps, 24.0);
  EXPECT_GE(f.clips[0].motion.skeleton.FindJoint("pelvis"), 0);
}

TEST(FbxReader, AsciiFileHoldsOneBvhFramePerSecond) {
  // cmu_131_01_ascii.fbx, written by Assimp 5.2.5's exporter from the binary
  // file, places key k at k seconds (KeyTime steps of 46186158554 ticks,
  // 1.0000 s) under TimeMode 24 fps, while its take's LocalStop says 8 s: the
  // writer used frame numbers as seconds. Read faithfully, the take lasts 8 s
  // and its second k holds the BVH's frame k (within the binary file's own
  // simplification error, see above): the writer is wrong, not the reader.
  const MotionFile f = MustRead(Interchange("cmu/cmu_131_01_ascii.fbx"));
  ASSERT_EQ(f.clips.size(), 1u);
  EXPECT_EQ(f.format_detail, "FBX 7.5 ASCII");
  const Motion& m = f.clips[0].motion;
  EXPECT_EQ(m.fps, 24.0);
  EXPECT_NEAR(m.duration_s(), 8.0, 1e-9);
  Result<Motion> bvh =
      ReadBvhFile(testing::SharedDataDir() + "/cmu131/131_01.bvh");
  ASSERT_TRUE(bvh.ok());
  const MotionFile bin = MustRead(Interchange("cmu/cmu_131_01.fbx"));
  const GlobalPositions pa = ComputeGlobalPositions(m);
  const GlobalPositions pb = ComputeGlobalPositions(bin.clips[0].motion);
  double worst = 0;
  for (int k = 0; k <= 8; ++k)
    for (int j = 0; j < m.num_joints(); ++j) {
      const int jb =
          bin.clips[0].motion.skeleton.FindJoint(m.skeleton.joints[j].name);
      ASSERT_GE(jb, 0);
      worst = std::max(
          worst, (pa.at(k * 24, j) - pb.at(k, jb)).norm() * f.meters_per_unit);
    }
  EXPECT_LT(worst, 1e-3);  // against the binary file it was written from
}

TEST(FbxReader, NegativeFilesGetTheirMessages) {
  struct Case {
    const char* file;
    StatusCode code;
    const char* says;
  } cases[] = {
      {"open/blender_279_sausage_6100_ascii.fbx", StatusCode::kUnsupported,
       "FBX 6.1 (6100) is older than FBX 7.1"},
      {"open/motionbuilder_actor_7700_ascii.fbx", StatusCode::kUnsupported,
       "no skeleton"},
      {"open/maya_human_ik_7400_ascii.fbx", StatusCode::kUnsupported,
       "joints and no animation"},
  };
  for (const Case& c : cases) {
    Result<MotionFile> f = ReadMotionFile(Interchange(c.file), InProcess());
    ASSERT_FALSE(f.ok()) << c.file;
    EXPECT_EQ(f.status().code(), c.code) << c.file;
    EXPECT_NE(f.status().message().find(c.says), std::string::npos)
        << f.status().message();
    EXPECT_NE(f.status().message().find(c.file), std::string::npos)
        << f.status().message();
  }
}

// A binary FBX's records are checked before Assimp reads them: Assimp 5.2
// aborts (an ai_assert) or reads past the buffer on some broken ones (the
// fuzzer found one). Each broken copy of a real file gets the reason and
// where; the file itself still reads.
TEST(FbxReader, BrokenBinaryRecordsAreRefusedBeforeAssimp) {
  std::string bytes;
  {
    std::ifstream in(Interchange("cmu/cmu_131_01.fbx"), std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  ASSERT_GT(bytes.size(), 1000u);
  ASSERT_TRUE(ParseMotionBytes(bytes, "whole.fbx", {}, InProcess()).ok());
  const auto put32 = [](std::string* b, std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) (*b)[at + i] = static_cast<char>(v >> (8 * i));
  };
  // FBX 7.4: the first record's end offset at byte 27, its property list
  // length at 35, its name's length at 39.
  struct Case {
    std::size_t at;
    std::uint32_t value;
    const char* says;
  } cases[] = {
      {27, static_cast<std::uint32_t>(bytes.size() + 100),
       "a record's end lies outside its parent at byte 27"},
      {27, 20, "a record's end lies outside its parent at byte 27"},
      {35, 1u << 30, "a record's properties run past it at byte 27"},
  };
  for (const Case& c : cases) {
    std::string broken = bytes;
    put32(&broken, c.at, c.value);
    Result<MotionFile> f =
        ParseMotionBytes(broken, "broken.fbx", {}, InProcess());
    ASSERT_FALSE(f.ok()) << c.says;
    EXPECT_EQ(f.status().code(), StatusCode::kParseError);
    EXPECT_EQ(f.status().message(),
              std::string("broken.fbx: malformed FBX: ") + c.says);
  }
  // Records nested past any real file's depth.
  std::string deep = bytes.substr(0, 27);
  const int levels = 100;
  const std::size_t record = 13 + 1;  // header, a 1-byte name, no properties
  const std::size_t total = 27 + levels * (record + 13);
  for (int d = 0; d < levels; ++d) {
    const std::size_t end = total - static_cast<std::size_t>(d) * 13;
    std::string r(12, '\0');  // end, no properties, an empty list
    put32(&r, 0, static_cast<std::uint32_t>(end));
    r += '\x01';  // a 1-byte name
    r += 'N';
    deep += r;
  }
  deep += std::string(static_cast<std::size_t>(levels) * 13, '\0');
  Result<MotionFile> f = ParseMotionBytes(deep, "deep.fbx", {}, InProcess());
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("malformed FBX: records nest too deep"),
            std::string::npos)
      << f.status().message();
}

TEST(FbxReader, KenneyTakeAt24Fps) {
  const MotionFile f =
      MustRead(Interchange("open/kenney_character_7700_binary.fbx"));
  ASSERT_EQ(f.clips.size(), 1u);
  EXPECT_EQ(f.clips[0].motion.fps, 24.0);
  EXPECT_NEAR(f.clips[0].motion.duration_s(), 20.0 / 24, 1e-6);
  EXPECT_GE(f.clips[0].motion.skeleton.FindJoint("Hips"), 0);
  EXPECT_LT(f.clips[0].motion.skeleton.FindJoint("characterMedium"), 0)
      << "a mesh node is not a joint";
}

// Blender's own reading (its FBX or glTF importer, then its BVH exporter at
// 24 fps) against mocapdb's: one fixed similarity (axes and units, fitted
// on the first frame's joints, centred) maps ours onto the reference; then
// every reference frame's joints agree within 1% of leg length, taken as
// half the reference's first-frame height (the proxy: no mapping needed).
struct ReferenceCase {
  const char* file;
  const char* clip;
  const char* reference;
  // Joints not compared, ",a,b,": where the reference cannot hold the
  // file's motion (the evidence is at the instantiation below).
  const char* exclude = ",";
};
class BlenderReference : public ::testing::TestWithParam<ReferenceCase> {};

TEST_P(BlenderReference, AgreesWithinOnePercentOfLegLength) {
  const ReferenceCase c = GetParam();
  Result<Motion> ref =
      ReadBvhFile(Interchange(std::string("blender-reference/") + c.reference));
  ASSERT_TRUE(ref.ok()) << ref.status().message();
  const MotionFile f = MustRead(Interchange(c.file));
  Result<const MotionClip*> clip = SelectClip(f, c.clip, c.file);
  ASSERT_TRUE(clip.ok()) << clip.status().message();
  const Motion& m = (*clip)->motion;
  const GlobalPositions pr = ComputeGlobalPositions(*ref),
                        pm = ComputeGlobalPositions(m);
  // Blender's BVH exporter writes position channels only on the bones at
  // the top of its tree: a joint whose translation the file animates below
  // that (kenney's RightKneeCtrl: 17 keys on Y and Z) keeps its rest offset
  // in the reference, so it and what hangs from it cannot agree.
  auto positions = [](const Joint& j) {
    for (ChannelType c : j.channels)
      if (c == ChannelType::kXposition || c == ChannelType::kYposition ||
          c == ChannelType::kZposition)
        return true;
    return false;
  };
  // Moving: by more than 0.25% of our height (0.5% of leg) over the clip;
  // smaller moves (key noise) stay within the 1% bound.
  double lo_y = 1e18, hi_y = -1e18;
  for (int k = 0; k < m.num_joints(); ++k) {
    lo_y = std::min(lo_y, pm.at(0, k).y());
    hi_y = std::max(hi_y, pm.at(0, k).y());
  }
  auto moves = [&](int k) {
    double most = 0;
    for (int f = 1; f < m.num_frames; ++f)
      most = std::max(most, (m.translation(f, k) - m.translation(0, k)).norm());
    return most > 0.0025 * (hi_y - lo_y);
  };
  std::string dropped;
  auto translation_lost = [&](int k) {
    for (int a = k; a > 0; a = m.skeleton.joints[a].parent) {
      const int r = ref->skeleton.FindJoint(m.skeleton.joints[a].name);
      if (r > 0 && positions(m.skeleton.joints[a]) && moves(a) &&
          !positions(ref->skeleton.joints[r]) &&
          ref->skeleton.joints[r].parent > 0)
        return true;
    }
    return false;
  };
  std::vector<std::pair<int, int>> pairs;  // reference joint, ours
  for (int j = 0; j < ref->num_joints(); ++j) {
    const std::string& name = ref->skeleton.joints[j].name;
    const int k = m.skeleton.FindJoint(name);
    if (k < 0 ||
        std::string(c.exclude).find("," + name + ",") != std::string::npos)
      continue;
    if (translation_lost(k)) {
      dropped += " " + name;
      continue;
    }
    pairs.push_back({j, k});
  }
  ASSERT_GE(pairs.size(), 15u);
  // Our frame at the reference frame's time. A clip starts at its first
  // key; Blender starts at 0 and holds the first key until its time
  // (CesiumMan's first key is at 1/24 s): `lead` reference frames, 0 or 1.
  const int lead =
      std::clamp(static_cast<int>(std::lround(ref->num_frames -
                                              m.duration_s() * ref->fps - 1)),
                 0, 1);
  auto ours_at = [&](int rf) {
    return std::clamp(
        static_cast<int>(std::lround((rf - lead) / ref->fps * m.fps)), 0,
        m.num_frames - 1);
  };
  auto centred = [&](const GlobalPositions& p, int frame, bool reference) {
    std::vector<Eigen::Vector3d> v;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (auto [a, b] : pairs) v.push_back(p.at(frame, reference ? a : b));
    for (const auto& x : v) mean += x / static_cast<double>(v.size());
    for (auto& x : v) x -= mean;
    return std::make_pair(v, mean);
  };
  const auto [r0, rmean] = centred(pr, 0, true);
  const auto [m0, mmean] = centred(pm, ours_at(0), false);
  double rn = 0, mn = 0;
  for (std::size_t i = 0; i < r0.size(); ++i)
    rn += r0[i].squaredNorm(), mn += m0[i].squaredNorm();
  const double scale = std::sqrt(rn / mn);
  std::vector<Eigen::Vector3d> m0s;
  for (const auto& x : m0) m0s.push_back(scale * x);
  const Eigen::Matrix3d rot = BestFitRotation(m0s, r0);
  double lo = 1e18, hi = -1e18;
  Eigen::Vector3d up = rot * Eigen::Vector3d::UnitY();  // ours is Y up
  for (auto [a, b] : pairs) {
    lo = std::min(lo, pr.at(0, a).dot(up));
    hi = std::max(hi, pr.at(0, a).dot(up));
  }
  const double leg = 0.5 * (hi - lo);
  double worst = 0;
  std::string where;
  std::map<std::string, double> per_joint;
  for (int rf = 0; rf < ref->num_frames; ++rf) {
    const int mf = ours_at(rf);
    for (auto [a, b] : pairs) {
      const Eigen::Vector3d mapped =
          rmean + rot * (scale * (pm.at(mf, b) - mmean));
      const double e = (mapped - pr.at(rf, a)).norm();
      per_joint[ref->skeleton.joints[a].name] =
          std::max(per_joint[ref->skeleton.joints[a].name], e);
      if (e > worst)
        worst = e,
        where = ref->skeleton.joints[a].name + " frame " + std::to_string(rf);
    }
  }
  std::printf(
      "%s: %zu joints, %d frames, scale %.4g, worst %.3g%% of leg (%s); "
      "translation not in the reference:%s\n",
      c.file, pairs.size(), ref->num_frames, scale, 100 * worst / leg,
      where.c_str(), dropped.c_str());
  for (const auto& [n, e] : per_joint)
    if (e > 0.005 * leg) std::printf("  %s %.3g%%\n", n.c_str(), 100 * e / leg);
  EXPECT_LT(worst, 0.01 * leg) << where;
}

INSTANTIATE_TEST_SUITE_P(
    Files, BlenderReference,
    // Measured: CesiumMan 0.76% of leg.
    //
    // mannequiny idle animates the scale of thigh.l (y 1.027-1.029, along
    // the bone), foot.l and ball.l (0.986-1.013). BVH has no scale, and
    // Blender's BVH exporter writes rotations over rest offsets: its own
    // posed armature (glTF importer, full scale inheritance) and the BVH it
    // wrote differ by 1.0-1.2 cm at calf.l, 2.2-2.4 cm at foot.l and
    // 2.6-2.8 cm at ball.l over the clip (blender -b, pose-bone heads of
    // both, every frame), the 2.4% mocapdb measured against it. The
    // reference is wrong there, so the joints below thigh.l are not
    // compared; thigh.r's 0.9% scale moves its children 0.4 cm, kept.
    ::testing::Values(
        ReferenceCase{"open/CesiumMan.glb", "", "CesiumMan.bvh"},
        // kenney: both knee IK controls are dropped by the rule above
        // (15% at RightKneeCtrl before). The thumbs and the first index
        // joints were still 1.9-2.5% off while the hands and the other
        // finger joints agree within 0.5%. Blender's own posed armature
        // (FBX importer, pose-bone heads at frames 1, 5, 9, 13, 17) equals
        // mocapdb's reading within 1 mm at LeftHandIndex1, LeftHand and
        // RightKneeCtrl, so its BVH export, not the reader, differs there
        // (how, not found: no scale and no moving translation). Not
        // compared:
        ReferenceCase{"open/kenney_character_7700_binary.fbx", "",
                      "kenney_character.bvh",
                      ",LeftHandIndex1,LeftHandThumb1,LeftHandThumb2,"
                      "LeftHandThumb2_end,RightHandIndex1,RightHandThumb1,"
                      "RightHandThumb2,RightHandThumb2_end,"},
        ReferenceCase{"open/mannequiny.glb", "idle_root.001",
                      "mannequiny_idle.bvh", ",calf.l,foot.l,ball.l,"}));

// The isolated read equals the in-process one bit for bit.
TEST(Isolation, ChildReadEqualsInProcessRead) {
  const std::string path = Interchange("cmu/cmu_131_02.glb");
  const MotionFile a = MustRead(path);
  const MotionFile b = MustRead(path, MotionReadOptions{});
  ASSERT_EQ(a.clips.size(), b.clips.size());
  EXPECT_EQ(a.format_detail, b.format_detail);
  EXPECT_EQ(a.clips[0].name, b.clips[0].name);
  EXPECT_EQ(a.clips[0].motion.num_frames, b.clips[0].motion.num_frames);
  EXPECT_EQ(a.clips[0].motion.skeleton.joints.size(),
            b.clips[0].motion.skeleton.joints.size());
  for (std::size_t i = 0; i < a.clips[0].motion.rotations.size(); ++i) {
    ASSERT_EQ(a.clips[0].motion.rotations[i].coeffs(),
              b.clips[0].motion.rotations[i].coeffs());
    ASSERT_EQ(a.clips[0].motion.translations[i],
              b.clips[0].motion.translations[i]);
  }
  // An error crosses the pipe with its code and message.
  Result<MotionFile> e =
      ReadMotionFile(Interchange("open/blender_279_sausage_6100_ascii.fbx"));
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kUnsupported);
  EXPECT_NE(e.status().message().find("older than FBX 7.1"), std::string::npos);
}

// A child that crashes, hangs, runs out of memory or answers garbage fails
// that file with the reason; the next file still reads.
TEST(Isolation, MisbehavingChildFailsOneFileOnly) {
  const std::string path = Interchange("cmu/cmu_131_01.fbx");
  struct Case {
    const char* fault;
    const char* says;
  } cases[] = {
      {"crash", "the FBX parser crashed (signal 11, SIGSEGV)"},
      {"hang", "the FBX parser took longer than 1 s"},
      {"garbage", "malformed answer"},
      {"exit", "exited with code 3"},
#ifndef MOCAPDB_SANITIZED
      {"oom", "ran out of memory"},
#endif
  };
  for (const Case& c : cases) {
    MotionReadOptions o;
    // 1 s to give up on the hang; the others finish (the oom case fills
    // 512 MiB page by page: 4 s wall on the loaded CI-like machine).
    o.timeout_s = std::string(c.fault) == "hang" ? 1 : 30;
    o.memory_limit_bytes = std::size_t{512} << 20;
    o.child_fault_for_tests = c.fault;
    Result<MotionFile> f = ReadMotionFile(path, o);
    ASSERT_FALSE(f.ok()) << c.fault;
    EXPECT_NE(f.status().message().find(c.says), std::string::npos)
        << c.fault << ": " << f.status().message();
    EXPECT_EQ(f.status().message().rfind(path, 0), 0u) << f.status().message();
    Result<MotionFile> next = ReadMotionFile(path);
    EXPECT_TRUE(next.ok()) << next.status().message();
  }
}

// One child reads file after file; one that failed is never reused: a
// reused child's failure is checked in a fresh child, then both are gone.
TEST(Isolation, ChildReadsFileAfterFileAndIsDroppedAfterAFailure) {
  const std::string glb = Interchange("cmu/cmu_131_01.glb");
  MustRead(glb, MotionReadOptions{});  // a child idle in the pool
  const IsolationStats s0 = GetIsolationStats();
  ASSERT_GE(s0.idle, 1);
  for (const char* f :
       {"cmu/cmu_131_02.fbx", "cmu/cmu_131_03.glb", "cmu/cmu_131_01.fbx"}) {
    const MotionFile a = MustRead(Interchange(f));
    const MotionFile b = MustRead(Interchange(f), MotionReadOptions{});
    ASSERT_EQ(a.clips.size(), 1u);
    ASSERT_EQ(b.clips.size(), 1u);
    EXPECT_EQ(a.clips[0].motion.rotations, b.clips[0].motion.rotations) << f;
    EXPECT_EQ(a.clips[0].motion.translations, b.clips[0].motion.translations)
        << f;
  }
  const IsolationStats s1 = GetIsolationStats();
  EXPECT_EQ(s1.spawned, s0.spawned);
  EXPECT_EQ(s1.reused, s0.reused + 3);

  MotionReadOptions crash;
  crash.child_fault_for_tests = "crash";
  Result<MotionFile> f = ReadMotionFile(glb, crash);
  ASSERT_FALSE(f.ok());
  EXPECT_NE(f.status().message().find("crashed (signal 11, SIGSEGV)"),
            std::string::npos)
      << f.status().message();
  const IsolationStats s2 = GetIsolationStats();
  EXPECT_EQ(s2.retried, s1.retried + 1);
  EXPECT_EQ(s2.spawned, s1.spawned + 1);  // the fresh child of the retry
  EXPECT_EQ(s2.idle, s1.idle - 1);        // neither went back

  // The next read starts a child; a parse error is a failure too: the
  // reused child that gave it and the fresh one that confirmed it are gone.
  EXPECT_TRUE(ReadMotionFile(glb).ok());
  const IsolationStats s3 = GetIsolationStats();
  EXPECT_EQ(s3.spawned, s2.spawned + 1);
  ASSERT_EQ(s3.idle, s2.idle + 1);
  Result<MotionFile> old =
      ReadMotionFile(Interchange("open/blender_279_sausage_6100_ascii.fbx"));
  ASSERT_FALSE(old.ok());
  EXPECT_NE(old.status().message().find("older than FBX 7.1"),
            std::string::npos);
  const IsolationStats s4 = GetIsolationStats();
  EXPECT_EQ(s4.retried, s3.retried + 1);
  EXPECT_EQ(s4.idle, s3.idle - 1);
  EXPECT_TRUE(ReadMotionFile(glb).ok());
  StopIdleReaders();
  EXPECT_EQ(GetIsolationStats().idle, 0);
  EXPECT_TRUE(ReadMotionFile(glb).ok());
}

// The sampling cursor is only a shortcut: forward, backward, jumping or
// standing still, every sample equals the one found by binary search.
TEST(SceneSampling, CursorGivesTheSameSamples) {
  KeyTrack tr;
  for (int k = 0; k < 50; ++k) {
    tr.times.push_back(0.1 * k + 0.03 * (k % 3));
    tr.values.push_back(
        Eigen::Vector4d(std::sin(k), std::cos(k), 0.5 * k, 1.0 + 0.1 * k));
  }
  std::size_t cursor_v = 0, cursor_r = 0;
  std::vector<double> ts;
  for (double t = -0.2; t < 5.2; t += 0.013) ts.push_back(t);  // forward
  for (double t : {4.0, 1.0, 1.0, 3.333, 0.05, 4.99, 6.0, -1.0, 2.5})
    ts.push_back(t);  // back, jumps, repeats, past both ends
  for (double t : ts) {
    EXPECT_EQ(SampleVector(tr, t, &cursor_v), SampleVector(tr, t)) << t;
    EXPECT_EQ(SampleRotation(tr, t, &cursor_r).coeffs(),
              SampleRotation(tr, t).coeffs())
        << t;
  }
}

}  // namespace
}  // namespace mocapdb
