#include "indexer/evaluate.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <thread>

#include "engine/base/progress.h"
#include "engine/eval/references.h"
#include "engine/model/features.h"
#include "engine/model/interpolation.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/forward_kinematics.h"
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

struct Positions {
  GlobalPositions p;
  std::vector<Eigen::Quaterniond> rotations;
};

Positions PositionsOf(const Skeleton& s, const FeatureLayout& l, double fps,
                      const float* features, int frames) {
  Positions out;
  const Motion m = MotionFromFeatures(s, l, fps, features, frames);
  out.p = ComputeGlobalPositions(m, false, &out.rotations);
  return out;
}

std::vector<float> FromPlacement(const FeatureLayout& l, const float* window,
                                 int frames, const KeyframePlacement& p) {
  const int dim = l.dim(), kf = static_cast<int>(p.frames.size());
  std::vector<float> keys(static_cast<std::size_t>(kf) * dim);
  for (int i = 0; i < kf; ++i) {
    std::copy_n(window + static_cast<std::size_t>(p.frames[i]) * dim, dim,
                keys.data() + static_cast<std::size_t>(i) * dim);
  }
  std::vector<float> out(static_cast<std::size_t>(frames) * dim);
  InterpolateKeyframes(l, keys.data(), p.times.data(), kf, frames, out.data());
  return out;
}

}  // namespace

Result<EvalReport> EvaluateModel(const KeyframeModel& model,
                                 const EvalOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  EvalReport report;
  report.split = opt.test_split ? "test" : "all";
  const ModelConfig& config = model.config();
  const int t = model.frames(), dim = model.dim(), kf = model.keyframes();
  report.frames = t;
  report.keyframes = kf;
  report.fps = config.window.fps;

  // ---- the takes the model can read, as training saw them --------------
  struct Take {
    std::string name, subject;
    Motion motion;  // at the model's rate
  };
  std::vector<Take> takes;
  const auto consider = [&](const std::string& name, const std::string& subject,
                            Result<Motion> raw) {
    if (!raw.ok()) {
      report.problems.push_back(raw.status().message());
      ++report.skipped_takes;
      return;
    }
    if (Status s = model.CheckSkeleton(raw->skeleton); !s.ok()) {
      report.problems.push_back(name + ": " + s.message());
      ++report.skipped_takes;
      return;
    }
    Result<Motion> m = Resample(*raw, config.window.fps);
    if (!m.ok()) {
      report.problems.push_back(name + ": " + m.status().message());
      ++report.skipped_takes;
      return;
    }
    if (m->num_frames < t) {
      ++report.skipped_takes;  // shorter than the window, as in training
      return;
    }
    takes.push_back({name, subject, std::move(*m)});
  };
  if (opt.library != nullptr) {
    Result<std::vector<SplitTake>> listed =
        LibraryTakesForSplit(*opt.library, opt.session);
    if (!listed.ok()) return listed.status();
    for (const SplitTake& st : *listed)
      consider(st.name, st.subject, opt.library->LoadMotion(st.id));
  } else {
    Result<std::vector<std::string>> files = CollectBvhFiles(opt.data_paths);
    if (!files.ok()) return files.status();
    for (const std::string& f : *files)
      consider(f, SubjectFromPath(f), ReadBvhFile(f));
  }
  if (takes.empty()) {
    return NotFound("no take of at least " +
                    std::to_string(config.window.window_s) +
                    " s with the model's skeleton to evaluate");
  }
  std::vector<bool> is_test(takes.size(), true);
  if (opt.test_split) {
    std::vector<std::string> names, subjects;
    for (const Take& tk : takes) {
      names.push_back(tk.name);
      subjects.push_back(tk.subject);
    }
    is_test = SplitTestTakes(names, subjects, opt.seed, opt.test_fraction,
                             &report.split_by);
  } else {
    report.split_by = "none";
  }

  // ---- windows ----------------------------------------------------------
  const Skeleton& skeleton = takes.front().motion.skeleton;
  const FeatureLayout& layout = model.layout();
  const int stride = std::max(
      1, static_cast<int>(std::lround(opt.stride_s * config.window.fps)));
  const std::size_t wf = static_cast<std::size_t>(t) * dim;
  std::vector<float> windows;
  for (std::size_t i = 0; i < takes.size(); ++i) {
    if (!is_test[i]) continue;
    ++report.takes;
    const PreparedTake p = PrepareTake(takes[i].motion, layout);
    for (int s : WindowStarts(takes[i].motion.num_frames, t, stride)) {
      if (opt.max_windows > 0 &&
          windows.size() / wf >= static_cast<std::size_t>(opt.max_windows))
        break;
      windows.resize(windows.size() + wf);
      ExtractWindow(p, s, t, windows.data() + windows.size() - wf);
    }
  }
  const int n = static_cast<int>(windows.size() / wf);
  report.windows = n;
  if (n == 0) return NotFound("the evaluated takes gave no windows");
  SetModelThreads(opt.threads);
  Result<std::vector<float>> recon = model.Reconstruct(windows.data(), n);
  if (!recon.ok()) return recon.status();
  Result<KeyframeEncoding> enc = model.Encode(windows.data(), n);
  if (!enc.ok()) return enc.status();
  const std::vector<float> mean_pose = model.normalisation().mean;
  const std::vector<int> joints = FindExtremityJoints(skeleton);
  for (int j : joints)
    report.extremity_joints.push_back(skeleton.joints[j].name);
  const int max_gap = opt.dp_max_gap > 0 ? opt.dp_max_gap : std::max(4, t / 3);
  const int nj = skeleton.num_joints();
  // The plotted window and joints: the middle window; the first extremity
  // joint named like a hand and like a heel (foot, ankle, heel, toe).
  const int example = n / 2;
  report.plots.window = example;
  const auto named = [&](std::initializer_list<const char*> parts) {
    for (int j : joints) {
      std::string name = skeleton.joints[j].name;
      for (char& ch : name) ch = static_cast<char>(std::tolower(ch));
      for (const char* part : parts)
        if (name.find(part) != std::string::npos) return j;
    }
    return joints.empty() ? 0 : joints.front();
  };
  const int hand = named({"hand", "wrist"});
  const int heel = named({"heel", "foot", "ankle", "toe"});
  report.plots.hand = skeleton.joints[hand].name;
  report.plots.heel = skeleton.joints[heel].name;

  // ---- per window, on threads ---------------------------------------------
  const int threads = std::max(1, opt.threads);
  std::vector<Accumulator> acc(threads);
  // Per window, so the sums do not depend on which thread took which window.
  std::vector<double> ade(static_cast<std::size_t>(n) * kMethods),
      mpjpe(ade.size());
  std::atomic<int> next{0}, done{0};
  ProgressBar bar("eval", n, "windows", opt.progress && StderrIsTerminal());
  const auto work = [&](int id) {
    Accumulator& a = acc[id];
    std::vector<float> mean_window(wf);
    for (int f = 0; f < t; ++f)
      std::copy(mean_pose.begin(), mean_pose.end(),
                mean_window.begin() + static_cast<std::size_t>(f) * dim);
    for (int w; (w = next.fetch_add(1)) < n; ++done) {
      const float* truth_f = windows.data() + w * wf;
      const Positions truth =
          PositionsOf(skeleton, layout, report.fps, truth_f, t);
      const std::vector<double> ts = JointSpeeds(truth.p, joints, report.fps);
      a.truth_speed.insert(a.truth_speed.end(), ts.begin(), ts.end());
      const std::vector<double> ta = AngularSpeeds(
          truth.rotations, skeleton.num_joints(), joints, report.fps);
      a.truth_angular.insert(a.truth_angular.end(), ta.begin(), ta.end());
      const KeyframePlacement uniform =
          UniformPlacement(skeleton, layout, truth_f, t, kf);
      const KeyframePlacement best =
          OptimalPlacement(skeleton, layout, truth_f, t, kf, max_gap);
      std::vector<float> method_f[kMethods];
      method_f[kModel].assign(recon->begin() + w * wf,
                              recon->begin() + (w + 1) * wf);
      method_f[kUniform] = FromPlacement(layout, truth_f, t, uniform);
      method_f[kBest] = FromPlacement(layout, truth_f, t, best);
      method_f[kMean] = mean_window;
      if (w == example) {
        report.plots.hand_truth = JointSpeeds(truth.p, {hand}, report.fps);
        report.plots.heel_truth = JointSpeeds(truth.p, {heel}, report.fps);
        report.plots.model_times.assign(enc->times.begin() + w * kf,
                                        enc->times.begin() + (w + 1) * kf);
      }
      for (int k = 0; k < kMethods; ++k) {
        const Positions p =
            PositionsOf(skeleton, layout, report.fps, method_f[k].data(), t);
        if (w == example && k == kModel) {
          report.plots.hand_model = JointSpeeds(p.p, {hand}, report.fps);
          report.plots.heel_model = JointSpeeds(p.p, {heel}, report.fps);
        }
        ade[w * kMethods + k] = AverageDisplacementError(truth.p, p.p, nj);
        mpjpe[w * kMethods + k] = MeanPerJointPositionError(truth.p, p.p, nj);
        const std::vector<double> s = JointSpeeds(p.p, joints, report.fps);
        a.method[k].speed.insert(a.method[k].speed.end(), s.begin(), s.end());
        const std::vector<double> r = AngularSpeeds(
            p.rotations, skeleton.num_joints(), joints, report.fps);
        a.method[k].angular.insert(a.method[k].angular.end(), r.begin(),
                                   r.end());
      }
      const auto add_gaps = [&](int k, const std::vector<float>& times) {
        const std::vector<double> g = KeyframeGapsInFrames(times.data(), kf, t);
        a.gaps[k].insert(a.gaps[k].end(), g.begin(), g.end());
      };
      add_gaps(kModel, std::vector<float>(enc->times.begin() + w * kf,
                                          enc->times.begin() + (w + 1) * kf));
      add_gaps(kUniform, uniform.times);
      add_gaps(kBest, best.times);
      if (id == 0) bar.Update(done.load());
    }
  };
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(work, i);
  work(0);
  for (std::thread& th : pool) th.join();
  bar.Finish();

  // ---- merge: histograms are counts and quartiles sort, so the thread a
  // window ran on does not matter -----------------------------------------
  std::vector<double> truth_speed, truth_angular;
  Sums total[kMethods];
  std::vector<double> gaps[kMethods];
  double ade_sum[kMethods] = {}, mpjpe_sum[kMethods] = {};
  for (int w = 0; w < n; ++w) {
    for (int k = 0; k < kMethods; ++k) {
      ade_sum[k] += ade[w * kMethods + k];
      mpjpe_sum[k] += mpjpe[w * kMethods + k];
    }
  }
  for (Accumulator& a : acc) {
    truth_speed.insert(truth_speed.end(), a.truth_speed.begin(),
                       a.truth_speed.end());
    truth_angular.insert(truth_angular.end(), a.truth_angular.begin(),
                         a.truth_angular.end());
    for (int k = 0; k < kMethods; ++k) {
      total[k].speed.insert(total[k].speed.end(), a.method[k].speed.begin(),
                            a.method[k].speed.end());
      total[k].angular.insert(total[k].angular.end(),
                              a.method[k].angular.begin(),
                              a.method[k].angular.end());
      gaps[k].insert(gaps[k].end(), a.gaps[k].begin(), a.gaps[k].end());
    }
  }
  const double hi_speed =
      std::max(1e-9, *std::max_element(truth_speed.begin(), truth_speed.end()));
  const double hi_angular = std::max(
      1e-9, *std::max_element(truth_angular.begin(), truth_angular.end()));
  const Histogram hs = MakeHistogram(truth_speed, 0, hi_speed);
  report.plots.speed_hi = hi_speed;
  report.plots.truth_histogram = hs.counts;
  const Histogram ha = MakeHistogram(truth_angular, 0, hi_angular);
  for (int k = 0; k < kMethods; ++k) {
    MethodMetrics mm;
    mm.name = kMethodNames[k];
    mm.ade = ade_sum[k] / n;
    mm.mpjpe = mpjpe_sum[k] / n;
    const Histogram mh = MakeHistogram(total[k].speed, 0, hi_speed);
    report.plots.method_histograms.push_back(mh.counts);
    mm.kl_velocity = KlDivergence(hs, mh);
    mm.kl_angular =
        KlDivergence(ha, MakeHistogram(total[k].angular, 0, hi_angular));
    if (k != kMean) {
      mm.has_spacing = true;
      mm.spacing = ComputeSpacingStats(gaps[k]);
    }
    report.methods.push_back(mm);
  }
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
  std::snprintf(line, sizeof line, "%-22s %9s %9s %9s %9s  %s\n", "method",
                "ADE", "MPJPE", "KL vel", "KL ang",
                "KF gaps (frames) min/q1/med/q3/max");
  out += line;
  for (const MethodMetrics& m : r.methods) {
    std::snprintf(line, sizeof line, "%-22s %9.3f %9.3f %9.4f %9.4f",
                  m.name.c_str(), m.ade, m.mpjpe, m.kl_velocity, m.kl_angular);
    out += line;
    if (m.has_spacing) {
      std::snprintf(line, sizeof line, "  %.1f/%.1f/%.1f/%.1f/%.1f",
                    m.spacing.min, m.spacing.q1, m.spacing.median, m.spacing.q3,
                    m.spacing.max);
      out += line;
    }
    out += "\n";
  }
  return out;
}

}  // namespace mocapdb
