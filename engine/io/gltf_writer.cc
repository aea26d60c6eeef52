#include "engine/io/gltf_writer.h"

#include <Eigen/LU>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>

#include "engine/motion/analysis.h"
#include "engine/motion/value_bounds.h"

namespace mocapdb {
namespace {

using nlohmann::json;

// glTF's constants (spec 2.0, 3.6 and 4.4).
constexpr std::uint32_t kGlbHeaderMagic = 0x46546C67;    // "glTF"
constexpr std::uint32_t kGlbJsonChunkType = 0x4E4F534A;  // "JSON"
constexpr std::uint32_t kGlbBinChunkType = 0x004E4942;   // "BIN\0"
constexpr int kGltfComponentFloat = 5126;
// Past ~1e4 fps no capture exists; a larger rate is a unit mistake.
constexpr double kGltfMaxFps = 1e4;

std::string GltfUpAxisLabel(int axis, int sign) {
  return std::string(sign < 0 ? "-" : "+") + "XYZ"[axis];
}

}  // namespace

Eigen::Matrix3d GltfUpRotation(int axis, int sign) {
  Eigen::Matrix3d r;
  if (axis == 1) {
    r = sign > 0 ? Eigen::Matrix3d::Identity()
                 : Eigen::Matrix3d(Eigen::Vector3d(1, -1, -1).asDiagonal());
  } else if (axis == 2) {
    r << 1, 0, 0, 0, 0, 1, 0, -1, 0;                // (x, y, z) -> (x, z, -y)
    if (sign < 0) r << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // -> (x, -z, y)
  } else {
    r << 0, -1, 0, 1, 0, 0, 0, 0, 1;                // (x, y, z) -> (-y, x, z)
    if (sign < 0) r << 0, 1, 0, -1, 0, 0, 0, 0, 1;  // -> (y, -x, z)
  }
  return r;
}

namespace {

std::string GltfJointAt(const Motion& m, int frame, int joint) {
  return "joint '" + m.skeleton.joints[joint].name + "'" +
         (frame >= 0 ? " at frame " + std::to_string(frame) : "");
}

bool AllFinite3(const Eigen::Vector3d& v) { return v.allFinite(); }

// Stage 1: everything a writer must refuse before a byte is written.
Status ValidateGltfMotion(const Motion& m, const GltfWriteOptions& o) {
  const int nj = m.num_joints();
  if (nj == 0) return InvalidArgument("glTF export: the motion has no joints");
  if (m.num_frames <= 0)
    return InvalidArgument("glTF export: the motion has no frames");
  const std::size_t total = static_cast<std::size_t>(m.num_frames) * nj;
  if (m.rotations.size() != total || m.translations.size() != total)
    return InvalidArgument("glTF export: the motion's frame arrays hold " +
                           std::to_string(m.rotations.size()) + " poses, not " +
                           std::to_string(total));
  if (!(o.meters_per_unit > 0) || !std::isfinite(o.meters_per_unit))
    return InvalidArgument("glTF export: metres per unit must be positive");
  if (o.up_axis < 0 || o.up_axis > 2 || (o.up_sign != 1 && o.up_sign != -1))
    return InvalidArgument("glTF export: up axis must be 0-2 and sign +-1");
  for (int j = 0; j < nj; ++j) {
    const Joint& joint = m.skeleton.joints[j];
    if ((j == 0) != (joint.parent < 0) || joint.parent >= j)
      return InvalidArgument("glTF export: " + GltfJointAt(m, -1, j) +
                             " breaks the skeleton's order (one root, parents "
                             "before children)");
    if (!AllFinite3(joint.offset) ||
        joint.offset.cwiseAbs().maxCoeff() > kMaxAbsPosition)
      return InvalidArgument("glTF export: " + GltfJointAt(m, -1, j) +
                             " has a non-finite or huge rest offset");
  }
  for (int f = 0; f < m.num_frames; ++f) {
    for (int j = 0; j < nj; ++j) {
      const Eigen::Quaterniond& q = m.rotation(f, j);
      const double n = q.coeffs().norm();
      if (!std::isfinite(n) || n < 1e-6)
        return InvalidArgument("glTF export: " + GltfJointAt(m, f, j) +
                               " has a non-finite or zero rotation");
      const Eigen::Vector3d& t = m.translation(f, j);
      if (!AllFinite3(t) || t.cwiseAbs().maxCoeff() > kMaxAbsPosition)
        return InvalidArgument("glTF export: " + GltfJointAt(m, f, j) +
                               " has a non-finite or huge translation");
    }
  }
  if (o.frame_times_s.empty()) {
    if (!(m.fps > 0) || m.fps > kGltfMaxFps)
      return InvalidArgument("glTF export: frame rate " +
                             std::to_string(m.fps) + " is not in (0, 1e4]");
  } else {
    if (o.frame_times_s.size() != static_cast<std::size_t>(m.num_frames))
      return InvalidArgument(
          "glTF export: " + std::to_string(o.frame_times_s.size()) +
          " frame times for " + std::to_string(m.num_frames) + " frames");
    for (std::size_t i = 0; i < o.frame_times_s.size(); ++i) {
      const double t = o.frame_times_s[i];
      // Compared as the file stores them (float32): equal there is a tie.
      if (!std::isfinite(t) || t < 0 || t > 1e7 ||
          (i > 0 &&
           static_cast<float>(t) <= static_cast<float>(o.frame_times_s[i - 1])))
        return InvalidArgument("glTF export: frame time " + std::to_string(i) +
                               " (" + std::to_string(t) +
                               " s) is not finite, non-negative and after "
                               "the one before");
    }
  }
  return Status::Ok();
}

// Stage 2: the motion in glTF's frame. Root: t' = s R t, q' = R q; every
// other joint's local transform only scales (its parent carries R).
struct GltfPoses {
  std::vector<Eigen::Vector3d> rest_translation;  // per joint, metres
  Eigen::Quaterniond root_rest_rotation = Eigen::Quaterniond::Identity();
  std::vector<bool> animate_translation;  // per joint
  std::vector<float> times;               // per frame, seconds
  // Per joint, frame-major: xyz and xyzw (glTF's order) as stored.
  std::vector<std::vector<float>> translation, rotation;
};

GltfPoses ConvertGltfPoses(const Motion& m, const GltfWriteOptions& o) {
  const int nj = m.num_joints();
  const double s = o.meters_per_unit;
  const Eigen::Matrix3d r = GltfUpRotation(o.up_axis, o.up_sign);
  const Eigen::Quaterniond qr(r);
  GltfPoses p;
  p.root_rest_rotation = qr;
  p.rest_translation.resize(nj);
  p.animate_translation.assign(nj, false);
  for (int j = 0; j < nj; ++j) {
    const Joint& joint = m.skeleton.joints[j];
    p.rest_translation[j] = s * (j == 0 ? r * joint.offset : joint.offset);
    bool moves = j == 0 || joint.num_position_channels() > 0;
    for (int f = 0; f < m.num_frames && !moves; ++f) {
      moves = (m.translation(f, j) - joint.offset).cwiseAbs().maxCoeff() > 1e-9;
    }
    p.animate_translation[j] = moves;
  }
  p.times.resize(m.num_frames);
  for (int f = 0; f < m.num_frames; ++f) {
    p.times[f] = static_cast<float>(
        o.frame_times_s.empty() ? f / m.fps : o.frame_times_s[f]);
  }
  p.translation.resize(nj);
  p.rotation.resize(nj);
  for (int j = 0; j < nj; ++j) {
    std::vector<float>& tr = p.translation[j];
    std::vector<float>& ro = p.rotation[j];
    if (p.animate_translation[j]) tr.reserve(3 * m.num_frames);
    ro.reserve(4 * m.num_frames);
    Eigen::Quaterniond prev = Eigen::Quaterniond::Identity();
    for (int f = 0; f < m.num_frames; ++f) {
      if (p.animate_translation[j]) {
        const Eigen::Vector3d t =
            s * (j == 0 ? r * m.translation(f, j) : m.translation(f, j));
        for (int a = 0; a < 3; ++a) tr.push_back(static_cast<float>(t[a]));
      }
      Eigen::Quaterniond q = m.rotation(f, j).normalized();
      if (j == 0) q = qr * q;
      // Keys on one hemisphere: every importer then interpolates the short
      // way, whether or not it checks the sign itself.
      if (f > 0 && q.dot(prev) < 0) q.coeffs() = -q.coeffs();
      prev = q;
      for (double c : {q.x(), q.y(), q.z(), q.w()})
        ro.push_back(static_cast<float>(c));
    }
  }
  return p;
}

// Column-major inverse of each joint's global rest transform.
std::vector<float> GltfInverseBindMatrices(const Skeleton& skel,
                                           const GltfPoses& p) {
  const int nj = skel.num_joints();
  std::vector<Eigen::Matrix4d> global(nj);
  std::vector<float> out;
  out.reserve(16 * static_cast<std::size_t>(nj));
  for (int j = 0; j < nj; ++j) {
    Eigen::Matrix4d local = Eigen::Matrix4d::Identity();
    if (j == 0) local.topLeftCorner<3, 3>() = p.root_rest_rotation.matrix();
    local.topRightCorner<3, 1>() = p.rest_translation[j];
    global[j] = j == 0 ? local : global[skel.joints[j].parent] * local;
    const Eigen::Matrix4d inv = global[j].inverse();
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) out.push_back(static_cast<float>(inv(r, c)));
  }
  return out;
}

// Stage 3: the JSON document and its binary buffer.
class GltfBuilder {
 public:
  // A float accessor over `values` (count = values / components).
  int Accessor(const std::vector<float>& values, int components,
               const char* type, bool with_bounds) {
    const std::size_t offset = bin_.size();
    bin_.resize(offset + values.size() * sizeof(float));
    std::memcpy(bin_.data() + offset, values.data(),
                values.size() * sizeof(float));
    views_.push_back({{"buffer", 0},
                      {"byteOffset", offset},
                      {"byteLength", values.size() * sizeof(float)}});
    json a = {{"bufferView", views_.size() - 1},
              {"componentType", kGltfComponentFloat},
              {"count", values.size() / components},
              {"type", type}};
    if (with_bounds) {
      json lo = json::array(), hi = json::array();
      for (int c = 0; c < components; ++c) {
        float mn = std::numeric_limits<float>::max(), mx = -mn;
        for (std::size_t i = c; i < values.size(); i += components) {
          mn = std::min(mn, values[i]);
          mx = std::max(mx, values[i]);
        }
        lo.push_back(mn);
        hi.push_back(mx);
      }
      a["min"] = lo;
      a["max"] = hi;
    }
    accessors_.push_back(std::move(a));
    return static_cast<int>(accessors_.size()) - 1;
  }
  json accessors() const { return accessors_; }
  json views() const { return views_; }
  const std::string& bin() const { return bin_; }

 private:
  json accessors_ = json::array(), views_ = json::array();
  std::string bin_;  // every accessor is float, so offsets stay 4-aligned
};

json BuildGltfDocument(const Motion& m, const GltfWriteOptions& o,
                       const GltfPoses& p, GltfBuilder* b) {
  const Skeleton& skel = m.skeleton;
  const int nj = skel.num_joints();
  const std::string name = o.name.empty() ? "take" : o.name;
  std::vector<std::vector<int>> children(nj);
  for (int j = 1; j < nj; ++j) children[skel.joints[j].parent].push_back(j);
  json nodes = json::array();
  for (int j = 0; j < nj; ++j) {
    const Eigen::Vector3d& t = p.rest_translation[j];
    json n = {{"name", skel.joints[j].name},
              {"translation", {t.x(), t.y(), t.z()}}};
    if (j == 0) {
      const Eigen::Quaterniond& q = p.root_rest_rotation;
      if (!q.isApprox(Eigen::Quaterniond::Identity()))
        n["rotation"] = {q.x(), q.y(), q.z(), q.w()};
    }
    if (!children[j].empty()) n["children"] = children[j];
    nodes.push_back(std::move(n));
  }
  const int times = b->Accessor(p.times, 1, "SCALAR", true);
  const int ibm =
      b->Accessor(GltfInverseBindMatrices(skel, p), 16, "MAT4", false);
  json samplers = json::array(), channels = json::array();
  auto channel = [&](int node, const char* path, int output) {
    samplers.push_back(
        {{"input", times}, {"output", output}, {"interpolation", "LINEAR"}});
    channels.push_back({{"sampler", samplers.size() - 1},
                        {"target", {{"node", node}, {"path", path}}}});
  };
  for (int j = 0; j < nj; ++j) {
    if (p.animate_translation[j])
      channel(j, "translation",
              b->Accessor(p.translation[j], 3, "VEC3", false));
    channel(j, "rotation", b->Accessor(p.rotation[j], 4, "VEC4", false));
  }
  json joints = json::array();
  for (int j = 0; j < nj; ++j) joints.push_back(j);
  json extras = {
      {"converted_to", "metres, +Y up"},
      {"source_meters_per_unit", o.meters_per_unit},
      {"source_up_axis", GltfUpAxisLabel(o.up_axis, o.up_sign)},
      {"frames", m.num_frames},
      {"sampling", o.frame_times_s.empty() ? "every frame at fps"
                                           : "key-frames at their times"}};
  if (o.frame_times_s.empty()) extras["fps"] = m.fps;
  if (!o.units_note.empty()) extras["source_units"] = o.units_note;
  for (const auto& [k, v] : o.extras) extras[k] = v;
  json doc = {
      {"asset",
       {{"version", "2.0"}, {"generator", "mocapdb"}, {"extras", extras}}},
      {"scene", 0},
      {"scenes", {{{"name", name}, {"nodes", {0}}}}},
      {"nodes", nodes},
      {"skins",
       {{{"name", name},
         {"joints", joints},
         {"skeleton", 0},
         {"inverseBindMatrices", ibm}}}},
      {"animations",
       {{{"name", name}, {"samplers", samplers}, {"channels", channels}}}},
      {"accessors", b->accessors()},
      {"bufferViews", b->views()},
      {"buffers", {{{"byteLength", b->bin().size()}}}}};
  return doc;
}

void AppendGlbU32(std::string* out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>(v >> (8 * i)));
}

// Stage 4: the GLB container (12-byte header, JSON chunk padded with spaces,
// BIN chunk padded with zeros, both to 4 bytes).
Result<std::string> PackGlbContainer(std::string json_text,
                                     const std::string& bin) {
  while (json_text.size() % 4 != 0) json_text.push_back(' ');
  std::string padded_bin = bin;
  while (padded_bin.size() % 4 != 0) padded_bin.push_back('\0');
  const std::uint64_t total = 12 + 8 + json_text.size() + 8 + padded_bin.size();
  if (total > std::numeric_limits<std::uint32_t>::max())
    return InvalidArgument("glTF export: " + std::to_string(total) +
                           " bytes is past the 4 GiB a .glb can hold; "
                           "export a shorter range");
  std::string out;
  out.reserve(total);
  AppendGlbU32(&out, kGlbHeaderMagic);
  AppendGlbU32(&out, 2);
  AppendGlbU32(&out, static_cast<std::uint32_t>(total));
  AppendGlbU32(&out, static_cast<std::uint32_t>(json_text.size()));
  AppendGlbU32(&out, kGlbJsonChunkType);
  out += json_text;
  AppendGlbU32(&out, static_cast<std::uint32_t>(padded_bin.size()));
  AppendGlbU32(&out, kGlbBinChunkType);
  out += padded_bin;
  return out;
}

}  // namespace

GltfWriteOptions GltfOptionsForMotion(const Motion& motion,
                                      const SkeletonMapping* mapping) {
  GltfWriteOptions o;
  if (mapping != nullptr) {
    o.up_axis = mapping->up_axis;
    o.up_sign = mapping->up_sign;
  } else {
    const UpAxis up = DetectUpAxis(motion);
    o.up_axis = up.axis;
    o.up_sign = up.sign;
  }
  if (mapping != nullptr && mapping->units_to_m > 0) {
    o.meters_per_unit = mapping->units_to_m;
    o.units_note = "from the skeleton's leg length";
    return o;
  }
  UpAxis up;
  up.axis = o.up_axis;
  up.sign = o.up_sign;
  up.up = Eigen::Vector3d::Unit(o.up_axis) * o.up_sign;
  const UnitsGuess g = GuessUnits(motion, up);
  if (g.meters_per_unit > 0) {
    o.meters_per_unit = g.meters_per_unit;
    o.units_note = g.unit + " (guessed from the body's height)";
  } else {
    o.meters_per_unit = 0.01;
    o.units_note = "unknown; written as cm";
  }
  return o;
}

GltfWriteOptions GltfOptionsForCanonicalBody() {
  GltfWriteOptions o;
  o.meters_per_unit = 0.01;
  o.up_axis = 1;
  o.up_sign = 1;
  o.units_note = "canonical body (cm)";
  return o;
}

Result<std::string> WriteGlb(const Motion& motion,
                             const GltfWriteOptions& options) {
  if (Status st = ValidateGltfMotion(motion, options); !st.ok()) return st;
  const GltfPoses poses = ConvertGltfPoses(motion, options);
  GltfBuilder builder;
  const json doc = BuildGltfDocument(motion, options, poses, &builder);
  // Joint names come from files: invalid UTF-8 is replaced, not thrown.
  return PackGlbContainer(
      doc.dump(-1, ' ', false, json::error_handler_t::replace), builder.bin());
}

Status WriteGlbFile(const Motion& motion, const std::string& path,
                    const GltfWriteOptions& options) {
  Result<std::string> bytes = WriteGlb(motion, options);
  if (!bytes.ok())
    return Status(bytes.status().code(),
                  path + ": " + bytes.status().message());
  const std::filesystem::path parent =
      std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  if (ec) return IoError(parent.string() + ": " + ec.message());
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr)
    return IoError(path + ": cannot write: " + std::strerror(errno));
  const bool ok =
      std::fwrite(bytes->data(), 1, bytes->size(), f) == bytes->size();
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) return IoError(path + ": write failed");
  return Status::Ok();
}

}  // namespace mocapdb
