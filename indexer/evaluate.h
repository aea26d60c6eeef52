// `mocapdb eval`: how well a model reconstructs motion, next to the
// non-learned references on the same windows and key-frame count (thesis
// chapter 4): uniform subsampling of the true poses + SLERP, the best
// placement of true poses (dynamic programming: the ceiling of any key-frame
// representation with this interpolator), and the mean pose of the training
// split (the floor a model must beat).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/eval/metrics.h"
#include "engine/model/features.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/skeleton_map.h"
#include "engine/store/library.h"

namespace mocapdb {

struct EvalOptions {
  std::vector<std::string> data_paths;  // .bvh files or folders, or
  const Library* library = nullptr;     // the library's takes (not owned)
  std::string session;                  // with library: one session only
  bool test_split = true;               // false: every take
  // The split must be the one training used: same takes, seed and fraction.
  std::uint64_t seed = 1;
  double test_fraction = 0.2;
  double stride_s = 1.0;   // between evaluated windows
  double window_s = 0;     // evaluated window length; 0: the model's longest
  MapOptions map_options;  // --skeleton-map for --data files
  int max_windows = 0;     // 0: all; else the first N in take order
  // Longest segment the best-placement search considers, in frames (0: a
  // third of the window): bounds its O(KF * T * gap) cost at high rates.
  int dp_max_gap = 0;
  int threads = 2;
  bool progress = true;
};

struct MethodMetrics {
  std::string name;
  // Centimetres (from the mapping's units guess; unknown units count as an
  // adult's). ade/mpjpe: world positions, the trajectory integrated from
  // the window's first frame; pose_mpjpe: relative to the pelvis, each frame
  // in its own heading frame.
  double ade = 0, mpjpe = 0, pose_mpjpe = 0;
  double kl_velocity = 0, kl_angular = 0;  // extremity joints, 200 bins
  bool has_spacing = false;
  SpacingStats spacing;  // key-frame gaps in frames
};

struct EvalReport {
  std::string split, split_by;
  int takes = 0, skipped_takes = 0;
  int windows = 0, frames = 0, keyframes = 0;
  double fps = 0;
  std::vector<std::string> extremity_joints;
  std::vector<MethodMetrics> methods;  // model, uniform, best placement, mean
  // The model's codes on the evaluated windows (VQ models; size 0 for AE).
  CodebookUsage codebook;
  // What the plots show: speed histograms of the extremity joints (all
  // windows, 200 bins on [0, speed_hi) units/s), and one window's hand and
  // heel speeds per frame with the model's key-frame times.
  struct PlotData {
    double speed_hi = 0;
    std::vector<double> truth_histogram;
    std::vector<std::vector<double>> method_histograms;  // as `methods`
    int window = -1;  // which evaluated window
    std::string hand, heel;
    std::vector<double> hand_truth, heel_truth, hand_model, heel_model;
    std::vector<float> model_times;  // normalised 0..1
  } plots;
  double seconds = 0;
  std::vector<std::string> problems;
};

// The stages below, in order.
Result<EvalReport> EvaluateModel(const KeyframeModel& model,
                                 const EvalOptions& options);

// ---- EvaluateModel's stages; each callable on its own from a test -------

// Stage 1: the evaluated window (the model's longest, or --window) in
// frames, and its key-frame count: sets report->frames, keyframes and fps.
Status PlanEvalWindow(const KeyframeModel& model, const EvalOptions& options,
                      EvalReport* report);

struct EvalTake {
  std::string name, subject;
  PreparedTake prepared;  // at the model's rate
};

// Stage 2: the takes (files or the library's) on the canonical body at the
// model's rate; unreadable or unmappable ones go to report->problems, and
// those shorter than the model's shortest window (training's rule) are
// dropped; both counted in skipped_takes. NotFound when none is left.
Result<std::vector<EvalTake>> ReadEvalTakes(const ModelConfig& config,
                                            const EvalOptions& options,
                                            EvalReport* report);

// The evaluated windows, cut from the takes (which must outlive them).
struct EvalWindows {
  int frames = 0;           // per window
  std::vector<float> rows;  // windows x frames x kFeatureDim
  struct Where {
    const EvalTake* take = nullptr;
    int start = 0;  // first frame in the take
  };
  std::vector<Where> where;
  int size() const { return static_cast<int>(where.size()); }
  const float* window(int i) const {
    return rows.data() + static_cast<std::size_t>(i) * frames * kFeatureDim;
  }
};

// Stage 3: the split training made (unless test_split is off), then
// report->frames windows every stride_s over each test take, up to
// max_windows; sets report->split_by, takes and windows.
Result<EvalWindows> CutEvalWindows(const std::vector<EvalTake>& takes,
                                   const ModelConfig& config,
                                   const EvalOptions& options,
                                   EvalReport* report);

// The model's output on the windows: reconstructed rows as EvalWindows'
// and report->keyframes normalised key-frame times per window.
struct EvalReconstruction {
  std::vector<float> rows, times;
};

// Stage 4: the model's reconstruction, and (VQ) its codebook usage on the
// windows into report->codebook.
Result<EvalReconstruction> ReconstructEvalWindows(const KeyframeModel& model,
                                                  const EvalWindows& windows,
                                                  const EvalOptions& options,
                                                  EvalReport* report);

// Per window and method (model, uniform, best placement, mean pose, in
// that order): position errors in cm, and the samples of the histograms
// and spacing statistics.
struct EvalScores {
  static constexpr int kMethods = 4;
  // [window * kMethods + method]
  std::vector<double> ade, mpjpe, pose_mpjpe;
  std::vector<double> truth_speed, truth_angular;
  std::vector<double> speed[kMethods], angular[kMethods], gaps[kMethods];
};

// Stage 5: every window against each method, on options.threads threads;
// also fills report->plots' curves of its middle window.
EvalScores ScoreEvalWindows(const KeyframeModel& model,
                            const EvalWindows& windows,
                            const EvalReconstruction& recon,
                            const EvalOptions& options, EvalReport* report);

// Stage 6: the means, histograms, KL divergences and spacing statistics of
// the scores into report->methods and report->plots' histograms.
void SummariseEvalScores(const EvalScores& scores, EvalReport* report);
std::string EvalReportJson(const EvalReport& report);
std::string EvalReportText(const EvalReport& report);

}  // namespace mocapdb
