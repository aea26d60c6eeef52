// Offline training of key-framing models from BVH folders.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/model/keyframe_model.h"
#include "engine/model/model_config.h"
#include "engine/motion/skeleton_map.h"
#include "engine/store/library.h"

namespace mocapdb {

struct TrainOptions {
  std::vector<std::string> data_paths;  // .bvh files or folders (recursive)
  // Or: train on the library's takes (all, or one session's). Not owned.
  const Library* library = nullptr;
  std::string session;
  std::string out;         // model file to write
  MapOptions map_options;  // --skeleton-map for --data files
  ModelConfig config;
  int epochs = 0;          // 0: until max_minutes
  double max_minutes = 0;  // 0: until epochs
  int threads = 2;
  std::uint64_t seed = 1;
  double test_fraction = 0.2;
  bool resume = false;     // continue from out + ".ckpt"
  bool progress = true;    // progress bar (only drawn on a terminal)
  bool log_epochs = true;  // one summary line per epoch on stderr
  // Tests only: multiplies the scheduled learning rate at a step (1 = none),
  // to force a divergence and watch the guard recover from it.
  std::function<double(std::int64_t step)> lr_fault;
};

// One epoch as training saw it.
struct EpochRecord {
  int epoch = 0;
  TrainLosses train, validation;
  CodebookUsage usage;
  double learning_rate = 0;  // at the epoch's last step
  int divergences = 0;       // restores during the epoch
  int codes_restarted = 0;   // codes re-seeded during the epoch (VQ)
};

struct TrainReport {
  // other_skeleton: takes whose skeleton could not be mapped.
  int files = 0, failed_files = 0, other_skeleton = 0, too_short = 0;
  int train_takes = 0, test_takes = 0;
  std::string split_by;    // "subject" or "take"
  std::uint64_t seed = 1;  // of the split (and initialisation)
  double test_fraction = 0.2;
  std::int64_t train_windows = 0, test_windows = 0;
  // What the epochs' codebook figures are measured on: full windows spread
  // evenly over the training takes, and how many takes they come from.
  int usage_windows = 0, usage_takes = 0;
  int epochs = 0;
  std::int64_t steps = 0;
  double seconds = 0, windows_per_s = 0;
  // The CPU that trained it (DescribeMachine): the same seed and binary give
  // the same model on one machine, not on another (float order differs).
  std::string machine;
  // The written model is the epoch with the best validation reconstruction
  // (training reconstruction when nothing is held out), ties broken by
  // codebook usage: best_epoch, and its figures in validation and usage.
  int best_epoch = 0;
  // Validation of the model before its first step (fresh or resumed).
  TrainLosses initial_validation;
  TrainLosses last_train, validation;
  CodebookUsage usage;
  EpochRecord last;  // the last epoch run, beside the best
  std::vector<EpochRecord> history;
  int divergences = 0;                // restores of the last good state, in all
  double lr_scale = 1;                // product of the back-offs so far
  std::vector<std::string> problems;  // failed files with reasons
};

// Subject of a take from its file name: CMU-style "131_02.bvh" gives "131";
// others have none (empty), and are split by take.
std::string SubjectFromPath(const std::string& path);

// Every .bvh (any case) under the paths, sorted and deduplicated: folders
// are walked recursively, plain files are kept, and a path that does not
// exist is expanded as a glob pattern (`takes/*_walk_*.bvh`). A path that
// matches nothing is an error, or, when `missing` is given, is appended to it
// and skipped.
Result<std::vector<std::string>> CollectBvhFiles(
    const std::vector<std::string>& paths,
    std::vector<std::string>* missing = nullptr);

// The same for every motion file mocapdb reads (.bvh .fbx .glb .gltf, any
// case). Files of other types found in folders (or by globs) are appended to
// `others` when given, except a .json sidecar beside a motion file of its
// stem; named plain files are kept whatever their type (the reader says
// what they are).
Result<std::vector<std::string>> CollectMotionFiles(
    const std::vector<std::string>& paths, std::vector<std::string>* missing,
    std::vector<std::string>* others);

// The 80/20 (test_fraction) split of `train` and `eval`: takes are grouped
// by subject when at least two subjects are known (else each take is its
// own group); a group is a test group when a hash of (seed, group key)
// falls under the fraction (at least one test and, with two groups or more,
// one training group), so a subset's split agrees with the whole's. Per
// take, whether it is a test take; *split_by is "subject" or "take".
std::vector<bool> SplitTestTakes(const std::vector<std::string>& names,
                                 const std::vector<std::string>& subjects,
                                 std::uint64_t seed, double test_fraction,
                                 std::string* split_by);

// The library's takes (all, or one session's) as train and eval split them:
// "session/name", and the subject: the session's --subject, else one from
// the take's name (SubjectFromPath).
struct SplitTake {
  std::int64_t id = 0;
  std::string name, subject;
};
Result<std::vector<SplitTake>> LibraryTakesForSplit(const Library& library,
                                                    const std::string& session);

Result<TrainReport> TrainModel(const TrainOptions& options);

std::string TrainReportJson(const TrainReport& report);

// The one-line summary `mocapdb train` prints (no newline): where the model
// was written, the best and last epochs' figures, steps and throughput.
std::string TrainSummaryText(const TrainReport& report,
                             const std::string& out_path);

// "MODEL NAME (family F, model M, stepping S), N cores, avx2 fma avx512f ..."
// from /proc/cpuinfo (the ISA extensions LibTorch's and oneDNN's kernels
// choose between); "unknown CPU, N cores" where there is none.
std::string DescribeMachine();

}  // namespace mocapdb
