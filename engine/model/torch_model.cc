// KeyframeModel's LibTorch side (model_backend.h), built into
// libmocapdb_torch.so: the network, its training, and the model file's
// tensors. Exceptions from LibTorch are caught here and returned as Status.
#include <dlfcn.h>
#include <xxhash.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "engine/base/file_io.h"
#include "engine/model/model_backend.h"
#include "engine/model/torch_net.h"
#include "engine/motion/bvh_reader.h"

namespace mocapdb {

using model_internal::ForwardOutput;
using model_internal::KeyframeNet;
using model_internal::NetBatch;

// The LibTorch model behind KeyframeModel (model_backend.h).
class TorchModel final : public ModelBackend {
 public:
  struct Impl;
  explicit TorchModel(std::unique_ptr<Impl> impl);
  ~TorchModel() override;
  static Result<std::unique_ptr<TorchModel>> Create(const ModelConfig& config,
                                                    const FeatureStats& stats,
                                                    std::uint64_t seed);
  static Result<std::unique_ptr<TorchModel>> FromBytes(
      std::string_view bytes, const std::string& source_name);

  std::string ToBytes() const override;
  const ModelConfig& config() const override;
  Result<KeyframeEncoding> Encode(const float* windows, int n, int frames,
                                  int batch_size) const override;
  Result<std::vector<float>> DecodeKeyPoses(
      const KeyframeEncoding& e) const override;
  FeatureStats normalisation() const override;
  std::vector<float> Codebook() const override;
  Result<std::vector<float>> Reconstruct(
      const float* windows, int n, int frames,
      std::vector<float>* times) const override;
  Result<TrainLosses> TrainStep(const std::vector<WindowRef>& batch,
                                double entropy_lambda) override;
  Result<TrainLosses> Evaluate(
      const std::vector<WindowRef>& windows) const override;
  Result<CodebookUsage> MeasureCodebook(
      const std::vector<WindowRef>& windows) const override;
  Result<int> RestartDeadCodes(const std::vector<WindowRef>& windows) override;
  void set_learning_rate(double lr) override;
  Result<std::string> SaveTrainingState() const override;
  Status RestoreTrainingState(const std::string& state) override;
  Status SaveOptimizerState(const std::string& path) const override;
  Status LoadOptimizerState(const std::string& path) override;
  void set_training_stats(const std::string& json) override;
  const std::string& training_stats() const override;

 private:
  std::unique_ptr<Impl> impl_;
};

struct TorchModel::Impl {
  ModelConfig config;
  std::string training_stats = "{}";
  KeyframeNet net{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer;
  torch::Tensor usage;  // codes chosen since the last dead-code restart
  bool codebook_seeded = false;       // set from data on the first step
  std::vector<KeyframeNet> replicas;  // data-parallel training copies

  // Windows padded to the longest of them, as the network reads them.
  NetBatch Batch(const WindowRef* refs, int n, const KeyframeNet& with) const {
    int t = 0;
    std::vector<int> lengths(n);
    for (int i = 0; i < n; ++i) {
      lengths[i] = refs[i].frames;
      t = std::max(t, refs[i].frames);
    }
    torch::Tensor raw = torch::zeros({n, t, kFeatureDim});
    float* dst = raw.data_ptr<float>();
    for (int i = 0; i < n; ++i) {
      std::copy_n(refs[i].rows,
                  static_cast<std::size_t>(refs[i].frames) * kFeatureDim,
                  dst + static_cast<std::size_t>(i) * t * kFeatureDim);
    }
    return model_internal::MakeNetBatch(config.window, raw, lengths, with->mean,
                                        with->std);
  }
  NetBatch Batch(const WindowRef* refs, int n) const {
    return Batch(refs, n, net);
  }
};

namespace {

Status TorchError(const char* what, const std::exception& e) {
  std::string msg = e.what();
  const std::size_t nl = msg.find('\n');
  if (nl != std::string::npos) msg.resize(nl);
  return Status(StatusCode::kInternal, std::string(what) + ": " + msg);
}

// Little-endian byte writer/reader for the model file.
void PutBytes(std::string* out, const void* p, std::size_t n) {
  out->append(static_cast<const char*>(p), n);
}
template <typename T>
void Put(std::string* out, T v) {
  PutBytes(out, &v, sizeof v);
}

class Reader {
 public:
  explicit Reader(std::string_view data) : data_(data) {}
  bool Get(void* p, std::size_t n) {
    if (n > data_.size() - pos_) return false;
    std::memcpy(p, data_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  template <typename T>
  bool Get(T* v) {
    return Get(v, sizeof *v);
  }
  std::size_t remaining() const { return data_.size() - pos_; }
  std::string_view Take(std::size_t n) {
    const std::string_view s = data_.substr(pos_, n);
    pos_ += n;
    return s;
  }

 private:
  std::string_view data_;
  std::size_t pos_ = 0;
};

std::vector<std::pair<std::string, torch::Tensor>> NamedState(
    KeyframeNet& net) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& p : net->named_parameters(true))
    out.emplace_back(p.key(), p.value());
  for (const auto& b : net->named_buffers(true))
    out.emplace_back(b.key(), b.value());
  return out;
}

}  // namespace

namespace {
std::atomic<int> g_model_threads{1};

// The model's ops are small: LibTorch's intra-op threads and OpenBLAS's own
// pool only fight each other (measured: 2x slower). mocapdb runs them single
// threaded and parallelises across batch slices instead.
void PinLibraryThreads() {
  at::set_num_threads(1);
  using SetThreads = void (*)(int);
  if (auto f = reinterpret_cast<SetThreads>(
          dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) {
    f(1);
  }
}

// Runs fn(slice, begin, end) over [0, n) split into up to `threads` slices,
// each on its own thread (the first on the caller's). Returns the first error.
template <typename Fn>
Status ParallelSlices(int n, int threads, Fn&& fn) {
  const int k = std::max(1, std::min(threads, n));
  std::vector<Status> status(k);
  std::vector<std::thread> workers;
  auto run = [&](int i) {
    const int begin = static_cast<int>(static_cast<long long>(n) * i / k);
    const int end = static_cast<int>(static_cast<long long>(n) * (i + 1) / k);
    try {
      status[i] = fn(i, begin, end);
    } catch (const std::exception& e) {
      status[i] = Status(StatusCode::kInternal, e.what());
    }
  };
  for (int i = 1; i < k; ++i) workers.emplace_back(run, i);
  run(0);
  for (auto& w : workers) w.join();
  for (const Status& s : status) {
    if (!s.ok()) return s;
  }
  return Status::Ok();
}
}  // namespace

namespace {

void EnsureOptimizer(TorchModel::Impl& m) {
  if (!m.optimizer) {
    m.optimizer = std::make_unique<torch::optim::Adam>(
        m.net->parameters(), torch::optim::AdamOptions(m.config.learning_rate)
                                 .weight_decay(m.config.weight_decay));
  }
}

// Refs to n windows of `frames` rows each, back to back from `windows`.
std::vector<WindowRef> Contiguous(const float* windows, int n, int frames) {
  std::vector<WindowRef> refs(n);
  for (int i = 0; i < n; ++i) {
    refs[i] = {windows + static_cast<std::size_t>(i) * frames * kFeatureDim,
               frames};
  }
  return refs;
}

// Window indices grouped by length, so each group runs unpadded.
std::map<int, std::vector<int>> ByLength(const std::vector<WindowRef>& w) {
  std::map<int, std::vector<int>> groups;
  for (int i = 0; i < static_cast<int>(w.size()); ++i)
    groups[w[i].frames].push_back(i);
  return groups;
}

Status CheckWindows(const ModelConfig& c, const std::vector<WindowRef>& w) {
  for (const WindowRef& r : w) {
    if (r.frames < c.window.min_frames() || r.frames > c.window.frames() ||
        r.rows == nullptr) {
      return InvalidArgument("a window of " + std::to_string(r.frames) +
                             " frames; this model reads " +
                             std::to_string(c.window.min_frames()) + " to " +
                             std::to_string(c.window.frames()) + " frames");
    }
  }
  return Status::Ok();
}

}  // namespace

TorchModel::TorchModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
TorchModel::~TorchModel() = default;

Result<std::unique_ptr<TorchModel>> TorchModel::Create(
    const ModelConfig& config, const FeatureStats& stats, std::uint64_t seed) {
  if (Status s = ValidateConfig(config); !s.ok()) return s;
  if (static_cast<int>(stats.mean.size()) != kFeatureDim ||
      static_cast<int>(stats.std.size()) != kFeatureDim) {
    return InvalidArgument(
        "normalisation statistics have " + std::to_string(stats.mean.size()) +
        " channels, the features " + std::to_string(kFeatureDim));
  }
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  PinLibraryThreads();
  try {
    torch::manual_seed(seed);
    impl->net = KeyframeNet(config);
    torch::NoGradGuard no_grad;
    impl->net->mean.copy_(torch::tensor(stats.mean));
    impl->net->std.copy_(torch::tensor(stats.std));
  } catch (const std::exception& e) {
    return TorchError("building the model", e);
  }
  return std::unique_ptr<TorchModel>(new TorchModel(std::move(impl)));
}

const ModelConfig& TorchModel::config() const { return impl_->config; }
void TorchModel::set_training_stats(const std::string& json) {
  impl_->training_stats = json;
}
const std::string& TorchModel::training_stats() const {
  return impl_->training_stats;
}

Result<KeyframeEncoding> TorchModel::Encode(const float* windows, int n,
                                            int frames, int batch_size) const {
  KeyframeEncoding e;
  e.num_windows = n;
  e.frames = frames;
  e.keyframes = config().window.KeyframesFor(frames);
  e.channels = impl_->config.channels;
  const int kf = e.keyframes, c = e.channels;
  const std::vector<WindowRef> refs = Contiguous(windows, n, frames);
  if (n > 0) {
    if (Status s = CheckWindows(impl_->config, {refs[0]}); !s.ok()) return s;
  }
  e.times.resize(static_cast<std::size_t>(n) * kf);
  e.latents.resize(static_cast<std::size_t>(n) * kf * c);
  if (impl_->config.uses_vq()) e.codes.resize(static_cast<std::size_t>(n) * kf);
  if (n == 0) return e;
  batch_size = std::max(1, batch_size);
  impl_->net->eval();
  KeyframeNet& net = impl_->net;
  const bool vq = impl_->config.uses_vq();
  // Slices of the windows run concurrently (the network is read-only here).
  const Status st =
      ParallelSlices(n, g_model_threads, [&](int, int begin, int end) {
        c10::InferenceMode guard;
        for (int start = begin; start < end; start += batch_size) {
          const int b = std::min(batch_size, end - start);
          const NetBatch batch = impl_->Batch(&refs[start], b);
          const torch::Tensor z_e = net->Encode(batch).contiguous();
          torch::Tensor z = z_e;
          if (vq) {
            auto q = net->Quantize(z_e, batch.token_mask);
            z = q.straight_through;
            const torch::Tensor idx = q.indices.to(torch::kInt32).contiguous();
            const int32_t* ip = idx.data_ptr<int32_t>();
            for (int64_t i = 0; i < static_cast<int64_t>(b) * kf; ++i) {
              e.codes[static_cast<std::size_t>(start) * kf + i] =
                  static_cast<std::uint16_t>(ip[i]);
            }
          }
          const torch::Tensor times =
              net->Times(net->Decode(z, batch.token_mask).second, batch)
                  .contiguous();
          std::memcpy(&e.times[static_cast<std::size_t>(start) * kf],
                      times.data_ptr<float>(), sizeof(float) * b * kf);
          std::memcpy(&e.latents[static_cast<std::size_t>(start) * kf * c],
                      z_e.data_ptr<float>(), sizeof(float) * b * kf * c);
        }
        return Status::Ok();
      });
  if (!st.ok()) return Status(st.code(), "encoding: " + st.message());
  return e;
}

FeatureStats TorchModel::normalisation() const {
  c10::InferenceMode guard;
  const torch::Tensor mean = impl_->net->mean.detach().contiguous();
  const torch::Tensor std = impl_->net->std.detach().contiguous();
  FeatureStats s;
  s.mean.assign(mean.data_ptr<float>(), mean.data_ptr<float>() + mean.numel());
  s.std.assign(std.data_ptr<float>(), std.data_ptr<float>() + std.numel());
  return s;
}

std::vector<float> TorchModel::Codebook() const {
  if (!impl_->config.uses_vq()) return {};
  c10::InferenceMode guard;
  const torch::Tensor cb = impl_->net->codebook.detach().contiguous();
  return std::vector<float>(cb.data_ptr<float>(),
                            cb.data_ptr<float>() + cb.numel());
}

Result<std::vector<float>> TorchModel::DecodeKeyPoses(
    const KeyframeEncoding& e) const {
  const int c = impl_->config.channels;
  const int kf = config().window.KeyframesFor(e.frames);
  if (e.keyframes != kf || e.channels != c) {
    return InvalidArgument("encoding has " + std::to_string(e.keyframes) +
                           " key-frames x " + std::to_string(e.channels) +
                           " channels; the model gives windows of " +
                           std::to_string(e.frames) + " frames " +
                           std::to_string(kf) + " x " + std::to_string(c));
  }
  std::vector<float> out(static_cast<std::size_t>(e.num_windows) * kf *
                         kFeatureDim);
  if (e.num_windows == 0) return out;
  try {
    c10::InferenceMode guard;
    impl_->net->eval();
    torch::Tensor z;
    if (impl_->config.uses_vq() && !e.codes.empty()) {
      std::vector<int64_t> idx(e.codes.begin(), e.codes.end());
      for (int64_t i : idx) {
        if (i >= impl_->config.codebook_size) {
          return InvalidArgument("code " + std::to_string(i) +
                                 " is outside the codebook");
        }
      }
      z = impl_->net->codebook.index_select(0, torch::tensor(idx))
              .view({e.num_windows, kf, c});
    } else {
      z = torch::from_blob(const_cast<float*>(e.latents.data()),
                           {e.num_windows, kf, c}, torch::kFloat);
    }
    const torch::Tensor mask = torch::ones({e.num_windows, kf}, torch::kBool);
    const torch::Tensor poses =
        (impl_->net->Decode(z, mask).first * impl_->net->std + impl_->net->mean)
            .contiguous();
    std::memcpy(out.data(), poses.data_ptr<float>(),
                sizeof(float) * out.size());
  } catch (const std::exception& ex) {
    return TorchError("decoding", ex);
  }
  return out;
}

Result<std::vector<float>> TorchModel::Reconstruct(
    const float* windows, int n, int frames, std::vector<float>* times) const {
  std::vector<float> out(static_cast<std::size_t>(n) * frames * kFeatureDim);
  const std::vector<WindowRef> refs = Contiguous(windows, n, frames);
  if (Status s = CheckWindows(impl_->config, refs); !s.ok()) return s;
  const int kf = config().window.KeyframesFor(frames);
  if (times != nullptr) times->resize(static_cast<std::size_t>(n) * kf);
  if (n == 0) return out;
  try {
    c10::InferenceMode guard;
    impl_->net->eval();
    for (int start = 0; start < n; start += 256) {
      const int b = std::min(256, n - start);
      const NetBatch batch = impl_->Batch(&refs[start], b);
      ForwardOutput f = model_internal::RunForward(impl_->net, batch);
      const torch::Tensor raw =
          (f.reconstruction * impl_->net->std + impl_->net->mean).contiguous();
      std::memcpy(
          out.data() + static_cast<std::size_t>(start) * frames * kFeatureDim,
          raw.data_ptr<float>(), sizeof(float) * b * frames * kFeatureDim);
      if (times != nullptr) {
        const torch::Tensor t = f.times.contiguous();
        std::memcpy(times->data() + static_cast<std::size_t>(start) * kf,
                    t.data_ptr<float>(), sizeof(float) * b * kf);
      }
    }
  } catch (const std::exception& ex) {
    return TorchError("reconstructing", ex);
  }
  return out;
}

Result<TrainLosses> TorchModel::TrainStep(const std::vector<WindowRef>& windows,
                                          double entropy_lambda) {
  TrainLosses l;
  Impl& m = *impl_;
  const int n = static_cast<int>(windows.size());
  if (n == 0) return InvalidArgument("an empty training batch");
  if (Status s = CheckWindows(m.config, windows); !s.ok()) return s;
  try {
    EnsureOptimizer(m);
    if (m.config.uses_vq() && !m.codebook_seeded) {
      // Seed the codebook with encoder outputs of real windows, so that codes
      // start where the latents are instead of collapsing onto a few.
      torch::NoGradGuard no_grad;
      m.net->eval();
      const NetBatch batch = m.Batch(windows.data(), n);
      const torch::Tensor z =
          m.net->Encode(batch).index({batch.token_mask});  // (tokens, C)
      const torch::Tensor pick =
          torch::randint(z.size(0), {m.config.codebook_size}, torch::kLong);
      model_internal::ResetCodes(
          m.net, torch::arange(m.config.codebook_size, torch::kLong),
          z.index_select(0, pick) +
              0.05 * torch::randn({m.config.codebook_size, m.config.channels}));
      m.codebook_seeded = true;
    }
    // Synchronous data parallelism: slice k runs forward and backward on its
    // own replica; gradients are summed in slice order (deterministic).
    const int k = std::max(1, std::min<int>(g_model_threads, n / 2));
    while (static_cast<int>(m.replicas.size()) < k - 1) {
      m.replicas.push_back(KeyframeNet(m.config));
    }
    std::vector<KeyframeNet*> nets = {&m.net};
    for (int i = 0; i < k - 1; ++i) nets.push_back(&m.replicas[i]);
    const auto master = m.net->named_parameters(true);
    {
      torch::NoGradGuard no_grad;
      for (int i = 1; i < k; ++i) {
        const auto rp = (*nets[i])->named_parameters(true);
        for (const auto& p : master) rp[p.key()].copy_(p.value());
        const auto rb = (*nets[i])->named_buffers(true);
        for (const auto& b : m.net->named_buffers(true))
          rb[b.key()].copy_(b.value());
      }
    }
    m.optimizer->zero_grad();
    std::vector<TrainLosses> parts(k);
    std::vector<torch::Tensor> indices(k), latents(k);
    const Status st = ParallelSlices(n, k, [&](int i, int begin, int end) {
      KeyframeNet& net = *nets[i];
      net->train();
      if (i > 0) net->zero_grad();
      const NetBatch batch = m.Batch(&windows[begin], end - begin, net);
      ForwardOutput f = model_internal::RunForward(net, batch);
      const double w = static_cast<double>(end - begin) / n;
      const torch::Tensor loss =
          model_internal::TotalLoss(f, m.config, entropy_lambda);
      (loss * w).backward();
      parts[i].total = w * loss.item<double>();
      parts[i].recon = w * f.recon_loss.item<double>();
      parts[i].feature = w * f.feature_loss.item<double>();
      parts[i].position = w * f.position_loss.item<double>();
      parts[i].codebook = w * f.codebook_loss.item<double>();
      parts[i].commit = w * f.commit_loss.item<double>();
      parts[i].entropy = w * f.entropy.item<double>();
      parts[i].code_token_entropy = w * f.token_entropy.item<double>();
      parts[i].code_batch_entropy = w * f.batch_entropy.item<double>();
      if (f.indices.defined()) {
        indices[i] = f.indices.index({batch.token_mask});
        latents[i] = f.z_e.detach().index({batch.token_mask});
      }
      return Status::Ok();
    });
    if (!st.ok()) return Status(st.code(), "training step: " + st.message());
    {
      torch::NoGradGuard no_grad;
      for (int i = 1; i < k; ++i) {
        const auto rp = (*nets[i])->named_parameters(true);
        for (const auto& p : master) {
          const torch::Tensor& g = rp[p.key()].grad();
          if (!g.defined()) continue;
          if (p.value().grad().defined()) {
            p.value().mutable_grad().add_(g);
          } else {
            p.value().mutable_grad() = g.clone();
          }
        }
      }
    }
    std::vector<torch::Tensor> grads;
    for (const auto& p : master) {
      if (p.value().grad().defined()) grads.push_back(p.value().grad());
    }
    if (!grads.empty()) {
      std::vector<torch::Tensor> norms;
      for (const torch::Tensor& g : grads) norms.push_back(g.norm());
      l.grad_norm = torch::stack(norms).norm().item<double>();
      if (m.config.grad_clip > 0 && std::isfinite(l.grad_norm) &&
          l.grad_norm > m.config.grad_clip) {
        torch::NoGradGuard no_grad;
        const double scale = m.config.grad_clip / (l.grad_norm + 1e-12);
        for (torch::Tensor& g : grads) g.mul_(scale);
      }
    }
    m.optimizer->step();
    if (m.config.uses_vq() && m.config.codebook_ema_decay > 0) {
      // Slices concatenated in order: the update is deterministic.
      model_internal::UpdateCodebookEma(m.net, torch::cat(latents),
                                        torch::cat(indices));
    }
    for (int i = 0; i < k; ++i) {
      l.total += parts[i].total;
      l.recon += parts[i].recon;
      l.feature += parts[i].feature;
      l.position += parts[i].position;
      l.codebook += parts[i].codebook;
      l.commit += parts[i].commit;
      l.entropy += parts[i].entropy;
      l.code_token_entropy += parts[i].code_token_entropy;
      l.code_batch_entropy += parts[i].code_batch_entropy;
      if (indices[i].defined()) {
        const torch::Tensor counts =
            torch::bincount(indices[i], {}, m.config.codebook_size);
        m.usage = m.usage.defined() ? m.usage + counts : counts;
      }
    }
  } catch (const std::exception& ex) {
    return TorchError("training step", ex);
  }
  return l;
}

Result<TrainLosses> TorchModel::Evaluate(
    const std::vector<WindowRef>& windows) const {
  TrainLosses sum;
  const int n = static_cast<int>(windows.size());
  if (n == 0) return sum;
  if (Status s = CheckWindows(impl_->config, windows); !s.ok()) return s;
  impl_->net->eval();
  // Batches of one length each, up to 256 windows; spread over the threads.
  std::vector<std::vector<WindowRef>> batches;
  for (const auto& [frames, members] : ByLength(windows)) {
    for (std::size_t i = 0; i < members.size(); i += 256) {
      std::vector<WindowRef> b;
      for (std::size_t j = i; j < std::min(members.size(), i + 256); ++j)
        b.push_back(windows[members[j]]);
      batches.push_back(std::move(b));
    }
  }
  const int nb = static_cast<int>(batches.size());
  const int k = std::max(1, std::min<int>(g_model_threads, nb));
  std::vector<TrainLosses> parts(k);
  const Status st = ParallelSlices(nb, k, [&](int i, int begin, int end) {
    torch::NoGradGuard no_grad;
    for (int bi = begin; bi < end; ++bi) {
      const std::vector<WindowRef>& b = batches[bi];
      const NetBatch batch = impl_->Batch(b.data(), static_cast<int>(b.size()));
      ForwardOutput f = model_internal::RunForward(impl_->net, batch);
      const double w = static_cast<double>(b.size()) / n;
      parts[i].recon += w * f.recon_loss.item<double>();
      parts[i].feature += w * f.feature_loss.item<double>();
      parts[i].position += w * f.position_loss.item<double>();
      parts[i].codebook += w * f.codebook_loss.item<double>();
      parts[i].commit += w * f.commit_loss.item<double>();
      parts[i].entropy += w * f.entropy.item<double>();
    }
    return Status::Ok();
  });
  if (!st.ok()) return Status(st.code(), "evaluation: " + st.message());
  for (const TrainLosses& p : parts) {
    sum.recon += p.recon;
    sum.feature += p.feature;
    sum.position += p.position;
    sum.codebook += p.codebook;
    sum.commit += p.commit;
    sum.entropy += p.entropy;
  }
  // As TotalLoss adds them (without the spacing entropy).
  sum.total = sum.recon + impl_->config.beta * sum.commit;
  if (impl_->config.codebook_ema_decay == 0) sum.total += sum.codebook;
  return sum;
}

Result<CodebookUsage> TorchModel::MeasureCodebook(
    const std::vector<WindowRef>& windows) const {
  CodebookUsage u;
  u.size = impl_->config.codebook_size;
  if (!impl_->config.uses_vq()) return u;
  std::vector<double> hist(u.size, 0.0);
  double total = 0;
  for (const auto& [frames, members] : ByLength(windows)) {
    // Windows of one length are contiguous only by reference: copy them.
    std::vector<float> rows(members.size() * frames * kFeatureDim);
    for (std::size_t i = 0; i < members.size(); ++i) {
      std::copy_n(windows[members[i]].rows,
                  static_cast<std::size_t>(frames) * kFeatureDim,
                  rows.data() + i * frames * kFeatureDim);
    }
    Result<KeyframeEncoding> e =
        Encode(rows.data(), static_cast<int>(members.size()), frames, 256);
    if (!e.ok()) return e.status();
    for (std::uint16_t c : e->codes) hist[c] += 1;
    total += static_cast<double>(e->codes.size());
  }
  double entropy = 0;
  for (double h : hist) {
    if (h > 0) {
      ++u.used;
      entropy -= (h / total) * std::log(h / total);
    }
  }
  u.perplexity = std::exp(entropy);
  return u;
}

Result<int> TorchModel::RestartDeadCodes(
    const std::vector<WindowRef>& windows) {
  Impl& m = *impl_;
  const int n = static_cast<int>(windows.size());
  if (!m.config.uses_vq() || !m.usage.defined() || n == 0) return 0;
  int restarted = 0;
  try {
    torch::NoGradGuard no_grad;
    // Unused (below 1), or below share * tokens / K uses.
    const double below =
        std::max(1.0, m.config.rare_code_share * m.usage.sum().item<double>() /
                          m.config.codebook_size);
    const torch::Tensor dead =
        (m.usage.to(torch::kDouble) < below).nonzero().reshape({-1});
    restarted = static_cast<int>(dead.size(0));
    if (restarted > 0) {
      m.net->eval();
      const NetBatch batch = m.Batch(windows.data(), n);
      const torch::Tensor z = m.net->Encode(batch).index({batch.token_mask});
      const torch::Tensor pick =
          torch::randint(z.size(0), {restarted}, torch::kLong);
      const torch::Tensor fresh =
          z.index_select(0, pick) +
          0.01 * torch::randn({restarted, m.config.channels});
      model_internal::ResetCodes(m.net, dead, fresh);
    }
    m.usage = torch::zeros({m.config.codebook_size}, torch::kLong);
  } catch (const std::exception& ex) {
    return TorchError("restarting dead codes", ex);
  }
  return restarted;
}

void TorchModel::set_learning_rate(double lr) {
  EnsureOptimizer(*impl_);
  for (auto& group : impl_->optimizer->param_groups()) {
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
  }
}

// State: "MCTS" magic, the model bytes (ToBytes), then LibTorch's archive
// of the optimiser; lengths as uint64. In memory only, never on disk.
Result<std::string> TorchModel::SaveTrainingState() const {
  std::string out = "MCTS";
  const std::string weights = ToBytes();
  Put<std::uint64_t>(&out, weights.size());
  out += weights;
  try {
    EnsureOptimizer(*impl_);
    std::ostringstream optim;
    torch::save(*impl_->optimizer, optim);
    const std::string o = optim.str();
    Put<std::uint64_t>(&out, o.size());
    out += o;
  } catch (const std::exception& e) {
    return TorchError("saving the training state", e);
  }
  Put<std::uint8_t>(&out, impl_->codebook_seeded ? 1 : 0);
  return out;
}

Status TorchModel::RestoreTrainingState(const std::string& state) {
  Reader r(state);
  char magic[4];
  std::uint64_t n = 0;
  if (!r.Get(magic, 4) || std::memcmp(magic, "MCTS", 4) != 0 || !r.Get(&n) ||
      n > r.remaining()) {
    return Status(StatusCode::kCorrupt, "not a training state");
  }
  Result<std::unique_ptr<TorchModel>> saved =
      FromBytes(r.Take(n), "training state");
  if (!saved.ok()) return saved.status();
  Impl& m = *impl_;
  try {
    torch::NoGradGuard no_grad;
    auto mine = NamedState(m.net);
    auto theirs = NamedState((*saved)->impl_->net);
    if (mine.size() != theirs.size()) {
      return Status(StatusCode::kCorrupt, "training state of another model");
    }
    for (std::size_t i = 0; i < mine.size(); ++i)
      mine[i].second.copy_(theirs[i].second);
    if (!r.Get(&n) || n > r.remaining()) {
      return Status(StatusCode::kCorrupt, "training state: optimiser cut");
    }
    EnsureOptimizer(m);
    std::istringstream optim(std::string(r.Take(n)));
    torch::load(*m.optimizer, optim);
  } catch (const std::exception& e) {
    return TorchError("restoring the training state", e);
  }
  std::uint8_t seeded = 0;
  if (!r.Get(&seeded)) {
    return Status(StatusCode::kCorrupt, "training state: flags cut");
  }
  m.codebook_seeded = seeded != 0;
  m.usage = torch::Tensor();  // dead-code bookkeeping starts afresh
  return Status::Ok();
}

Status TorchModel::SaveOptimizerState(const std::string& path) const {
  try {
    EnsureOptimizer(*impl_);
    torch::save(*impl_->optimizer, path);
  } catch (const std::exception& e) {
    return IoError(path + ": cannot save the optimiser state: " + e.what());
  }
  return Status::Ok();
}

Status TorchModel::LoadOptimizerState(const std::string& path) {
  try {
    EnsureOptimizer(*impl_);
    torch::load(*impl_->optimizer, path);
  } catch (const std::exception& e) {
    std::string msg = e.what();
    msg.resize(std::min<std::size_t>(msg.find('\n'), msg.size()));
    return Status(StatusCode::kCorrupt,
                  path + ": cannot load the optimiser state: " + msg);
  }
  return Status::Ok();
}

std::string TorchModel::ToBytes() const {
  const Impl& m = *impl_;
  nlohmann::json header = {
      {"config", nlohmann::json::parse(ConfigToJson(m.config))},
      {"feature_version", kFeatureVersion},
      {"canonical_body_version", kCanonicalBodyVersion},
      {"training_stats",
       nlohmann::json::parse(m.training_stats, nullptr, false)},
  };
  const std::string header_text = header.dump();
  std::string out;
  PutBytes(&out, kModelMagic, sizeof kModelMagic);
  Put<std::uint32_t>(&out, kModelFormatVersion);
  Put<std::uint32_t>(&out, 0);
  Put<std::uint64_t>(&out, header_text.size());
  out += header_text;
  auto state = NamedState(impl_->net);
  Put<std::uint32_t>(&out, static_cast<std::uint32_t>(state.size()));
  for (auto& [name, tensor] : state) {
    const torch::Tensor t = tensor.detach().to(torch::kFloat).contiguous();
    Put<std::uint16_t>(&out, static_cast<std::uint16_t>(name.size()));
    out += name;
    Put<std::uint8_t>(&out, static_cast<std::uint8_t>(t.dim()));
    for (int64_t d : t.sizes()) Put<std::int64_t>(&out, d);
    PutBytes(&out, t.data_ptr<float>(), sizeof(float) * t.numel());
  }
  Put<std::uint64_t>(&out, XXH64(out.data(), out.size(), 0));
  return out;
}

Result<std::unique_ptr<TorchModel>> TorchModel::FromBytes(
    std::string_view bytes, const std::string& source) {
  auto corrupt = [&](const std::string& why) {
    return Status(StatusCode::kCorrupt,
                  source + ": not a usable mocapdb model: " + why);
  };
  if (bytes.size() < 32 || std::memcmp(bytes.data(), kModelMagic, 8) != 0) {
    return corrupt("missing the MOCAPDBM magic (a foreign or empty file)");
  }
  std::uint64_t stored_sum;
  std::memcpy(&stored_sum, bytes.data() + bytes.size() - 8, 8);
  if (XXH64(bytes.data(), bytes.size() - 8, 0) != stored_sum) {
    return corrupt("checksum mismatch (the file is truncated or damaged)");
  }
  Reader r(bytes.substr(0, bytes.size() - 8));
  char magic[8];
  std::uint32_t version = 0, reserved = 0;
  std::uint64_t header_len = 0;
  r.Get(magic, 8);
  r.Get(&version);
  r.Get(&reserved);
  if (version == 1) {
    return corrupt(
        "a format 1 model: it reads the joint rotations of the one skeleton "
        "it was trained on, not the canonical body this mocapdb uses; train "
        "a new model (mocapdb train) or use the shipped default model");
  }
  if (version != kModelFormatVersion && version != 2) {
    return corrupt("format version " + std::to_string(version) +
                   "; this mocapdb reads version " +
                   std::to_string(kModelFormatVersion));
  }
  if (!r.Get(&header_len) || header_len > r.remaining()) {
    return corrupt("header length out of range");
  }
  const nlohmann::json header =
      nlohmann::json::parse(r.Take(header_len), nullptr, false);
  if (header.is_discarded() || !header.is_object()) {
    return corrupt("header is not JSON");
  }
  ModelConfig config;
  std::string training_stats;
  try {
    Result<ModelConfig> c = ConfigFromJson(header.at("config").dump());
    if (!c.ok()) return corrupt(c.status().message());
    config = *c;
    if (version == 2) config.trajectory = Trajectory::kAbsolute;
    const int features = header.at("feature_version").get<int>();
    const int body = header.at("canonical_body_version").get<int>();
    if (features != kFeatureVersion || body != kCanonicalBodyVersion) {
      return corrupt("made for feature version " + std::to_string(features) +
                     " on canonical body " + std::to_string(body) +
                     "; this mocapdb reads features " +
                     std::to_string(kFeatureVersion) + " on body " +
                     std::to_string(kCanonicalBodyVersion) +
                     ": train a new model (mocapdb train), or use the "
                     "shipped one (in a library: mocapdb models "
                     "--add-shipped --activate, then mocapdb reindex)");
    }
    training_stats = header.at("training_stats").dump();
  } catch (const nlohmann::json::exception& e) {
    return corrupt(std::string("header: ") + e.what());
  }
  FeatureStats identity;
  identity.mean.assign(kFeatureDim, 0.0f);
  identity.std.assign(kFeatureDim, 1.0f);
  Result<std::unique_ptr<TorchModel>> model = Create(config, identity, 0);
  if (!model.ok()) return corrupt(model.status().message());
  (*model)->impl_->training_stats = training_stats;
  // A stored codebook is a trained one (its running counts and sums come
  // with it): training on from it (train --resume) must not re-seed it from
  // the first batch, as a fresh model's is.
  (*model)->impl_->codebook_seeded = true;
  try {
    torch::NoGradGuard no_grad;
    auto state = NamedState((*model)->impl_->net);
    std::uint32_t count = 0;
    if (!r.Get(&count) || count != state.size()) {
      return corrupt("expected " + std::to_string(state.size()) + " tensors");
    }
    for (auto& [name, tensor] : state) {
      std::uint16_t name_len = 0;
      std::uint8_t rank = 0;
      if (!r.Get(&name_len) || name_len > r.remaining())
        return corrupt("tensor name");
      const std::string_view stored_name = r.Take(name_len);
      if (stored_name != name) {
        return corrupt("tensor '" + std::string(stored_name) + "' where '" +
                       name + "' was expected");
      }
      if (!r.Get(&rank) || rank != tensor.dim())
        return corrupt("rank of " + name);
      for (int d = 0; d < rank; ++d) {
        std::int64_t size = 0;
        if (!r.Get(&size) || size != tensor.size(d)) {
          return corrupt("shape of " + name + " does not match the config");
        }
      }
      const std::size_t n = sizeof(float) * tensor.numel();
      if (n > r.remaining())
        return corrupt("data of " + name + " is cut short");
      torch::Tensor loaded = torch::empty_like(tensor);
      r.Get(loaded.data_ptr<float>(), n);
      tensor.copy_(loaded);
    }
    if (r.remaining() != 0) return corrupt("trailing bytes after the tensors");
  } catch (const std::exception& e) {
    return TorchError("loading the model", e);
  }
  return model;
}

// ---- the entry point libmocapdb_torch.so exports ----------------------------

namespace {

void SetBackendThreads(int threads) {
  if (threads > 0) g_model_threads = threads;
  PinLibraryThreads();
}

Result<std::unique_ptr<ModelBackend>> CreateBackend(const ModelConfig& config,
                                                    const FeatureStats& stats,
                                                    std::uint64_t seed) {
  Result<std::unique_ptr<TorchModel>> m =
      TorchModel::Create(config, stats, seed);
  if (!m.ok()) return m.status();
  return std::unique_ptr<ModelBackend>(std::move(m).value());
}

Result<std::unique_ptr<ModelBackend>> BackendFromBytes(
    std::string_view bytes, const std::string& source_name) {
  Result<std::unique_ptr<TorchModel>> m =
      TorchModel::FromBytes(bytes, source_name);
  if (!m.ok()) return m.status();
  return std::unique_ptr<ModelBackend>(std::move(m).value());
}

constexpr ModelBackendApi kTorchBackend = {
    kModelBackendAbi, &CreateBackend, &BackendFromBytes, &SetBackendThreads};

}  // namespace

}  // namespace mocapdb

extern "C" const mocapdb::ModelBackendApi* mocapdb_model_backend() {
  return &mocapdb::kTorchBackend;
}
