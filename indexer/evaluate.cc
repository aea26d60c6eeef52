#include "indexer/evaluate.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "engine/base/progress.h"
#include "engine/eval/references.h"
#include "engine/model/features.h"
#include "engine/model/interpolation.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "indexer/train.h"

namespace mocapdb {
namespace {

enum Method { kModel = 0, kUniform, kBest, kMean, kMethods };
const char* const kMethodNames[kMethods] = {"model", "uniform",
                                            "best placement (DP)", "mean pose"};

struct Sums {
  std::vector<double> speed, angular;
};

struct Accumulator {
  Sums method[kMethods];
  std::vector<double> truth_speed, truth_angular;
  std::vector<double> gaps[kMethods];
};

// The extremity parts of the thesis' velocity histograms: elbows (the
// forearms' origin), hands, knees (the shins') and heels (the feet's).
const std::vector<int>& ExtremityParts() {
  static const std::vector<int> parts = {
      PartIndex(BodyPart::kForearmL), PartIndex(BodyPart::kForearmR),
      PartIndex(BodyPart::kHandL),    PartIndex(BodyPart::kHandR),
      PartIndex(BodyPart::kShinL),    PartIndex(BodyPart::kShinR),
      PartIndex(BodyPart::kFootL),    PartIndex(BodyPart::kFootR)};
  return parts;
}

// Angular speed (radians per second) of the bones ending at the extremity
// parts: the angle between consecutive frames' directions.
std::vector<double> BoneAngularSpeeds(const float* rows, int frames,
                                      double fps) {
  std::vector<double> out;
  for (int f = 0; f + 1 < frames; ++f) {
    for (int part : ExtremityParts()) {
      const int b = part - 1;
      const float* a = rows + static_cast<std::size_t>(f) * kFeatureDim +
                       kFeatureBones + 3 * b;
      const float* c = a + kFeatureDim;
      const Eigen::Vector3d u(a[0], a[1], a[2]), v(c[0], c[1], c[2]);
      const double cosine =
          std::clamp(u.normalized().dot(v.normalized()), -1.0, 1.0);
      out.push_back(std::acos(cosine) * fps);
    }
  }
  return out;
}

}  // namespace

Status PlanEvalWindow(const KeyframeModel& model, const EvalOptions& opt,
                      EvalReport* report) {
  const ModelConfig& config = model.config();
  const int t =
      opt.window_s > 0
          ? static_cast<int>(std::lround(opt.window_s * config.window.fps))
          : model.frames();
  if (t < config.window.min_frames() || t > model.frames()) {
    return InvalidArgument(
        "--window must be between the model's shortest (" +
        std::to_string(config.window.min_window_s) + " s) and longest (" +
        std::to_string(config.window.window_s) + " s) window");
  }
  report->frames = t;
  report->keyframes = config.window.KeyframesFor(t);
  report->fps = config.window.fps;
  return Status::Ok();
}

Result<std::vector<EvalTake>> ReadEvalTakes(const ModelConfig& config,
                                            const EvalOptions& opt,
                                            EvalReport* report) {
  std::vector<EvalTake> takes;
  const auto consider = [&](const std::string& name, const std::string& subject,
                            Result<Motion> raw,
                            std::optional<std::int64_t> library_id) {
    if (!raw.ok()) {
      report->problems.push_back(raw.status().message());
      ++report->skipped_takes;
      return;
    }
    Result<SkeletonMapping> mapping =
        library_id ? opt.library->TakeMapping(*library_id, *raw)
                   : MapSkeleton(*raw, opt.map_options);
    Result<PreparedTake> p =
        mapping.ok() ? PrepareMotion(*raw, config.window.fps, &*mapping)
                     : Result<PreparedTake>(mapping.status());
    if (!p.ok()) {
      report->problems.push_back(name + ": " + p.status().message());
      ++report->skipped_takes;
      return;
    }
    takes.push_back({name, subject, std::move(*p)});
  };
  if (opt.library != nullptr) {
    Result<std::vector<SplitTake>> listed =
        LibraryTakesForSplit(*opt.library, opt.session);
    if (!listed.ok()) return listed.status();
    for (const SplitTake& st : *listed)
      consider(st.name, st.subject, opt.library->LoadMotion(st.id), st.id);
  } else {
    Result<std::vector<std::string>> files = CollectBvhFiles(opt.data_paths);
    if (!files.ok()) return files.status();
    for (const std::string& f : *files)
      consider(f, SubjectFromPath(f), ReadBvhFile(f), std::nullopt);
  }
  // Training splits the takes that hold the shortest window; so does this.
  std::erase_if(takes, [&](const EvalTake& tk) {
    const bool short_take = tk.prepared.num_frames < config.window.min_frames();
    report->skipped_takes += short_take;
    return short_take;
  });
  if (takes.empty()) {
    return NotFound("no take on a mappable skeleton to evaluate");
  }
  return takes;
}

Result<EvalWindows> CutEvalWindows(const std::vector<EvalTake>& takes,
                                   const ModelConfig& config,
                                   const EvalOptions& opt, EvalReport* report) {
  std::vector<bool> is_test(takes.size(), true);
  if (opt.test_split) {
    std::vector<std::string> names, subjects;
    for (const EvalTake& tk : takes) {
      names.push_back(tk.name);
      subjects.push_back(tk.subject);
    }
    is_test = SplitTestTakes(names, subjects, opt.seed, opt.test_fraction,
                             &report->split_by);
  } else {
    report->split_by = "none";
  }
  const int t = report->frames;
  const int stride = std::max(
      1, static_cast<int>(std::lround(opt.stride_s * config.window.fps)));
  const std::size_t wf = static_cast<std::size_t>(t) * kFeatureDim;
  EvalWindows out;
  out.frames = t;
  for (std::size_t i = 0; i < takes.size(); ++i) {
    if (!is_test[i]) continue;
    const std::vector<int> starts =
        WindowStarts(takes[i].prepared.num_frames, t, stride);
    if (starts.empty()) {
      ++report->skipped_takes;  // shorter than the evaluated window
      continue;
    }
    ++report->takes;
    for (int s : starts) {
      if (opt.max_windows > 0 &&
          out.where.size() >= static_cast<std::size_t>(opt.max_windows))
        break;
      out.rows.resize(out.rows.size() + wf);
      ExtractWindow(takes[i].prepared, s, t,
                    out.rows.data() + out.rows.size() - wf);
      out.where.push_back({&takes[i], s});
    }
  }
  report->windows = out.size();
  if (out.size() == 0) return NotFound("the evaluated takes gave no windows");
  return out;
}

Result<EvalReconstruction> ReconstructEvalWindows(const KeyframeModel& model,
                                                  const EvalWindows& windows,
                                                  const EvalOptions& opt,
                                                  EvalReport* report) {
  const int n = windows.size(), t = windows.frames;
  SetModelThreads(opt.threads);
  EvalReconstruction out;
  Result<std::vector<float>> recon =
      model.Reconstruct(windows.rows.data(), n, t, &out.times);
  if (!recon.ok()) return recon.status();
  out.rows = std::move(recon).value();
  if (model.config().uses_vq()) {
    std::vector<WindowRef> refs(n);
    for (int i = 0; i < n; ++i) refs[i] = {windows.window(i), t};
    Result<CodebookUsage> usage = model.MeasureCodebook(refs);
    if (!usage.ok()) return usage.status();
    report->codebook = *usage;
  }
  return out;
}

EvalScores ScoreEvalWindows(const KeyframeModel& model,
                            const EvalWindows& windows,
                            const EvalReconstruction& recon,
                            const EvalOptions& opt, EvalReport* report) {
  static_assert(EvalScores::kMethods == kMethods);
  const int n = windows.size(), t = windows.frames, kf = report->keyframes;
  const std::size_t wf = static_cast<std::size_t>(t) * kFeatureDim;
  const std::vector<float>& model_times = recon.times;
  const std::vector<float> mean_pose = model.normalisation().mean;
  report->extremity_joints.clear();
  for (int part : ExtremityParts())
    report->extremity_joints.push_back(std::string(BodyPartName(PartAt(part))));
  const int max_gap = opt.dp_max_gap > 0 ? opt.dp_max_gap : std::max(4, t / 3);
  // The plotted window and parts: the middle window, the left hand and heel.
  const int example = n / 2;
  report->plots.window = example;
  const int hand = PartIndex(BodyPart::kHandL);
  const int heel = PartIndex(BodyPart::kFootL);
  report->plots.hand = "hand_l";
  report->plots.heel = "foot_l";
  const std::vector<int> extremities = ExtremityParts();
  const double fps = report->fps;
  EvalReport::PlotData& plots = report->plots;

  const int threads = std::max(1, opt.threads);
  std::vector<Accumulator> acc(threads);
  EvalScores scores;
  // Per window, so the sums do not depend on which thread took which window.
  scores.ade.assign(static_cast<std::size_t>(n) * kMethods, 0);
  scores.mpjpe.assign(scores.ade.size(), 0);
  scores.pose_mpjpe.assign(scores.ade.size(), 0);
  std::atomic<int> next{0}, done{0};
  ProgressBar bar("eval", n, "windows", opt.progress && StderrIsTerminal());
  const std::size_t pf = static_cast<std::size_t>(t) * kNumBodyParts;
  const auto work = [&](int id) {
    Accumulator& a = acc[id];
    std::vector<float> mean_window(wf);
    for (int f = 0; f < t; ++f)
      std::copy(
          mean_pose.begin(), mean_pose.end(),
          mean_window.begin() + static_cast<std::size_t>(f) * kFeatureDim);
    std::vector<Eigen::Vector3d> world(pf), local(pf);
    for (int w; (w = next.fetch_add(1)) < n; ++done) {
      const PreparedTake& take = windows.where[w].take->prepared;
      const int start = windows.where[w].start;
      const double cm = take.track.cm_per_leg;
      const float* truth_f = windows.window(w);
      std::vector<Eigen::Vector3d> truth = WindowTruth(take, start, t);
      std::vector<Eigen::Vector3d> truth_local = PoseTruth(take, start, t);
      for (auto* v : {&truth, &truth_local})
        for (Eigen::Vector3d& p : *v) p *= cm;
      const std::vector<double> ts =
          PartSpeeds(truth.data(), t, kNumBodyParts, extremities, fps);
      a.truth_speed.insert(a.truth_speed.end(), ts.begin(), ts.end());
      const std::vector<double> ta = BoneAngularSpeeds(truth_f, t, fps);
      a.truth_angular.insert(a.truth_angular.end(), ta.begin(), ta.end());
      // The references work in leg lengths, like the features.
      std::vector<Eigen::Vector3d> truth_legs = truth;
      for (Eigen::Vector3d& p : truth_legs) p /= cm;
      const TrueWindow tw{truth_f, t, fps, take.bone_lengths,
                          truth_legs.data()};
      const KeyframePlacement uniform = UniformPlacement(tw, kf);
      const KeyframePlacement best = OptimalPlacement(tw, kf, max_gap);
      const auto placed = [&](const KeyframePlacement& p) {
        std::vector<float> keys(static_cast<std::size_t>(kf) * kFeatureDim),
            out(wf);
        for (int i = 0; i < kf; ++i) {
          std::copy_n(
              truth_f + static_cast<std::size_t>(p.frames[i]) * kFeatureDim,
              kFeatureDim, keys.data() + i * kFeatureDim);
        }
        InterpolateKeyframes(keys.data(), p.times.data(), kf, t, out.data());
        return out;
      };
      std::vector<float> method_f[kMethods];
      method_f[kModel].assign(recon.rows.begin() + w * wf,
                              recon.rows.begin() + (w + 1) * wf);
      method_f[kUniform] = placed(uniform);
      method_f[kBest] = placed(best);
      method_f[kMean] = mean_window;
      if (w == example) {
        plots.hand_truth =
            PartSpeeds(truth.data(), t, kNumBodyParts, {hand}, fps);
        plots.heel_truth =
            PartSpeeds(truth.data(), t, kNumBodyParts, {heel}, fps);
        plots.model_times.assign(model_times.begin() + w * kf,
                                 model_times.begin() + (w + 1) * kf);
      }
      for (int k = 0; k < kMethods; ++k) {
        PositionsFromFeatures(method_f[k].data(), t, fps, take.bone_lengths,
                              world.data());
        PoseFromFeatures(method_f[k].data(), t, take.bone_lengths,
                         local.data());
        for (Eigen::Vector3d& p : world) p *= cm;
        for (Eigen::Vector3d& p : local) p *= cm;
        if (w == example && k == kModel) {
          plots.hand_model =
              PartSpeeds(world.data(), t, kNumBodyParts, {hand}, fps);
          plots.heel_model =
              PartSpeeds(world.data(), t, kNumBodyParts, {heel}, fps);
        }
        const PositionErrors e =
            BodyPositionErrors(truth.data(), world.data(), t, kNumBodyParts);
        scores.ade[w * kMethods + k] = e.ade;
        scores.mpjpe[w * kMethods + k] = e.mpjpe;
        scores.pose_mpjpe[w * kMethods + k] =
            BodyPositionErrors(truth_local.data(), local.data(), t,
                               kNumBodyParts)
                .mpjpe;
        const std::vector<double> sp =
            PartSpeeds(world.data(), t, kNumBodyParts, extremities, fps);
        a.method[k].speed.insert(a.method[k].speed.end(), sp.begin(), sp.end());
        const std::vector<double> r =
            BoneAngularSpeeds(method_f[k].data(), t, fps);
        a.method[k].angular.insert(a.method[k].angular.end(), r.begin(),
                                   r.end());
      }
      const auto add_gaps = [&](int k, const float* times) {
        const std::vector<double> g = KeyframeGapsInFrames(times, kf, t);
        a.gaps[k].insert(a.gaps[k].end(), g.begin(), g.end());
      };
      add_gaps(kModel, model_times.data() + w * kf);
      add_gaps(kUniform, uniform.times.data());
      add_gaps(kBest, best.times.data());
      if (id == 0) bar.Update(done.load());
    }
  };
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work, i);
  work(0);
  for (std::thread& th : pool) th.join();
  bar.Finish();

  // Histograms are counts and quartiles sort, so the thread a window ran on
  // does not matter to what is made of these samples.
  for (Accumulator& a : acc) {
    scores.truth_speed.insert(scores.truth_speed.end(), a.truth_speed.begin(),
                              a.truth_speed.end());
    scores.truth_angular.insert(scores.truth_angular.end(),
                                a.truth_angular.begin(), a.truth_angular.end());
    for (int k = 0; k < kMethods; ++k) {
      scores.speed[k].insert(scores.speed[k].end(), a.method[k].speed.begin(),
                             a.method[k].speed.end());
      scores.angular[k].insert(scores.angular[k].end(),
                               a.method[k].angular.begin(),
                               a.method[k].angular.end());
      scores.gaps[k].insert(scores.gaps[k].end(), a.gaps[k].begin(),
                            a.gaps[k].end());
    }
  }
  return scores;
}

void SummariseEvalScores(const EvalScores& scores, EvalReport* report) {
  const int n = static_cast<int>(scores.ade.size() / kMethods);
  double ade_sum[kMethods] = {}, mpjpe_sum[kMethods] = {},
         pose_sum[kMethods] = {};
  for (int w = 0; w < n; ++w) {
    for (int k = 0; k < kMethods; ++k) {
      ade_sum[k] += scores.ade[w * kMethods + k];
      mpjpe_sum[k] += scores.mpjpe[w * kMethods + k];
      pose_sum[k] += scores.pose_mpjpe[w * kMethods + k];
    }
  }
  const std::vector<double>& truth_speed = scores.truth_speed;
  const std::vector<double>& truth_angular = scores.truth_angular;
  const double hi_speed =
      truth_speed.empty()
          ? 1e-9
          : std::max(1e-9,
                     *std::max_element(truth_speed.begin(), truth_speed.end()));
  const double hi_angular =
      truth_angular.empty()
          ? 1e-9
          : std::max(1e-9, *std::max_element(truth_angular.begin(),
                                             truth_angular.end()));
  const Histogram hs = MakeHistogram(truth_speed, 0, hi_speed);
  report->plots.speed_hi = hi_speed;
  report->plots.truth_histogram = hs.counts;
  report->plots.method_histograms.clear();
  report->methods.clear();
  const Histogram ha = MakeHistogram(truth_angular, 0, hi_angular);
  for (int k = 0; k < kMethods; ++k) {
    MethodMetrics mm;
    mm.name = kMethodNames[k];
    mm.ade = ade_sum[k] / n;
    mm.mpjpe = mpjpe_sum[k] / n;
    mm.pose_mpjpe = pose_sum[k] / n;
    const Histogram mh = MakeHistogram(scores.speed[k], 0, hi_speed);
    report->plots.method_histograms.push_back(mh.counts);
    mm.kl_velocity = KlDivergence(hs, mh);
    mm.kl_angular =
        KlDivergence(ha, MakeHistogram(scores.angular[k], 0, hi_angular));
    if (k != kMean) {
      mm.has_spacing = true;
      mm.spacing = ComputeSpacingStats(scores.gaps[k]);
    }
    report->methods.push_back(mm);
  }
}

Result<EvalReport> EvaluateModel(const KeyframeModel& model,
                                 const EvalOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  EvalReport report;
  report.split = opt.test_split ? "test" : "all";
  if (Status s = PlanEvalWindow(model, opt, &report); !s.ok()) return s;
  Result<std::vector<EvalTake>> takes =
      ReadEvalTakes(model.config(), opt, &report);
  if (!takes.ok()) return takes.status();
  Result<EvalWindows> windows =
      CutEvalWindows(*takes, model.config(), opt, &report);
  if (!windows.ok()) return windows.status();
  Result<EvalReconstruction> recon =
      ReconstructEvalWindows(model, *windows, opt, &report);
  if (!recon.ok()) return recon.status();
  SummariseEvalScores(ScoreEvalWindows(model, *windows, *recon, opt, &report),
                      &report);
  report.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  return report;
}

std::string EvalReportJson(const EvalReport& r) {
  nlohmann::json methods = nlohmann::json::array();
  for (const MethodMetrics& m : r.methods) {
    nlohmann::json j = {{"name", m.name},
                        {"ade", m.ade},
                        {"mpjpe", m.mpjpe},
                        {"pose_mpjpe", m.pose_mpjpe},
                        {"kl_velocity", m.kl_velocity},
                        {"kl_angular_velocity", m.kl_angular}};
    if (m.has_spacing) {
      j["spacing_frames"] = {{"min", m.spacing.min},
                             {"q1", m.spacing.q1},
                             {"median", m.spacing.median},
                             {"q3", m.spacing.q3},
                             {"max", m.spacing.max}};
    }
    methods.push_back(j);
  }
  return nlohmann::json({{"split", r.split},
                         {"split_by", r.split_by},
                         {"takes", r.takes},
                         {"skipped_takes", r.skipped_takes},
                         {"windows", r.windows},
                         {"frames", r.frames},
                         {"keyframes", r.keyframes},
                         {"fps", r.fps},
                         {"extremity_joints", r.extremity_joints},
                         {"methods", methods},
                         {"codebook",
                          {{"used", r.codebook.used},
                           {"size", r.codebook.size},
                           {"perplexity", r.codebook.perplexity}}},
                         {"seconds", r.seconds},
                         {"problems", r.problems}})
      .dump(2);
}

std::string EvalReportText(const EvalReport& r) {
  std::string out;
  char line[256];
  std::snprintf(line, sizeof line,
                "%d windows of %d frames (%.0f fps, %d key-frames) from %d "
                "%s takes (split by %s)\n\n",
                r.windows, r.frames, r.fps, r.keyframes, r.takes,
                r.split.c_str(), r.split_by.c_str());
  out += line;
  std::snprintf(line, sizeof line, "%-22s %9s %9s %9s %9s %9s  %s\n",
                "method (cm)", "ADE", "MPJPE", "pose", "KL vel", "KL ang",
                "KF gaps (frames) min/q1/med/q3/max");
  out += line;
  for (const MethodMetrics& m : r.methods) {
    std::snprintf(line, sizeof line, "%-22s %9.3f %9.3f %9.3f %9.4f %9.4f",
                  m.name.c_str(), m.ade, m.mpjpe, m.pose_mpjpe, m.kl_velocity,
                  m.kl_angular);
    out += line;
    if (m.has_spacing) {
      std::snprintf(line, sizeof line, "  %.1f/%.1f/%.1f/%.1f/%.1f",
                    m.spacing.min, m.spacing.q1, m.spacing.median, m.spacing.q3,
                    m.spacing.max);
      out += line;
    }
    out += "\n";
  }
  if (r.codebook.size > 0) {
    std::snprintf(line, sizeof line,
                  "\ncodebook on these windows: %d of %d codes used, "
                  "perplexity %.1f\n",
                  r.codebook.used, r.codebook.size, r.codebook.perplexity);
    out += line;
  }
  return out;
}

}  // namespace mocapdb
