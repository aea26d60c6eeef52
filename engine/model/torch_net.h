// LibTorch networks of the key-framing model. Internal to engine/model: only
// the model's .cc files and its tests include this (it pulls in torch).
//
// Windows in a batch may have different lengths (from the spec's shortest
// window to its longest): frames past a window's length are padding, masked
// out of attention, loss and interpolation, and a window of n frames gets
// KeyframesFor(n) key-frames, the rest of the KF slots masked. Positions
// (of frames and of key-frame tokens) are relative to the window, in frames
// of the longest window T: frame f of n sits at f / (n - 1) * (T - 1),
// token i of k at i / (k - 1) * (T - 1), so a short window looks like a long
// one seen at a coarser rate; its duration is an input of its own.
#pragma once

#include <torch/torch.h>

#include "engine/model/features.h"
#include "engine/model/model_config.h"

namespace mocapdb::model_internal {

// Sinusoids at continuous positions: (..., ) -> (..., channels); sin at even
// channels, cos at odd ones, frequencies 1 / 10000^(2i / channels).
torch::Tensor SinusoidalEncoding(const torch::Tensor& positions, int channels);

// A batch as the network reads it.
struct NetBatch {
  torch::Tensor x;            // (B, T, D) normalised features, 0 in padding
  torch::Tensor frame_mask;   // (B, T) bool: real frames
  torch::Tensor lengths;      // (B) int64 frames
  torch::Tensor keyframes;    // (B) int64 key-frames of each window
  torch::Tensor token_mask;   // (B, K) bool, K = the batch's most key-frames
  torch::Tensor frame_pos;    // (B, T) float, see above
  torch::Tensor token_pos;    // (B, K) float
  torch::Tensor token_query;  // (B, K) int64: learned query of each token
  torch::Tensor duration;     // (B, 1) float: length / the spec's frames
};

// raw: (B, T, D) raw features (padding allowed), lengths[b] <= T.
NetBatch MakeNetBatch(const WindowSpec& spec, const torch::Tensor& raw,
                      const std::vector<int>& lengths,
                      const torch::Tensor& mean, const torch::Tensor& std);

// Post-norm attention layer, batch-first: attention(query, context) with a
// residual and LayerNorm, then a ReLU feed-forward with residual and norm.
// key_bias: (B, 1, 1, L) added to the scores (-inf-like where masked).
struct AttentionLayerImpl : torch::nn::Module {
  AttentionLayerImpl(int channels, int heads, int feedforward);
  torch::Tensor forward(const torch::Tensor& query,
                        const torch::Tensor& context,
                        const torch::Tensor& key_bias);
  // The context's keys and values, split into heads (B, H, L, dh): a
  // context attended to more than once is projected once.
  std::pair<torch::Tensor, torch::Tensor> KeysValues(
      const torch::Tensor& context);
  torch::Tensor Attend(const torch::Tensor& query, const torch::Tensor& keys,
                       const torch::Tensor& values,
                       const torch::Tensor& key_bias);
  int heads;
  torch::nn::Linear q{nullptr}, k{nullptr}, v{nullptr}, o{nullptr};
  torch::nn::Linear ff1{nullptr}, ff2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
};
TORCH_MODULE(AttentionLayer);

struct Quantized {
  torch::Tensor straight_through;  // z_e + sg(z_q - z_e), (B, K, C)
  torch::Tensor indices;           // (B, K) int64
  torch::Tensor codebook_loss;     // ||sg[z_e] - z_q||^2 over real tokens
  torch::Tensor commit_loss;       // ||z_e - sg[z_q]||^2 over real tokens
  // Entropies (nats) of the soft code assignment: per real token, averaged,
  // and of the assignment averaged over the real tokens.
  torch::Tensor token_entropy, batch_entropy;
};

struct KeyframeNetImpl : torch::nn::Module {
  KeyframeNetImpl(const ModelConfig& config);

  // -> z_e (B, K, C); tokens past a window's key-frames are zero.
  torch::Tensor Encode(const NetBatch& b);
  Quantized Quantize(const torch::Tensor& z_e, const torch::Tensor& mask);
  // z: (B, K, C) -> normalised key poses (B, K, D), time logits (B, K-1).
  // With a relative trajectory the paths are already summed (ComposePath).
  std::pair<torch::Tensor, torch::Tensor> Decode(const torch::Tensor& z,
                                                 const torch::Tensor& mask);
  // Normalised poses whose ground (x, z) and heading channels hold steps
  // from the previous key pose (in its heading frame, in std units) ->
  // normalised poses holding positions relative to the window's first frame.
  torch::Tensor ComposePath(const torch::Tensor& steps);
  // Normalised key-frame times (B, K): t_0 = 0, t_{k-1} = 1 for a window of
  // k key-frames, each gap at least a tenth of a frame; 2 past k.
  torch::Tensor Times(const torch::Tensor& logits, const NetBatch& b);

  ModelConfig config;
  int dim, max_frames, max_keyframes;
  torch::nn::Linear embed{nullptr}, duration_embed{nullptr};
  torch::Tensor queries;
  AttentionLayer cross{nullptr};
  torch::nn::ModuleList self_layers{nullptr};
  torch::nn::Conv1d cnn1{nullptr}, cnn2{nullptr}, cnn3{nullptr},
      cnn_out{nullptr};
  torch::Tensor codebook;  // (K, C)
  // codebook_ema_decay > 0 only: decayed counts (K) and latent sums (K, C)
  // of the codes' assignments; codebook = code_sum / smoothed code_count.
  torch::Tensor code_count, code_sum;
  torch::nn::Conv1d dec1{nullptr}, dec2{nullptr};
  torch::Tensor mean, std;  // normalisation buffers (D)
};
TORCH_MODULE(KeyframeNet);

// Batched irregular interpolation of raw key poses (B, K, D) at times
// (B, K) to (B, T, D) raw features: bone directions by SLERP on the sphere,
// height, ground position and heading linearly. Differentiable in poses and
// times. Frame f of a window of n frames sits at f / (n - 1).
torch::Tensor InterpolateBatch(const torch::Tensor& key_poses,
                               const torch::Tensor& times,
                               const NetBatch& batch);

// Part positions (B, T, 22, 3) from raw window rows (B, T, D), as
// PositionsFromFeatures gives them, with the canonical bone lengths (leg
// lengths).
torch::Tensor PositionsBatch(const torch::Tensor& raw, double fps);

struct ForwardOutput {
  torch::Tensor reconstruction;  // normalised (B, T, D)
  torch::Tensor key_poses;       // normalised (B, K, D)
  torch::Tensor times;           // (B, K)
  torch::Tensor z_e;             // (B, K, C)
  torch::Tensor indices;         // (B, K) or undefined for AE
  // recon = feature MSE + position_loss_weight * position MSE (leg lengths^2)
  torch::Tensor recon_loss, feature_loss, position_loss;
  torch::Tensor codebook_loss, commit_loss, entropy;
  torch::Tensor token_entropy, batch_entropy;  // code assignment (Quantized)
};

ForwardOutput RunForward(KeyframeNet& net, const NetBatch& batch);

// Total training loss: recon + codebook (gradient-moved codes only) + beta *
// commit - lambda * entropy + code_usage_weight * (log(codebook_size) +
// token_entropy - batch_entropy).
torch::Tensor TotalLoss(const ForwardOutput& out, const ModelConfig& config,
                        double entropy_lambda);

// codebook_ema_decay > 0: folds one step's assignments (latents z (N, C),
// their codes idx (N)) into the running counts and sums, and sets each code
// to its running mean. Counts are Laplace-smoothed: an unused code stays put
// until its count decays to ~1e-5, then drifts to 0 (restarts come first).
void UpdateCodebookEma(KeyframeNet& net, const torch::Tensor& z,
                       const torch::Tensor& idx);

// Puts codes `which` at `vectors` (rows), as if each had been chosen once.
void ResetCodes(KeyframeNet& net, const torch::Tensor& which,
                const torch::Tensor& vectors);

}  // namespace mocapdb::model_internal
