#include "indexer/encode.h"

#include <chrono>
#include <cmath>

#include "engine/base/progress.h"
#include "engine/model/features.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/space_index.h"
#include "indexer/default_model.h"

namespace mocapdb {

int ClassStrideFrames(const WindowSpec& spec, int frames, double stride_s) {
  const double seconds = std::min(stride_s, frames / spec.fps / 4);
  return std::max(1, static_cast<int>(std::lround(seconds * spec.fps)));
}

Result<TakeEncoding> EncodePrepared(const KeyframeModel& model,
                                    const PreparedTake& take, double stride_s) {
  const WindowSpec& spec = model.config().window;
  TakeEncoding out;
  out.channels = model.config().channels;
  std::vector<float> windows;
  for (int frames : spec.ClassFrames()) {
    WindowClassEncoding c;
    c.frames = frames;
    c.stride_frames = ClassStrideFrames(spec, frames, stride_s);
    c.keyframes = spec.KeyframesFor(frames);
    c.start_frames = WindowStarts(take.num_frames, frames, c.stride_frames);
    const int n = c.num_windows();
    if (n == 0) continue;
    const std::size_t wf = static_cast<std::size_t>(frames) * kFeatureDim;
    windows.resize(n * wf);
    for (int w = 0; w < n; ++w)
      ExtractWindow(take, c.start_frames[w], frames, windows.data() + w * wf);
    Result<KeyframeEncoding> e = model.Encode(windows.data(), n, frames);
    if (!e.ok()) return e.status();
    c.times = std::move(e->times);
    c.codes = std::move(e->codes);
    c.latents = std::move(e->latents);
    out.classes.push_back(std::move(c));
  }
  return out;
}

Result<TakeEncoding> EncodeTake(const KeyframeModel& model,
                                const Motion& motion,
                                const SkeletonMapping& mapping,
                                double stride_s) {
  Result<PreparedTake> prepared =
      PrepareMotion(motion, model.config().window.fps, &mapping);
  if (!prepared.ok()) return prepared.status();
  return EncodePrepared(model, *prepared, stride_s);
}

Result<std::unique_ptr<KeyframeModel>> LoadLibraryModel(const Library& library,
                                                        std::int64_t model_id) {
  Result<std::string> bytes = library.ModelBytes(model_id);
  if (!bytes.ok()) return bytes.status();
  return KeyframeModel::FromBytes(
      *bytes, library.path() + ": model " + std::to_string(model_id));
}

Result<std::int64_t> RegisterModel(Library* library, const KeyframeModel& model,
                                   const std::string& name) {
  const ModelConfig& c = model.config();
  NewModel m;
  m.name = name;
  m.variant = VariantName(c.variant);
  m.spacing = SpacingName(c.spacing);
  m.fps = c.window.fps;
  m.window_frames = c.window.frames();
  m.keyframes = c.window.keyframes();
  m.channels = c.channels;
  m.skeleton_signature =
      "canonical-body-" + std::to_string(kCanonicalBodyVersion);
  m.config_json = ConfigToJson(c);
  m.training_stats_json = model.training_stats();
  m.bytes = model.ToBytes();
  return library->AddModel(m);
}

Result<std::int64_t> RegisterModelFile(Library* library,
                                       const std::string& path,
                                       const std::string& name, bool activate) {
  Result<std::unique_ptr<KeyframeModel>> model = KeyframeModel::Load(path);
  if (!model.ok()) return model.status();
  Result<std::int64_t> id = RegisterModel(library, **model, name);
  if (!id.ok()) return id.status();
  if (activate) {
    if (Status s = library->SetActiveModel(*id); !s.ok()) return s;
  }
  return id;
}

Result<ReindexReport> Reindex(Library* library, const ReindexOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  ReindexReport report;
  if (opt.model_id) {
    report.model_id = *opt.model_id;
  } else {
    std::string note;
    Result<std::optional<std::int64_t>> added =
        EnsureDefaultModel(library, &note);
    if (!added.ok()) return added.status();
    if (*added) report.notes.push_back(note);
    Result<std::optional<std::int64_t>> active = library->ActiveModel();
    if (!active.ok()) return active.status();
    if (!*active) {
      return NotFound(
          "the library has no active model; train one with 'mocapdb train "
          "--db " +
          library->path() + " --activate' or pass --model ID");
    }
    report.model_id = **active;
  }
  Result<std::unique_ptr<KeyframeModel>> model =
      LoadLibraryModel(*library, report.model_id);
  if (!model.ok()) return model.status();
  SetModelThreads(opt.threads);
  Result<std::vector<std::int64_t>> todo =
      library->TakesNotEncodedBy(report.model_id);
  if (!todo.ok()) return todo.status();
  Result<std::vector<TakeInfo>> all = library->ListTakes();
  if (!all.ok()) return all.status();
  report.already_encoded = static_cast<int>(all->size() - todo->size());
  std::int64_t total_frames = 0;
  std::map<std::int64_t, int> frames_of;
  for (const TakeInfo& t : *all) frames_of[t.id] = t.num_frames;
  for (std::int64_t id : *todo) total_frames += frames_of[id];
  ProgressBar bar("reindex", total_frames, "frames",
                  opt.progress && StderrIsTerminal());
  for (std::int64_t id : *todo) {
    Result<Motion> m = library->LoadMotion(id);
    if (!m.ok()) return m.status();
    report.frames += m->num_frames;
    Result<SkeletonMapping> mapping = library->TakeMapping(id, *m);
    if (!mapping.ok() && mapping.status().code() != StatusCode::kUnsupported) {
      // A take from before mappings were stored whose skeleton does not map:
      // remember why, so listings say it is not encodable.
      if (Status s =
              library->StoreMapping(id, nullptr, mapping.status().message());
          !s.ok())
        return s;
    }
    if (!mapping.ok()) {
      ++report.other_skeleton;
      report.problems.push_back("take " + std::to_string(id) + ": " +
                                mapping.status().message());
      bar.Update(report.frames);
      continue;
    }
    if (Status s = library->StoreMapping(id, &*mapping, ""); !s.ok()) return s;
    Result<TakeEncoding> e = EncodeTake(**model, *m, *mapping, opt.stride_s);
    if (!e.ok()) return e.status();
    if (Status s = library->StoreEncoding(report.model_id, id, *e); !s.ok())
      return s;
    ++report.encoded;
    if (e->num_windows() == 0) ++report.too_short;
    report.windows += e->num_windows();
    char status[96];
    std::snprintf(status, sizeof status, "| %d takes, %lld windows",
                  report.encoded, static_cast<long long>(report.windows));
    bar.Update(report.frames, status);
  }
  bar.Finish();
  if (report.windows > 0) {
    Result<std::vector<std::string>> notes = search::UpdateSearchIndexes(
        *library, report.model_id, (*model)->Codebook(),
        search::IndexOptions{});
    if (!notes.ok()) return notes.status();
    report.index_notes = std::move(*notes);
  }
  report.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  return report;
}

}  // namespace mocapdb
