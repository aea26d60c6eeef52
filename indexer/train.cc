#include "indexer/train.h"

#include <glob.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "engine/base/file_io.h"
#include "engine/base/progress.h"
#include "engine/io/motion_file.h"
#include "engine/model/features.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

bool HasBvhExtension(const fs::path& p) {
  std::string ext = p.extension().string();
  for (char& c : ext)
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".bvh";
}

// --data entries: a BVH file, or one "FILE#CLIP" per clip of an FBX or glTF
// file (a file that does not read stays one entry: reading it reports why).
std::vector<std::string> ExpandClipFiles(
    const std::vector<std::string>& files) {
  std::vector<std::string> out;
  for (const std::string& f : files) {
    if (FormatFromExtension(f).value_or(MotionFormat::kBvh) ==
        MotionFormat::kBvh) {
      out.push_back(f);
      continue;
    }
    Result<MotionFile> file = ReadMotionFile(f);
    if (!file.ok()) {
      out.push_back(f);
      continue;
    }
    for (const MotionClip& c : file->clips) out.push_back(f + "#" + c.name);
  }
  return out;
}

// Reads --data entries in order, keeping the last FBX/glTF file read, so its
// clips are parsed once and memory holds one file.
class DataClipReader {
 public:
  Result<Motion> Read(const std::string& entry) {
    const ClipRef ref = ParseClipRef(entry);
    if (FormatFromExtension(ref.path).value_or(MotionFormat::kBvh) ==
        MotionFormat::kBvh) {
      return ReadBvhFile(ref.path);
    }
    if (!file_ || path_ != ref.path) {
      file_.reset();
      Result<MotionFile> f = ReadMotionFile(ref.path);
      if (!f.ok()) return f.status();
      file_ = std::move(f).value();
      path_ = ref.path;
    }
    Result<const MotionClip*> c = SelectClip(*file_, ref.clip, ref.path);
    if (!c.ok()) return c.status();
    return (*c)->motion;
  }

 private:
  std::string path_;
  std::optional<MotionFile> file_;
};

struct Take {
  std::string path, subject;
  PreparedTake prepared;
};

double Now() {
  return std::chrono::duration<double>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

nlohmann::json LossesJson(const TrainLosses& l) {
  return {{"total", l.total},
          {"recon", l.recon},
          {"codebook", l.codebook},
          {"commit", l.commit},
          {"entropy", l.entropy},
          {"grad_norm", l.grad_norm},
          {"code_token_entropy", l.code_token_entropy},
          {"code_batch_entropy", l.code_batch_entropy}};
}

TrainLosses LossesFromJson(const nlohmann::json& j) {
  TrainLosses l;
  l.total = j.value("total", 0.0);
  l.recon = j.value("recon", 0.0);
  l.codebook = j.value("codebook", 0.0);
  l.commit = j.value("commit", 0.0);
  l.entropy = j.value("entropy", 0.0);
  l.grad_norm = j.value("grad_norm", 0.0);
  l.code_token_entropy = j.value("code_token_entropy", 0.0);
  l.code_batch_entropy = j.value("code_batch_entropy", 0.0);
  return l;
}

nlohmann::json UsageJson(const CodebookUsage& u) {
  return {{"used", u.used}, {"size", u.size}, {"perplexity", u.perplexity}};
}

nlohmann::json EpochJson(const EpochRecord& e) {
  return {{"epoch", e.epoch},
          {"train", LossesJson(e.train)},
          {"validation", LossesJson(e.validation)},
          {"codebook", UsageJson(e.usage)},
          {"learning_rate", e.learning_rate},
          {"divergences", e.divergences},
          {"codes_restarted", e.codes_restarted}};
}

}  // namespace

std::string SubjectFromPath(const std::string& path) {
  static const std::regex kCmu(R"(^(\d+)_\d+)");
  std::smatch m;
  const std::string stem = fs::path(path).stem().string();
  return std::regex_search(stem, m, kCmu) ? m[1].str() : "";
}

namespace {

// Files under `paths` that `keep` accepts; the others found in folders and
// globs go to `others` (when given).
Result<std::vector<std::string>> CollectFilesWhere(
    const std::vector<std::string>& paths, std::vector<std::string>* missing,
    std::vector<std::string>* others, bool (*keep)(const fs::path&)) {
  std::vector<std::string> files, rest;
  for (const std::string& p : paths) {
    std::error_code ec;
    if (fs::is_directory(p, ec)) {
      for (auto it = fs::recursive_directory_iterator(p, ec);
           !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
        if (!it->is_regular_file()) continue;
        (keep(it->path()) ? files : rest).push_back(it->path().string());
      }
      if (ec) return IoError(p + ": cannot list: " + ec.message());
      continue;
    }
    if (fs::is_regular_file(p, ec)) {
      files.push_back(p);
      continue;
    }
    std::size_t matched = 0;
    if (p.find_first_of("*?[") != std::string::npos) {
      glob_t g{};
      if (glob(p.c_str(), 0, nullptr, &g) == 0) {
        for (std::size_t i = 0; i < g.gl_pathc; ++i) {
          const fs::path m = g.gl_pathv[i];
          if (!fs::is_regular_file(m, ec)) continue;
          (keep(m) ? files : rest).push_back(m.string());
          ++matched;
        }
      }
      globfree(&g);
    }
    if (matched == 0) {
      if (missing == nullptr) return NotFound(p + ": no such file or folder");
      missing->push_back(p);
    }
  }
  auto sort_unique = [](std::vector<std::string>* v) {
    std::sort(v->begin(), v->end());
    v->erase(std::unique(v->begin(), v->end()), v->end());
  };
  sort_unique(&files);
  if (others != nullptr) {
    // A .json beside a motion file of its stem is that file's sidecar.
    std::set<std::string> stems;
    for (const std::string& f : files)
      stems.insert(fs::path(f).replace_extension().string());
    for (const std::string& r : rest) {
      fs::path rp(r);
      std::string ext = rp.extension().string();
      for (char& c : ext)
        c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      if (ext == ".json" && stems.count(rp.replace_extension().string()))
        continue;
      others->push_back(r);
    }
    sort_unique(others);
  }
  return files;
}

bool IsMotionFilePath(const fs::path& p) {
  return FormatFromExtension(p.string()).has_value();
}

}  // namespace

Result<std::vector<std::string>> CollectBvhFiles(
    const std::vector<std::string>& paths, std::vector<std::string>* missing) {
  return CollectFilesWhere(paths, missing, nullptr, &HasBvhExtension);
}

Result<std::vector<std::string>> CollectMotionFiles(
    const std::vector<std::string>& paths, std::vector<std::string>* missing,
    std::vector<std::string>* others) {
  return CollectFilesWhere(paths, missing, others, &IsMotionFilePath);
}

std::vector<bool> SplitTestTakes(const std::vector<std::string>& names,
                                 const std::vector<std::string>& subjects,
                                 std::uint64_t seed, double test_fraction,
                                 std::string* split_by) {
  std::set<std::string> known;
  for (const std::string& s : subjects)
    if (!s.empty()) known.insert(s);
  const bool by_subject = known.size() >= 2;
  *split_by = by_subject ? "subject" : "take";
  std::map<std::string, std::vector<std::size_t>> groups;
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string key = by_subject && !subjects[i].empty()
                                ? "s:" + subjects[i]
                                : "t:" + fs::path(names[i]).stem().string();
    groups[key].push_back(i);
  }
  // A take's key is its file stem, not its path, so the split is the same
  // wherever the data is unpacked. A group is held out when its (seed, key)
  // hash falls under the fraction,
  // so the split of a subset of the data is that subset of the split: a
  // model trained on datasets 1 and 2 is evaluated on dataset 1's held-out
  // takes alone without leaking its training takes into the test.
  const auto unit_hash = [seed](const std::string& key) {
    std::uint64_t h = 1469598103934665603ull ^ seed;  // FNV-1a, then mixed
    for (unsigned char c : key) h = (h ^ c) * 1099511628211ull;
    h += 0x9e3779b97f4a7c15ull;
    h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ull;
    h = (h ^ (h >> 27)) * 0x94d049bb133111ebull;
    h ^= h >> 31;
    return static_cast<double>(h >> 11) * 0x1.0p-53;
  };
  std::vector<std::pair<double, std::string>> ranked;
  for (auto& [k, v] : groups) ranked.push_back({unit_hash(k), k});
  std::sort(ranked.begin(), ranked.end());
  std::set<std::string> test_keys;
  for (const auto& [u, k] : ranked)
    if (u < test_fraction) test_keys.insert(k);
  // Tiny data: at least one group on each side when there are two.
  if (test_keys.empty() && !ranked.empty()) test_keys.insert(ranked[0].second);
  if (ranked.size() >= 2 && test_keys.size() == ranked.size())
    test_keys.erase(ranked.back().second);
  std::vector<bool> is_test(names.size(), false);
  for (const std::string& k : test_keys) {
    for (std::size_t i : groups[k]) is_test[i] = true;
  }
  return is_test;
}

Result<std::vector<SplitTake>> LibraryTakesForSplit(
    const Library& library, const std::string& session) {
  TakeFilter filter;
  filter.session = session;
  Result<std::vector<TakeInfo>> listed = library.ListTakes(filter);
  if (!listed.ok()) return listed.status();
  Result<std::vector<SessionInfo>> sessions = library.ListSessions();
  if (!sessions.ok()) return sessions.status();
  std::map<std::int64_t, std::string> session_subject;
  for (const SessionInfo& si : *sessions) session_subject[si.id] = si.subject;
  std::vector<SplitTake> out;
  for (const TakeInfo& ti : *listed) {
    const std::string& subj = session_subject[ti.session_id];
    out.push_back({ti.id, ti.session + "/" + ti.name,
                   !subj.empty() ? subj : SubjectFromPath(ti.name)});
  }
  return out;
}

namespace {

// Takes read and prepared on the canonical body.
struct TrainingData {
  std::vector<Take> takes;
};

// Stage 1: read the sources (BVH files or the library's takes), map them
// onto the canonical body at the model's rate, keep those that hold the
// shortest window. Problems are counted in the report.
Result<TrainingData> ReadTrainingTakes(const TrainOptions& opt,
                                       const ModelConfig& config,
                                       TrainReport* report) {
  std::vector<std::string> files;
  std::vector<SplitTake> library_takes;
  if (opt.library != nullptr) {
    Result<std::vector<SplitTake>> listed =
        LibraryTakesForSplit(*opt.library, opt.session);
    if (!listed.ok()) return listed.status();
    library_takes = std::move(*listed);
    if (library_takes.empty()) {
      return NotFound(opt.session.empty()
                          ? opt.library->path() + ": the library has no takes"
                          : opt.library->path() + ": no takes in session '" +
                                opt.session + "'");
    }
    report->files = static_cast<int>(library_takes.size());
  } else {
    Result<std::vector<std::string>> found =
        CollectMotionFiles(opt.data_paths, nullptr, nullptr);
    if (!found.ok()) return found.status();
    files = ExpandClipFiles(*found);
    if (files.empty()) {
      return NotFound(
          "no motion files (.bvh .fbx .glb .gltf) under the given --data");
    }
    report->files = static_cast<int>(files.size());
  }
  const int min_frames = config.window.min_frames();
  TrainingData data;
  DataClipReader clip_reader;
  ProgressBar bar("reading", report->files, "takes",
                  opt.progress && StderrIsTerminal());
  for (int done = 0; done < report->files; ++done) {
    bar.Update(done);
    const bool from_library = opt.library != nullptr;
    const std::string path =
        from_library ? library_takes[done].name : files[done];
    Result<Motion> raw = from_library
                             ? opt.library->LoadMotion(library_takes[done].id)
                             : clip_reader.Read(path);
    if (!raw.ok()) {
      ++report->failed_files;
      report->problems.push_back(raw.status().message());
      continue;
    }
    Result<SkeletonMapping> mapping =
        from_library ? opt.library->TakeMapping(library_takes[done].id, *raw)
                     : MapSkeleton(*raw, opt.map_options);
    if (!mapping.ok()) {
      ++report->other_skeleton;
      report->problems.push_back(path + ": " + mapping.status().message());
      continue;
    }
    Result<PreparedTake> prepared =
        PrepareMotion(*raw, config.window.fps, &*mapping);
    if (!prepared.ok()) {
      ++report->failed_files;
      report->problems.push_back(path + ": " + prepared.status().message());
      continue;
    }
    if (prepared->num_frames < min_frames) {
      ++report->too_short;
      continue;
    }
    Take take;
    take.path = path;
    take.subject =
        from_library ? library_takes[done].subject : SubjectFromPath(path);
    take.prepared = std::move(*prepared);
    data.takes.push_back(std::move(take));
  }
  bar.Finish();
  if (opt.log_epochs && report->too_short > 0) {
    std::fprintf(
        stderr,
        "train: %d take(s) shorter than the %.2f s shortest window were "
        "skipped\n",
        report->too_short, config.window.min_window_s);
  }
  if (data.takes.size() < 2) {
    return InvalidArgument(
        "need at least 2 takes of at least " +
        std::to_string(config.window.min_window_s) +
        " s on mappable skeletons to train and validate; found " +
        std::to_string(data.takes.size()));
  }
  return data;
}

// Where training windows start: every train stride over each training take
// (a take shorter than a batch's length gives its whole length instead).
struct Anchor {
  int take = 0, start = 0;
};

struct WindowSets {
  std::vector<const Take*> train_takes, test_takes;
  std::vector<Anchor> anchors;
  // Validation: every class length at a 1 s stride over each test take,
  // plus each test take shorter than the longest window whole.
  std::vector<WindowRef> validation;
  // Codebook usage is measured on up to 2,048 full windows spread evenly
  // over all training takes; normalisation comes from the training takes'
  // windows of every class length at a 1 s stride.
  std::vector<WindowRef> usage_sample;
  std::vector<WindowRef> stats_sample;
  // The cut windows the refs above point into.
  std::deque<std::vector<float>> storage;
  WindowRef Cut(const PreparedTake& p, int start, int frames) {
    storage.emplace_back(static_cast<std::size_t>(frames) * kFeatureDim);
    ExtractWindow(p, start, frames, storage.back().data());
    return {storage.back().data(), frames};
  }
};

// Stage 2: the seeded split by subject where known, else by take, the
// training anchors and the validation windows.
Result<WindowSets> SplitTakes(const TrainingData& data, const TrainOptions& opt,
                              const ModelConfig& config, TrainReport* report) {
  WindowSets sets;
  std::vector<std::string> names, subjects;
  for (const Take& tk : data.takes) {
    names.push_back(tk.path);
    subjects.push_back(tk.subject);
  }
  const std::vector<bool> is_test = SplitTestTakes(
      names, subjects, opt.seed, opt.test_fraction, &report->split_by);
  report->seed = opt.seed;
  report->test_fraction = opt.test_fraction;
  for (std::size_t i = 0; i < data.takes.size(); ++i)
    (is_test[i] ? sets.test_takes : sets.train_takes).push_back(&data.takes[i]);
  if (sets.train_takes.empty())
    return InvalidArgument("the split left no training takes");
  report->train_takes = static_cast<int>(sets.train_takes.size());
  report->test_takes = static_cast<int>(sets.test_takes.size());
  const WindowSpec& w = config.window;
  const int stride =
      std::max(1, static_cast<int>(std::lround(config.train_stride_s * w.fps)));
  const int t = w.frames();
  std::vector<Anchor> full;  // every full window of the training takes
  for (int i = 0; i < static_cast<int>(sets.train_takes.size()); ++i) {
    const PreparedTake& p = sets.train_takes[i]->prepared;
    for (int s : WindowStarts(p.num_frames, w.min_frames(), stride))
      sets.anchors.push_back({i, s});
    for (int s : WindowStarts(p.num_frames, t, stride)) full.push_back({i, s});
  }
  // Evenly spaced over all of them: the first ones in path order would be
  // one dataset's first takes (before, bandai1's alone when given beside
  // bandai2: perplexity 284 there, 681 on the held-out windows of both).
  const std::size_t usage_n = std::min<std::size_t>(full.size(), 2048);
  std::set<int> usage_takes;
  for (std::size_t j = 0; j < usage_n; ++j) {
    const Anchor& a = full[j * full.size() / usage_n];
    sets.usage_sample.push_back(
        sets.Cut(sets.train_takes[a.take]->prepared, a.start, t));
    usage_takes.insert(a.take);
  }
  report->usage_windows = static_cast<int>(usage_n);
  report->usage_takes = static_cast<int>(usage_takes.size());
  const int second = static_cast<int>(std::lround(w.fps));
  for (const Take* take : sets.train_takes) {
    const PreparedTake& p = take->prepared;
    for (int n : w.ClassFrames()) {
      for (int s : WindowStarts(p.num_frames, n, second))
        sets.stats_sample.push_back(sets.Cut(p, s, n));
    }
    if (p.num_frames < t)
      sets.stats_sample.push_back(sets.Cut(p, 0, p.num_frames));
  }
  for (const Take* take : sets.test_takes) {
    const PreparedTake& p = take->prepared;
    for (int n : w.ClassFrames()) {
      for (int s : WindowStarts(p.num_frames, n, second))
        sets.validation.push_back(sets.Cut(p, s, n));
    }
    if (p.num_frames < t)
      sets.validation.push_back(sets.Cut(p, 0, p.num_frames));
  }
  report->train_windows = static_cast<std::int64_t>(sets.anchors.size());
  report->test_windows = static_cast<std::int64_t>(sets.validation.size());
  if (opt.log_epochs) {
    std::fprintf(stderr,
                 "train: %d takes (%d train / %d test, split by %s), %lld "
                 "training windows (every %.2f s, %.1f to %.1f s long), %lld "
                 "validation windows\n",
                 static_cast<int>(data.takes.size()), report->train_takes,
                 report->test_takes, report->split_by.c_str(),
                 static_cast<long long>(report->train_windows),
                 config.train_stride_s, w.min_window_s, w.window_s,
                 static_cast<long long>(report->test_windows));
  }
  return sets;
}

struct ModelStart {
  std::unique_ptr<KeyframeModel> model;
  int epoch = 0;
  std::int64_t step = 0;
};

// Stage 3: a fresh model (normalisation from the training windows), or
// the checkpoint with its optimiser state for --resume.
Result<ModelStart> CreateOrResume(const TrainOptions& opt,
                                  const WindowSets& sets, ModelConfig* config) {
  ModelStart start;
  const std::string checkpoint = opt.out + ".ckpt";
  if (opt.resume) {
    Result<std::unique_ptr<KeyframeModel>> loaded =
        KeyframeModel::Load(checkpoint);
    if (!loaded.ok()) return loaded.status();
    start.model = std::move(loaded).value();
    if (Status s = start.model->LoadOptimizerState(checkpoint + ".optim");
        !s.ok())
      return s;
    const auto stats =
        nlohmann::json::parse(start.model->training_stats(), nullptr, false);
    if (stats.is_object()) {
      start.epoch = stats.value("epochs", 0);
      start.step = stats.value("steps", 0);
    }
    *config = start.model->config();
    if (opt.log_epochs) {
      std::fprintf(stderr, "train: resuming %s after epoch %d (step %lld)\n",
                   checkpoint.c_str(), start.epoch,
                   static_cast<long long>(start.step));
    }
    return start;
  }
  std::vector<float> rows;
  for (const WindowRef& r : sets.stats_sample)
    rows.insert(rows.end(), r.rows,
                r.rows + static_cast<std::size_t>(r.frames) * kFeatureDim);
  const FeatureStats stats = ComputeFeatureStats(
      rows.data(), static_cast<std::int64_t>(rows.size() / kFeatureDim),
      kFeatureDim);
  Result<std::unique_ptr<KeyframeModel>> created =
      KeyframeModel::Create(*config, stats, opt.seed);
  if (!created.ok()) return created.status();
  start.model = std::move(created).value();
  return start;
}

// Stage 4: the epochs. Each shuffles the training windows and steps through
// them in batches under the learning-rate schedule and the divergence
// guard, then measures validation and codebook usage, keeps the best epoch
// and writes the checkpoint.
class TrainingLoop {
 public:
  TrainingLoop(const TrainOptions& opt, const ModelConfig& config,
               const WindowSets& sets, double t_start, ModelStart* start,
               TrainReport* report)
      : opt_(opt),
        config_(config),
        sets_(sets),
        model_(*start->model),
        report_(*report),
        t_start_(t_start),
        epoch_(start->epoch),
        step_(start->step) {
    batch_ = config.batch_size;
    steps_per_epoch_ =
        std::max<std::int64_t>(1, report_.train_windows / batch_);
    planned_steps_ = opt.epochs > 0 ? steps_per_epoch_ * opt.epochs : 0;
    deadline_ = opt.max_minutes > 0 ? t_start + 60 * opt.max_minutes : 1e300;
    batch_data_.resize(static_cast<std::size_t>(batch_) *
                       config.window.frames() * kFeatureDim);
    batch_rng_.seed(opt.seed * 104729 + epoch_);
    order_.resize(report_.train_windows);
    for (int i = 0; i < static_cast<int>(order_.size()); ++i) order_[i] = i;
    shuffle_rng_.seed(opt.seed * 7919 + epoch_);
  }

  // Resuming: the best epoch so far and the back-off, from the checkpoint.
  void Resume(const std::string& stats_json) {
    const auto stats = nlohmann::json::parse(stats_json, nullptr, false);
    if (!stats.is_object()) return;
    report_.lr_scale = stats.value("lr_scale", 1.0);
    report_.divergences = stats.value("divergences", 0);
    Result<std::string> best = ReadFileToString(BestPath());
    if (stats.value("best_epoch", 0) <= 0 || !best.ok()) return;
    report_.best_epoch = stats.value("best_epoch", 0);
    best_bytes_ = std::move(*best);
    best_criterion_ = stats.value("best_criterion", kNone);
    if (auto v = stats.find("validation"); v != stats.end() && v->is_object())
      report_.validation = LossesFromJson(*v);
    if (auto u = stats.find("codebook"); u != stats.end() && u->is_object()) {
      report_.usage = {u->value("used", 0), u->value("size", 0),
                       u->value("perplexity", 0.0)};
      best_used_ = report_.usage.used;
    }
  }

  Status Run() {
    if (report_.test_windows > 0) {
      Result<TrainLosses> v = model_.Evaluate(sets_.validation);
      if (!v.ok()) return v.status();
      report_.initial_validation = *v;
      if (opt_.log_epochs) {
        std::fprintf(stderr, "train: validation recon %.4f before training\n",
                     v->recon);
      }
    }
    loop_start_ = Now();
    if (Result<std::string> s = model_.SaveTrainingState(); s.ok()) {
      good_state_ = std::move(*s);
    } else {
      return s.status();
    }
    while ((opt_.epochs <= 0 || epoch_ < opt_.epochs) && !out_of_time_ &&
           !gave_up_) {
      if (Status s = RunEpoch(); !s.ok()) return s;
      if (Status s = MeasureEpoch(); !s.ok()) return s;
      if (Status s = Checkpoint(); !s.ok()) return s;
    }
    return Status::Ok();
  }

  // The model to write: the best epoch's (the last one when none was
  // measured), with the final report as its training stats.
  Result<std::unique_ptr<KeyframeModel>> BestModel() const {
    if (best_bytes_.empty()) return Status(StatusCode::kNotFound, "no epoch");
    return KeyframeModel::FromBytes(best_bytes_, "the best epoch");
  }

  static constexpr double kNone = 1e300;

 private:
  std::string BestPath() const { return opt_.out + ".ckpt.best"; }

  double Progress() const {
    const double p = planned_steps_ > 0
                         ? static_cast<double>(step_) / planned_steps_
                         : (Now() - t_start_) / (deadline_ - t_start_);
    return std::clamp(p, 0.0, 1.0);
  }

  // Entropy weight: linear decay to 0 over the first part of training.
  double EntropyLambda() const {
    return config_.entropy_lambda *
           std::max(0.0,
                    1.0 - Progress() /
                              std::max(1e-9, config_.entropy_decay_fraction));
  }

  // Linear warm-up, then cosine to the floor; times the guard's back-off.
  double LearningRate() const {
    const double p = Progress(), w = config_.warmup_fraction;
    const double floor = config_.min_lr_fraction;
    double f = 1;
    if (p < w) {
      f = std::max(0.02, p / w);
    } else {
      const double q = (p - w) / std::max(1e-9, 1 - w);
      f = floor + (1 - floor) * 0.5 * (1 + std::cos(M_PI * q));
    }
    return config_.learning_rate * f * report_.lr_scale;
  }

  // The median of the recent healthy steps' losses (0 until there are 50).
  double RecentMedian() const {
    if (recent_.size() < 50) return 0;
    std::vector<double> v(recent_.begin(), recent_.end());
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  }

  // The guard: true when this step's loss says training diverged.
  bool Diverged(double loss) const {
    if (!std::isfinite(loss)) return true;
    const double median = RecentMedian();
    return config_.divergence_factor > 0 && median > 0 &&
           loss > config_.divergence_factor * median;
  }

  // Every period of healthy steps (100, or half an epoch when epochs are
  // short) the state two snapshots back becomes the one a divergence
  // restores: a slow blow-up inside the last period is not kept.
  Status MaybeSnapshot() {
    const std::int64_t period =
        std::clamp<std::int64_t>(steps_per_epoch_ / 2, 10, 100);
    if (++since_snapshot_ < period) return Status::Ok();
    since_snapshot_ = 0;
    Result<std::string> now = model_.SaveTrainingState();
    if (!now.ok()) return now.status();
    if (!pending_state_.empty()) good_state_ = std::move(pending_state_);
    pending_state_ = std::move(*now);
    return Status::Ok();
  }

  Status Recover(double loss, int* epoch_divergences) {
    const double median = RecentMedian();
    if (Status s = model_.RestoreTrainingState(good_state_); !s.ok()) return s;
    pending_state_.clear();
    since_snapshot_ = 0;
    report_.lr_scale *= config_.lr_backoff;
    ++report_.divergences;
    ++*epoch_divergences;
    if (opt_.log_epochs) {
      char why[120];
      if (std::isfinite(loss)) {
        std::snprintf(why, sizeof why, "is over %.3g x the recent median %.4g",
                      config_.divergence_factor, median);
      } else {
        std::snprintf(why, sizeof why, "is not finite");
      }
      std::fprintf(stderr,
                   "\nstep %lld: loss %.4g %s: training diverged; restored "
                   "the last good state, learning rate x%.3g from now on\n",
                   static_cast<long long>(step_), loss, why, report_.lr_scale);
    }
    // Halving past 1/1000 of the rate means the data or settings are the
    // problem, not the step size: stop with the best epoch so far.
    if (report_.lr_scale < 1e-3) gave_up_ = true;
    return Status::Ok();
  }

  // Batch s of the epoch: the next anchors in the shuffled order, all cut to
  // one length (the longest window, or with probability 1 -
  // full_window_fraction one drawn uniformly down to the shortest); a take
  // shorter than that gives all of itself. Each window is mirrored with
  // mirror_probability.
  std::vector<WindowRef> NextBatch(std::int64_t s) {
    const WindowSpec& w = config_.window;
    std::uniform_real_distribution<double> unit(0, 1);
    int length = w.frames();
    if (unit(batch_rng_) >= config_.full_window_fraction) {
      std::uniform_int_distribution<int> pick(w.min_frames(), w.frames());
      length = pick(batch_rng_);
    }
    std::vector<WindowRef> batch(batch_);
    for (int b = 0; b < batch_; ++b) {
      const Anchor& a = sets_.anchors[order_[(s * batch_ + b) % order_.size()]];
      const PreparedTake& p = sets_.train_takes[a.take]->prepared;
      const int n = std::min(length, p.num_frames);
      const int start = std::min(a.start, p.num_frames - n);
      float* dst =
          &batch_data_[static_cast<std::size_t>(b) * w.frames() * kFeatureDim];
      ExtractWindow(p, start, n, dst);
      if (unit(batch_rng_) < config_.mirror_probability)
        MirrorFeatureRows(dst, n);
      batch[b] = {dst, n};
    }
    return batch;
  }

  Status RunEpoch() {
    std::shuffle(order_.begin(), order_.end(), shuffle_rng_);
    ProgressBar bar("epoch " + std::to_string(epoch_ + 1),
                    steps_per_epoch_ * batch_, "windows",
                    opt_.progress && StderrIsTerminal());
    TrainLosses sum;
    std::int64_t epoch_steps = 0;
    int epoch_divergences = 0, epoch_restarted = 0;
    double lr = 0;
    for (std::int64_t s = 0; s < steps_per_epoch_ && !gave_up_; ++s) {
      const std::vector<WindowRef> batch = NextBatch(s);
      lr = LearningRate() * (opt_.lr_fault ? opt_.lr_fault(step_) : 1.0);
      model_.set_learning_rate(lr);
      Result<TrainLosses> l = model_.TrainStep(batch, EntropyLambda());
      if (!l.ok()) return l.status();
      ++step_;
      ++steps_counted_;
      windows_seen_ += batch_;
      if (Diverged(l->total)) {
        if (Status st = Recover(l->total, &epoch_divergences); !st.ok())
          return st;
        continue;
      }
      recent_.push_back(l->total);
      if (recent_.size() > 200) recent_.pop_front();
      if (Status st = MaybeSnapshot(); !st.ok()) return st;
      ++epoch_steps;
      sum.total += l->total;
      sum.recon += l->recon;
      sum.codebook += l->codebook;
      sum.commit += l->commit;
      sum.entropy += l->entropy;
      sum.grad_norm += l->grad_norm;
      sum.code_token_entropy += l->code_token_entropy;
      sum.code_batch_entropy += l->code_batch_entropy;
      if (config_.uses_vq() && config_.dead_code_restart_steps > 0 &&
          steps_counted_ >= config_.dead_code_restart_steps) {
        steps_counted_ = 0;
        Result<int> r = model_.RestartDeadCodes(batch);
        if (!r.ok()) return r.status();
        epoch_restarted += *r;
      }
      // The code-usage entropies only when the term is on (else both 0).
      char codes[48] = "";
      if (config_.code_usage_weight > 0) {
        std::snprintf(codes, sizeof codes, "codes H %.2f/%.2f ",
                      l->code_token_entropy, l->code_batch_entropy);
      }
      char status[240];
      std::snprintf(status, sizeof status,
                    "| step %lld loss %.4f recon %.4f vq %.4f H %.3f %slr %.2g",
                    static_cast<long long>(step_), l->total, l->recon,
                    l->codebook + config_.beta * l->commit, l->entropy, codes,
                    lr);
      bar.Update((s + 1) * batch_, status);
      if (Now() > deadline_) {
        out_of_time_ = true;
        break;
      }
    }
    bar.Finish();
    ++epoch_;
    const double n =
        static_cast<double>(std::max<std::int64_t>(epoch_steps, 1));
    // Named fields: the positional form put the gradient norm in `feature`.
    TrainLosses& t = report_.last_train;
    t = TrainLosses{};
    t.total = sum.total / n;
    t.recon = sum.recon / n;
    t.codebook = sum.codebook / n;
    t.commit = sum.commit / n;
    t.entropy = sum.entropy / n;
    t.grad_norm = sum.grad_norm / n;
    t.code_token_entropy = sum.code_token_entropy / n;
    t.code_batch_entropy = sum.code_batch_entropy / n;
    current_ = EpochRecord{};
    current_.epoch = epoch_;
    current_.train = report_.last_train;
    current_.learning_rate = lr;
    current_.divergences = epoch_divergences;
    current_.codes_restarted = epoch_restarted;
    return Status::Ok();
  }

  Status MeasureEpoch() {
    if (report_.test_windows > 0) {
      Result<TrainLosses> v = model_.Evaluate(sets_.validation);
      if (!v.ok()) return v.status();
      current_.validation = *v;
    }
    if (config_.uses_vq()) {
      Result<CodebookUsage> u = model_.MeasureCodebook(
          sets_.usage_sample.empty() ? sets_.validation : sets_.usage_sample);
      if (!u.ok()) return u.status();
      current_.usage = *u;
    }
    report_.epochs = epoch_;
    report_.steps = step_;
    report_.seconds = Now() - t_start_;
    report_.windows_per_s = windows_seen_ / std::max(1e-9, Now() - loop_start_);
    report_.last = current_;
    report_.history.push_back(current_);
    // Best: lowest validation recon (training recon without a test split);
    // a tie goes to the epoch that uses more codes.
    const double criterion = report_.test_windows > 0
                                 ? current_.validation.recon
                                 : current_.train.recon;
    const bool better = std::isfinite(criterion) &&
                        (criterion < best_criterion_ * (1 - 1e-9) ||
                         (criterion <= best_criterion_ * (1 + 1e-9) &&
                          current_.usage.used > best_used_));
    if (better) {
      best_criterion_ = criterion;
      best_used_ = current_.usage.used;
      report_.best_epoch = epoch_;
      report_.validation = current_.validation;
      report_.usage = current_.usage;
      best_bytes_ = model_.ToBytes();
      if (Status s = WriteFileAtomically(BestPath(), best_bytes_); !s.ok())
        return s;
    }
    if (opt_.log_epochs) {
      char extra[160] = "";
      if (current_.divergences > 0) {
        std::snprintf(extra, sizeof extra,
                      " | %d divergence(s) restored, lr now %.2g",
                      current_.divergences, current_.learning_rate);
      }
      char codes[120] = "no codebook";  // the AE
      if (config_.uses_vq()) {
        std::snprintf(codes, sizeof codes,
                      "codes used %d/%d, perplexity %.1f, %d restarted",
                      current_.usage.used, current_.usage.size,
                      current_.usage.perplexity, current_.codes_restarted);
      }
      std::fprintf(stderr,
                   "epoch %d: train loss %.4f (recon %.4f) | validation recon "
                   "%.4f%s | %s | lr %.2g | %.0f windows/s, %s elapsed%s\n",
                   epoch_, current_.train.total, current_.train.recon,
                   current_.validation.recon, better ? " (best)" : "", codes,
                   current_.learning_rate, report_.windows_per_s,
                   ProgressBar::FormatDuration(report_.seconds).c_str(), extra);
    }
    return Status::Ok();
  }

  // Every epoch: the current state, to resume from; the best epoch is in
  // its own file (BestPath) and is what TrainModel writes at the end.
  Status Checkpoint() {
    const std::string checkpoint = opt_.out + ".ckpt";
    nlohmann::json stats = nlohmann::json::parse(TrainReportJson(report_));
    stats["best_criterion"] = best_criterion_;
    model_.set_training_stats(stats.dump());
    if (Status s = model_.Save(checkpoint); !s.ok()) return s;
    return model_.SaveOptimizerState(checkpoint + ".optim");
  }

  const TrainOptions& opt_;
  const ModelConfig& config_;
  const WindowSets& sets_;
  KeyframeModel& model_;
  TrainReport& report_;
  const double t_start_;
  int epoch_;
  std::int64_t step_;
  // Steps whose codes the model has counted since the last dead-code restart
  // (or since this process started: a resumed model's counts start empty, so
  // its first restart waits a whole interval instead of firing at the next
  // multiple of the global step with a few steps' counts).
  std::int64_t steps_counted_ = 0;
  int batch_ = 1;
  std::int64_t steps_per_epoch_ = 1, planned_steps_ = 0;
  double deadline_ = 1e300, loop_start_ = 0;
  std::vector<float> batch_data_;  // the batch's windows, copied (mirrored)
  std::mt19937_64 batch_rng_;
  std::vector<int> order_;
  std::mt19937_64 shuffle_rng_;
  std::int64_t windows_seen_ = 0;
  bool out_of_time_ = false, gave_up_ = false;
  EpochRecord current_;
  std::deque<double> recent_;  // healthy steps' total losses
  std::string good_state_, pending_state_;
  int since_snapshot_ = 0;
  std::string best_bytes_;
  double best_criterion_ = kNone;
  int best_used_ = -1;
};

}  // namespace

std::string DescribeMachine() {
  std::map<std::string, std::string> entry;  // the first processor's
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  // Every core of these machines is alike: the first blank line ends it.
  while (std::getline(in, line) && !(line.empty() && !entry.empty())) {
    const std::size_t colon = line.find(':');
    if (colon == std::string::npos || colon == 0) continue;
    const std::size_t key_end = line.find_last_not_of(" \t", colon - 1);
    if (key_end == std::string::npos) continue;
    entry.emplace(line.substr(0, key_end + 1),
                  line.substr(std::min(line.size(), colon + 2)));
  }
  const auto field = [&](const char* key) {
    const auto it = entry.find(key);
    return it == entry.end() ? std::string() : it->second;
  };
  std::string out =
      field("model name").empty() ? "unknown CPU" : field("model name");
  // Two machines both named "AMD EPYC" with the same flags trained apart
  // (2026-12-22): the family and model tell their generations apart.
  if (!field("cpu family").empty()) {
    out += " (family " + field("cpu family") + ", model " + field("model") +
           ", stepping " + field("stepping") + ")";
  }
  out += ", " + std::to_string(std::thread::hardware_concurrency()) + " cores";
  std::set<std::string> flags;
  std::istringstream words(field("flags"));
  for (std::string w; words >> w;) flags.insert(w);
  std::string isa;
  for (const char* f :
       {"avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile"}) {
    if (flags.count(f)) isa += std::string(isa.empty() ? "" : " ") + f;
  }
  return isa.empty() ? out : out + ", " + isa;
}

Result<TrainReport> TrainModel(const TrainOptions& opt) {
  TrainReport report;
  report.machine = DescribeMachine();
  ModelConfig config = opt.config;
  if (Status s = ValidateConfig(config); !s.ok()) return s;
  if (opt.out.empty()) return InvalidArgument("--out MODEL is required");
  if (opt.epochs <= 0 && opt.max_minutes <= 0) {
    return InvalidArgument("give --epochs N or --max-minutes M");
  }
  SetModelThreads(opt.threads);
  const double t_start = Now();
  Result<TrainingData> data = ReadTrainingTakes(opt, config, &report);
  if (!data.ok()) return data.status();
  Result<WindowSets> sets = SplitTakes(*data, opt, config, &report);
  if (!sets.ok()) return sets.status();
  Result<ModelStart> start = CreateOrResume(opt, *sets, &config);
  if (!start.ok()) return start.status();
  TrainingLoop loop(opt, config, *sets, t_start, &*start, &report);
  if (opt.resume) loop.Resume(start->model->training_stats());
  if (Status s = loop.Run(); !s.ok()) return s;
  Result<std::unique_ptr<KeyframeModel>> best = loop.BestModel();
  if (!best.ok()) return best.status();
  (*best)->set_training_stats(TrainReportJson(report));
  if (Status s = (*best)->Save(opt.out); !s.ok()) return s;
  return report;
}

std::string TrainReportJson(const TrainReport& r) {
  nlohmann::json j = {
      {"files", r.files},
      {"failed_files", r.failed_files},
      {"other_skeleton", r.other_skeleton},
      {"too_short", r.too_short},
      {"train_takes", r.train_takes},
      {"test_takes", r.test_takes},
      {"split_by", r.split_by},
      {"seed", r.seed},
      {"test_fraction", r.test_fraction},
      {"train_windows", r.train_windows},
      {"usage_windows", r.usage_windows},
      {"usage_takes", r.usage_takes},
      {"test_windows", r.test_windows},
      {"epochs", r.epochs},
      {"steps", r.steps},
      {"seconds", r.seconds},
      {"windows_per_s", r.windows_per_s},
      {"machine", r.machine},
      {"best_epoch", r.best_epoch},
      {"initial_validation", LossesJson(r.initial_validation)},
      {"last_train", LossesJson(r.last_train)},
      {"validation", LossesJson(r.validation)},
      {"codebook", UsageJson(r.usage)},
      {"last_epoch", EpochJson(r.last)},
      {"divergences", r.divergences},
      {"lr_scale", r.lr_scale},
  };
  nlohmann::json history = nlohmann::json::array();
  for (const EpochRecord& e : r.history) history.push_back(EpochJson(e));
  j["history"] = std::move(history);
  return j.dump();
}

std::string TrainSummaryText(const TrainReport& r, const std::string& out) {
  char codes[96] = "", last_codes[48] = "";  // none for the AE
  if (r.usage.size > 0) {
    std::snprintf(codes, sizeof codes, ", codes used %d/%d (perplexity %.1f)",
                  r.usage.used, r.usage.size, r.usage.perplexity);
    std::snprintf(last_codes, sizeof last_codes, ", codes used %d",
                  r.last.usage.used);
  }
  char line[1024];
  std::snprintf(
      line, sizeof line,
      "wrote %s: the best of %d epochs, epoch %d: validation recon %.4f%s; "
      "last epoch: validation recon %.4f%s; %lld steps in %.0f s (%.0f "
      "windows/s)",
      out.c_str(), r.epochs, r.best_epoch, r.validation.recon, codes,
      r.last.validation.recon, last_codes, static_cast<long long>(r.steps),
      r.seconds, r.windows_per_s);
  std::string text = line;
  if (r.divergences > 0) {
    std::snprintf(line, sizeof line,
                  "; %d divergence(s) restored (learning rate x%.3g)",
                  r.divergences, r.lr_scale);
    text += line;
  }
  return text;
}

}  // namespace mocapdb
