#include "engine/motion/bvh_reader.h"

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <sstream>

#include "tests/test_data.h"

namespace mocapdb {
namespace {

using ::mocapdb::testing::AllSharedBvhFiles;
using ::mocapdb::testing::BandaiFiles;
using ::mocapdb::testing::CmuFiles;

// Declared counts read with a regex, independently of the reader.
struct Declared {
  int joints = 0;
  int frames = -1;
};
Declared ScanDeclared(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  Declared d;
  static const std::regex kJoint(R"((^|\n)\s*(ROOT|JOINT)\s)");
  d.joints = static_cast<int>(
      std::distance(std::sregex_iterator(text.begin(), text.end(), kJoint),
                    std::sregex_iterator()));
  std::smatch m;
  static const std::regex kFrames(R"(Frames:\s*(\d+))");
  if (std::regex_search(text, m, kFrames)) d.frames = std::stoi(m[1]);
  return d;
}

TEST(BvhReaderTest, EverySharedFileParsesWithItsDeclaredCounts) {
  const auto files = AllSharedBvhFiles();
  ASSERT_EQ(files.size(), 177u) << "174 Bandai takes + 3 CMU takes";
  long long bandai_frames = 0;
  for (const std::string& path : files) {
    std::vector<std::string> warnings;
    Result<Motion> m = ReadBvhFile(path, {}, &warnings);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_TRUE(warnings.empty()) << path << ": " << warnings.front();
    const Declared d = ScanDeclared(path);
    EXPECT_EQ(m->num_joints(), d.joints) << path;
    EXPECT_EQ(m->num_frames, d.frames) << path;
    EXPECT_EQ(m->rotations.size(),
              static_cast<std::size_t>(m->num_frames) * m->num_joints());
    if (path.find("bandai1") != std::string::npos) {
      bandai_frames += m->num_frames;
      EXPECT_EQ(m->num_joints(), 22) << path;
      EXPECT_EQ(m->fps, 30.0) << path;
      EXPECT_EQ(m->skeleton.num_channels(), 22 * 6) << path;
    } else {
      EXPECT_EQ(m->num_joints(), 31) << path;
      EXPECT_EQ(m->fps, 120.0) << path;
    }
  }
  EXPECT_EQ(bandai_frames, 31914);
}

TEST(BvhReaderTest, DecodesCmuChannelsAndFirstFrame) {
  Result<Motion> m = ReadBvhFile(CmuFiles().at(0));
  ASSERT_TRUE(m.ok()) << m.status().message();
  const Joint& hips = m->skeleton.joints[0];
  EXPECT_EQ(hips.name, "Hips");
  EXPECT_EQ(hips.channels.size(), 6u);
  EXPECT_EQ(hips.rotation_order, EulerOrder::kZYX);
  EXPECT_EQ(m->skeleton.joints[1].channels.size(), 3u);
  // 131_01 frame 1 starts "5.2300 16.9002 -33.8986 -5.4029 9.8098 10.4956".
  EXPECT_NEAR(
      (m->translation(0, 0) - Eigen::Vector3d(5.23, 16.9002, -33.8986)).norm(),
      0, 1e-12);
  const Eigen::Quaterniond want = EulerToQuaternion(
      Eigen::Vector3d(DegToRad(-5.4029), DegToRad(9.8098), DegToRad(10.4956)),
      EulerOrder::kZYX);
  EXPECT_LT(QuaternionAngleBetween(m->rotation(0, 0), want), 1e-12);
  EXPECT_EQ(m->skeleton.end_sites.size(), 7u);
}

TEST(BvhReaderTest, KeepsTranslationChannelsOnNonRootJoints) {
  Result<Motion> m = ReadBvhFile(BandaiFiles().at(0));
  ASSERT_TRUE(m.ok()) << m.status().message();
  const int spine = m->skeleton.FindJoint("Spine");
  ASSERT_GE(spine, 0);
  EXPECT_EQ(m->skeleton.joints[spine].num_position_channels(), 3);
  // Bandai's first data line has Spine's position as 15.7357 5.1072e-06 ...
  EXPECT_NEAR(m->translation(0, spine).x(), 15.7357, 1e-12);
  EXPECT_NEAR(m->translation(0, spine).y(), 5.1072e-06, 1e-18);
}

constexpr const char* kTiny =
    "HIERARCHY\n"
    "ROOT Hips\n"
    "{\n"
    "  OFFSET 0 0 0\n"
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
    "  JOINT Left Up Leg\n"
    "  {\n"
    "    OFFSET 1 -2 0\n"
    "    CHANNELS 3 Xrotation Yrotation Zrotation\n"
    "    JOINT mixamorig:Knee.L\n"
    "    {\n"
    "      OFFSET 0 -4 0\n"
    "      CHANNELS 4 Yrotation Xposition Yposition Zposition\n"
    "      End Site\n"
    "      {\n"
    "        OFFSET 0 -1 0\n"
    "      }\n"
    "    }\n"
    "  }\n"
    "}\n"
    "MOTION\n"
    "Frames: 2\n"
    "Frame Time: .0333333\n"
    "1 2 3 10 20 30 1 2 3 90 5 6 7\n"
    "-1 -2 -3 -10 -20 -30 -1 -2 -3 -90 -5 -6 -7\n";

void ExpectTinyMotion(const Result<Motion>& m, const std::string& label) {
  ASSERT_TRUE(m.ok()) << label << ": " << m.status().message();
  ASSERT_EQ(m->num_joints(), 3) << label;
  EXPECT_EQ(m->num_frames, 2) << label;
  EXPECT_EQ(m->fps, 30.0) << label;
  EXPECT_EQ(m->skeleton.joints[1].name, "Left Up Leg") << label;
  EXPECT_EQ(m->skeleton.joints[2].name, "mixamorig:Knee.L") << label;
  EXPECT_EQ(m->skeleton.joints[1].rotation_order, EulerOrder::kXYZ) << label;
  // One rotation channel: the order starts with it.
  EXPECT_EQ(m->skeleton.joints[2].rotation_order, EulerOrder::kYXZ) << label;
  ASSERT_EQ(m->skeleton.end_sites.size(), 1u);
  EXPECT_EQ(m->skeleton.end_sites[0].parent, 2);
  EXPECT_EQ(m->translation(1, 2), Eigen::Vector3d(-5, -6, -7)) << label;
  EXPECT_EQ(m->translation(0, 1), Eigen::Vector3d(1, -2, 0)) << label;
  const Eigen::Quaterniond want = AxisQuaternion(1, DegToRad(-90));
  EXPECT_LT(QuaternionAngleBetween(m->rotation(1, 2), want), 1e-12) << label;
}

TEST(BvhReaderTest, AcceptsLayoutVariants) {
  const std::string base = kTiny;
  auto replace_all = [](std::string s, const std::string& from,
                        const std::string& to) {
    for (std::size_t at = 0; (at = s.find(from, at)) != std::string::npos;
         at += to.size()) {
      s.replace(at, from.size(), to);
    }
    return s;
  };
  const std::pair<std::string, std::string> variants[] = {
      {"LF", base},
      {"CRLF", replace_all(base, "\n", "\r\n")},
      {"CR only", replace_all(base, "\n", "\r")},
      {"tabs", replace_all(base, "  ", "\t")},
      {"BOM", "\xEF\xBB\xBF" + base},
      {"no final newline", base.substr(0, base.size() - 1)},
      {"blank lines", replace_all(base, "\n", "\n\n \t\n")},
      {"values wrapped", replace_all(base, "10 20 30 ", "10\n20\n30\n")},
      {"glued Frames", replace_all(base, "Frames: 2", "Frames:2")},
      {"brace on name line", replace_all(base, "ROOT Hips\n{", "ROOT Hips {")},
      {"lower-case keywords", replace_all(base, "End Site", "end site")},
  };
  for (const auto& [label, text] : variants) {
    ExpectTinyMotion(ParseBvh(text, label), label);
  }
}

TEST(BvhReaderTest, FrameCountPolicy) {
  const std::string base = kTiny;
  std::string three = base;
  three.replace(three.find("Frames: 2"), 9, "Frames: 3");
  // Strict (default): the data must match.
  Result<Motion> strict = ParseBvh(three, "three.bvh");
  ASSERT_FALSE(strict.ok());
  EXPECT_NE(strict.status().message().find("ends inside frame 3 of 3"),
            std::string::npos)
      << strict.status().message();
  // Trust data: the two real frames are kept, with a warning.
  BvhReadOptions trust;
  trust.frame_count_policy = BvhReadOptions::FrameCountPolicy::kTrustData;
  std::vector<std::string> warnings;
  Result<Motion> m = ParseBvh(three, "three.bvh", trust, &warnings);
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 2);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("declares 3 frames but the data holds 2"),
            std::string::npos)
      << warnings[0];
  // More frames than declared: also accepted under kTrustData.
  std::string one = base;
  one.replace(one.find("Frames: 2"), 9, "Frames: 1");
  warnings.clear();
  Result<Motion> extra = ParseBvh(one, "one.bvh", trust, &warnings);
  ASSERT_TRUE(extra.ok()) << extra.status().message();
  EXPECT_EQ(extra->num_frames, 2);
  EXPECT_EQ(warnings.size(), 1u);
  // A partial trailing frame is an error under both policies.
  Result<Motion> partial = ParseBvh(base + "1 2 3\n", "partial.bvh", trust);
  ASSERT_FALSE(partial.ok());
  EXPECT_NE(partial.status().message().find("ends inside frame 3"),
            std::string::npos)
      << partial.status().message();
}

// A take needs a frame; a hierarchy alone (how the library stores
// skeletons) is read only when asked for.
TEST(BvhReaderTest, ZeroFramesIsARestPoseOnlyWhenAllowed) {
  std::string text = kTiny;
  text =
      text.substr(0, text.find("Frames: 2")) + "Frames: 0\nFrame Time: 0.01\n";
  Result<Motion> take = ParseBvh(text, "rest.bvh");
  ASSERT_FALSE(take.ok());
  EXPECT_NE(take.status().message().find("'Frames: 0': the take has no motion"),
            std::string::npos)
      << take.status().message();
  BvhReadOptions hierarchy_only;
  hierarchy_only.allow_no_frames = true;
  Result<Motion> m = ParseBvh(text, "rest.bvh", hierarchy_only);
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 0);
  EXPECT_EQ(m->fps, 100.0);
}

TEST(BvhReaderTest, MissingFileIsAnIoError) {
  Result<Motion> m = ReadBvhFile("/nonexistent/dir/take.bvh");
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), StatusCode::kIoError);
  EXPECT_NE(m.status().message().find("/nonexistent/dir/take.bvh: cannot open"),
            std::string::npos);
}

TEST(BvhReaderTest, SnapsFrameTimesToRoundRates) {
  EXPECT_EQ(FpsFromFrameTime(0.0333333), 30.0);
  EXPECT_EQ(FpsFromFrameTime(0.0083333), 120.0);
  EXPECT_EQ(FpsFromFrameTime(1.0 / 29.97), 29.97);
  EXPECT_EQ(FpsFromFrameTime(0.04), 25.0);
  EXPECT_EQ(FpsFromFrameTime(0.03333), 30.0);  // five digits still snap
  EXPECT_NEAR(FpsFromFrameTime(0.0123), 81.300813, 1e-6);  // not near a rate
}

}  // namespace
}  // namespace mocapdb
