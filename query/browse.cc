#include "query/browse.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/eval/metrics.h"
#include "engine/io/gltf_writer.h"
#include "engine/model/canonical_motion.h"
#include "engine/model/features.h"
#include "engine/model/model_config.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "engine/motion/rotations.h"
#include "indexer/encode.h"

namespace mocapdb {

using nlohmann::json;

Result<LibraryListing> BrowseLibrary(const Library& library,
                                     const std::string& session) {
  LibraryListing out;
  Result<std::vector<SessionInfo>> sessions = library.ListSessions();
  if (!sessions.ok()) return sessions.status();
  Result<std::vector<ModelRecord>> models = library.ListModels();
  if (!models.ok()) return models.status();
  out.models = std::move(models).value();
  for (const SessionInfo& s : *sessions) {
    if (!session.empty() && s.name != session) continue;
    TakeFilter f;
    f.session = s.name;
    Result<std::vector<TakeInfo>> takes = library.ListTakes(f);
    if (!takes.ok()) return takes.status();
    out.sessions.push_back({s, std::move(takes).value()});
  }
  if (!session.empty() && out.sessions.empty()) {
    return NotFound("no session named '" + session +
                    "' (mocapdb sessions lists them)");
  }
  return out;
}

std::vector<int> TakeSummary::key_frames() const {
  std::vector<int> f;
  for (const TakeKeyframe& k : keyframes) f.push_back(k.frame);
  return f;
}

namespace {

// A window key-frame at its (fractional) frame in the take.
struct WindowKeyframe {
  double frame;
  int window, keyframe;
};

// Groups the windows' key-frames into take key-frames (see TakeSummary):
// the candidates' frames are smoothed into a density (Gaussian, a quarter of
// the nominal spacing wide); its peaks, strongest first and at least
// kMinSeparation nominal spacings apart, are the take's key-frames, with the
// first and last frame always among them. Each window key-frame then joins
// its nearest take key-frame.
constexpr double kMinSeparation = 0.6;

std::vector<TakeKeyframe> MergeKeyframes(const WindowClassEncoding& e,
                                         int window_frames, int take_frames) {
  const int kf = e.keyframes;
  std::vector<WindowKeyframe> all;
  for (int w = 0; w < e.num_windows(); ++w) {
    for (int k = 0; k < kf; ++k) {
      const double t = e.times[static_cast<std::size_t>(w) * kf + k];
      all.push_back({e.start_frames[w] + t * (window_frames - 1), w, k});
    }
  }
  const double spacing =
      static_cast<double>(window_frames - 1) / std::max(kf - 1, 1);
  const double sigma = std::max(0.25 * spacing, 0.5);
  constexpr int kSub = 4;  // density samples per frame
  const int samples = (take_frames - 1) * kSub + 1;
  std::vector<double> density(std::max(samples, 1), 0.0);
  const int reach = static_cast<int>(std::ceil(3 * sigma * kSub));
  for (const WindowKeyframe& c : all) {
    const int centre = static_cast<int>(std::lround(c.frame * kSub));
    for (int i = std::max(0, centre - reach);
         i <= std::min(samples - 1, centre + reach); ++i) {
      const double d = (static_cast<double>(i) / kSub - c.frame) / sigma;
      density[i] += std::exp(-0.5 * d * d);
    }
  }
  std::vector<int> peaks;  // in samples
  for (int i = 1; i + 1 < samples; ++i)
    if (density[i] > density[i - 1] && density[i] >= density[i + 1])
      peaks.push_back(i);
  std::sort(peaks.begin(), peaks.end(),
            [&](int a, int b) { return density[a] > density[b]; });
  std::vector<double> chosen = {0.0, static_cast<double>(take_frames - 1)};
  const double min_gap = kMinSeparation * spacing;
  for (int p : peaks) {
    const double f = static_cast<double>(p) / kSub;
    bool clear = true;
    for (double c : chosen) clear = clear && std::abs(c - f) >= min_gap;
    if (clear) chosen.push_back(f);
  }
  std::sort(chosen.begin(), chosen.end());
  std::vector<std::vector<const WindowKeyframe*>> members(chosen.size());
  for (const WindowKeyframe& c : all) {
    const auto it = std::lower_bound(chosen.begin(), chosen.end(), c.frame);
    std::size_t i = static_cast<std::size_t>(it - chosen.begin());
    if (i == chosen.size() ||
        (i > 0 && c.frame - chosen[i - 1] < chosen[i] - c.frame))
      --i;
    members[i].push_back(&c);
  }
  const double centre = 0.5 * (kf - 1);
  std::vector<TakeKeyframe> out;
  for (std::size_t i = 0; i < chosen.size(); ++i) {
    TakeKeyframe k;
    // The pose: at the take's ends the window key-frame that sits there
    // exactly; elsewhere the one most central in its window.
    const auto distance = [&](const WindowKeyframe* c) {
      if (i == 0) return c->frame;
      if (i + 1 == chosen.size()) return (take_frames - 1) - c->frame;
      return std::abs(c->keyframe - centre);
    };
    const WindowKeyframe* pose = nullptr;
    for (const WindowKeyframe* c : members[i]) {
      k.windows.push_back(c->window);
      if (pose == nullptr || distance(c) < distance(pose)) pose = c;
    }
    if (pose == nullptr) continue;  // no window key-frame near this peak
    // At the shown pose's own frame, so the pose and its time agree.
    k.frame = i == 0 ? 0
              : i + 1 == chosen.size()
                  ? take_frames - 1
                  : std::clamp(static_cast<int>(std::lround(pose->frame)), 0,
                               take_frames - 1);
    if (!out.empty() && k.frame <= out.back().frame) {
      if (i + 1 < chosen.size()) continue;
      out.pop_back();  // the take's last frame wins over a pose rounded onto it
    }
    k.pose_window = pose->window;
    k.pose_keyframe = pose->keyframe;
    std::sort(k.windows.begin(), k.windows.end());
    k.windows.erase(std::unique(k.windows.begin(), k.windows.end()),
                    k.windows.end());
    out.push_back(std::move(k));
  }
  return out;
}

}  // namespace

Status PoseKeyframes(TakeSummary* s) {
  // The model chooses when; the take itself gives the pose at that frame,
  // on its own skeleton (what keying the take there in a DCC tool gives).
  s->key_poses = Motion();
  s->key_poses.skeleton = s->truth.skeleton;
  s->key_poses.fps = s->fps;
  s->key_poses.Resize(static_cast<int>(s->keyframes.size()));
  const int nj = s->truth.num_joints();
  for (std::size_t i = 0; i < s->keyframes.size(); ++i) {
    const int frame = s->keyframes[i].frame;
    if (frame < 0 || frame >= s->truth.num_frames) {
      return InvalidArgument("key-frame " + std::to_string(i) +
                             " lies outside the take");
    }
    for (int j = 0; j < nj; ++j) {
      s->key_poses.rotation(static_cast<int>(i), j) =
          s->truth.rotation(frame, j);
      s->key_poses.translation(static_cast<int>(i), j) =
          s->truth.translation(frame, j);
    }
  }
  Result<Motion> recon =
      InterpolateKeyPoses(s->key_poses, s->key_frames(), s->fps);
  if (!recon.ok()) return recon.status();
  s->reconstruction = std::move(recon).value();
  const GlobalPositions a = ComputeGlobalPositions(s->truth);
  const GlobalPositions b = ComputeGlobalPositions(s->reconstruction);
  s->mpjpe = MeanPerJointPositionError(a, b, a.points_per_frame);
  return Status::Ok();
}

Status MoveSummaryToCanonicalBody(const SkeletonMapping& mapping,
                                  TakeSummary* s) {
  Result<Motion> truth = CanonicalMotion(s->truth, mapping);
  if (!truth.ok()) return truth.status();
  s->truth = std::move(truth).value();
  s->up = Eigen::Vector3d::UnitY();
  s->on_canonical_body = true;
  return PoseKeyframes(s);
}

Status AssembleTakeSummary(const WindowClassEncoding& enc, TakeSummary* s) {
  const int n = s->truth.num_frames, kf = enc.keyframes;
  if (enc.num_windows() == 0 ||
      enc.times.size() != static_cast<std::size_t>(enc.num_windows()) * kf) {
    return InvalidArgument("the encoding has no windows to summarise");
  }
  for (int start : enc.start_frames) {
    if (start < 0 || start + s->window_frames > n) {
      return Status(StatusCode::kCorrupt,
                    "take '" + s->take.name + "': a stored window (frame " +
                        std::to_string(start) + ") runs past the take's " +
                        std::to_string(n) +
                        " frames at the model's rate; "
                        "run mocapdb reindex to encode it again");
    }
  }
  s->window_starts = enc.start_frames;
  s->stride_frames = enc.stride_frames;
  s->window_keyframes = kf;
  s->keyframes = MergeKeyframes(enc, s->window_frames, n);
  for (TakeKeyframe& k : s->keyframes) {
    const std::size_t slot =
        static_cast<std::size_t>(k.pose_window) * kf + k.pose_keyframe;
    k.time_s = k.frame / s->fps;
    k.source_frame =
        std::min(static_cast<int>(std::lround(k.time_s * s->take.fps)),
                 std::max(s->take.num_frames - 1, 0));
    k.code = enc.codes.empty() ? -1 : enc.codes[slot];
  }
  if (Status st = PoseKeyframes(s); !st.ok()) return st;
  const double duration = s->truth.duration_s();
  s->keyframes_per_s = duration > 0 ? s->keyframes.size() / duration : 0;
  return Status::Ok();
}

Result<TakeSummary> SummarizeTake(const Library& library,
                                  const std::string& take_ref,
                                  std::optional<std::int64_t> model_id) {
  TakeSummary s;
  Result<TakeInfo> take = library.FindTake(take_ref);
  if (!take.ok()) return take.status();
  s.take = std::move(take).value();
  if (!model_id) {
    Result<std::optional<std::int64_t>> active = library.ActiveModel();
    if (!active.ok()) return active.status();
    if (!*active) {
      return NotFound(
          "the library has no active model, so take '" + s.take.name +
          "' has no key-frames: train one (mocapdb train --db LIB --activate)"
          " or register one (mocapdb models --add MODEL.mkf --activate), then "
          "mocapdb reindex");
    }
    model_id = **active;
  }
  Result<ModelRecord> record = library.GetModel(*model_id);
  if (!record.ok()) return record.status();
  s.model = std::move(record).value();
  if (std::find(s.take.encoded_by.begin(), s.take.encoded_by.end(),
                *model_id) == s.take.encoded_by.end()) {
    return NotFound("take '" + s.take.name + "' is not encoded by model " +
                    std::to_string(*model_id) + " (" + s.model.name +
                    "): run mocapdb reindex --model " +
                    std::to_string(*model_id) + " to encode it");
  }
  Result<TakeEncoding> enc = library.LoadEncoding(*model_id, s.take.id);
  if (!enc.ok()) return enc.status();
  if (enc->num_windows() == 0) {
    return NotFound("take '" + s.take.name + "' (" +
                    std::to_string(s.take.duration_s()) +
                    " s) is shorter than model " + std::to_string(*model_id) +
                    "'s shortest window, so it has no key-frames");
  }
  Result<ModelConfig> config = ConfigFromJson(s.model.config_json);
  if (!config.ok()) return config.status();
  Result<Motion> raw = library.LoadMotion(s.take.id);
  if (!raw.ok()) return raw.status();
  Result<Motion> truth = Resample(*raw, config->window.fps);
  if (!truth.ok()) return truth.status();
  s.truth = std::move(truth).value();
  s.fps = config->window.fps;
  s.up = DetectUpAxis(s.truth).up;
  // The summary reads the longest windows the take holds.
  const WindowClassEncoding& longest = enc->classes.front();
  s.window_frames = longest.frames;
  s.model_keyframes_per_s = config->window.keyframes_per_s;
  if (Status st = AssembleTakeSummary(longest, &s); !st.ok()) return st;
  return s;
}

// ---- exports ---------------------------------------------------------------

std::string KeyframeSidecarPath(const std::string& bvh_path) {
  std::filesystem::path p(bvh_path);
  return (p.parent_path() / (p.stem().string() + ".keyframes.json")).string();
}

Status PrepareOutputPath(const std::string& path) {
  const std::filesystem::path parent =
      std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  if (ec) return IoError(parent.string() + ": " + ec.message());
  return Status::Ok();
}

Status WriteTextFile(const std::string& path, const std::string& text) {
  if (Status st = PrepareOutputPath(path); !st.ok()) return st;
  std::ofstream out(path, std::ios::binary);
  out << text;
  out.close();
  if (!out) return IoError(path + ": could not write");
  return Status::Ok();
}

Status WriteKeyframeExport(const TakeSummary& s, const std::string& bvh_path) {
  if (Status st = PrepareOutputPath(bvh_path); !st.ok()) return st;
  if (Status st = WriteBvhFile(s.key_poses, bvh_path); !st.ok()) return st;
  json keys = json::array();
  for (std::size_t i = 0; i < s.keyframes.size(); ++i) {
    const TakeKeyframe& k = s.keyframes[i];
    keys.push_back({{"index", i},
                    {"time_s", k.time_s},
                    {"frame", k.frame},
                    {"source_frame", k.source_frame},
                    {"code", k.code},
                    {"windows", k.windows}});
  }
  const json doc = {
      {"format", "mocapdb-keyframes"},
      {"version", 1},
      {"bvh", std::filesystem::path(bvh_path).filename().string()},
      {"take",
       {{"id", s.take.id},
        {"session", s.take.session},
        {"name", s.take.name},
        {"fps", s.take.fps},
        {"frames", s.take.num_frames}}},
      {"model", {{"id", s.model.id}, {"name", s.model.name}}},
      {"skeleton", s.on_canonical_body ? "canonical" : "take"},
      {"fps", s.fps},
      {"num_frames", s.truth.num_frames},
      {"interpolation",
       "key pose i at frame keyframes[i].frame (at fps); between keys SLERP "
       "each joint's local rotation and lerp its local translation"},
      {"keyframes", keys}};
  return WriteTextFile(KeyframeSidecarPath(bvh_path), doc.dump(2) + "\n");
}

Result<KeyframeExport> ReadKeyframeExport(const std::string& bvh_path) {
  KeyframeExport out;
  Result<Motion> poses = ReadBvhFile(bvh_path);
  if (!poses.ok()) return poses.status();
  out.key_poses = std::move(poses).value();
  const std::string sidecar = KeyframeSidecarPath(bvh_path);
  Result<std::string> text = ReadFileToString(sidecar);
  if (!text.ok()) return text.status();
  const json doc = json::parse(*text, nullptr, false);
  auto bad = [&](const std::string& why) {
    return ParseError(sidecar + ": " + why);
  };
  if (doc.is_discarded() || !doc.is_object()) return bad("not a JSON object");
  if (doc.value("format", "") != "mocapdb-keyframes")
    return bad("not a mocapdb key-frame sidecar (format)");
  if (!doc.contains("version") || !doc["version"].is_number_integer() ||
      doc["version"].get<int>() != 1)
    return bad("unsupported version (this mocapdb reads version 1)");
  if (!doc.contains("fps") || !doc["fps"].is_number() ||
      !(doc["fps"].get<double>() > 0))
    return bad("fps missing or not positive");
  if (!doc.contains("num_frames") || !doc["num_frames"].is_number_integer())
    return bad("num_frames missing");
  if (!doc.contains("keyframes") || !doc["keyframes"].is_array())
    return bad("keyframes missing");
  out.fps = doc["fps"].get<double>();
  out.num_frames = doc["num_frames"].get<int>();
  for (const json& k : doc["keyframes"]) {
    if (!k.is_object() || !k.contains("frame") ||
        !k["frame"].is_number_integer() || !k.contains("time_s") ||
        !k["time_s"].is_number())
      return bad("a key-frame without an integer frame and a time_s");
    out.frames.push_back(k["frame"].get<int>());
    out.times_s.push_back(k["time_s"].get<double>());
  }
  if (static_cast<int>(out.frames.size()) != out.key_poses.num_frames) {
    return bad(std::to_string(out.frames.size()) + " key-frames but " +
               bvh_path + " has " + std::to_string(out.key_poses.num_frames) +
               " poses");
  }
  if (out.frames.empty() || out.frames.back() != out.num_frames - 1)
    return bad("the last key-frame is not the take's last frame");
  return out;
}

Status WriteReconstructionBvh(const TakeSummary& s, const std::string& path) {
  if (Status st = PrepareOutputPath(path); !st.ok()) return st;
  return WriteBvhFile(s.reconstruction, path);
}

namespace {

GltfWriteOptions SummaryGltfOptions(const TakeSummary& s,
                                    const SkeletonMapping* mapping,
                                    const char* what) {
  GltfWriteOptions o = s.on_canonical_body
                           ? GltfOptionsForCanonicalBody()
                           : GltfOptionsForMotion(s.truth, mapping);
  o.name = s.take.name + " " + what;
  o.extras = {{"take", s.take.name},
              {"session", s.take.session},
              {"model", s.model.name},
              {"skeleton", s.on_canonical_body ? "canonical" : "take"},
              {"export", what}};
  return o;
}

}  // namespace

Status WriteKeyframeGlb(const TakeSummary& s, const SkeletonMapping* mapping,
                        const std::string& path) {
  GltfWriteOptions o = SummaryGltfOptions(s, mapping, "key-frames");
  for (const TakeKeyframe& k : s.keyframes)
    o.frame_times_s.push_back(k.frame / s.fps);
  return WriteGlbFile(s.key_poses, path, o);
}

Status WriteReconstructionGlb(const TakeSummary& s,
                              const SkeletonMapping* mapping,
                              const std::string& path) {
  return WriteGlbFile(s.reconstruction, path,
                      SummaryGltfOptions(s, mapping, "reconstruction"));
}

}  // namespace mocapdb
