// KeyframeModel without LibTorch: it finds, loads and checks
// libmocapdb_torch.so on first use and forwards every call to the
// ModelBackend the library makes (model_backend.h).
#include "engine/model/keyframe_model.h"

#include <dlfcn.h>
#include <xxhash.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "engine/base/file_io.h"
#include "engine/model/model_backend.h"
#include "engine/motion/bvh_reader.h"

#ifndef MOCAPDB_BACKEND_DIR
#define MOCAPDB_BACKEND_DIR ""
#endif

namespace mocapdb {
namespace {

constexpr char kBackendFile[] = "libmocapdb_torch.so";

// The last SetModelThreads (0: none yet), and the backend once loaded.
std::atomic<int> g_requested_threads{0};
std::atomic<const ModelBackendApi*> g_loaded_api{nullptr};

// Where the library may be: $MOCAPDB_MODEL_BACKEND (a file) if set, else
// beside the running binary, then the build folder it was built into (tests
// and benchmarks live in subfolders of it).
std::vector<std::string> BackendPaths() {
  std::vector<std::string> paths;
  if (const char* env = std::getenv("MOCAPDB_MODEL_BACKEND"); env && *env)
    return {env};
  std::error_code ec;
  const std::filesystem::path exe =
      std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) paths.push_back((exe.parent_path() / kBackendFile).string());
  if (*MOCAPDB_BACKEND_DIR)
    paths.push_back(std::string(MOCAPDB_BACKEND_DIR) + "/" + kBackendFile);
  return paths;
}

struct LoadedBackend {
  const ModelBackendApi* api = nullptr;
  Status status;
};

LoadedBackend LoadBackend() {
  LoadedBackend out;
  std::string tried;
  for (const std::string& path : BackendPaths()) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) {
      tried += "\n  " + path + ": no such file";
      continue;
    }
    // Never closed: the models it makes live until the process ends. Global,
    // so the backend finds OpenBLAS's thread setting with dlsym(RTLD_DEFAULT).
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_GLOBAL);
    if (!handle) {
      const char* why = dlerror();
      tried += "\n  " + path + ": " + (why ? why : "dlopen failed");
      continue;
    }
    using Entry = const ModelBackendApi* (*)();
    const auto entry =
        reinterpret_cast<Entry>(dlsym(handle, "mocapdb_model_backend"));
    const ModelBackendApi* api = entry ? entry() : nullptr;
    if (!api) {
      tried += "\n  " + path + ": not a mocapdb model backend";
      continue;
    }
    if (api->abi != kModelBackendAbi) {
      tried += "\n  " + path + ": built from other sources (interface " +
               std::to_string(api->abi) + ", this binary's " +
               std::to_string(kModelBackendAbi) + ")";
      continue;
    }
    g_loaded_api = api;
    if (const int t = g_requested_threads; t > 0) api->set_threads(t);
    out.api = api;
    return out;
  }
  out.status =
      Status(StatusCode::kNotFound,
             std::string("cannot load the model backend (") + kBackendFile +
                 ", built beside the mocapdb binary); tried:" + tried +
                 "\nset MOCAPDB_MODEL_BACKEND to the library's path");
  return out;
}

const LoadedBackend& Backend() {
  static const LoadedBackend loaded = LoadBackend();  // thread-safe, once
  return loaded;
}

}  // namespace

KeyframeModel::KeyframeModel(std::unique_ptr<ModelBackend> backend)
    : backend_(std::move(backend)) {}
KeyframeModel::~KeyframeModel() = default;

Result<std::unique_ptr<KeyframeModel>> KeyframeModel::Adopt(
    Result<std::unique_ptr<ModelBackend>> made) {
  if (!made.ok()) return made.status();
  return std::unique_ptr<KeyframeModel>(
      new KeyframeModel(std::move(made).value()));
}

void SetModelThreads(int threads) {
  if (threads > 0) g_requested_threads = threads;
  // A backend not loaded yet is told when it is (LoadBackend).
  if (const ModelBackendApi* api = g_loaded_api) api->set_threads(threads);
}

Result<std::unique_ptr<KeyframeModel>> KeyframeModel::Create(
    const ModelConfig& config, const FeatureStats& stats, std::uint64_t seed) {
  const LoadedBackend& b = Backend();
  if (!b.api) return b.status;
  return Adopt(b.api->create(config, stats, seed));
}

Status VerifyModelFileChecksum(std::string_view bytes,
                               const std::string& source) {
  if (bytes.size() < 32 ||
      std::memcmp(bytes.data(), kModelMagic, sizeof kModelMagic) != 0) {
    return Status(StatusCode::kCorrupt,
                  source + ": not a mocapdb model file (no MOCAPDBM magic)");
  }
  std::uint64_t stored = 0;
  std::memcpy(&stored, bytes.data() + bytes.size() - 8, 8);
  if (XXH64(bytes.data(), bytes.size() - 8, 0) != stored) {
    return Status(StatusCode::kCorrupt,
                  source +
                      ": fails its checksum (the model file is truncated "
                      "or damaged)");
  }
  return Status::Ok();
}

Result<std::unique_ptr<KeyframeModel>> KeyframeModel::FromBytes(
    std::string_view bytes, const std::string& source_name) {
  const LoadedBackend& b = Backend();
  if (!b.api) return b.status;
  return Adopt(b.api->from_bytes(bytes, source_name));
}

Result<std::unique_ptr<KeyframeModel>> KeyframeModel::Load(
    const std::string& path) {
  Result<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) return bytes.status();
  return FromBytes(*bytes, path);
}

Status KeyframeModel::Save(const std::string& path) const {
  return WriteFileAtomically(path, ToBytes());
}

std::string KeyframeModel::ToBytes() const { return backend_->ToBytes(); }
const ModelConfig& KeyframeModel::config() const { return backend_->config(); }

Result<KeyframeEncoding> KeyframeModel::Encode(const float* windows, int n,
                                               int frames,
                                               int batch_size) const {
  return backend_->Encode(windows, n, frames, batch_size);
}
Result<std::vector<float>> KeyframeModel::DecodeKeyPoses(
    const KeyframeEncoding& e) const {
  return backend_->DecodeKeyPoses(e);
}
FeatureStats KeyframeModel::normalisation() const {
  return backend_->normalisation();
}
std::vector<float> KeyframeModel::Codebook() const {
  return backend_->Codebook();
}
Result<std::vector<float>> KeyframeModel::Reconstruct(
    const float* windows, int n, int frames, std::vector<float>* times) const {
  return backend_->Reconstruct(windows, n, frames, times);
}

Result<TrainLosses> KeyframeModel::TrainStep(
    const std::vector<WindowRef>& batch, double entropy_lambda) {
  return backend_->TrainStep(batch, entropy_lambda);
}
Result<TrainLosses> KeyframeModel::Evaluate(
    const std::vector<WindowRef>& windows) const {
  return backend_->Evaluate(windows);
}
Result<CodebookUsage> KeyframeModel::MeasureCodebook(
    const std::vector<WindowRef>& windows) const {
  return backend_->MeasureCodebook(windows);
}
Result<int> KeyframeModel::RestartDeadCodes(
    const std::vector<WindowRef>& windows) {
  return backend_->RestartDeadCodes(windows);
}
void KeyframeModel::set_learning_rate(double lr) {
  backend_->set_learning_rate(lr);
}
Result<std::string> KeyframeModel::SaveTrainingState() const {
  return backend_->SaveTrainingState();
}
Status KeyframeModel::RestoreTrainingState(const std::string& state) {
  return backend_->RestoreTrainingState(state);
}
Status KeyframeModel::SaveOptimizerState(const std::string& path) const {
  return backend_->SaveOptimizerState(path);
}
Status KeyframeModel::LoadOptimizerState(const std::string& path) {
  return backend_->LoadOptimizerState(path);
}
void KeyframeModel::set_training_stats(const std::string& json) {
  backend_->set_training_stats(json);
}
const std::string& KeyframeModel::training_stats() const {
  return backend_->training_stats();
}

}  // namespace mocapdb
