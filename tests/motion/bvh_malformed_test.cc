// Malformed BVH inputs: each must give its specific reason at the right
// line (and column where it matters), never a crash or an assert.
#include <gtest/gtest.h>

#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "engine/motion/bvh_reader.h"

namespace mocapdb {
namespace {

const std::vector<std::string> kBase = {
    /* 1 */ "HIERARCHY",
    /* 2 */ "ROOT Hips",
    /* 3 */ "{",
    /* 4 */ "  OFFSET 0 0 0",
    /* 5 */
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
    /* 6 */ "  JOINT Chest",
    /* 7 */ "  {",
    /* 8 */ "    OFFSET 0 10 0",
    /* 9 */ "    CHANNELS 3 Zrotation Xrotation Yrotation",
    /* 10 */ "    End Site",
    /* 11 */ "    {",
    /* 12 */ "      OFFSET 0 5 0",
    /* 13 */ "    }",
    /* 14 */ "  }",
    /* 15 */ "}",
    /* 16 */ "MOTION",
    /* 17 */ "Frames: 2",
    /* 18 */ "Frame Time: 0.0333333",
    /* 19 */ "0 90 0 0 0 0 10 20 30",
    /* 20 */ "1 91 1 1 1 1 11 21 31",
};

std::string Join(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\n";
  return s;
}
// Line n (1-based) replaced.
std::string With(int n, const std::string& text) {
  auto lines = kBase;
  lines[n - 1] = text;
  return Join(lines);
}
// Text inserted after line n.
std::string InsertAfter(int n, const std::string& text) {
  auto lines = kBase;
  lines.insert(lines.begin() + n, text);
  return Join(lines);
}
// Lines [first, last] removed.
std::string Without(int first, int last) {
  auto lines = kBase;
  lines.erase(lines.begin() + first - 1, lines.begin() + last);
  return Join(lines);
}

struct Case {
  std::string name;
  std::string text;
  int line;
  std::string reason;  // substring of the message
  int column = -1;     // checked when >= 0
};

std::string DeepNesting(int depth) {
  std::string s =
      "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation "
      "Zrotation\n";
  for (int i = 1; i < depth; ++i) {
    s += "JOINT j" + std::to_string(i) + "\n{\nOFFSET 0 1 0\nCHANNELS 0\n";
  }
  return s;
}

std::vector<Case> Cases() {
  return {
      {"empty file", "", 1, "empty file: expected 'HIERARCHY'", 1},
      {"whitespace only", "  \n\n", 3, "empty file"},
      {"wrong first keyword", With(1, "HIERARCHYY"), 1,
       "expected 'HIERARCHY' at the start of a BVH file, found 'HIERARCHYY'"},
      {"utf16",
       "\xFF\xFE"
       "H\0I\0",
       1, "UTF-16"},
      {"missing ROOT", With(2, "JOINT Hips"), 2,
       "expected 'ROOT' after 'HIERARCHY', found 'JOINT'"},
      {"ROOT without name", With(2, "ROOT"), 2, "'ROOT' needs a joint name"},
      {"JOINT without name", With(6, "  JOINT {"), 6,
       "'JOINT' needs a joint name"},
      {"missing brace after ROOT", Without(3, 3), 3,
       "expected '{' after ROOT 'Hips', found 'OFFSET'", 3},
      {"unknown keyword", With(4, "  OFSET 0 0 0"), 4,
       "unknown keyword 'OFSET' in joint 'Hips'", 3},
      {"OFFSET non-numeric", With(8, "    OFFSET 0 abc 0"), 8,
       "OFFSET of joint 'Chest' needs 3 numbers; 'abc' is not a number", 14},
      {"OFFSET too few numbers", With(8, "    OFFSET 0 10"), 9,
       "'CHANNELS' is not a number"},
      {"OFFSET non-finite", With(8, "    OFFSET 0 nan 0"), 8,
       "non-finite OFFSET value 'nan' in joint 'Chest'"},
      {"second OFFSET", InsertAfter(8, "    OFFSET 1 1 1"), 9,
       "second OFFSET in joint 'Chest'"},
      {"missing OFFSET", Without(8, 8), 13, "joint 'Chest' has no OFFSET"},
      {"missing CHANNELS", Without(9, 9), 13,
       "joint 'Chest' has no CHANNELS line"},
      {"CHANNELS count not a number",
       With(9, "    CHANNELS three Zrotation Xrotation Yrotation"), 9,
       "CHANNELS of joint 'Chest' needs a channel count, found 'three'"},
      {"CHANNELS count too large",
       With(9, "    CHANNELS 7 Zrotation Xrotation Yrotation"), 9,
       "CHANNELS count '7' of joint 'Chest' is outside 0..6"},
      {"CHANNELS count negative", With(9, "    CHANNELS -1"), 9,
       "is outside 0..6"},
      {"CHANNELS count absurd", With(9, "    CHANNELS 99999999999999999999"), 9,
       "needs a channel count"},
      {"unknown channel",
       With(9, "    CHANNELS 3 Zrotation Wrotation Yrotation"), 9,
       "'Wrotation' is not a channel name", 26},
      {"duplicate channel",
       With(9, "    CHANNELS 3 Zrotation Zrotation Yrotation"), 9,
       "duplicate channel 'Zrotation' in joint 'Chest'"},
      {"fewer channels than declared",
       With(9, "    CHANNELS 4 Zrotation Xrotation Yrotation"), 10,
       "declares 4 channels but 'End' is not a channel name"},
      {"second CHANNELS",
       InsertAfter(9, "    CHANNELS 3 Zrotation Xrotation Yrotation"), 10,
       "second CHANNELS line in joint 'Chest'"},
      {"CHANNELS in End Site", InsertAfter(12, "      CHANNELS 1 Xrotation"),
       13, "an End Site holds only an OFFSET"},
      {"End without Site", With(10, "    End Sight"), 10,
       "expected 'Site' after 'End', found 'Sight'"},
      {"End Site without OFFSET", Without(12, 12), 12,
       "the End Site of joint 'Chest' has no OFFSET"},
      {"End Site without brace", Without(11, 11), 11,
       "expected '{' after 'End Site', found 'OFFSET'"},
      {"MOTION before root closed", Without(15, 15), 15,
       "'MOTION' before joint 'Hips' was closed: missing '}'"},
      {"truncated hierarchy", Join({kBase.begin(), kBase.begin() + 12}), 13,
       "the End Site of joint 'Chest' opened with '{' at line 11 is never "
       "closed"},
      {"extra closing brace", InsertAfter(15, "}"), 16, "unbalanced '}'"},
      {"duplicate joint name", With(6, "  JOINT Hips"), 6,
       "duplicate joint name 'Hips'"},
      {"second ROOT", InsertAfter(15, "ROOT Prop"), 16,
       "a second ROOT hierarchy"},
      {"ROOT inside a joint", With(6, "  ROOT Chest"), 6,
       "'ROOT' inside joint 'Hips'"},
      {"missing MOTION", Join({kBase.begin(), kBase.begin() + 15}), 16,
       "missing MOTION section"},
      {"misspelt MOTION", With(16, "MOTON"), 16,
       "unknown keyword 'MOTON' after the hierarchy (expected 'MOTION')"},
      {"missing Frames", With(17, "Count: 2"), 17,
       "expected 'Frames:' after MOTION, found 'Count:'"},
      {"fractional Frames", With(17, "Frames: 2.5"), 17,
       "'Frames:' needs a whole number, found '2.5'"},
      {"negative Frames", With(17, "Frames: -3"), 17, "negative frame count"},
      {"absurd Frames", With(17, "Frames: 999999999999"), 17,
       "exceeds the supported maximum of 100000000"},
      {"missing Frame Time", Without(18, 18), 18,
       "expected 'Frame Time:' after the Frames line, found '0'"},
      {"zero Frame Time", With(18, "Frame Time: 0"), 18,
       "must be a positive number of seconds"},
      {"negative Frame Time", With(18, "Frame Time: -0.01"), 18,
       "Frame Time '-0.01' must be a positive"},
      {"non-numeric Frame Time", With(18, "Frame Time: fast"), 18,
       "'Frame Time:' needs a finite number of seconds, found 'fast'"},
      {"infinite Frame Time", With(18, "Frame Time: inf"), 18,
       "needs a finite number"},
      {"implausible Frame Time", With(18, "Frame Time: 1e-9"), 18,
       "implausibly small"},
      {"huge Frame Time", With(18, "Frame Time: 1e300"), 18,
       "implausibly large"},
      {"Frame Time at end of file",
       Join({kBase.begin(), kBase.begin() + 17}) + "Frame Time:", 18,
       "found end of file"},
      {"non-numeric value", With(20, "1 91 1 x 1 1 11 21 31"), 20,
       "invalid number 'x' in frame 2 (Zrotation of joint 'Hips')", 8},
      {"infinite value", With(19, "0 90 0 0 inf 0 10 20 30"), 19,
       "non-finite value 'inf' in frame 1 (Xrotation of joint 'Hips')", 10},
      {"NaN value", With(19, "0 90 0 0 0 0 10 nan 30"), 19,
       "non-finite value 'nan' in frame 1 (Xrotation of joint 'Chest')"},
      {"overflowing value", With(19, "0 90 0 0 0 0 10 1e999 30"), 19,
       "non-finite value '1e999'"},
      {"malformed number", With(19, "0 90 0 0 0 0 10 1.2.3 30"), 19,
       "invalid number '1.2.3'", 17},
      {"comma decimal", With(19, "0 90 0 0 0 0 10 2,5 30"), 19,
       "invalid number '2,5'"},
      {"NUL byte", With(19, std::string("0 90 0 0 0 0 10 \0 30", 21)), 19,
       "invalid number '\\x00'"},
      {"too few values", With(20, "1 91 1 1 1 1 11 21"), 21,
       "the motion data ends inside frame 2 of 2 (it has 8 of 9 values)"},
      {"too many values", With(20, "1 91 1 1 1 1 11 21 31 5"), 20,
       "more motion data than the 2 frames declared by 'Frames:' (found '5')",
       23},
      {"extra frame", InsertAfter(20, "2 92 2 2 2 2 12 22 32"), 21,
       "more motion data than the 2 frames declared"},
      {"huge Frames in a small file", With(17, "Frames: 99999999"), 21,
       "ends inside frame 3 of 99999999"},
      // ROOT plus 511 joints are open when j512 (line 6 + 4 * 511) comes.
      {"nesting too deep", DeepNesting(600), 6 + 4 * 511,
       "nested deeper than 512"},
  };
}

TEST(BvhMalformedTest, EachInputGivesItsReasonAndLine) {
  const auto cases = Cases();
  ASSERT_GE(cases.size(), 30u);
  static const std::regex kMessage(R"(^case\.bvh:(\d+):(\d+): (.*)$)");
  for (const Case& c : cases) {
    Result<Motion> m = ParseBvh(c.text, "case.bvh");
    ASSERT_FALSE(m.ok()) << c.name << ": parsed but should not";
    EXPECT_EQ(m.status().code(), StatusCode::kParseError) << c.name;
    const std::string& msg = m.status().message();
    std::smatch match;
    ASSERT_TRUE(std::regex_match(msg, match, kMessage))
        << c.name << ": message not file:line:column: reason: " << msg;
    EXPECT_EQ(std::stoi(match[1]), c.line) << c.name << ": " << msg;
    if (c.column >= 0) {
      EXPECT_EQ(std::stoi(match[2]), c.column) << c.name << ": " << msg;
    }
    EXPECT_NE(match[3].str().find(c.reason), std::string::npos)
        << c.name << ": " << msg;
  }
}

// kBase with `Frames: 0` and no data lines.
std::string NoFrames() {
  auto lines = kBase;
  lines.resize(18);
  lines[16] = "Frames: 0";
  return Join(lines);
}

// A root with `children` joints below it, two lines each (the i-th's JOINT
// on line 6 + 2 (i - 1)), and one frame.
std::string WideSkeleton(int children) {
  std::string s =
      "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation "
      "Yrotation\n";
  for (int i = 1; i <= children; ++i)
    s += "JOINT j" + std::to_string(i) + "\n{ OFFSET 0 1 0 CHANNELS 0 }\n";
  return s + "}\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n0 0 0\n";
}

// A take with no frames, counts past kBvhMax*, and values past
// value_bounds.h: the whole message, with line and column.
TEST(BvhMalformedTest, EmptyTakesAndValuesPastTheBoundsGiveTheirPlace) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {NoFrames(),
       "case.bvh:17:9: 'Frames: 0': the take has no motion (a take needs at "
       "least one frame)"},
      {With(17, "Frames: 100000001"),
       "case.bvh:17:9: frame count '100000001' exceeds the supported maximum "
       "of 100000000"},
      {WideSkeleton(4096), "case.bvh:8196:1: more than 4096 joints"},
      {With(19, "0 90 0 0 1e308 0 10 20 30"),
       "case.bvh:19:10: rotation '1e308' in frame 1 (Xrotation of joint "
       "'Hips') is past the bound of 1e5 degrees (no capture produces it)"},
      {With(20, "1 91 1 1 1 1 11 -100000.5 31"),
       "case.bvh:20:17: rotation '-100000.5' in frame 2 (Xrotation of joint "
       "'Chest') is past the bound of 1e5 degrees (no capture produces it)"},
      {With(19, "0 2e7 0 0 0 0 10 20 30"),
       "case.bvh:19:3: position '2e7' in frame 1 (Yposition of joint 'Hips') "
       "is past the bound of 1e7 units (no capture produces it)"},
      {With(8, "    OFFSET 0 -1e8 0"),
       "case.bvh:8:14: OFFSET value '-1e8' in joint 'Chest' is past the bound "
       "of 1e7 units (no capture holds a bone that long)"},
      {With(19, "0 90 0 0 nan 0 10 20 30"),
       "case.bvh:19:10: non-finite value 'nan' in frame 1 (Xrotation of joint "
       "'Hips')"},
  };
  for (const auto& [text, message] : cases) {
    Result<Motion> m = ParseBvh(text, "case.bvh");
    ASSERT_FALSE(m.ok()) << message;
    EXPECT_EQ(m.status().code(), StatusCode::kParseError);
    EXPECT_EQ(m.status().message(), message);
  }
  // Data holding no frame, under the policy that trusts the data's count.
  BvhReadOptions trust;
  trust.frame_count_policy = BvhReadOptions::FrameCountPolicy::kTrustData;
  auto header = kBase;
  header.resize(18);
  Result<Motion> none = ParseBvh(Join(header), "case.bvh", trust);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message(),
            "case.bvh:19:1: the motion data holds no frame (a take needs at "
            "least one)");
}

TEST(BvhMalformedTest, ValuesAtTheBoundsAreKept) {
  Result<Motion> m =
      ParseBvh(With(19, "-1e7 1e7 0 100000 -100000 0 10 20 30"), "case.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 2);
  EXPECT_EQ(m->translations[0].x(), -1e7);
  EXPECT_EQ(m->translations[0].y(), 1e7);
  Result<Motion> wide = ParseBvh(WideSkeleton(4095), "case.bvh");
  ASSERT_TRUE(wide.ok()) << wide.status().message();
  EXPECT_EQ(wide->skeleton.num_joints(), 4096);
}

// The library keeps skeletons as BVH files of 0 frames and inspect shows a
// hierarchy alone: allow_no_frames reads them, and nothing after them.
TEST(BvhMalformedTest, AHierarchyAloneIsReadWhenAllowed) {
  BvhReadOptions hierarchy_only;
  hierarchy_only.allow_no_frames = true;
  Result<Motion> m = ParseBvh(NoFrames(), "case.bvh", hierarchy_only);
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 0);
  EXPECT_EQ(m->skeleton.num_joints(), 2);
  Result<Motion> extra = ParseBvh(NoFrames() + "0 90 0 0 0 0 10 20 30\n",
                                  "case.bvh", hierarchy_only);
  ASSERT_FALSE(extra.ok());
  EXPECT_EQ(extra.status().message().rfind("case.bvh:19:1: more motion data "
                                           "than the 0 frames declared",
                                           0),
            0u)
      << extra.status().message();
}

TEST(BvhMalformedTest, SkeletonWithoutChannelsIsRefused) {
  std::string text = Join(kBase);
  text.replace(text.find("CHANNELS 6 Xposition Yposition Zposition Zrotation "
                         "Xrotation Yrotation"),
               std::string("CHANNELS 6 Xposition Yposition Zposition "
                           "Zrotation Xrotation Yrotation")
                   .size(),
               "CHANNELS 0");
  text.replace(text.find("CHANNELS 3 Zrotation Xrotation Yrotation"),
               std::string("CHANNELS 3 Zrotation Xrotation Yrotation").size(),
               "CHANNELS 0");
  Result<Motion> m = ParseBvh(text, "case.bvh");
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("the skeleton has no channels"),
            std::string::npos)
      << m.status().message();
}

TEST(BvhMalformedTest, CrOnlyLineNumbers) {
  std::string text = With(20, "1 91 1 x 1 1 11 21 31");
  for (char& ch : text) {
    if (ch == '\n') ch = '\r';
  }
  Result<Motion> m = ParseBvh(text, "case.bvh");
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().message().rfind("case.bvh:20:8: ", 0), 0u)
      << m.status().message();
}

TEST(BvhMalformedTest, EveryTruncationOfAValidFileFailsCleanly) {
  // Cutting a valid file anywhere must give a parse error (or, at a value
  // boundary inside the last frame, still an error), never a crash.
  const std::string text = Join(kBase);
  int errors = 0;
  for (std::size_t n = 0; n + 1 < text.size(); ++n) {
    Result<Motion> m = ParseBvh(text.substr(0, n), "cut.bvh");
    if (!m.ok()) ++errors;
  }
  // Only cuts inside the last value ("31" -> "3") can still parse.
  EXPECT_GE(errors, static_cast<int>(text.size()) - 3);
}

}  // namespace
}  // namespace mocapdb
