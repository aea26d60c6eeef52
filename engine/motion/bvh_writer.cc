#include "engine/motion/bvh_writer.h"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>

namespace mocapdb {
namespace {

void AppendNumber(std::string* out, double v, int decimals) {
  // Fixed notation of the largest double needs 309 digits plus decimals.
  char buf[400];
  auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed,
                         decimals);
  if (r.ec != std::errc()) {
    r = std::to_chars(buf, buf + sizeof buf, v);  // shortest round trip
    out->append(buf, r.ptr);
    return;
  }
  char* end = r.ptr;
  if (decimals > 0) {
    while (end > buf && end[-1] == '0') --end;
    if (end > buf && end[-1] == '.') --end;
  }
  if (end - buf == 2 && buf[0] == '-' && buf[1] == '0') {  // "-0" -> "0"
    buf[0] = '0';
    end = buf + 1;
  }
  out->append(buf, end);
}

// Channel layout to write for each joint.
std::vector<std::vector<ChannelType>> PlanChannels(
    const Motion& m, const BvhWriteOptions& options) {
  const int nj = m.num_joints();
  std::vector<std::vector<ChannelType>> plan(nj);
  for (int j = 0; j < nj; ++j) {
    const Joint& joint = m.skeleton.joints[j];
    bool pos_axis[3] = {false, false, false};
    for (ChannelType c : joint.channels) {
      if (IsPosition(c)) pos_axis[ChannelAxis(c)] = true;
    }
    // A translation component that moves without a channel needs one.
    bool promote = false;
    for (int f = 0; f < m.num_frames && !promote; ++f) {
      const Eigen::Vector3d& t = m.translation(f, j);
      for (int a = 0; a < 3; ++a) {
        if (!pos_axis[a] && std::abs(t[a] - joint.offset[a]) > 1e-9) {
          promote = true;
        }
      }
    }
    std::vector<ChannelType>& out = plan[j];
    if (promote) {
      out = {ChannelType::kXposition, ChannelType::kYposition,
             ChannelType::kZposition};
    } else {
      for (ChannelType c : joint.channels) {
        if (IsPosition(c)) out.push_back(c);
      }
    }
    // Likewise a rotation about an axis that has no channel.
    bool rot_axis[3] = {false, false, false};
    for (ChannelType c : joint.channels) {
      if (!IsPosition(c)) rot_axis[ChannelAxis(c)] = true;
    }
    bool promote_rotation = false;
    if (!(rot_axis[0] && rot_axis[1] && rot_axis[2])) {
      const auto axes = EulerAxes(joint.rotation_order);
      for (int f = 0; f < m.num_frames && !promote_rotation; ++f) {
        const Eigen::Vector3d e =
            QuaternionToEuler(m.rotation(f, j), joint.rotation_order);
        for (int k = 0; k < 3; ++k) {
          if (!rot_axis[axes[k]] && std::abs(e[k]) > 1e-9) {
            promote_rotation = true;
          }
        }
      }
    }
    if (options.euler_order || promote_rotation) {
      const EulerOrder order =
          options.euler_order ? *options.euler_order : joint.rotation_order;
      for (int axis : EulerAxes(order)) {
        out.push_back(static_cast<ChannelType>(3 + axis));
      }
    } else {
      for (ChannelType c : joint.channels) {
        if (!IsPosition(c)) out.push_back(c);
      }
    }
  }
  return plan;
}

}  // namespace

std::string WriteBvh(const Motion& m, const BvhWriteOptions& options) {
  const Skeleton& skel = m.skeleton;
  const int nj = skel.num_joints();
  const auto plan = PlanChannels(m, options);
  std::vector<EulerOrder> orders(nj);
  for (int j = 0; j < nj; ++j) {
    orders[j] = options.euler_order ? *options.euler_order
                                    : skel.joints[j].rotation_order;
  }

  std::string out;
  out.reserve(static_cast<std::size_t>(m.num_frames) * nj * 40 + 4096);
  out += "HIERARCHY\n";
  // Children lists keep the file's depth-first order.
  std::vector<std::vector<int>> children(nj);
  for (int j = 1; j < nj; ++j) children[skel.joints[j].parent].push_back(j);
  std::vector<std::vector<int>> end_sites(nj);
  for (int e = 0; e < static_cast<int>(skel.end_sites.size()); ++e) {
    end_sites[skel.end_sites[e].parent].push_back(e);
  }
  auto offset_line = [&](const Eigen::Vector3d& o, const std::string& indent) {
    out += indent + "OFFSET ";
    for (int a = 0; a < 3; ++a) {
      if (a) out += ' ';
      AppendNumber(&out, o[a], options.position_decimals);
    }
    out += '\n';
  };
  // Iterative depth-first emission: (joint, closing?) pairs.
  std::vector<std::pair<int, bool>> stack = {{0, false}};
  while (nj > 0 && !stack.empty()) {
    auto [j, closing] = stack.back();
    stack.pop_back();
    const std::string indent(static_cast<std::size_t>(skel.Depth(j)), '\t');
    if (closing) {
      for (int e : end_sites[j]) {
        out += indent + "\tEnd Site\n" + indent + "\t{\n";
        offset_line(skel.end_sites[e].offset, indent + "\t\t");
        out += indent + "\t}\n";
      }
      out += indent + "}\n";
      continue;
    }
    out += indent + (j == 0 ? "ROOT " : "JOINT ") + skel.joints[j].name + "\n";
    out += indent + "{\n";
    offset_line(skel.joints[j].offset, indent + "\t");
    out += indent + "\tCHANNELS " + std::to_string(plan[j].size());
    for (ChannelType c : plan[j]) {
      out += ' ';
      out += ChannelName(c);
    }
    out += '\n';
    stack.push_back({j, true});
    for (auto it = children[j].rbegin(); it != children[j].rend(); ++it) {
      stack.push_back({*it, false});
    }
  }
  out += "MOTION\nFrames: " + std::to_string(m.num_frames) + "\nFrame Time: ";
  {
    char buf[64];
    auto r = std::to_chars(buf, buf + sizeof buf, 1.0 / m.fps);
    out.append(buf, r.ptr);
  }
  out += '\n';
  for (int f = 0; f < m.num_frames; ++f) {
    bool first = true;
    for (int j = 0; j < nj; ++j) {
      const Eigen::Vector3d& t = m.translation(f, j);
      const Eigen::Vector3d euler_rad =
          QuaternionToEuler(m.rotation(f, j), orders[j]);
      const auto axes = EulerAxes(orders[j]);
      for (ChannelType c : plan[j]) {
        if (!first) out += ' ';
        first = false;
        if (IsPosition(c)) {
          AppendNumber(&out, t[ChannelAxis(c)], options.position_decimals);
        } else {
          const int k = static_cast<int>(
              std::find(axes.begin(), axes.end(), ChannelAxis(c)) -
              axes.begin());
          AppendNumber(&out, RadToDeg(euler_rad[k]), options.angle_decimals);
        }
      }
    }
    out += '\n';
  }
  return out;
}

Status WriteBvhFile(const Motion& motion, const std::string& path,
                    const BvhWriteOptions& options) {
  const std::string text = WriteBvh(motion, options);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) {
    return IoError(path + ": cannot write: " + std::strerror(errno));
  }
  const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) return IoError(path + ": write failed");
  return Status::Ok();
}

}  // namespace mocapdb
