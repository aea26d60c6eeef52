#include "query/inspect.h"

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "engine/motion/bvh_reader.h"

namespace mocapdb {
namespace {

std::string AxisLabel(const UpAxis& up) {
  return std::string(up.sign > 0 ? "+" : "-") + "XYZ"[up.axis];
}

std::string Printf(const char* fmt, double a, double b, double c) {
  char buf[128];
  std::snprintf(buf, sizeof buf, fmt, a, b, c);
  return buf;
}

std::string Vec(const Eigen::Vector3d& v) {
  return Printf("(%.3f, %.3f, %.3f)", v.x(), v.y(), v.z());
}

std::string ChannelList(const Joint& joint) {
  std::string s;
  for (ChannelType c : joint.channels) {
    if (!s.empty()) s += ' ';
    s += ChannelName(c);
  }
  return s.empty() ? "(none)" : s;
}

nlohmann::json JsonVec(const Eigen::Vector3d& v) {
  return nlohmann::json::array({v.x(), v.y(), v.z()});
}

}  // namespace

// "  pelvis       Hips (name)"; a blend reads "0.52 Chest + 0.48 Chest2".
std::string PartSourceText(const Skeleton& s, const PartSource& p) {
  if (p.joint < 0) return "-";
  if (p.blend_joint < 0) return PointName(s, p.joint);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.2f ", 1 - p.blend);
  std::string out = buf + PointName(s, p.joint);
  std::snprintf(buf, sizeof buf, " + %.2f ", p.blend);
  return out + buf + PointName(s, p.blend_joint);
}

std::string MappingText(const InspectReport& r) {
  if (!r.mapping) return "mapping     none: " + r.mapping_error + "\n";
  const SkeletonMapping& map = *r.mapping;
  const Skeleton& s = r.motion.skeleton;
  char buf[512];
  std::string units = "units unknown";
  if (map.units_to_m > 0) {
    std::snprintf(buf, sizeof buf, "%.2f m at %.4g m per unit",
                  map.leg_length * map.units_to_m, map.units_to_m);
    units = buf;
  }
  std::snprintf(buf, sizeof buf,
                "mapping     convention %s, confidence %.2f, up %s%c; leg "
                "length %.4g file units (%s)\n",
                map.convention.c_str(), map.confidence,
                map.up_sign > 0 ? "+" : "-", "XYZ"[map.up_axis], map.leg_length,
                units.c_str());
  std::string out = buf;
  if (!map.complete()) {
    out += "  partial: " + std::to_string(kNumBodyParts - map.missing.size()) +
           " of " + std::to_string(kNumBodyParts) +
           " parts; not encodable (the model needs every part)\n";
    for (const std::string& m : map.missing) out += "  missing: " + m + "\n";
  }
  for (BodyPart part : AllBodyParts()) {
    const PartSource& p = map.parts[PartIndex(part)];
    if (p.joint < 0) continue;
    std::snprintf(buf, sizeof buf, "  %-12s %s (%s)\n",
                  std::string(BodyPartName(part)).c_str(),
                  PartSourceText(s, p).c_str(), p.method.c_str());
    out += buf;
  }
  if (!map.skipped.empty()) {
    std::string line = "  skipped:";
    for (std::size_t i = 0; i < map.skipped.size(); ++i) {
      line += (i == 0 ? " " : ", ") + map.skipped[i];
    }
    out += line + "\n";
  }
  for (const std::string& w : map.warnings)
    out += "  mapping warning: " + w + "\n";
  return out;
}

nlohmann::json MappingJson(const InspectReport& r) {
  if (!r.mapping) return {{"ok", false}, {"error", r.mapping_error}};
  const SkeletonMapping& map = *r.mapping;
  const Skeleton& s = r.motion.skeleton;
  nlohmann::json parts = nlohmann::json::array();
  for (BodyPart part : AllBodyParts()) {
    const PartSource& p = map.parts[PartIndex(part)];
    nlohmann::json o = {{"part", BodyPartName(part)},
                        {"joint", PointName(s, p.joint)},
                        {"end_site", p.joint >= s.num_joints()},
                        {"method", p.method},
                        {"confidence", p.confidence}};
    if (p.blend_joint >= 0) {
      o["blend_joint"] = PointName(s, p.blend_joint);
      o["blend"] = p.blend;
    }
    parts.push_back(o);
  }
  return {{"ok", map.complete()},
          {"canonical_body_version", kCanonicalBodyVersion},
          {"convention", map.convention},
          {"confidence", map.confidence},
          {"complete", map.complete()},
          {"missing", map.missing},
          {"error", r.mapping_error},
          {"up_axis",
           std::string(map.up_sign > 0 ? "+" : "-") + "XYZ"[map.up_axis]},
          {"leg_length", map.leg_length},
          {"units_to_m", map.units_to_m},
          {"parts", parts},
          {"skipped", map.skipped},
          {"warnings", map.warnings}};
}

Result<InspectReport> InspectMotionFile(const std::string& path_arg,
                                        const std::string& clip_arg,
                                        const SkeletonMapOverride* skeleton_map,
                                        const MotionReadOptions& read_options) {
  const ClipRef ref = ParseClipRef(path_arg);
  const std::string& path = ref.path;
  const std::string clip_name = clip_arg.empty() ? ref.clip : clip_arg;
  Result<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) return bytes.status();
  std::optional<MotionFormat> format =
      SniffFormat(std::string_view(*bytes).substr(0, 4096));
  if (!format) format = FormatFromExtension(path);
  MotionReadOptions options_with_dir = read_options;
  // A hierarchy alone (a rest-pose file) is worth inspecting; ingest and
  // queries refuse it.
  options_with_dir.bvh.allow_no_frames = true;
  if (options_with_dir.base_dir.empty()) {
    const std::string dir = std::filesystem::path(path).parent_path().string();
    options_with_dir.base_dir = dir.empty() ? "." : dir;
  }
  Result<MotionFile> file =
      ParseMotionBytes(*bytes, path, format, options_with_dir);
  if (!file.ok()) return file.status();
  InspectReport r;
  r.path = path;
  r.file_bytes = bytes->size();
  r.format = file->format;
  r.format_detail = file->format_detail;
  r.meters_per_unit = file->meters_per_unit;
  r.notes = file->notes;
  r.warnings = file->warnings;
  for (const MotionClip& c : file->clips) {
    r.clips.push_back(
        {c.name, c.motion.num_frames, c.motion.fps, c.motion.duration_s()});
  }
  // Inspecting a file describes its first clip unless one is named.
  const MotionClip* chosen = file->clips.empty() ? nullptr : &file->clips[0];
  if (!clip_name.empty()) {
    Result<const MotionClip*> c = SelectClip(*file, clip_name, path);
    if (!c.ok()) return c.status();
    chosen = *c;
  }
  if (chosen == nullptr) return NotFound(path + ": holds no clip");
  r.clip = chosen->name;
  r.motion = chosen->motion;
  r.up = DetectUpAxis(r.motion);
  r.units = GuessUnits(r.motion, r.up);
  r.bounds = ComputeBoundingBox(r.motion);
  r.reference_joint = FindReferenceJoint(r.motion.skeleton);
  r.mirror = BuildMirrorMap(r.motion, r.up.axis);
  MapOptions options;
  if (skeleton_map != nullptr) options.override_map = *skeleton_map;
  Result<SkeletonMapping> mapping = MapSkeleton(r.motion, options);
  if (mapping.ok()) {
    r.mapping = std::move(mapping).value();
  } else {
    r.mapping_error = mapping.status().message();
    // What does map (a game rig whose legs end at the shin), shown as a
    // partial mapping; a take on it is stored but not encodable.
    options.allow_partial = true;
    Result<SkeletonMapping> partial = MapSkeleton(r.motion, options);
    if (partial.ok()) r.mapping = std::move(partial).value();
  }
  return r;
}

Result<InspectReport> InspectBvhFile(const std::string& path,
                                     const SkeletonMapOverride* skeleton_map) {
  return InspectMotionFile(path, "", skeleton_map);
}

std::string FormatInspectText(const InspectReport& r) {
  const Motion& m = r.motion;
  const Skeleton& s = m.skeleton;
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof buf, "file        %s (%llu bytes)\n",
                r.path.c_str(), static_cast<unsigned long long>(r.file_bytes));
  out += buf;
  out += "format      " + r.format_detail;
  if (r.meters_per_unit > 0) {
    std::snprintf(buf, sizeof buf, "; %.4g m per unit stated",
                  r.meters_per_unit);
    out += buf;
  }
  out += "\n";
  if (r.format != MotionFormat::kBvh) {
    std::snprintf(buf, sizeof buf, "clips       %zu\n", r.clips.size());
    out += buf;
    for (const InspectReport::Clip& c : r.clips) {
      std::snprintf(buf, sizeof buf,
                    "  %s %-24s %6d frames at %g fps, %.3f s\n",
                    c.name == r.clip ? "*" : " ", ("'" + c.name + "'").c_str(),
                    c.frames, c.fps, c.duration_s);
      out += buf;
    }
    for (const std::string& n : r.notes) out += "  skipped: " + n + "\n";
    out += "clip        '" + r.clip + "' (the one described below)\n";
  }
  if (r.format == MotionFormat::kBvh) {
    std::snprintf(buf, sizeof buf,
                  "frames      %d at %g fps (Frame Time %.7g s), %.3f s\n",
                  m.num_frames, m.fps, 1.0 / m.fps, m.duration_s());
  } else {
    std::snprintf(buf, sizeof buf, "frames      %d sampled at %g fps, %.3f s\n",
                  m.num_frames, m.fps, m.duration_s());
  }
  out += buf;
  std::snprintf(buf, sizeof buf,
                "skeleton    %d joints, %zu end sites, %d channels; reference "
                "joint '%s'\n",
                s.num_joints(), s.end_sites.size(), s.num_channels(),
                s.joints[r.reference_joint].name.c_str());
  out += buf;
  std::snprintf(buf, sizeof buf, "up axis     %s (%s; confidence %.2f)\n",
                AxisLabel(r.up).c_str(), r.up.method.c_str(), r.up.confidence);
  out += buf;
  if (r.units.unit == "unknown") {
    std::snprintf(buf, sizeof buf,
                  "units       unknown (body height %.3f file units matches "
                  "no common unit)\n",
                  r.units.stature);
  } else {
    std::snprintf(buf, sizeof buf,
                  "units       probably %s (body height %.3f %s = %.2f m)\n",
                  r.units.unit.c_str(), r.units.stature, r.units.unit.c_str(),
                  r.units.stature * r.units.meters_per_unit);
  }
  out += buf;
  out += "bounds      min " + Vec(r.bounds.min) + " max " + Vec(r.bounds.max) +
         " size " + Vec(r.bounds.max - r.bounds.min) + "\n";
  std::snprintf(buf, sizeof buf,
                "mirror      %d left/right pairs; mirrored through the world "
                "plane normal to %c\n",
                r.mirror.num_pairs, "XYZ"[r.mirror.world_axis]);
  out += buf;
  out += MappingText(r);
  out +=
      "\nhierarchy   (joint: channels in file order [Euler order]; offset)\n";
  for (int j = 0; j < s.num_joints(); ++j) {
    const Joint& joint = s.joints[j];
    const std::string indent(2 * (s.Depth(j) + 1), ' ');
    std::string order;
    if (joint.num_rotation_channels() > 0) {
      order = " [" + std::string(EulerOrderName(joint.rotation_order)) + "]";
    }
    out += indent + joint.name + ": " + ChannelList(joint) + order + "; " +
           Vec(joint.offset) + "\n";
    for (const EndSite& e : s.end_sites) {
      if (e.parent == j) {
        out += indent + "  (End Site) " + Vec(e.offset) + "\n";
      }
    }
  }
  for (const std::string& w : r.warnings) out += w + "\n";
  return out;
}

std::string FormatInspectJson(const InspectReport& r) {
  const Motion& m = r.motion;
  const Skeleton& s = m.skeleton;
  nlohmann::json j;
  j["file"] = r.path;
  j["bytes"] = r.file_bytes;
  j["format"] = MotionFormatName(r.format);
  j["format_detail"] = r.format_detail;
  j["meters_per_unit_stated"] = r.meters_per_unit;
  nlohmann::json clips = nlohmann::json::array();
  for (const InspectReport::Clip& c : r.clips) {
    clips.push_back({{"name", c.name},
                     {"frames", c.frames},
                     {"fps", c.fps},
                     {"duration_s", c.duration_s}});
  }
  j["clips"] = clips;
  j["clip"] = r.clip;
  j["notes"] = r.notes;
  j["frames"] = m.num_frames;
  j["fps"] = m.fps;
  j["frame_time_s"] = 1.0 / m.fps;
  j["duration_s"] = m.duration_s();
  j["num_joints"] = s.num_joints();
  j["num_end_sites"] = s.end_sites.size();
  j["num_channels"] = s.num_channels();
  j["reference_joint"] = s.joints[r.reference_joint].name;
  nlohmann::json joints = nlohmann::json::array();
  for (int i = 0; i < s.num_joints(); ++i) {
    const Joint& joint = s.joints[i];
    nlohmann::json channels = nlohmann::json::array();
    for (ChannelType c : joint.channels) channels.push_back(ChannelName(c));
    joints.push_back({
        {"name", joint.name},
        {"parent", joint.parent < 0
                       ? nlohmann::json(nullptr)
                       : nlohmann::json(s.joints[joint.parent].name)},
        {"depth", s.Depth(i)},
        {"offset", JsonVec(joint.offset)},
        {"channels", channels},
        {"rotation_order",
         joint.num_rotation_channels() > 0
             ? nlohmann::json(EulerOrderName(joint.rotation_order))
             : nlohmann::json(nullptr)},
    });
  }
  j["joints"] = joints;
  nlohmann::json sites = nlohmann::json::array();
  for (const EndSite& e : s.end_sites) {
    sites.push_back(
        {{"parent", s.joints[e.parent].name}, {"offset", JsonVec(e.offset)}});
  }
  j["end_sites"] = sites;
  j["up_axis"] = {{"axis", AxisLabel(r.up)},
                  {"confidence", r.up.confidence},
                  {"method", r.up.method}};
  j["units"] = {{"guess", r.units.unit},
                {"stature", r.units.stature},
                {"meters_per_unit", r.units.meters_per_unit}};
  j["bounding_box"] = {{"min", JsonVec(r.bounds.min)},
                       {"max", JsonVec(r.bounds.max)},
                       {"size", JsonVec(r.bounds.max - r.bounds.min)}};
  j["mirror"] = {
      {"pairs", r.mirror.num_pairs},
      {"world_plane_normal", std::string(1, "XYZ"[r.mirror.world_axis])}};
  j["mapping"] = MappingJson(r);
  j["warnings"] = r.warnings;
  return j.dump(2) + "\n";
}

}  // namespace mocapdb
