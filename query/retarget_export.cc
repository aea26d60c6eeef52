#include "query/retarget_export.h"

#include <filesystem>

#include "engine/io/motion_file.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"

namespace mocapdb {
namespace {

bool IsFile(const std::string& path) {
  std::error_code ec;
  return !path.empty() && std::filesystem::is_regular_file(path, ec);
}

Result<MotionRef> FromFile(const ClipRef& ref, const std::string& arg) {
  Result<MotionFile> file = ReadMotionFile(ref.path);
  if (!file.ok()) return file.status();
  Result<const MotionClip*> clip = SelectClip(*file, ref.clip, ref.path);
  if (!clip.ok()) return clip.status();
  MotionRef out;
  out.motion = (*clip)->motion;
  out.name = arg;
  return out;
}

}  // namespace

Result<MotionRef> LoadMotionRef(const Library* lib, const std::string& ref) {
  const ClipRef clip = ParseClipRef(ref);
  if (IsFile(clip.path)) return FromFile(clip, ref);
  if (lib == nullptr) {
    return NotFound(ref + ": no such motion file");
  }
  Result<TakeInfo> take = lib->FindTake(ref);
  if (!take.ok()) {
    return NotFound(ref + ": neither a motion file nor a library take (" +
                    take.status().message() + ")");
  }
  Result<Motion> motion = lib->LoadMotion(take->id);
  if (!motion.ok()) return motion.status();
  MotionRef out;
  out.motion = std::move(*motion);
  out.name = take->session + "/" + take->name;
  out.take_id = take->id;
  return out;
}

Result<MotionRef> LoadCharacter(const std::string& db_path,
                                const std::string& ref) {
  const ClipRef clip = ParseClipRef(ref);
  if (IsFile(clip.path)) return FromFile(clip, ref);
  Result<std::unique_ptr<Library>> lib =
      Library::Open(db_path, LibraryMode::kReadOnly);
  if (!lib.ok()) {
    return NotFound(ref +
                    ": no such motion file, and no library to find a "
                    "take in (" +
                    lib.status().message() + ")");
  }
  return LoadMotionRef(lib->get(), ref);
}

Status MoveSummaryOnto(const SkeletonMapping& mapping, const RetargetRig& onto,
                       TakeSummary* s) {
  Result<RetargetRig> from = MakeRetargetRig(s->truth.skeleton, mapping);
  if (!from.ok()) return from.status();
  Result<Motion> truth = Retarget(s->truth, *from, onto);
  if (!truth.ok()) return truth.status();
  s->truth = std::move(truth).value();
  s->up = onto.mapping.up();
  return PoseKeyframes(s);
}

Result<Motion> CharacterFromBytes(std::string_view bytes,
                                  std::string_view source_name) {
  if (bytes.empty()) {
    return InvalidArgument(std::string(source_name) +
                           ": empty body (send the character's skeleton: a "
                           "BVH, or a BVH hierarchy alone)");
  }
  const std::optional<MotionFormat> format = SniffFormat(bytes.substr(0, 64));
  if (format == MotionFormat::kBvh) {
    std::string text(bytes);
    // A hierarchy alone: the character needs no frames.
    const bool has_motion = text.find("MOTION") != std::string::npos;
    if (!has_motion) {
      if (!text.empty() && text.back() != '\n') text += '\n';
      text += "MOTION\nFrames: 0\nFrame Time: 0.0333333\n";
    }
    return ParseBvh(text, source_name);
  }
  Result<MotionFile> file = ParseMotionBytes(bytes, source_name, format);
  if (!file.ok()) return file.status();
  Result<const MotionClip*> clip = SelectClip(*file, "", source_name);
  if (!clip.ok()) {
    // A character file with several clips: any clip carries the skeleton.
    if (file->clips.empty()) return clip.status();
    return file->clips.front().motion;
  }
  return (*clip)->motion;
}

Result<Motion> RetargetRange(const Motion& motion, const RetargetRig& onto,
                             const RetargetRangeOptions& o,
                             RetargetReport* report) {
  const double length_s = motion.num_frames / motion.fps;
  const double end = o.end_s > 0 ? o.end_s : length_s;
  if (o.start_s < 0 || end <= o.start_s || end > length_s + 1e-9) {
    return InvalidArgument(
        "the range " + std::to_string(o.start_s) + "-" + std::to_string(end) +
        " s is not within the take's 0-" + std::to_string(length_s) + " s");
  }
  Result<Motion> seg = TrimSeconds(motion, o.start_s, std::min(end, length_s));
  if (!seg.ok()) return seg.status();
  if (seg->num_frames < 1) return InvalidArgument("the range holds no frame");
  Result<RetargetRig> from = [&]() -> Result<RetargetRig> {
    if (o.mapping != nullptr) {
      Result<RetargetRig> r = MakeRetargetRig(motion.skeleton, *o.mapping);
      if (!r.ok())
        return Status(r.status().code(),
                      "source skeleton: " + r.status().message());
      return r;
    }
    return MakeRetargetRig(motion, "source");
  }();
  if (!from.ok()) return from.status();
  return Retarget(*seg, *from, onto, o.retarget, report);
}

}  // namespace mocapdb
