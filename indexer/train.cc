#include "indexer/train.h"

#include <glob.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <regex>
#include <set>

#include "engine/base/progress.h"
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

struct Take {
  std::string path, subject;
  PreparedTake prepared;
  std::vector<int> starts;
};

double Now() {
  return std::chrono::duration<double>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

void CutWindows(const std::vector<const Take*>& takes, int t, int dim,
                std::vector<float>* out) {
  std::size_t n = 0;
  for (const Take* take : takes) n += take->starts.size();
  out->resize(n * t * dim);
  std::size_t i = 0;
  for (const Take* take : takes) {
    for (int s : take->starts) {
      ExtractWindow(take->prepared, s, t, out->data() + i * t * dim);
      ++i;
    }
  }
}

nlohmann::json LossesJson(const TrainLosses& l) {
  return {{"total", l.total},
          {"recon", l.recon},
          {"codebook", l.codebook},
          {"commit", l.commit},
          {"entropy", l.entropy}};
}

}  // namespace

std::string SubjectFromPath(const std::string& path) {
  static const std::regex kCmu(R"(^(\d+)_\d+)");
  std::smatch m;
  const std::string stem = fs::path(path).stem().string();
  return std::regex_search(stem, m, kCmu) ? m[1].str() : "";
}

Result<std::vector<std::string>> CollectBvhFiles(
    const std::vector<std::string>& paths, std::vector<std::string>* missing) {
  std::vector<std::string> files;
  for (const std::string& p : paths) {
    std::error_code ec;
    if (fs::is_directory(p, ec)) {
      for (auto it = fs::recursive_directory_iterator(p, ec);
           !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
        if (it->is_regular_file() && HasBvhExtension(it->path())) {
          files.push_back(it->path().string());
        }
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
          if (fs::is_regular_file(m, ec) && HasBvhExtension(m)) {
            files.push_back(m.string());
            ++matched;
          }
        }
      }
      globfree(&g);
    }
    if (matched == 0) {
      if (missing == nullptr) return NotFound(p + ": no such file or folder");
      missing->push_back(p);
    }
  }
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  return files;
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
                                : "t:" + names[i];
    groups[key].push_back(i);
  }
  std::vector<std::string> keys;
  for (auto& [k, v] : groups) keys.push_back(k);
  std::mt19937_64 rng(seed);
  std::shuffle(keys.begin(), keys.end(), rng);
  const int n_test =
      std::max(1, static_cast<int>(std::lround(test_fraction * keys.size())));
  std::vector<bool> is_test(names.size(), false);
  for (int g = 0; g < n_test && g < static_cast<int>(keys.size()); ++g) {
    for (std::size_t i : groups[keys[g]]) is_test[i] = true;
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

Result<TrainReport> TrainModel(const TrainOptions& opt) {
  TrainReport report;
  ModelConfig config = opt.config;
  if (Status s = ValidateConfig(config); !s.ok()) return s;
  if (opt.out.empty()) return InvalidArgument("--out MODEL is required");
  if (opt.epochs <= 0 && opt.max_minutes <= 0) {
    return InvalidArgument("give --epochs N or --max-minutes M");
  }
  SetModelThreads(opt.threads);
  const double t_start = Now();

  // ---- data ------------------------------------------------------------
  // Sources: BVH files, or the library's takes (--db).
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
    report.files = static_cast<int>(library_takes.size());
  } else {
    Result<std::vector<std::string>> found = CollectBvhFiles(opt.data_paths);
    if (!found.ok()) return found.status();
    files = std::move(found).value();
    if (files.empty()) return NotFound("no .bvh files under the given --data");
    report.files = static_cast<int>(files.size());
  }
  const int t = config.window.frames();
  std::vector<Take> takes;
  std::string signature;
  FeatureLayout layout;
  Skeleton skeleton;
  {
    ProgressBar bar("reading", report.files, "takes",
                    opt.progress && StderrIsTerminal());
    for (int done = 0; done < report.files; ++done) {
      bar.Update(done);
      const bool from_library = opt.library != nullptr;
      const std::string path =
          from_library ? library_takes[done].name : files[done];
      Result<Motion> raw = from_library
                               ? opt.library->LoadMotion(library_takes[done].id)
                               : ReadBvhFile(path);
      if (!raw.ok()) {
        ++report.failed_files;
        report.problems.push_back(raw.status().message());
        continue;
      }
      Result<Motion> m = Resample(*raw, config.window.fps);
      if (!m.ok()) {
        ++report.failed_files;
        report.problems.push_back(path + ": " + m.status().message());
        continue;
      }
      if (signature.empty()) {
        signature = SkeletonSignature(m->skeleton);
        skeleton = m->skeleton;
        layout.num_joints = m->num_joints();
        layout.reference_joint = FindReferenceJoint(m->skeleton);
        layout.up = DetectUpAxis(*m).up;
      } else if (SkeletonSignature(m->skeleton) != signature) {
        ++report.other_skeleton;
        report.problems.push_back(
            path + ": skeleton differs from the first take's; skipped");
        continue;
      }
      Take take;
      take.path = path;
      take.subject =
          from_library ? library_takes[done].subject : SubjectFromPath(path);
      take.starts = WindowStarts(
          m->num_frames, t,
          std::max(1, static_cast<int>(std::lround(config.train_stride_s *
                                                   config.window.fps))));
      if (take.starts.empty()) {
        ++report.too_short;
        continue;
      }
      take.prepared = PrepareTake(*m, layout);
      takes.push_back(std::move(take));
    }
    bar.Finish();
  }
  if (opt.log_epochs && report.too_short > 0) {
    std::fprintf(
        stderr,
        "train: %d take(s) shorter than the %.2f s window were skipped\n",
        report.too_short, config.window.window_s);
  }
  if (takes.size() < 2) {
    return InvalidArgument(
        "need at least 2 takes of at least " +
        std::to_string(config.window.window_s) +
        " s with one skeleton to train and validate; found " +
        std::to_string(takes.size()));
  }

  // ---- split by subject where known, else by take (seeded) -------------
  std::vector<const Take*> train_takes, test_takes;
  {
    std::vector<std::string> names, subjects;
    for (const Take& tk : takes) {
      names.push_back(tk.path);
      subjects.push_back(tk.subject);
    }
    const std::vector<bool> is_test = SplitTestTakes(
        names, subjects, opt.seed, opt.test_fraction, &report.split_by);
    report.seed = opt.seed;
    report.test_fraction = opt.test_fraction;
    for (std::size_t i = 0; i < takes.size(); ++i)
      (is_test[i] ? test_takes : train_takes).push_back(&takes[i]);
  }
  if (train_takes.empty())
    return InvalidArgument("the split left no training takes");
  report.train_takes = static_cast<int>(train_takes.size());
  report.test_takes = static_cast<int>(test_takes.size());
  std::vector<float> train, test;
  CutWindows(train_takes, t, layout.dim(), &train);
  CutWindows(test_takes, t, layout.dim(), &test);
  const std::size_t wf = static_cast<std::size_t>(t) * layout.dim();
  report.train_windows = static_cast<std::int64_t>(train.size() / wf);
  report.test_windows = static_cast<std::int64_t>(test.size() / wf);
  if (opt.log_epochs) {
    std::fprintf(stderr,
                 "train: %d takes (%d train / %d test, split by %s), %lld / "
                 "%lld windows of %d frames\n",
                 static_cast<int>(takes.size()), report.train_takes,
                 report.test_takes, report.split_by.c_str(),
                 static_cast<long long>(report.train_windows),
                 static_cast<long long>(report.test_windows), t);
  }

  // ---- model -----------------------------------------------------------
  const std::string checkpoint = opt.out + ".ckpt";
  const std::string optimizer_state = opt.out + ".ckpt.optim";
  std::unique_ptr<KeyframeModel> model;
  int start_epoch = 0;
  std::int64_t step = 0;
  if (opt.resume) {
    Result<std::unique_ptr<KeyframeModel>> loaded =
        KeyframeModel::Load(checkpoint);
    if (!loaded.ok()) return loaded.status();
    model = std::move(loaded).value();
    if (Status s = model->CheckSkeleton(skeleton); !s.ok()) return s;
    if (Status s = model->LoadOptimizerState(optimizer_state); !s.ok())
      return s;
    const auto stats =
        nlohmann::json::parse(model->training_stats(), nullptr, false);
    if (stats.is_object()) {
      start_epoch = stats.value("epochs", 0);
      step = stats.value("steps", 0);
    }
    config = model->config();
    if (opt.log_epochs) {
      std::fprintf(stderr, "train: resuming %s after epoch %d (step %lld)\n",
                   checkpoint.c_str(), start_epoch,
                   static_cast<long long>(step));
    }
  } else {
    const FeatureStats stats = ComputeFeatureStats(
        train.data(), report.train_windows * t, layout.dim());
    Result<std::unique_ptr<KeyframeModel>> created =
        KeyframeModel::Create(config, layout, signature, stats, opt.seed);
    if (!created.ok()) return created.status();
    model = std::move(created).value();
  }

  // ---- loop ------------------------------------------------------------
  const int batch = config.batch_size;
  const std::int64_t steps_per_epoch =
      std::max<std::int64_t>(1, report.train_windows / batch);
  const std::int64_t planned_steps =
      opt.epochs > 0 ? steps_per_epoch * opt.epochs : 0;
  const double deadline =
      opt.max_minutes > 0 ? t_start + 60 * opt.max_minutes : 1e300;
  std::vector<float> batch_data(static_cast<std::size_t>(batch) * wf);
  std::vector<int> order(report.train_windows);
  for (int i = 0; i < static_cast<int>(order.size()); ++i) order[i] = i;
  std::mt19937_64 shuffle_rng(opt.seed * 7919 + start_epoch);
  const bool bar_on = opt.progress && StderrIsTerminal();
  const double loop_start = Now();
  std::int64_t windows_seen = 0;
  int epoch = start_epoch;
  bool out_of_time = false;
  while ((opt.epochs <= 0 || epoch < opt.epochs) && !out_of_time) {
    std::shuffle(order.begin(), order.end(), shuffle_rng);
    ProgressBar bar("epoch " + std::to_string(epoch + 1),
                    steps_per_epoch * batch, "windows", bar_on);
    TrainLosses sum;
    std::int64_t epoch_steps = 0;
    for (std::int64_t s = 0; s < steps_per_epoch; ++s) {
      for (int b = 0; b < batch; ++b) {
        const int w = order[(s * batch + b) % order.size()];
        std::copy_n(&train[w * wf], wf, &batch_data[b * wf]);
      }
      // Entropy weight: linear decay to 0 over the first part of training.
      const double progress = planned_steps > 0
                                  ? static_cast<double>(step) / planned_steps
                                  : (Now() - t_start) / (deadline - t_start);
      const double lambda =
          config.entropy_lambda *
          std::max(
              0.0,
              1.0 - progress / std::max(1e-9, config.entropy_decay_fraction));
      Result<TrainLosses> l =
          model->TrainStep(batch_data.data(), batch, lambda);
      if (!l.ok()) return l.status();
      ++step;
      ++epoch_steps;
      windows_seen += batch;
      sum.total += l->total;
      sum.recon += l->recon;
      sum.codebook += l->codebook;
      sum.commit += l->commit;
      sum.entropy += l->entropy;
      if (config.uses_vq() && config.dead_code_restart_steps > 0 &&
          step % config.dead_code_restart_steps == 0) {
        if (Result<int> r = model->RestartDeadCodes(batch_data.data(), batch);
            !r.ok()) {
          return r.status();
        }
      }
      char status[200];
      std::snprintf(status, sizeof status,
                    "| step %lld loss %.4f recon %.4f vq %.4f H %.3f",
                    static_cast<long long>(step), l->total, l->recon,
                    l->codebook + config.beta * l->commit, l->entropy);
      bar.Update((s + 1) * batch, status);
      if (Now() > deadline) {
        out_of_time = true;
        break;
      }
    }
    bar.Finish();
    ++epoch;
    const double n =
        static_cast<double>(std::max<std::int64_t>(epoch_steps, 1));
    report.last_train = {sum.total / n, sum.recon / n, sum.codebook / n,
                         sum.commit / n, sum.entropy / n};
    if (report.test_windows > 0) {
      Result<TrainLosses> v =
          model->Evaluate(test.data(), static_cast<int>(report.test_windows));
      if (!v.ok()) return v.status();
      report.validation = *v;
    }
    if (config.uses_vq()) {
      const int sample =
          static_cast<int>(std::min<std::int64_t>(report.train_windows, 4096));
      Result<CodebookUsage> u = model->MeasureCodebook(train.data(), sample);
      if (!u.ok()) return u.status();
      report.usage = *u;
    }
    report.epochs = epoch;
    report.steps = step;
    report.seconds = Now() - t_start;
    report.windows_per_s = windows_seen / std::max(1e-9, Now() - loop_start);
    if (opt.log_epochs) {
      std::fprintf(
          stderr,
          "epoch %d: train loss %.4f (recon %.4f) | validation recon %.4f | "
          "codes used %d/%d, perplexity %.1f | %.0f windows/s, %s elapsed\n",
          epoch, report.last_train.total, report.last_train.recon,
          report.validation.recon, report.usage.used, report.usage.size,
          report.usage.perplexity, report.windows_per_s,
          ProgressBar::FormatDuration(report.seconds).c_str());
    }
    // Checkpoint every epoch; the final model is written below.
    model->set_training_stats(TrainReportJson(report));
    if (Status s = model->Save(checkpoint); !s.ok()) return s;
    if (Status s = model->SaveOptimizerState(optimizer_state); !s.ok())
      return s;
  }
  model->set_training_stats(TrainReportJson(report));
  if (Status s = model->Save(opt.out); !s.ok()) return s;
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
      {"test_windows", r.test_windows},
      {"epochs", r.epochs},
      {"steps", r.steps},
      {"seconds", r.seconds},
      {"windows_per_s", r.windows_per_s},
      {"last_train", LossesJson(r.last_train)},
      {"validation", LossesJson(r.validation)},
      {"codebook",
       {{"used", r.usage.used},
        {"size", r.usage.size},
        {"perplexity", r.usage.perplexity}}},
  };
  return j.dump();
}

}  // namespace mocapdb
