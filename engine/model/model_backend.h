// Internal: the interface between KeyframeModel (torch-free, in every
// binary) and its LibTorch implementation in libmocapdb_torch.so, which is
// loaded the first time a model is made or read. Commands that never touch
// a model (listings, inspect, --help) then start without LibTorch's ~290
// shared objects (0.55 s and 167 MB for `mocapdb --help` when linked).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "engine/model/keyframe_model.h"

namespace mocapdb {

// One model, as KeyframeModel's methods describe it (keyframe_model.h).
class ModelBackend {
 public:
  virtual ~ModelBackend() = default;
  virtual std::string ToBytes() const = 0;
  virtual const ModelConfig& config() const = 0;
  virtual Result<KeyframeEncoding> Encode(const float* windows, int n,
                                          int frames, int batch_size) const = 0;
  virtual Result<std::vector<float>> DecodeKeyPoses(
      const KeyframeEncoding& e) const = 0;
  virtual FeatureStats normalisation() const = 0;
  virtual std::vector<float> Codebook() const = 0;
  virtual Result<std::vector<float>> Reconstruct(
      const float* windows, int n, int frames,
      std::vector<float>* times) const = 0;
  virtual Result<TrainLosses> TrainStep(const std::vector<WindowRef>& batch,
                                        double entropy_lambda) = 0;
  virtual Result<TrainLosses> Evaluate(
      const std::vector<WindowRef>& windows) const = 0;
  virtual Result<CodebookUsage> MeasureCodebook(
      const std::vector<WindowRef>& windows) const = 0;
  virtual Result<int> RestartDeadCodes(
      const std::vector<WindowRef>& windows) = 0;
  virtual void set_learning_rate(double lr) = 0;
  virtual Result<std::string> SaveTrainingState() const = 0;
  virtual Status RestoreTrainingState(const std::string& state) = 0;
  virtual Status SaveOptimizerState(const std::string& path) const = 0;
  virtual Status LoadOptimizerState(const std::string& path) = 0;
  virtual void set_training_stats(const std::string& json) = 0;
  virtual const std::string& training_stats() const = 0;
};

// Bumped whenever ModelBackend or ModelBackendApi changes, so a binary never
// calls a library built from other sources (a copied binary finding the
// build folder's library): the loader refuses a mismatch with a message.
constexpr std::uint32_t kModelBackendAbi = 1;

struct ModelBackendApi {
  std::uint32_t abi = 0;
  Result<std::unique_ptr<ModelBackend>> (*create)(const ModelConfig& config,
                                                  const FeatureStats& stats,
                                                  std::uint64_t seed) = nullptr;
  Result<std::unique_ptr<ModelBackend>> (*from_bytes)(
      std::string_view bytes, const std::string& source_name) = nullptr;
  void (*set_threads)(int threads) = nullptr;  // SetModelThreads
};

}  // namespace mocapdb

// The one symbol libmocapdb_torch.so exports for the loader.
extern "C" const mocapdb::ModelBackendApi* mocapdb_model_backend();
