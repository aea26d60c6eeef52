#include "engine/motion/bvh_reader.h"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <unordered_set>

#include "engine/motion/number_parse.h"
#include "engine/motion/value_bounds.h"

namespace mocapdb {
namespace {

bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' ||
         c == '\f';
}

bool EqualsIgnoreCase(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    char x = a[i], y = b[i];
    if (x >= 'a' && x <= 'z') x = static_cast<char>(x - 'a' + 'A');
    if (y >= 'a' && y <= 'z') y = static_cast<char>(y - 'a' + 'A');
    if (x != y) return false;
  }
  return true;
}

bool StartsWithIgnoreCase(std::string_view s, std::string_view prefix) {
  return s.size() >= prefix.size() &&
         EqualsIgnoreCase(s.substr(0, prefix.size()), prefix);
}

// A token for an error message: quoted, truncated, control bytes escaped.
std::string Quote(std::string_view token) {
  std::string out = "'";
  const std::size_t limit = 40;
  for (std::size_t i = 0; i < token.size() && i < limit; ++i) {
    const unsigned char c = static_cast<unsigned char>(token[i]);
    if (c < 0x20 || c >= 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  if (token.size() > limit) out += "...";
  out += "'";
  return out;
}

// A bound as a person writes it: 1e5 for a power of ten, else %g.
std::string BoundText(double bound) {
  const double e = std::round(std::log10(bound));
  if (bound > 0 && std::pow(10.0, e) == bound) {
    return "1e" + std::to_string(static_cast<int>(e));
  }
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", bound);
  return buf;
}

struct Token {
  std::string_view text;  // empty at end of input
  std::size_t offset = 0;
  bool eof() const { return text.empty(); }
};

// Per-joint decoding plan for the MOTION section.
struct ChannelPlan {
  int num_channels = 0;
  // For each channel in file order: 0..2 = position axis, 3..5 = rotation axis.
  std::uint8_t slot[6] = {};
  std::uint8_t num_rot = 0;
  std::uint8_t rot_axes[3] = {};  // rotation axes in listed order
};

class BvhParser {
 public:
  BvhParser(std::string_view text, std::string_view source,
            const BvhReadOptions& options, std::vector<std::string>* warnings)
      : text_(text), source_(source), options_(options), warnings_(warnings) {}

  Result<Motion> Parse() {
    Motion motion;
    if (Status s = ParseHeader(&motion.skeleton); !s.ok()) return s;
    if (Status s = ParseMotion(&motion); !s.ok()) return s;
    return motion;
  }

 private:
  // ---- errors -------------------------------------------------------------
  // 1-based line of a byte offset, and where that line starts. CRLF, LF and
  // CR-only line breaks all count once.
  void Locate(std::size_t offset, int* line, std::size_t* line_start) const {
    *line = 1;
    *line_start = 0;
    const std::size_t end = std::min(offset, text_.size());
    for (std::size_t i = 0; i < end; ++i) {
      const char c = text_[i];
      if (c == '\n' ||
          (c == '\r' && (i + 1 >= text_.size() || text_[i + 1] != '\n'))) {
        ++*line;
        *line_start = i + 1;
      }
    }
  }
  Status Error(std::size_t offset, const std::string& reason) const {
    int line;
    std::size_t line_start;
    Locate(offset, &line, &line_start);
    const std::size_t column = std::min(offset, text_.size()) - line_start + 1;
    return ParseError(std::string(source_) + ":" + std::to_string(line) + ":" +
                      std::to_string(column) + ": " + reason);
  }
  int LineOf(std::size_t offset) const {
    int line;
    std::size_t line_start;
    Locate(offset, &line, &line_start);
    return line;
  }
  void Warn(std::size_t offset, const std::string& what) {
    if (warnings_ != nullptr) {
      warnings_->push_back(std::string(source_) + ":" +
                           std::to_string(LineOf(offset)) +
                           ": warning: " + what);
    }
  }

  // ---- lexing -------------------------------------------------------------
  void SkipSpace() {
    while (pos_ < text_.size() && IsSpace(text_[pos_])) ++pos_;
  }
  Token NextToken() {
    SkipSpace();
    const std::size_t start = pos_;
    while (pos_ < text_.size() && !IsSpace(text_[pos_])) ++pos_;
    return Token{text_.substr(start, pos_ - start), start};
  }
  // The rest of the current line, trimmed; leaves pos_ at the line break.
  Token RestOfLine() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t'))
      ++pos_;
    const std::size_t start = pos_;
    while (pos_ < text_.size() && text_[pos_] != '\n' && text_[pos_] != '\r')
      ++pos_;
    std::size_t end = pos_;
    while (end > start && IsSpace(text_[end - 1])) --end;
    return Token{text_.substr(start, end - start), start};
  }
  static std::string Describe(const Token& t) {
    return t.eof() ? std::string("end of file") : Quote(t.text);
  }

  // ---- header -------------------------------------------------------------
  struct OpenBlock {
    int joint;  // joint index, or the parent joint for an End Site
    bool is_end_site;
    std::size_t brace_offset;
    bool has_offset = false;
    bool has_channels = false;
  };

  std::string BlockName(const OpenBlock& b, const Skeleton& s) const {
    return b.is_end_site
               ? "the End Site of joint '" + s.joints[b.joint].name + "'"
               : "joint '" + s.joints[b.joint].name + "'";
  }

  Status ParseHeader(Skeleton* skeleton) {
    // UTF-8 byte order mark; UTF-16 is refused with a hint.
    if (text_.size() >= 3 && text_.substr(0, 3) == "\xEF\xBB\xBF") pos_ = 3;
    if (text_.size() >= 2 && (text_.substr(0, 2) == "\xFF\xFE" ||
                              text_.substr(0, 2) == "\xFE\xFF")) {
      return Error(0, "the file is UTF-16 encoded; BVH must be ASCII/UTF-8");
    }
    Token t = NextToken();
    if (t.eof()) return Error(t.offset, "empty file: expected 'HIERARCHY'");
    if (!EqualsIgnoreCase(t.text, "HIERARCHY")) {
      return Error(t.offset,
                   "expected 'HIERARCHY' at the start of a BVH "
                   "file, found " +
                       Describe(t));
    }
    t = NextToken();
    if (!EqualsIgnoreCase(t.text, "ROOT")) {
      return Error(t.offset,
                   "expected 'ROOT' after 'HIERARCHY', found " + Describe(t));
    }
    std::unordered_set<std::string> names;
    std::vector<OpenBlock> stack;
    if (Status s = OpenJoint(t, -1, skeleton, &names, &stack); !s.ok()) {
      return s;
    }
    while (!stack.empty()) {
      t = NextToken();
      OpenBlock& top = stack.back();
      if (t.eof()) {
        return Error(t.offset,
                     "unexpected end of file: " + BlockName(top, *skeleton) +
                         " opened with '{' at line " +
                         std::to_string(LineOf(top.brace_offset)) +
                         " is never closed");
      }
      if (t.text == "}") {
        if (!top.has_offset) {
          return Error(t.offset, BlockName(top, *skeleton) + " has no OFFSET");
        }
        if (!top.is_end_site && !top.has_channels) {
          return Error(t.offset,
                       BlockName(top, *skeleton) + " has no CHANNELS line");
        }
        stack.pop_back();
        continue;
      }
      if (EqualsIgnoreCase(t.text, "OFFSET")) {
        if (top.has_offset) {
          return Error(t.offset,
                       "second OFFSET in " + BlockName(top, *skeleton));
        }
        Eigen::Vector3d offset;
        if (Status s = ParseOffset(BlockName(top, *skeleton), &offset);
            !s.ok()) {
          return s;
        }
        top.has_offset = true;
        if (top.is_end_site) {
          skeleton->end_sites.back().offset = offset;
        } else {
          skeleton->joints[top.joint].offset = offset;
        }
        continue;
      }
      if (top.is_end_site) {
        return Error(t.offset, "unknown keyword " + Describe(t) + " in " +
                                   BlockName(top, *skeleton) +
                                   " (an End Site holds only an OFFSET)");
      }
      if (EqualsIgnoreCase(t.text, "CHANNELS")) {
        if (top.has_channels) {
          return Error(t.offset,
                       "second CHANNELS line in " + BlockName(top, *skeleton));
        }
        if (Status s = ParseChannels(&skeleton->joints[top.joint]); !s.ok()) {
          return s;
        }
        top.has_channels = true;
        continue;
      }
      if (EqualsIgnoreCase(t.text, "JOINT")) {
        if (Status s = OpenJoint(t, top.joint, skeleton, &names, &stack);
            !s.ok()) {
          return s;
        }
        continue;
      }
      if (EqualsIgnoreCase(t.text, "End")) {
        const int parent = top.joint;
        Token site = NextToken();
        if (!EqualsIgnoreCase(site.text, "Site")) {
          return Error(site.offset,
                       "expected 'Site' after 'End', found " + Describe(site));
        }
        Token brace = NextToken();
        if (brace.text != "{") {
          return Error(brace.offset, "expected '{' after 'End Site', found " +
                                         Describe(brace));
        }
        if (static_cast<int>(stack.size()) >= kBvhMaxDepth) {
          return Error(brace.offset, "hierarchy nested deeper than " +
                                         std::to_string(kBvhMaxDepth));
        }
        skeleton->end_sites.push_back(EndSite{parent, Eigen::Vector3d::Zero()});
        stack.push_back(OpenBlock{parent, true, brace.offset});
        continue;
      }
      if (EqualsIgnoreCase(t.text, "ROOT")) {
        return Error(t.offset, "'ROOT' inside " + BlockName(top, *skeleton) +
                                   " (use 'JOINT' for child joints)");
      }
      if (EqualsIgnoreCase(t.text, "MOTION")) {
        return Error(t.offset, "'MOTION' before " + BlockName(top, *skeleton) +
                                   " was closed: missing '}'");
      }
      return Error(t.offset, "unknown keyword " + Describe(t) + " in " +
                                 BlockName(top, *skeleton) +
                                 " (expected OFFSET, CHANNELS, JOINT, "
                                 "End Site or '}')");
    }
    t = NextToken();
    if (EqualsIgnoreCase(t.text, "MOTION")) return Status::Ok();
    if (t.eof()) {
      return Error(t.offset, "missing MOTION section after the hierarchy");
    }
    if (EqualsIgnoreCase(t.text, "ROOT")) {
      return Error(t.offset,
                   "a second ROOT hierarchy; mocapdb reads one skeleton per "
                   "file (split the file, one ROOT each)");
    }
    if (t.text == "}") {
      return Error(t.offset,
                   "unbalanced '}': the ROOT joint is already "
                   "closed");
    }
    return Error(t.offset, "unknown keyword " + Describe(t) +
                               " after the hierarchy (expected 'MOTION')");
  }

  Status OpenJoint(const Token& keyword, int parent, Skeleton* skeleton,
                   std::unordered_set<std::string>* names,
                   std::vector<OpenBlock>* stack) {
    Token name = RestOfLine();
    bool brace_on_line = false;
    if (name.text == "{") {
      name.text = {};
    } else if (name.text.size() >= 2 && name.text.back() == '{' &&
               IsSpace(name.text[name.text.size() - 2])) {
      name.text.remove_suffix(1);
      while (!name.text.empty() && IsSpace(name.text.back()))
        name.text.remove_suffix(1);
      brace_on_line = true;
    }
    const std::string kw(keyword.text);
    if (name.text.empty()) {
      return Error(keyword.offset, "'" + kw +
                                       "' needs a joint name on the "
                                       "same line");
    }
    if (skeleton->num_joints() >= kBvhMaxJoints) {
      return Error(keyword.offset,
                   "more than " + std::to_string(kBvhMaxJoints) + " joints");
    }
    if (static_cast<int>(stack->size()) >= kBvhMaxDepth) {
      return Error(keyword.offset, "hierarchy nested deeper than " +
                                       std::to_string(kBvhMaxDepth));
    }
    std::string joint_name(name.text);
    if (!names->insert(joint_name).second) {
      return Error(name.offset, "duplicate joint name " + Quote(name.text));
    }
    std::size_t brace_offset = name.offset;
    if (!brace_on_line) {
      Token brace = NextToken();
      if (brace.text != "{") {
        return Error(brace.offset, "expected '{' after " + kw + " " +
                                       Quote(name.text) + ", found " +
                                       Describe(brace));
      }
      brace_offset = brace.offset;
    }
    Joint joint;
    joint.name = std::move(joint_name);
    joint.parent = parent;
    skeleton->joints.push_back(std::move(joint));
    stack->push_back(
        OpenBlock{skeleton->num_joints() - 1, false, brace_offset});
    return Status::Ok();
  }

  Status ParseOffset(const std::string& owner, Eigen::Vector3d* offset) {
    for (int i = 0; i < 3; ++i) {
      Token t = NextToken();
      double v;
      if (!ParseNumberToken(t.text, &v)) {
        return Error(t.offset, "OFFSET of " + owner + " needs 3 numbers; " +
                                   Describe(t) + " is not a number");
      }
      if (!std::isfinite(v)) {
        return Error(t.offset, "non-finite OFFSET value " + Quote(t.text) +
                                   " in " + owner);
      }
      if (std::abs(v) > kMaxAbsPosition) {
        return Error(t.offset,
                     "OFFSET value " + Quote(t.text) + " in " + owner +
                         " is past the bound of " + BoundText(kMaxAbsPosition) +
                         " units (no capture holds a bone that long)");
      }
      (*offset)[i] = v;
    }
    return Status::Ok();
  }

  Status ParseChannels(Joint* joint) {
    Token count_tok = NextToken();
    long long count = -1;
    if (!ParseIntegerToken(count_tok.text, &count)) {
      return Error(count_tok.offset, "CHANNELS of joint '" + joint->name +
                                         "' needs a channel count, found " +
                                         Describe(count_tok));
    }
    if (count < 0 || count > 6) {
      return Error(count_tok.offset, "CHANNELS count " + Quote(count_tok.text) +
                                         " of joint '" + joint->name +
                                         "' is outside 0..6");
    }
    int rot_axes[3];
    int num_rot = 0;
    for (long long i = 0; i < count; ++i) {
      Token t = NextToken();
      ChannelType type;
      if (!ChannelFromName(t.text, &type)) {
        return Error(t.offset, "joint '" + joint->name + "' declares " +
                                   std::to_string(count) + " channels but " +
                                   Describe(t) +
                                   " is not a channel name (Xposition ... "
                                   "Zrotation)");
      }
      if (std::find(joint->channels.begin(), joint->channels.end(), type) !=
          joint->channels.end()) {
        return Error(t.offset, "duplicate channel " + Quote(t.text) +
                                   " in joint '" + joint->name + "'");
      }
      joint->channels.push_back(type);
      if (!IsPosition(type)) rot_axes[num_rot++] = ChannelAxis(type);
    }
    // Complete the order with the axes that have no channel.
    for (int axis = 0; axis < 3 && num_rot < 3; ++axis) {
      if (std::find(rot_axes, rot_axes + num_rot, axis) == rot_axes + num_rot)
        rot_axes[num_rot++] = axis;
    }
    joint->rotation_order =
        *EulerOrderFromAxes(rot_axes[0], rot_axes[1], rot_axes[2]);
    return Status::Ok();
  }

  static bool ChannelFromName(std::string_view s, ChannelType* type) {
    for (int i = 0; i < 6; ++i) {
      const auto c = static_cast<ChannelType>(i);
      if (EqualsIgnoreCase(s, ChannelName(c))) {
        *type = c;
        return true;
      }
    }
    return false;
  }

  static bool ParseIntegerToken(std::string_view s, long long* out) {
    if (!s.empty() && s[0] == '+') s.remove_prefix(1);
    if (s.empty()) return false;
    const auto r = std::from_chars(s.data(), s.data() + s.size(), *out);
    return r.ec == std::errc() && r.ptr == s.data() + s.size();
  }

  // ---- MOTION section -----------------------------------------------------
  // Reads "<keyword><rest>" where the keyword may be glued to ':' and the
  // value (e.g. "Frames:128"), returning the value token.
  Token ValueAfterLabel(const Token& label, std::size_t prefix_len) {
    Token rest{label.text.substr(prefix_len), label.offset + prefix_len};
    if (!rest.text.empty() && rest.text[0] == ':') {
      rest.text.remove_prefix(1);
      rest.offset += 1;
    }
    if (!rest.text.empty()) return rest;
    Token next = NextToken();
    if (next.text == ":") next = NextToken();
    return next;
  }

  Status ParseMotion(Motion* motion) {
    Token t = NextToken();
    if (!StartsWithIgnoreCase(t.text, "Frames")) {
      return Error(t.offset,
                   "expected 'Frames:' after MOTION, found " + Describe(t));
    }
    Token frames_tok = ValueAfterLabel(t, 6);
    long long declared = -1;
    if (!ParseIntegerToken(frames_tok.text, &declared)) {
      return Error(frames_tok.offset, "'Frames:' needs a whole number, found " +
                                          Describe(frames_tok));
    }
    if (declared < 0) {
      return Error(frames_tok.offset,
                   "negative frame count " + Quote(frames_tok.text));
    }
    if (declared == 0 && !options_.allow_no_frames) {
      return Error(frames_tok.offset,
                   "'Frames: 0': the take has no motion (a take needs at "
                   "least one frame)");
    }
    if (declared > kBvhMaxFrames) {
      return Error(frames_tok.offset, "frame count " + Quote(frames_tok.text) +
                                          " exceeds the supported maximum of " +
                                          std::to_string(kBvhMaxFrames));
    }
    t = NextToken();
    Token time_tok;
    if (StartsWithIgnoreCase(t.text, "FrameTime")) {
      time_tok = ValueAfterLabel(t, 9);
    } else if (EqualsIgnoreCase(t.text, "Frame")) {
      Token t2 = NextToken();
      if (!StartsWithIgnoreCase(t2.text, "Time")) {
        return Error(t2.offset,
                     "expected 'Frame Time:', found 'Frame' " + Describe(t2));
      }
      time_tok = ValueAfterLabel(t2, 4);
    } else {
      return Error(t.offset,
                   "expected 'Frame Time:' after the Frames line, "
                   "found " +
                       Describe(t));
    }
    double frame_time = 0;
    if (!ParseNumberToken(time_tok.text, &frame_time) ||
        !std::isfinite(frame_time)) {
      return Error(time_tok.offset,
                   "'Frame Time:' needs a finite number of "
                   "seconds, found " +
                       Describe(time_tok));
    }
    if (frame_time <= 0) {
      return Error(time_tok.offset, "Frame Time " + Quote(time_tok.text) +
                                        " must be a positive number of "
                                        "seconds");
    }
    if (1.0 / frame_time > kBvhMaxFps) {
      return Error(time_tok.offset,
                   "Frame Time " + Quote(time_tok.text) +
                       " is implausibly small (more than 100000 fps)");
    }
    if (frame_time > 3600.0) {
      return Error(time_tok.offset,
                   "Frame Time " + Quote(time_tok.text) +
                       " is implausibly large (over an hour per frame)");
    }
    motion->fps = FpsFromFrameTime(frame_time);
    return ParseFrames(motion, declared);
  }

  Status ParseFrames(Motion* motion, long long declared) {
    const Skeleton& skel = motion->skeleton;
    const int num_joints = skel.num_joints();
    const int channels = skel.num_channels();
    std::vector<ChannelPlan> plans(num_joints);
    for (int j = 0; j < num_joints; ++j) {
      ChannelPlan& p = plans[j];
      const Joint& joint = skel.joints[j];
      p.num_channels = static_cast<int>(joint.channels.size());
      for (int c = 0; c < p.num_channels; ++c) {
        const ChannelType type = joint.channels[c];
        const int axis = ChannelAxis(type);
        p.slot[c] =
            static_cast<std::uint8_t>(IsPosition(type) ? axis : 3 + axis);
        if (!IsPosition(type))
          p.rot_axes[p.num_rot++] = static_cast<std::uint8_t>(axis);
      }
    }
    const bool trust_data = options_.frame_count_policy ==
                            BvhReadOptions::FrameCountPolicy::kTrustData;
    // Each value needs at least two bytes (a digit and a separator), so the
    // remaining bytes bound how many frames can really follow.
    if (channels == 0) {
      return Error(pos_,
                   "the skeleton has no channels, so there is no "
                   "motion to read");
    }
    const std::size_t remaining = text_.size() - pos_;
    const long long capacity = std::min<long long>(
        declared, static_cast<long long>(remaining / (2 * channels) + 1));
    motion->rotations.reserve(static_cast<std::size_t>(capacity) * num_joints);
    motion->translations.reserve(static_cast<std::size_t>(capacity) *
                                 num_joints);

    const char* const begin = text_.data();
    const char* const end = begin + text_.size();
    const char* p = begin + pos_;
    long long frame = 0;
    for (;; ++frame) {
      if (frame >= declared) {
        while (p < end && IsSpace(*p)) ++p;
        if (p >= end) break;
        if (!trust_data) {
          return Error(static_cast<std::size_t>(p - begin),
                       "more motion data than the " + std::to_string(declared) +
                           " frames declared by 'Frames:' (found " +
                           Quote(Token0(p, end)) +
                           "); the Frames count or the data is wrong");
        }
        if (frame >= kBvhMaxFrames) {
          return Error(
              static_cast<std::size_t>(p - begin),
              "more than " + std::to_string(kBvhMaxFrames) + " frames of data");
        }
      }
      for (int j = 0; j < num_joints; ++j) {
        const ChannelPlan& plan = plans[j];
        double v[6];
        for (int c = 0; c < plan.num_channels; ++c) {
          while (p < end && IsSpace(*p)) ++p;
          if (p >= end) {
            if (j == 0 && c == 0 && trust_data) {
              if (frame < declared) {
                Warn(text_.size(),
                     "'Frames:' declares " + std::to_string(declared) +
                         " frames but the data holds " + std::to_string(frame));
              }
              return Finish(motion, frame);
            }
            const int done = ChannelsBefore(plans, j) + c;
            return Error(text_.size(),
                         "the motion data ends inside frame " +
                             std::to_string(frame + 1) + " of " +
                             std::to_string(std::max(declared, frame + 1)) +
                             " (it has " + std::to_string(done) + " of " +
                             std::to_string(channels) +
                             " values); the file is truncated or its Frames "
                             "count is wrong");
          }
          const char* next = ParseNumber(p, end, &v[c]);
          if (next == nullptr || (next < end && !IsSpace(*next))) {
            return ValueError(p, end, motion->skeleton, j, c, frame);
          }
          if (!std::isfinite(v[c])) {
            return ValueError(p, end, motion->skeleton, j, c, frame);
          }
          if (std::abs(v[c]) >
              (plan.slot[c] < 3 ? kMaxAbsPosition : kMaxAbsAngleDeg)) {
            return BoundError(p, end, motion->skeleton, j, c, frame);
          }
          p = next;
        }
        // Build the local transform of joint j.
        Eigen::Vector3d translation = skel.joints[j].offset;
        double angle[3] = {0, 0, 0};
        int r = 0;
        for (int c = 0; c < plan.num_channels; ++c) {
          if (plan.slot[c] < 3) {
            translation[plan.slot[c]] = v[c];
          } else {
            angle[r++] = v[c];
          }
        }
        Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
        if (plan.num_rot > 0) {
          q = AxisQuaternion(plan.rot_axes[0], DegToRad(angle[0]));
          for (int k = 1; k < plan.num_rot; ++k) {
            q = q * AxisQuaternion(plan.rot_axes[k], DegToRad(angle[k]));
          }
        }
        motion->rotations.push_back(q);
        motion->translations.push_back(translation);
      }
    }
    if (trust_data && frame != declared) {
      Warn(text_.size(), "'Frames:' declares " + std::to_string(declared) +
                             " frames but the data holds " +
                             std::to_string(frame));
    }
    return Finish(motion, frame);
  }

  Status Finish(Motion* motion, long long frames) const {
    if (frames == 0 && !options_.allow_no_frames) {
      return Error(text_.size(),
                   "the motion data holds no frame (a take needs at least "
                   "one)");
    }
    motion->num_frames = static_cast<int>(frames);
    return Status::Ok();
  }

  static int ChannelsBefore(const std::vector<ChannelPlan>& plans, int joint) {
    int n = 0;
    for (int j = 0; j < joint; ++j) n += plans[j].num_channels;
    return n;
  }

  static std::string_view Token0(const char* p, const char* end) {
    const char* q = p;
    while (q < end && !IsSpace(*q)) ++q;
    return std::string_view(p, static_cast<std::size_t>(q - p));
  }

  Status ValueError(const char* p, const char* end, const Skeleton& skel,
                    int joint, int channel, long long frame) const {
    const std::string_view tok = Token0(p, end);
    double v;
    const bool non_finite = ParseNumberToken(tok, &v) && !std::isfinite(v);
    const std::string where =
        " in frame " + std::to_string(frame + 1) + " (" +
        std::string(ChannelName(skel.joints[joint].channels[channel])) +
        " of joint '" + skel.joints[joint].name + "')";
    return Error(static_cast<std::size_t>(p - text_.data()),
                 (non_finite ? "non-finite value " : "invalid number ") +
                     Quote(tok) + where);
  }

  // A finite value past value_bounds.h: its channel, frame and the bound.
  Status BoundError(const char* p, const char* end, const Skeleton& skel,
                    int joint, int channel, long long frame) const {
    const ChannelType type = skel.joints[joint].channels[channel];
    const bool position = IsPosition(type);
    return Error(static_cast<std::size_t>(p - text_.data()),
                 std::string(position ? "position " : "rotation ") +
                     Quote(Token0(p, end)) + " in frame " +
                     std::to_string(frame + 1) + " (" +
                     std::string(ChannelName(type)) + " of joint '" +
                     skel.joints[joint].name + "') is past the bound of " +
                     (position ? BoundText(kMaxAbsPosition) + " units"
                               : BoundText(kMaxAbsAngleDeg) + " degrees") +
                     " (no capture produces it)");
  }

  std::string_view text_;
  std::string_view source_;
  BvhReadOptions options_;
  std::vector<std::string>* warnings_;
  std::size_t pos_ = 0;
};

}  // namespace

Result<Motion> ParseBvh(std::string_view text, std::string_view source_name,
                        const BvhReadOptions& options,
                        std::vector<std::string>* warnings) {
  return BvhParser(text, source_name, options, warnings).Parse();
}

Result<std::string> ReadFileToString(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    return IoError(path + ": cannot open: " + std::strerror(errno));
  }
  std::string data;
  if (std::fseek(f, 0, SEEK_END) == 0) {
    const long size = std::ftell(f);
    if (size > 0 && static_cast<unsigned long>(size) > kBvhMaxFileBytes) {
      std::fclose(f);
      return IoError(path + ": file of " + std::to_string(size) +
                     " bytes is larger than the 4 GiB limit");
    }
    if (size > 0) data.reserve(static_cast<std::size_t>(size));
    std::rewind(f);
  }
  char buf[1 << 16];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) {
    if (data.size() + n > kBvhMaxFileBytes) {
      std::fclose(f);
      return IoError(path + ": larger than the 4 GiB limit");
    }
    data.append(buf, n);
  }
  const bool failed = std::ferror(f) != 0;
  std::fclose(f);
  if (failed) return IoError(path + ": read error");
  return data;
}

Result<Motion> ReadBvhFile(const std::string& path,
                           const BvhReadOptions& options,
                           std::vector<std::string>* warnings) {
  Result<std::string> text = ReadFileToString(path);
  if (!text.ok()) return text.status();
  return ParseBvh(*text, path, options, warnings);
}

}  // namespace mocapdb
