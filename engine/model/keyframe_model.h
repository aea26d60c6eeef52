// The key-framing model: encode windows into key-frame times, codes and
// latents, decode them back to key poses, train, save and load. LibTorch
// lives in libmocapdb_torch.so, loaded the first time a model is made or
// read (model_backend.h); exceptions from it are caught and returned as
// Status, and so is a backend that cannot be loaded.
//
// A model reads canonical-body features (features.h, kFeatureVersion), so it
// serves any skeleton that maps onto the canonical body, and windows of any
// length from config().window.min_frames() to frames(): a window of n frames
// is encoded from its n real frames into KeyframesFor(n) key-frames.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/model/features.h"
#include "engine/model/model_config.h"

namespace mocapdb {

// Model file: "MOCAPDBM", format version (uint32), reserved (uint32), header
// length (uint64), header JSON (config, feature and canonical-body versions,
// training stats), tensor count (uint32), per tensor: name length (uint16),
// name, rank (uint8), dims (int64 each), float32 data; then an XXH64
// checksum (uint64) of everything before it. Little-endian. Version 1 models
// read one skeleton's joint rotations and are refused with a message;
// version 2 (no "trajectory" in the config) is read as absolute paths.
constexpr char kModelMagic[8] = {'M', 'O', 'C', 'A', 'P', 'D', 'B', 'M'};
constexpr std::uint32_t kModelFormatVersion = 3;

// The model file's magic and trailing XXH64 checksum, without loading the
// model (or LibTorch): kCorrupt naming `source` and what is wrong.
Status VerifyModelFileChecksum(std::string_view bytes,
                               const std::string& source);

// A window to feed the model: `frames` rows of kFeatureDim raw features
// (not owned).
struct WindowRef {
  const float* rows = nullptr;
  int frames = 0;
};

// Windows of one length, encoded.
struct KeyframeEncoding {
  int num_windows = 0;
  int frames = 0;  // of each window
  int keyframes = 0;
  int channels = 0;
  std::vector<float> times;          // [window][KF], normalised 0..1
  std::vector<std::uint16_t> codes;  // [window][KF]; empty for AE models
  std::vector<float> latents;        // [window][KF][C], continuous z_e
};

struct TrainLosses {
  double total = 0, recon = 0, codebook = 0, commit = 0, entropy = 0;
  double feature = 0, position = 0;  // the two parts of recon
  double grad_norm = 0;  // global L2 norm before clipping (TrainStep only)
  // Code-usage term's entropies (nats; TrainStep with code_usage_weight > 0).
  double code_token_entropy = 0, code_batch_entropy = 0;
};

struct CodebookUsage {
  int used = 0;  // codes chosen at least once
  int size = 0;
  double perplexity = 0;  // exp(entropy of the code histogram)
};

class ModelBackend;  // model_backend.h

class KeyframeModel {
 public:
  ~KeyframeModel();
  KeyframeModel(const KeyframeModel&) = delete;
  KeyframeModel& operator=(const KeyframeModel&) = delete;

  // A fresh, randomly initialised model (seeded) with the given
  // normalisation statistics (from the training split).
  static Result<std::unique_ptr<KeyframeModel>> Create(
      const ModelConfig& config, const FeatureStats& stats, std::uint64_t seed);
  static Result<std::unique_ptr<KeyframeModel>> Load(const std::string& path);
  static Result<std::unique_ptr<KeyframeModel>> FromBytes(
      std::string_view bytes, const std::string& source_name);
  Status Save(const std::string& path) const;
  std::string ToBytes() const;

  const ModelConfig& config() const;
  int frames() const { return config().window.frames(); }
  int keyframes() const { return config().window.keyframes(); }

  // windows: n x frames x kFeatureDim raw rows (ExtractWindow), every
  // window `frames` long. Inference mode.
  Result<KeyframeEncoding> Encode(const float* windows, int n, int frames,
                                  int batch_size = 256) const;
  // Raw key poses, [window][KF][D], from the encoding's codes (VQ) or
  // latents (AE).
  Result<std::vector<float>> DecodeKeyPoses(const KeyframeEncoding& e) const;
  // Per-channel normalisation of the raw features (from the training split).
  FeatureStats normalisation() const;
  // The VQ codebook, [codebook_size][C] (row i is code i); empty for AE.
  std::vector<float> Codebook() const;
  // Full reconstruction n x frames x D raw rows through the LibTorch
  // interpolator, and the key-frame times it used (n x KF).
  Result<std::vector<float>> Reconstruct(
      const float* windows, int n, int frames,
      std::vector<float>* times = nullptr) const;

  // ---- training --------------------------------------------------------
  // One optimiser step on a batch of windows (any lengths), the gradients'
  // global norm clipped to config().grad_clip (when > 0) first.
  Result<TrainLosses> TrainStep(const std::vector<WindowRef>& batch,
                                double entropy_lambda);
  // Mean losses over windows, no gradients (lambda 0); windows are grouped
  // by length.
  Result<TrainLosses> Evaluate(const std::vector<WindowRef>& windows) const;
  // Codes chosen over these windows.
  Result<CodebookUsage> MeasureCodebook(
      const std::vector<WindowRef>& windows) const;
  // Re-seeds codes unused since the last call (and, with rare_code_share,
  // codes chosen fewer times than that share of an even split) from the
  // given windows' latents; returns how many were restarted.
  Result<int> RestartDeadCodes(const std::vector<WindowRef>& windows);
  // The optimiser's learning rate from the next step on.
  void set_learning_rate(double lr);
  // Weights, codebook bookkeeping and optimiser moments in memory, for the
  // divergence guard: RestoreTrainingState puts a snapshot back exactly.
  Result<std::string> SaveTrainingState() const;
  Status RestoreTrainingState(const std::string& state);
  // Optimiser moments for --resume (LibTorch's own format, in a side file
  // next to the checkpoint). A missing or unreadable file is an error.
  Status SaveOptimizerState(const std::string& path) const;
  Status LoadOptimizerState(const std::string& path);
  // Free-form JSON stored in the model file (validation loss, usage, ...).
  void set_training_stats(const std::string& json);
  const std::string& training_stats() const;

 private:
  explicit KeyframeModel(std::unique_ptr<ModelBackend> backend);
  static Result<std::unique_ptr<KeyframeModel>> Adopt(
      Result<std::unique_ptr<ModelBackend>> made);
  std::unique_ptr<ModelBackend> backend_;
};

// The threads the model's batch slices run on (process-wide); LibTorch's
// and OpenBLAS's own pools are pinned to 1. Does not load the backend.
void SetModelThreads(int threads);

}  // namespace mocapdb
