#include "engine/model/torch_net.h"

#include <cmath>

namespace mocapdb::model_internal {

namespace F = torch::nn::functional;

namespace {

// Masked mean of `values` (B, T, ...) over the real entries of mask (B, T).
torch::Tensor MaskedMean(const torch::Tensor& values,
                         const torch::Tensor& mask) {
  torch::Tensor m = mask.to(values.dtype());
  while (m.dim() < values.dim()) m = m.unsqueeze(-1);
  const double per_entry =
      static_cast<double>(values.numel()) / std::max<int64_t>(1, mask.numel());
  return (values * m).sum() / (m.sum() * per_entry).clamp_min(1.0);
}

torch::Tensor KeyBias(const torch::Tensor& mask) {
  return torch::where(mask, torch::zeros({}), torch::full({}, -1e9))
      .to(torch::kFloat)
      .unsqueeze(1)
      .unsqueeze(1);
}

// Rotation of (B, T, ..., 3) vectors about +Y by angle (B, T): +Z goes to
// (sin a, 0, cos a), as in features.cc.
torch::Tensor TurnY(const torch::Tensor& v, const torch::Tensor& angle) {
  torch::Tensor c = torch::cos(angle), s = torch::sin(angle);
  while (c.dim() < v.dim() - 1) {
    c = c.unsqueeze(-1);
    s = s.unsqueeze(-1);
  }
  const torch::Tensor x = v.select(-1, 0), y = v.select(-1, 1),
                      z = v.select(-1, 2);
  return torch::stack({c * x + s * z, y, -s * x + c * z}, -1);
}

}  // namespace

torch::Tensor SinusoidalEncoding(const torch::Tensor& positions, int channels) {
  const torch::Tensor c = torch::arange(channels, torch::kFloat);
  const torch::Tensor i = torch::floor(c / 2);
  const torch::Tensor inv_freq = torch::pow(10000.0, -2.0 * i / channels);
  const torch::Tensor angle = positions.unsqueeze(-1) * inv_freq;
  const torch::Tensor even = (c.remainder(2) == 0);
  return torch::where(even, torch::sin(angle), torch::cos(angle));
}

NetBatch MakeNetBatch(const WindowSpec& spec, const torch::Tensor& raw,
                      const std::vector<int>& lengths,
                      const torch::Tensor& mean, const torch::Tensor& std) {
  NetBatch b;
  const int64_t n = raw.size(0), t = raw.size(1);
  const int kmax = spec.keyframes();
  std::vector<int64_t> len(lengths.begin(), lengths.end());
  std::vector<int64_t> kf(n);
  int64_t k = 2;
  for (int64_t i = 0; i < n; ++i) {
    kf[i] = spec.KeyframesFor(lengths[i]);
    k = std::max(k, kf[i]);
  }
  b.lengths = torch::tensor(len, torch::kLong);
  b.keyframes = torch::tensor(kf, torch::kLong);
  const torch::Tensor frame = torch::arange(t, torch::kLong).unsqueeze(0);
  b.frame_mask = frame < b.lengths.unsqueeze(1);
  const torch::Tensor token = torch::arange(k, torch::kLong).unsqueeze(0);
  b.token_mask = token < b.keyframes.unsqueeze(1);
  // Positions in frames of the longest window: a full window's frames sit
  // at 0, 1, ..., T - 1 and its tokens spread over the same range.
  const double top = spec.frames() - 1;
  const torch::Tensor span =
      top / (b.lengths - 1).clamp_min(1).to(torch::kFloat);
  b.frame_pos = (frame.to(torch::kFloat) * span.unsqueeze(1)).clamp_max(top);
  const torch::Tensor tspan =
      top / (b.keyframes - 1).clamp_min(1).to(torch::kFloat);
  b.token_pos = (token.to(torch::kFloat) * tspan.unsqueeze(1)).clamp_max(top);
  b.token_query = torch::round(b.token_pos * ((kmax - 1) / top))
                      .to(torch::kLong)
                      .clamp(0, kmax - 1);
  b.duration = (b.lengths.to(torch::kFloat) / spec.frames()).unsqueeze(1);
  b.x = ((raw - mean) / std) * b.frame_mask.unsqueeze(-1).to(torch::kFloat);
  return b;
}

AttentionLayerImpl::AttentionLayerImpl(int channels, int heads_,
                                       int feedforward)
    : heads(heads_) {
  q = register_module("q", torch::nn::Linear(channels, channels));
  k = register_module("k", torch::nn::Linear(channels, channels));
  v = register_module("v", torch::nn::Linear(channels, channels));
  o = register_module("o", torch::nn::Linear(channels, channels));
  ff1 = register_module("ff1", torch::nn::Linear(channels, feedforward));
  ff2 = register_module("ff2", torch::nn::Linear(feedforward, channels));
  norm1 = register_module(
      "norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels})));
  norm2 = register_module(
      "norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({channels})));
}

std::pair<torch::Tensor, torch::Tensor> AttentionLayerImpl::KeysValues(
    const torch::Tensor& context) {
  const int64_t b = context.size(0), lk = context.size(1);
  const int64_t c = context.size(2), dh = c / heads;
  return {k(context).view({b, lk, heads, dh}).transpose(1, 2),
          v(context).view({b, lk, heads, dh}).transpose(1, 2)};
}

torch::Tensor AttentionLayerImpl::Attend(const torch::Tensor& query,
                                         const torch::Tensor& kh,
                                         const torch::Tensor& vh,
                                         const torch::Tensor& key_bias) {
  const int64_t b = query.size(0), lq = query.size(1);
  const int64_t c = query.size(2), dh = c / heads;
  const torch::Tensor qh = q(query).view({b, lq, heads, dh}).transpose(1, 2);
  const torch::Tensor attn =
      torch::softmax(torch::matmul(qh, kh.transpose(-2, -1)) /
                             std::sqrt(static_cast<double>(dh)) +
                         key_bias,
                     -1);
  const torch::Tensor mixed =
      torch::matmul(attn, vh).transpose(1, 2).reshape({b, lq, c});
  torch::Tensor x = norm1(query + o(mixed));
  return norm2(x + ff2(torch::relu(ff1(x))));
}

torch::Tensor AttentionLayerImpl::forward(const torch::Tensor& query,
                                          const torch::Tensor& context,
                                          const torch::Tensor& key_bias) {
  auto [kh, vh] = KeysValues(context);
  return Attend(query, kh, vh, key_bias);
}

KeyframeNetImpl::KeyframeNetImpl(const ModelConfig& cfg)
    : config(cfg),
      dim(kFeatureDim),
      max_frames(cfg.window.frames()),
      max_keyframes(cfg.window.keyframes()) {
  const int c = cfg.channels;
  if (cfg.is_transformer()) {
    embed = register_module("embed", torch::nn::Linear(dim, c));
    duration_embed = register_module("duration_embed", torch::nn::Linear(1, c));
    queries = register_parameter("queries", torch::randn({max_keyframes, c}));
    cross = register_module(
        "cross", AttentionLayer(c, cfg.cross_heads, cfg.feedforward));
    self_layers = register_module("self_layers", torch::nn::ModuleList());
    for (int i = 0; i < cfg.self_layers; ++i) {
      self_layers->push_back(
          AttentionLayer(c, cfg.self_heads, cfg.feedforward));
    }
  } else {
    // Baseline: 1D convolutions over time (two of them strided), then each
    // key-frame token averages its share of the window's frames.
    using torch::nn::Conv1dOptions;
    cnn1 = register_module(
        "cnn1", torch::nn::Conv1d(Conv1dOptions(dim, c, 5).padding(2)));
    cnn2 = register_module(
        "cnn2", torch::nn::Conv1d(Conv1dOptions(c, c, 5).stride(2).padding(2)));
    cnn3 = register_module(
        "cnn3", torch::nn::Conv1d(Conv1dOptions(c, c, 5).stride(2).padding(2)));
    cnn_out =
        register_module("cnn_out", torch::nn::Conv1d(Conv1dOptions(c, c, 1)));
  }
  if (cfg.uses_vq()) {
    codebook =
        register_parameter("codebook", torch::randn({cfg.codebook_size, c}));
  }
  const int kernel = cfg.decoder_kernel;
  dec1 = register_module(
      "dec1",
      torch::nn::Conv1d(torch::nn::Conv1dOptions(c, cfg.decoder_hidden, kernel)
                            .padding(kernel / 2)));
  dec2 = register_module(
      "dec2", torch::nn::Conv1d(
                  torch::nn::Conv1dOptions(cfg.decoder_hidden, dim + 1, kernel)
                      .padding(kernel / 2)));
  mean = register_buffer("mean", torch::zeros({dim}));
  std = register_buffer("std", torch::ones({dim}));
  if (cfg.uses_vq() && cfg.codebook_ema_decay > 0) {
    // The codes follow their latents' running means, not a gradient.
    codebook.set_requires_grad(false);
    code_count =
        register_buffer("code_count", torch::ones({cfg.codebook_size}));
    code_sum = register_buffer("code_sum", codebook.detach().clone());
  }
}

torch::Tensor KeyframeNetImpl::Encode(const NetBatch& b) {
  const int c = config.channels;
  const torch::Tensor token_mask_f =
      b.token_mask.unsqueeze(-1).to(torch::kFloat);
  if (!config.is_transformer()) {
    // Each layer's outputs past the window's (reduced) length are zeroed,
    // so padding never reaches a real frame through the kernels' overlap.
    const auto masked = [](const torch::Tensor& h, const torch::Tensor& len) {
      const torch::Tensor keep =
          torch::arange(h.size(2), torch::kLong).unsqueeze(0) <
          len.unsqueeze(1);
      return h * keep.unsqueeze(1).to(torch::kFloat);
    };
    const torch::Tensor len1 = b.lengths;
    const torch::Tensor len2 = torch::floor_divide(len1 - 1, 2) + 1;
    const torch::Tensor len3 = torch::floor_divide(len2 - 1, 2) + 1;
    torch::Tensor h = masked(torch::relu(cnn1(b.x.transpose(1, 2))), len1);
    h = masked(torch::relu(cnn2(h)), len2);
    h = masked(torch::relu(cnn3(h)), len3);  // (B, C, T') T' = ceil(T / 4)
    const int64_t tq = h.size(2);
    // Token i of k averages the reduced frames whose centre falls in
    // [i / k, (i + 1) / k) of the window's real (reduced) length.
    const torch::Tensor reduced = len3.to(torch::kFloat);  // (B)
    const torch::Tensor centre =
        (torch::arange(tq, torch::kFloat).unsqueeze(0) + 0.5) /
        reduced.unsqueeze(1);  // (B, T')
    const torch::Tensor k_f = b.keyframes.to(torch::kFloat).unsqueeze(1);
    const torch::Tensor bin =
        torch::floor(centre * k_f).clamp_max(k_f - 1);  // (B, T')
    const int64_t kmax = b.token_mask.size(1);
    const torch::Tensor tokens = torch::arange(kmax, torch::kFloat);
    torch::Tensor w = (bin.unsqueeze(1) == tokens.view({1, -1, 1}))
                          .to(torch::kFloat);  // (B, K, T')
    w = w * (centre.unsqueeze(1) < 1.0).to(torch::kFloat);
    w = w / w.sum(-1, true).clamp_min(1.0);
    const torch::Tensor pooled = torch::matmul(w, h.transpose(1, 2));
    return cnn_out(pooled.transpose(1, 2)).transpose(1, 2) * token_mask_f;
  }
  // Windows of one length (most batches) share their encodings.
  const bool one_length = (b.lengths == b.lengths[0]).all().item<bool>();
  const torch::Tensor frame_pe =
      one_length ? SinusoidalEncoding(b.frame_pos.narrow(0, 0, 1), c)
                 : SinusoidalEncoding(b.frame_pos, c);
  const torch::Tensor token_pe =
      one_length ? SinusoidalEncoding(b.token_pos.narrow(0, 0, 1), c)
                 : SinusoidalEncoding(b.token_pos, c);
  const torch::Tensor e = embed(b.x) + frame_pe;
  torch::Tensor tokens =
      queries.index_select(0, b.token_query.reshape({-1}))
          .view({b.token_query.size(0), b.token_query.size(1), c}) +
      duration_embed(b.duration).unsqueeze(1);
  const torch::Tensor frame_bias = KeyBias(b.frame_mask);
  const torch::Tensor token_bias = KeyBias(b.token_mask);
  // Two rounds of cross- then self-attention; the rounds share weights, so
  // the frames' keys and values are the same in both.
  auto [frame_keys, frame_values] = cross->KeysValues(e);
  for (int round = 0; round < 2; ++round) {
    tokens =
        cross->Attend(tokens + token_pe, frame_keys, frame_values, frame_bias);
    for (const auto& layer : *self_layers) {
      const torch::Tensor t = tokens + token_pe;
      tokens = layer->as<AttentionLayer>()->forward(t, t, token_bias);
    }
  }
  return tokens * token_mask_f;
}

Quantized KeyframeNetImpl::Quantize(const torch::Tensor& z_e,
                                    const torch::Tensor& mask) {
  const torch::Tensor flat = z_e.reshape({-1, z_e.size(2)});
  const torch::Tensor d = flat.pow(2).sum(1, true) -
                          2 * torch::matmul(flat, codebook.t()) +
                          codebook.pow(2).sum(1).unsqueeze(0);
  const torch::Tensor idx = d.argmin(1);
  const torch::Tensor z_q = codebook.index_select(0, idx).view_as(z_e);
  Quantized out;
  out.indices = idx.view({z_e.size(0), z_e.size(1)});
  out.codebook_loss = MaskedMean((z_q - z_e.detach()).pow(2), mask);
  out.commit_loss = MaskedMean((z_e - z_q.detach()).pow(2), mask);
  out.straight_through = z_e + (z_q - z_e).detach();
  // A training term only: encoding skips it.
  if (config.code_usage_weight > 0 && is_training()) {
    const torch::Tensor real = mask.reshape({-1});
    const torch::Tensor dr = d.index({real});  // (N, codes)
    const torch::Tensor nearest = std::get<0>(dr.min(1));
    const torch::Tensor tau =
        (config.code_temperature * nearest.mean()).detach().clamp_min(1e-6);
    const torch::Tensor logits = -(dr - nearest.detach().unsqueeze(1)) / tau;
    const torch::Tensor logp = torch::log_softmax(logits, 1);
    const torch::Tensor p = logp.exp();
    out.token_entropy = -(p * logp).sum(1).mean();
    const torch::Tensor mean_p = p.mean(0);
    out.batch_entropy = -(mean_p * torch::log(mean_p.clamp_min(1e-12))).sum();
  } else {
    out.token_entropy = torch::zeros({});
    out.batch_entropy = torch::zeros({});
  }
  return out;
}

std::pair<torch::Tensor, torch::Tensor> KeyframeNetImpl::Decode(
    const torch::Tensor& z, const torch::Tensor& mask) {
  const torch::Tensor m = mask.unsqueeze(1).to(torch::kFloat);  // (B, 1, K)
  const torch::Tensor h = torch::relu(dec1(z.transpose(1, 2) * m)) * m;
  const torch::Tensor y = dec2(h).transpose(1, 2);
  const int64_t k = z.size(1);
  torch::Tensor poses = y.narrow(2, 0, dim);
  if (config.trajectory == Trajectory::kRelative) poses = ComposePath(poses);
  return {poses, y.select(2, dim).narrow(1, 0, k - 1)};
}

torch::Tensor KeyframeNetImpl::ComposePath(const torch::Tensor& steps) {
  const int64_t k = steps.size(1);
  const torch::Tensor path_std = std.narrow(0, kFeatureGround, 3);
  const torch::Tensor path_mean = mean.narrow(0, kFeatureGround, 3);
  // The first key pose sits at the window's first frame: origin, heading 0.
  const torch::Tensor after_first =
      (torch::arange(k) > 0).to(torch::kFloat).view({1, k, 1});
  const torch::Tensor step =
      steps.narrow(2, kFeatureGround, 3) * path_std * after_first;
  const torch::Tensor turn = step.select(2, 2);  // radians
  const torch::Tensor heading = torch::cumsum(turn, 1);
  const torch::Tensor before = heading - turn;  // the previous pose's
  const torch::Tensor c = torch::cos(before), s = torch::sin(before);
  const torch::Tensor dx = step.select(2, 0), dz = step.select(2, 1);
  // As TurnY: the previous pose's heading frame -> the window's.
  const torch::Tensor x = torch::cumsum(c * dx + s * dz, 1);
  const torch::Tensor zz = torch::cumsum(-s * dx + c * dz, 1);
  const torch::Tensor path =
      (torch::stack({x, zz, heading}, 2) - path_mean) / path_std;
  return torch::cat({steps.narrow(2, 0, kFeatureGround), path,
                     steps.narrow(2, kFeatureBones, dim - kFeatureBones)},
                    2);
}

torch::Tensor KeyframeNetImpl::Times(const torch::Tensor& logits,
                                     const NetBatch& b) {
  const int64_t n = b.token_mask.size(0), k = b.token_mask.size(1);
  const torch::Tensor index = torch::arange(k, torch::kFloat).unsqueeze(0);
  const torch::Tensor kf = b.keyframes.to(torch::kFloat).unsqueeze(1);
  torch::Tensor times;
  if (config.spacing == Spacing::kUniform) {
    times = index / (kf - 1);
  } else {
    // Every gap keeps at least a tenth of a frame, so times stay strictly
    // increasing in float even when the softmax saturates.
    const torch::Tensor gap_mask = b.token_mask.narrow(1, 1, k - 1);
    const torch::Tensor min_gap =
        (0.1 / (b.lengths - 1).clamp_min(1).to(torch::kFloat)).unsqueeze(1);
    const torch::Tensor p =
        torch::softmax(logits.masked_fill(gap_mask.logical_not(), -1e9), 1);
    const torch::Tensor gaps =
        torch::where(gap_mask, min_gap + (1.0 - (kf - 1) * min_gap) * p,
                     torch::zeros_like(p));
    times = torch::cat({torch::zeros({n, 1}), torch::cumsum(gaps, 1)}, 1);
    // The last real key-frame at exactly 1.
    times = torch::where(index == kf - 1, torch::ones_like(times), times);
  }
  return torch::where(b.token_mask, times, torch::full_like(times, 2.0));
}

torch::Tensor InterpolateBatch(const torch::Tensor& key_poses,
                               const torch::Tensor& times,
                               const NetBatch& batch) {
  const int64_t b = key_poses.size(0), kf = key_poses.size(1);
  const int64_t frames = batch.frame_mask.size(1);
  const torch::Tensor tau =
      (torch::arange(frames, torch::kFloat).unsqueeze(0) /
       (batch.lengths - 1).clamp_min(1).to(torch::kFloat).unsqueeze(1))
          .clamp_max(1.0)
          .contiguous();
  // Left key-frame: how many inner key-frame times are <= tau (times past a
  // window's key-frames are 2, never counted).
  torch::Tensor left;
  if (kf > 2) {
    left = torch::searchsorted(times.narrow(1, 1, kf - 2).contiguous(), tau,
                               /*out_int32=*/false, /*right=*/true);
  } else {
    left = torch::zeros({b, frames}, torch::kLong);
  }
  const torch::Tensor right = left + 1;
  const torch::Tensor t_left = times.gather(1, left);
  const torch::Tensor t_right = times.gather(1, right);
  const torch::Tensor span = t_right - t_left;
  const torch::Tensor alpha = torch::where(
      span > 1e-6, ((tau - t_left) / span.clamp_min(1e-6)).clamp(0, 1),
      torch::zeros_like(span));

  // Bone directions: SLERP on the sphere between consecutive key poses,
  // what it needs computed once per pair (K - 1) rather than per frame.
  const torch::Tensor dirs =
      F::normalize(key_poses.narrow(2, kFeatureBones, 3 * kNumBones)
                       .reshape({b, kf, kNumBones, 3}),
                   F::NormalizeFuncOptions().dim(-1).eps(1e-9));
  const torch::Tensor d0 = dirs.narrow(1, 0, kf - 1);
  const torch::Tensor d1 = dirs.narrow(1, 1, kf - 1);
  const torch::Tensor dot = (d0 * d1).sum(-1, true);
  // Nearly equal (or opposite) directions: normalised lerp; the other
  // branch gets a harmless angle there so no NaN reaches the gradients.
  const torch::Tensor near = (dot > 1 - 1e-5).logical_or(dot < -1 + 1e-5);
  // acos is fed a safe value where it is not used: its gradient at +-1 is
  // infinite, and where() would multiply that by 0 into a NaN.
  const torch::Tensor safe_dot =
      torch::where(near, torch::zeros_like(dot), dot);
  const torch::Tensor theta =
      torch::where(near, torch::full_like(dot, 0.5), torch::acos(safe_dot));
  const torch::Tensor inv_sin = 1 / torch::sin(theta);
  const torch::Tensor pair =
      torch::cat({d0, d1, theta, inv_sin, near.to(torch::kFloat)}, -1);
  const int64_t width = pair.size(-1);  // 9
  const torch::Tensor per_frame = pair.gather(
      1, left.view({b, frames, 1, 1}).expand({b, frames, kNumBones, width}));
  const torch::Tensor f0 = per_frame.narrow(-1, 0, 3);
  const torch::Tensor f1 = per_frame.narrow(-1, 3, 3);
  const torch::Tensor f_theta = per_frame.narrow(-1, 6, 1);
  const torch::Tensor f_inv_sin = per_frame.narrow(-1, 7, 1);
  const torch::Tensor f_near = per_frame.narrow(-1, 8, 1) > 0.5;
  const torch::Tensor a = alpha.view({b, frames, 1, 1});
  const torch::Tensor w0 =
      torch::where(f_near, 1 - a, torch::sin((1 - a) * f_theta) * f_inv_sin);
  const torch::Tensor w1 =
      torch::where(f_near, a, torch::sin(a * f_theta) * f_inv_sin);
  const torch::Tensor bones =
      F::normalize(w0 * f0 + w1 * f1,
                   F::NormalizeFuncOptions().dim(-1).eps(1e-9))
          .reshape({b, frames, 3 * kNumBones});

  const torch::Tensor traj = key_poses.narrow(2, 0, kFeatureBones);
  const torch::Tensor idx =
      left.unsqueeze(-1).expand({b, frames, kFeatureBones});
  const torch::Tensor a1 = alpha.unsqueeze(-1);
  const torch::Tensor lerped =
      (1 - a1) * traj.gather(1, idx) + a1 * traj.gather(1, idx + 1);
  return torch::cat({lerped, bones}, 2);
}

torch::Tensor PositionsBatch(const torch::Tensor& raw, double) {
  // reach[p][b]: the length of bone b when it lies on the path from the
  // pelvis to part p, else 0; positions are then one matrix product.
  // Made outside inference mode whatever the first caller's mode: an
  // inference tensor cannot be saved for backward, so a process that
  // encoded first (a library user, a test binary) could not train after.
  static const torch::Tensor reach = [] {
    c10::InferenceMode normal(false);
    torch::Tensor r = torch::zeros({kNumBodyParts, kNumBones});
    auto a = r.accessor<float, 2>();
    for (int p = 1; p < kNumBodyParts; ++p) {
      for (int q = p; q > 0; q = BoneParentPart(q - 1)) {
        a[p][q - 1] = static_cast<float>(CanonicalBoneLengths()[q - 1]);
      }
    }
    return r;
  }();
  const int64_t b = raw.size(0), t = raw.size(1);
  const torch::Tensor heading = raw.select(2, kFeatureHeading);  // (B, T)
  const torch::Tensor dirs =
      TurnY(F::normalize(raw.narrow(2, kFeatureBones, 3 * kNumBones)
                             .reshape({b, t, kNumBones, 3}),
                         F::NormalizeFuncOptions().dim(-1).eps(1e-9)),
            heading);
  const torch::Tensor pelvis = torch::stack(
      {raw.select(2, kFeatureGround), raw.select(2, kFeatureHeight),
       raw.select(2, kFeatureGround + 1)},
      -1);
  return torch::matmul(reach, dirs) + pelvis.unsqueeze(2);
}

ForwardOutput RunForward(KeyframeNet& net, const NetBatch& batch) {
  ForwardOutput out;
  out.z_e = net->Encode(batch);
  torch::Tensor z = out.z_e;
  if (net->config.uses_vq()) {
    Quantized qz = net->Quantize(out.z_e, batch.token_mask);
    z = qz.straight_through;
    out.indices = qz.indices;
    out.codebook_loss = qz.codebook_loss;
    out.commit_loss = qz.commit_loss;
    out.token_entropy = qz.token_entropy;
    out.batch_entropy = qz.batch_entropy;
  } else {
    out.codebook_loss = torch::zeros({});
    out.commit_loss = torch::zeros({});
    out.token_entropy = torch::zeros({});
    out.batch_entropy = torch::zeros({});
  }
  auto [poses, logits] = net->Decode(z, batch.token_mask);
  out.key_poses = poses;
  out.times = net->Times(logits, batch);
  const torch::Tensor raw_poses = poses * net->std + net->mean;
  const torch::Tensor raw = InterpolateBatch(raw_poses, out.times, batch);
  out.reconstruction = (raw - net->mean) / net->std;
  out.feature_loss =
      MaskedMean((out.reconstruction - batch.x).pow(2), batch.frame_mask);
  const double fps = net->config.window.fps;
  if (net->config.position_loss_weight > 0) {
    torch::Tensor truth;
    {
      // The truth's positions need no gradient.
      torch::NoGradGuard no_grad;
      truth = PositionsBatch(batch.x * net->std + net->mean, fps);
    }
    const torch::Tensor diff = PositionsBatch(raw, fps) - truth;
    // Mean squared distance per part and frame (sum over x, y, z).
    out.position_loss = 3 * MaskedMean(diff.pow(2), batch.frame_mask);
  } else {
    out.position_loss = torch::zeros({});
  }
  out.recon_loss =
      out.feature_loss + net->config.position_loss_weight * out.position_loss;
  if (net->config.spacing == Spacing::kLearned) {
    const int64_t k = batch.token_mask.size(1);
    const torch::Tensor gap_mask = batch.token_mask.narrow(1, 1, k - 1);
    const torch::Tensor p =
        torch::softmax(logits.masked_fill(gap_mask.logical_not(), -1e9), 1);
    // Entropy of the spacing over each window's real gaps, as a fraction of
    // its maximum log(k - 1), so windows of any length weigh the same.
    const torch::Tensor h =
        -(p * torch::log(p.clamp_min(1e-12))).sum(1) /
        torch::log((batch.keyframes - 1).to(torch::kFloat).clamp_min(2));
    out.entropy = h.mean();
  } else {
    out.entropy = torch::zeros({});
  }
  return out;
}

torch::Tensor TotalLoss(const ForwardOutput& out, const ModelConfig& config,
                        double entropy_lambda) {
  torch::Tensor loss = out.recon_loss + config.beta * out.commit_loss -
                       entropy_lambda * out.entropy;
  // With running-mean codes the codebook loss has nothing to move.
  if (config.codebook_ema_decay == 0) loss = loss + out.codebook_loss;
  if (config.code_usage_weight > 0) {
    // Offset by the most the batch entropy can be, so the term (and the
    // total the divergence guard compares with its recent median) is >= 0.
    const double most = std::log(static_cast<double>(config.codebook_size));
    loss = loss + config.code_usage_weight *
                      (most + out.token_entropy - out.batch_entropy);
  }
  return loss;
}

void UpdateCodebookEma(KeyframeNet& net, const torch::Tensor& z,
                       const torch::Tensor& idx) {
  torch::NoGradGuard no_grad;
  const double decay = net->config.codebook_ema_decay;
  const int64_t codes = net->config.codebook_size;
  const torch::Tensor counts =
      torch::bincount(idx, {}, codes).to(torch::kFloat);
  const torch::Tensor sums =
      torch::zeros({codes, z.size(1)}).index_add_(0, idx, z.to(torch::kFloat));
  net->code_count.mul_(decay).add_(counts, 1 - decay);
  net->code_sum.mul_(decay).add_(sums, 1 - decay);
  constexpr double kEps = 1e-5;
  const torch::Tensor n = net->code_count.sum();
  const torch::Tensor smoothed =
      (net->code_count + kEps) / (n + codes * kEps) * n;
  net->codebook.copy_(net->code_sum / smoothed.unsqueeze(1));
}

void ResetCodes(KeyframeNet& net, const torch::Tensor& which,
                const torch::Tensor& vectors) {
  torch::NoGradGuard no_grad;
  net->codebook.index_copy_(0, which, vectors);
  if (net->code_count.defined()) {
    net->code_count.index_fill_(0, which, 1.0);
    net->code_sum.index_copy_(0, which, vectors);
  }
}

}  // namespace mocapdb::model_internal
