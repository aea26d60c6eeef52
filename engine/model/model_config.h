// Every hyper-parameter of a key-framing model, in one place. Stored inside
// the model file as JSON.
#pragma once

#include <string>

#include "engine/base/status.h"
#include "engine/model/features.h"

namespace mocapdb {

enum class EncoderVariant { kTransformerVq, kTransformerAe, kCnnVq };
enum class Spacing { kLearned, kUniform };
// How decoded key poses carry the pelvis path. kAbsolute: each key pose holds
// its ground position and heading relative to the window's first frame, as
// the features do. kRelative: each holds its step from the previous key pose
// (ground offset in that pose's heading frame, heading change), summed over
// the key-frames; a code then names a step, wherever in the window it falls.
enum class Trajectory { kAbsolute, kRelative };

struct ModelConfig {
  EncoderVariant variant = EncoderVariant::kTransformerVq;
  Spacing spacing = Spacing::kLearned;
  // Absolute by default: relative measured no better (bandai2, 6 epochs:
  // world MPJPE 11.35 against 10.95 cm). Format 2 files are all absolute.
  Trajectory trajectory = Trajectory::kAbsolute;
  WindowSpec window;    // fps, window seconds, kf/s
  int channels = 32;    // C: embedding, query tokens, latents, codes
  int cross_heads = 1;  // cross-attention: 1 layer
  int self_heads = 4;   // self-attention: self_layers layers
  int self_layers = 2;
  int feedforward = 64;     // attention blocks' feed-forward width
  int decoder_hidden = 64;  // 1D CNN decoder, kernel 15, stride 1
  int decoder_kernel = 15;
  int codebook_size = 1024;  // K
  double beta = 0.25;        // commitment weight
  // Reconstruction = MSE of the normalised features + this weight times the
  // mean squared distance of the 22 part positions (leg lengths), both
  // rebuilt from the interpolated features (heading and ground position
  // integrated from the window's first frame). The feature term alone lets
  // small velocity errors add up to metres of drift over a window.
  double position_loss_weight = 5.0;
  // Entropy regularisation of the spacing: weight lambda, decayed linearly to
  // 0 over the first entropy_decay_fraction of training.
  double entropy_lambda = 0.05;
  double entropy_decay_fraction = 0.5;
  double learning_rate = 1e-3;  // peak, after warm-up
  // Schedule over training progress p (steps done / planned, or time spent /
  // budget): linear warm-up to learning_rate over the first warmup_fraction,
  // then cosine decay to learning_rate * min_lr_fraction at p = 1.
  double warmup_fraction = 0.03;
  double min_lr_fraction = 0.05;
  double grad_clip = 1.0;  // global gradient-norm clip; 0: off
  // Divergence guard: a step whose loss is non-finite or above this factor
  // times the median of the recent healthy steps restores the last good
  // state and multiplies the learning rate by lr_backoff. 0: off.
  double divergence_factor = 4.0;
  double lr_backoff = 0.5;
  int batch_size = 64;
  double train_stride_s = 0.1;  // window stride when cutting training data
  // Share of training batches of full windows; the rest are one length drawn
  // uniformly from the shortest window to the longest, per batch.
  double full_window_fraction = 0.5;
  double mirror_probability = 0.5;   // each training window mirrored
  double weight_decay = 0;           // Adam's L2 penalty
  int dead_code_restart_steps = 20;  // unused codes re-seeded this often
  // VQ, in [0, 1): at each restart, codes chosen fewer times than this share
  // of an even split of the tokens since the last one are re-seeded as well
  // (so rare codes split the crowded ones). 0: only unused codes.
  double rare_code_share = 0;
  // Code-usage term (VQ), >= 0: weight * (log(codebook_size) + mean entropy
  // of each token's soft code assignment - entropy of the batch's mean
  // assignment), so tokens pick one code confidently while the batch spreads
  // over the codebook. Soft assignment: softmax(-d / (code_temperature * mean
  // nearest d)), d the squared distances to the codes. 0: off, as in models
  // trained before it.
  double code_usage_weight = 0;
  double code_temperature = 0.1;
  // VQ codebook update, in [0, 1). 0: the codebook loss's gradient moves the
  // codes (Adam). > 0: each code is the running mean of the latents assigned
  // to it, counts and sums decayed by this factor per step (k-means-like, as
  // VQ-VAE-2); the codebook loss is then only reported. The running counts
  // and sums are model buffers, so checkpoints (--resume) and the divergence
  // guard's snapshots carry them.
  double codebook_ema_decay = 0;

  bool uses_vq() const { return variant != EncoderVariant::kTransformerAe; }
  bool is_transformer() const { return variant != EncoderVariant::kCnnVq; }
};

std::string VariantName(EncoderVariant v);  // "vq", "ae", "cnn-vq"
std::string SpacingName(Spacing s);         // "learned", "uniform"
std::string TrajectoryName(Trajectory t);   // "absolute", "relative"
Result<Trajectory> ParseTrajectory(const std::string& name);
Result<EncoderVariant> ParseVariant(const std::string& name);
Result<Spacing> ParseSpacing(const std::string& name);

// Range checks with messages naming the field; KF >= 2, T > KF, and so on.
Status ValidateConfig(const ModelConfig& config);

std::string ConfigToJson(const ModelConfig& config);
Result<ModelConfig> ConfigFromJson(const std::string& json);

}  // namespace mocapdb
