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

Result<EvalReport> EvaluateModel(const KeyframeModel& model,
                                 const EvalOptions& options);
std::string EvalReportJson(const EvalReport& report);
std::string EvalReportText(const EvalReport& report);

}  // namespace mocapdb
