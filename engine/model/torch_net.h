// LibTorch networks of the key-framing model. Internal to engine/model: only
// the model's .cc files and its tests include this (it pulls in torch).
#pragma once

#include <torch/torch.h>

#include "engine/model/features.h"
#include "engine/model/model_config.h"

namespace mocapdb::model_internal {

// (length, channels) sinusoids: sin at even channels, cos at odd ones.
torch::Tensor SinusoidalEncoding(int length, int channels);

// Post-norm attention layer, batch-first: attention(query, context) with a
// residual and LayerNorm, then a ReLU feed-forward with residual and norm.
// Self-attention passes the same tensor twice.
struct AttentionLayerImpl : torch::nn::Module {
  AttentionLayerImpl(int channels, int heads, int feedforward);
  torch::Tensor forward(const torch::Tensor& query,
                        const torch::Tensor& context);
  // The context's keys and values, split into heads (B, H, L, dh): a
  // context attended to more than once is projected once.
  std::pair<torch::Tensor, torch::Tensor> KeysValues(
      const torch::Tensor& context);
  torch::Tensor Attend(const torch::Tensor& query, const torch::Tensor& keys,
                       const torch::Tensor& values);
  int heads;
  torch::nn::Linear q{nullptr}, k{nullptr}, v{nullptr}, o{nullptr};
  torch::nn::Linear ff1{nullptr}, ff2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
};
TORCH_MODULE(AttentionLayer);

struct Quantized {
  torch::Tensor straight_through;  // z_e + sg(z_q - z_e), (B, KF, C)
  torch::Tensor indices;           // (B, KF) int64
  torch::Tensor codebook_loss;     // ||sg[z_e] - z_q||^2
  torch::Tensor commit_loss;       // ||z_e - sg[z_q]||^2
};

struct KeyframeNetImpl : torch::nn::Module {
  KeyframeNetImpl(const ModelConfig& config, int dim);

  // x: normalised features (B, T, D) -> z_e (B, KF, C).
  torch::Tensor Encode(const torch::Tensor& x);
  Quantized Quantize(const torch::Tensor& z_e);
  // z: (B, KF, C) -> normalised key poses (B, KF, D), time logits (B, KF-1).
  std::pair<torch::Tensor, torch::Tensor> Decode(const torch::Tensor& z);
  // Only the time logits (B, KF-1): the decoder's last output channel, for
  // encoding without computing the key poses.
  torch::Tensor TimeLogits(const torch::Tensor& z);
  // Normalised key-frame times (B, KF): t_0 = 0, t_KF-1 = 1, each gap at
  // least 0.1 frame: gap_i = g + (1 - (KF-1) g) softmax(logits)_i.
  torch::Tensor Times(const torch::Tensor& logits);

  ModelConfig config;
  int dim, frames, keyframes;
  torch::nn::Linear embed{nullptr};
  torch::Tensor queries, frame_pe, token_pe;
  AttentionLayer cross{nullptr};
  torch::nn::ModuleList self_layers{nullptr};
  torch::nn::Sequential cnn_encoder{nullptr};
  torch::Tensor codebook;  // (K, C)
  torch::nn::Conv1d dec1{nullptr}, dec2{nullptr};
  torch::Tensor mean, std;  // normalisation buffers (D)
};
TORCH_MODULE(KeyframeNet);

// Rotation helpers on trailing dimensions.
torch::Tensor Rot6dToMatrix(const torch::Tensor& r6);  // (...,6)->(...,3,3)
torch::Tensor MatrixToQuaternion(
    const torch::Tensor& m);  // (...,3,3)->(...,4) wxyz
torch::Tensor QuaternionToMatrix(const torch::Tensor& q);  // (...,4)->(...,3,3)

// Batched irregular SLERP of raw key poses (B, KF, D) at times (B, KF) to
// (B, T, D) raw features. Differentiable in poses and times.
torch::Tensor InterpolateBatch(const FeatureLayout& layout,
                               const torch::Tensor& key_poses,
                               const torch::Tensor& times, int frames);

struct ForwardOutput {
  torch::Tensor reconstruction;  // normalised (B, T, D)
  torch::Tensor key_poses;       // normalised (B, KF, D)
  torch::Tensor times;           // (B, KF)
  torch::Tensor z_e;             // (B, KF, C)
  torch::Tensor indices;         // (B, KF) or undefined for AE
  torch::Tensor recon_loss, codebook_loss, commit_loss, entropy;
};

// The whole model on normalised input x (B, T, D).
ForwardOutput RunForward(KeyframeNet& net, const FeatureLayout& layout,
                         const torch::Tensor& x);

// Total training loss: recon + codebook + beta * commit - lambda * entropy,
// where recon = MSE(rotation channels) + w * MSE(position channels).
torch::Tensor TotalLoss(const ForwardOutput& out, const ModelConfig& config,
                        double entropy_lambda);

}  // namespace mocapdb::model_internal
