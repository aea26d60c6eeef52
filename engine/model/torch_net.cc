#include "engine/model/torch_net.h"

#include <cmath>

namespace mocapdb::model_internal {

namespace F = torch::nn::functional;

torch::Tensor SinusoidalEncoding(int length, int channels) {
  torch::Tensor pe = torch::zeros({length, channels});
  auto acc = pe.accessor<float, 2>();
  for (int pos = 0; pos < length; ++pos) {
    for (int c = 0; c < channels; ++c) {
      const int i = c / 2;
      const double angle =
          pos / std::pow(10000.0, 2.0 * i / static_cast<double>(channels));
      acc[pos][c] =
          static_cast<float>(c % 2 == 0 ? std::sin(angle) : std::cos(angle));
    }
  }
  return pe;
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
                                         const torch::Tensor& vh) {
  const int64_t b = query.size(0), lq = query.size(1);
  const int64_t c = query.size(2), dh = c / heads;
  const torch::Tensor qh = q(query).view({b, lq, heads, dh}).transpose(1, 2);
  const torch::Tensor attn =
      torch::softmax(torch::matmul(qh, kh.transpose(-2, -1)) /
                         std::sqrt(static_cast<double>(dh)),
                     -1);
  const torch::Tensor mixed =
      torch::matmul(attn, vh).transpose(1, 2).reshape({b, lq, c});
  torch::Tensor x = norm1(query + o(mixed));
  return norm2(x + ff2(torch::relu(ff1(x))));
}

torch::Tensor AttentionLayerImpl::forward(const torch::Tensor& query,
                                          const torch::Tensor& context) {
  auto [kh, vh] = KeysValues(context);
  return Attend(query, kh, vh);
}

KeyframeNetImpl::KeyframeNetImpl(const ModelConfig& cfg, int dim_)
    : config(cfg),
      dim(dim_),
      frames(cfg.window.frames()),
      keyframes(cfg.window.keyframes()) {
  const int c = cfg.channels;
  if (cfg.is_transformer()) {
    embed = register_module("embed", torch::nn::Linear(dim, c));
    queries = register_parameter("queries", torch::randn({keyframes, c}));
    frame_pe = register_buffer("frame_pe", SinusoidalEncoding(frames, c));
    token_pe = register_buffer("token_pe", SinusoidalEncoding(keyframes, c));
    cross = register_module(
        "cross", AttentionLayer(c, cfg.cross_heads, cfg.feedforward));
    self_layers = register_module("self_layers", torch::nn::ModuleList());
    for (int i = 0; i < cfg.self_layers; ++i) {
      self_layers->push_back(
          AttentionLayer(c, cfg.self_heads, cfg.feedforward));
    }
  } else {
    // Baseline: strided 1D convolutions over time, pooled to KF tokens.
    using torch::nn::Conv1dOptions;
    cnn_encoder = register_module(
        "cnn_encoder",
        torch::nn::Sequential(
            torch::nn::Conv1d(Conv1dOptions(dim, c, 5).padding(2)),
            torch::nn::ReLU(),
            torch::nn::Conv1d(Conv1dOptions(c, c, 5).stride(2).padding(2)),
            torch::nn::ReLU(),
            torch::nn::Conv1d(Conv1dOptions(c, c, 5).stride(2).padding(2)),
            torch::nn::ReLU(),
            torch::nn::AdaptiveAvgPool1d(
                torch::nn::AdaptiveAvgPool1dOptions(keyframes)),
            torch::nn::Conv1d(Conv1dOptions(c, c, 1))));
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
}

torch::Tensor KeyframeNetImpl::Encode(const torch::Tensor& x) {
  if (!config.is_transformer()) {
    return cnn_encoder->forward(x.transpose(1, 2)).transpose(1, 2);
  }
  const int64_t b = x.size(0);
  const torch::Tensor e = embed(x) + frame_pe;
  torch::Tensor tokens = queries.unsqueeze(0).expand({b, keyframes, -1});
  // Two rounds of cross- then self-attention; the rounds share weights, so
  // the frames' keys and values are the same in both.
  auto [frame_keys, frame_values] = cross->KeysValues(e);
  for (int round = 0; round < 2; ++round) {
    tokens = cross->Attend(tokens + token_pe, frame_keys, frame_values);
    for (const auto& layer : *self_layers) {
      const torch::Tensor t = tokens + token_pe;
      tokens = layer->as<AttentionLayer>()->forward(t, t);
    }
  }
  return tokens;
}

Quantized KeyframeNetImpl::Quantize(const torch::Tensor& z_e) {
  const torch::Tensor flat = z_e.reshape({-1, z_e.size(2)});
  const torch::Tensor d = flat.pow(2).sum(1, true) -
                          2 * torch::matmul(flat, codebook.t()) +
                          codebook.pow(2).sum(1).unsqueeze(0);
  const torch::Tensor idx = d.argmin(1);
  const torch::Tensor z_q = codebook.index_select(0, idx).view_as(z_e);
  Quantized out;
  out.indices = idx.view({z_e.size(0), z_e.size(1)});
  out.codebook_loss = F::mse_loss(z_q, z_e.detach());
  out.commit_loss = F::mse_loss(z_e, z_q.detach());
  out.straight_through = z_e + (z_q - z_e).detach();
  return out;
}

std::pair<torch::Tensor, torch::Tensor> KeyframeNetImpl::Decode(
    const torch::Tensor& z) {
  const torch::Tensor y =
      dec2(torch::relu(dec1(z.transpose(1, 2)))).transpose(1, 2);
  return {y.narrow(2, 0, dim), y.select(2, dim).narrow(1, 0, keyframes - 1)};
}

torch::Tensor KeyframeNetImpl::TimeLogits(const torch::Tensor& z) {
  if (config.spacing == Spacing::kUniform) {
    return torch::zeros({z.size(0), keyframes - 1});  // unused by Times
  }
  const torch::Tensor h = torch::relu(dec1(z.transpose(1, 2)));
  const torch::Tensor row = F::conv1d(h, dec2->weight.narrow(0, dim, 1),
                                      F::Conv1dFuncOptions()
                                          .bias(dec2->bias.narrow(0, dim, 1))
                                          .padding(config.decoder_kernel / 2));
  return row.select(1, 0).narrow(1, 0, keyframes - 1);
}

torch::Tensor KeyframeNetImpl::Times(const torch::Tensor& logits) {
  const int64_t b = logits.size(0);
  if (config.spacing == Spacing::kUniform) {
    return torch::linspace(0, 1, keyframes).unsqueeze(0).expand({b, -1});
  }
  // Every gap keeps at least a tenth of a frame, so times stay strictly
  // increasing in float even when the softmax saturates.
  const double min_gap = 0.1 / (frames - 1);
  const torch::Tensor gaps =
      min_gap + (1.0 - (keyframes - 1) * min_gap) * torch::softmax(logits, 1);
  const torch::Tensor cumulative = torch::cumsum(gaps, 1);
  return torch::cat(
      {torch::zeros({b, 1}), cumulative.narrow(1, 0, keyframes - 2),
       torch::ones({b, 1})},
      1);
}

torch::Tensor Rot6dToMatrix(const torch::Tensor& r6) {
  const torch::Tensor a1 = r6.narrow(-1, 0, 3), a2 = r6.narrow(-1, 3, 3);
  const torch::Tensor b1 = F::normalize(a1, F::NormalizeFuncOptions().dim(-1));
  const torch::Tensor b2 = F::normalize(a2 - (b1 * a2).sum(-1, true) * b1,
                                        F::NormalizeFuncOptions().dim(-1));
  const torch::Tensor b3 = torch::cross(b1, b2, -1);
  return torch::stack({b1, b2, b3}, -1);  // columns
}

torch::Tensor MatrixToQuaternion(const torch::Tensor& m) {
  auto e = [&](int r, int c) { return m.select(-2, r).select(-1, c); };
  const torch::Tensor m00 = e(0, 0), m11 = e(1, 1), m22 = e(2, 2);
  const torch::Tensor m01 = e(0, 1), m10 = e(1, 0), m02 = e(0, 2);
  const torch::Tensor m20 = e(2, 0), m12 = e(1, 2), m21 = e(2, 1);
  const torch::Tensor trace_w = 1 + m00 + m11 + m22;
  const torch::Tensor trace_x = 1 + m00 - m11 - m22;
  const torch::Tensor trace_y = 1 - m00 + m11 - m22;
  const torch::Tensor trace_z = 1 - m00 - m11 + m22;
  auto s = [](const torch::Tensor& t) {
    return 2 * torch::sqrt(t.clamp_min(1e-8));
  };
  const torch::Tensor sw = s(trace_w), sx = s(trace_x), sy = s(trace_y),
                      sz = s(trace_z);
  // The four textbook candidates; each is accurate where its trace is large.
  const torch::Tensor cw = torch::stack(
      {sw / 4, (m21 - m12) / sw, (m02 - m20) / sw, (m10 - m01) / sw}, -1);
  const torch::Tensor cx = torch::stack(
      {(m21 - m12) / sx, sx / 4, (m01 + m10) / sx, (m02 + m20) / sx}, -1);
  const torch::Tensor cy = torch::stack(
      {(m02 - m20) / sy, (m01 + m10) / sy, sy / 4, (m12 + m21) / sy}, -1);
  const torch::Tensor cz = torch::stack(
      {(m10 - m01) / sz, (m02 + m20) / sz, (m12 + m21) / sz, sz / 4}, -1);
  const torch::Tensor candidates = torch::stack({cw, cx, cy, cz}, -2);
  const torch::Tensor best =
      torch::stack({trace_w, trace_x, trace_y, trace_z}, -1).argmax(-1);
  std::vector<int64_t> shape = best.sizes().vec();
  shape.push_back(1);
  shape.push_back(4);
  torch::Tensor index = best.unsqueeze(-1).unsqueeze(-1);
  index = index.expand(shape);
  const torch::Tensor q = candidates.gather(-2, index).squeeze(-2);
  return F::normalize(q, F::NormalizeFuncOptions().dim(-1));
}

torch::Tensor QuaternionToMatrix(const torch::Tensor& q) {
  const torch::Tensor w = q.select(-1, 0), x = q.select(-1, 1),
                      y = q.select(-1, 2), z = q.select(-1, 3);
  const torch::Tensor r0 = torch::stack(
      {1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)}, -1);
  const torch::Tensor r1 = torch::stack(
      {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)}, -1);
  const torch::Tensor r2 = torch::stack(
      {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}, -1);
  return torch::stack({r0, r1, r2}, -2);
}

// The first two columns of each quaternion's rotation matrix, laid out as
// the 6D features are: (c0x, c0y, c0z, c1x, c1y, c1z). Only what the loss
// needs, in one stack.
torch::Tensor QuaternionTo6d(const torch::Tensor& q) {
  const torch::Tensor w = q.select(-1, 0), x = q.select(-1, 1),
                      y = q.select(-1, 2), z = q.select(-1, 3);
  const torch::Tensor xx = x * x, yy = y * y, zz = z * z;
  const torch::Tensor xy = x * y, xz = x * z, yz = y * z;
  const torch::Tensor wx = w * x, wy = w * y, wz = w * z;
  return torch::stack({1 - 2 * (yy + zz), 2 * (xy + wz), 2 * (xz - wy),
                       2 * (xy - wz), 1 - 2 * (xx + zz), 2 * (yz + wx)},
                      -1);
}

torch::Tensor InterpolateBatch(const FeatureLayout& layout,
                               const torch::Tensor& key_poses,
                               const torch::Tensor& times, int frames) {
  const int64_t b = key_poses.size(0), kf = key_poses.size(1);
  const int64_t nj = layout.num_joints;
  const torch::Tensor quats = MatrixToQuaternion(
      Rot6dToMatrix(key_poses.narrow(2, 0, 6 * nj).reshape({b, kf, nj, 6})));
  const torch::Tensor positions =
      key_poses.narrow(2, layout.position_offset(), 3);
  const torch::Tensor tau = torch::linspace(0, 1, frames)
                                .unsqueeze(0)
                                .expand({b, frames})
                                .contiguous();
  // Left key-frame: how many inner key-frame times are <= tau.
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

  // What SLERP needs of each pair of consecutive key poses, computed once
  // per pair (KF - 1 of them) rather than once per frame (T): the
  // shortest-arc right quaternion, the arc and its sine.
  const torch::Tensor q0 = quats.narrow(1, 0, kf - 1);
  torch::Tensor q1 = quats.narrow(1, 1, kf - 1);
  torch::Tensor dot = (q0 * q1).sum(-1, true);
  const torch::Tensor sign =
      torch::where(dot < 0, -torch::ones_like(dot), torch::ones_like(dot));
  q1 = q1 * sign;
  dot = dot * sign;
  // Near-identical rotations: normalised lerp. The other branch is fed a
  // harmless angle there so that no NaN reaches the gradients.
  const torch::Tensor near = dot > 1 - 1e-5;
  const torch::Tensor theta = torch::where(
      near, torch::full_like(dot, 0.5), torch::acos(dot.clamp(-1, 1 - 1e-7)));
  const torch::Tensor inv_sin = 1 / torch::sin(theta);
  // Per pair and joint: q0, q1, theta, 1/sin(theta), near as one tensor, so
  // one gather brings a frame everything it needs.
  const torch::Tensor pair =
      torch::cat({q0, q1, theta, inv_sin, near.to(torch::kFloat)}, -1);
  const int64_t width = pair.size(-1);  // 11
  const torch::Tensor per_frame = pair.gather(
      1, left.view({b, frames, 1, 1}).expand({b, frames, nj, width}));
  const torch::Tensor f_q0 = per_frame.narrow(-1, 0, 4);
  const torch::Tensor f_q1 = per_frame.narrow(-1, 4, 4);
  const torch::Tensor f_theta = per_frame.narrow(-1, 8, 1);
  const torch::Tensor f_inv_sin = per_frame.narrow(-1, 9, 1);
  const torch::Tensor f_near = per_frame.narrow(-1, 10, 1) > 0.5;
  const torch::Tensor a = alpha.view({b, frames, 1, 1});
  const torch::Tensor w_left =
      torch::where(f_near, 1 - a, torch::sin((1 - a) * f_theta) * f_inv_sin);
  const torch::Tensor w_right =
      torch::where(f_near, a, torch::sin(a * f_theta) * f_inv_sin);
  const torch::Tensor q = F::normalize(w_left * f_q0 + w_right * f_q1,
                                       F::NormalizeFuncOptions().dim(-1));
  const torch::Tensor r6 = QuaternionTo6d(q).reshape({b, frames, 6 * nj});

  const torch::Tensor idx3 = left.unsqueeze(-1).expand({b, frames, 3});
  const torch::Tensor p_left = positions.gather(1, idx3);
  const torch::Tensor p_right = positions.gather(1, idx3 + 1);
  const torch::Tensor a3 = alpha.unsqueeze(-1);
  return torch::cat({r6, (1 - a3) * p_left + a3 * p_right}, 2);
}

ForwardOutput RunForward(KeyframeNet& net, const FeatureLayout& layout,
                         const torch::Tensor& x) {
  ForwardOutput out;
  out.z_e = net->Encode(x);
  torch::Tensor z = out.z_e;
  if (net->config.uses_vq()) {
    Quantized qz = net->Quantize(out.z_e);
    z = qz.straight_through;
    out.indices = qz.indices;
    out.codebook_loss = qz.codebook_loss;
    out.commit_loss = qz.commit_loss;
  } else {
    out.codebook_loss = torch::zeros({});
    out.commit_loss = torch::zeros({});
  }
  auto [poses, logits] = net->Decode(z);
  out.key_poses = poses;
  out.times = net->Times(logits);
  const torch::Tensor raw_poses = poses * net->std + net->mean;
  const torch::Tensor raw =
      InterpolateBatch(layout, raw_poses, out.times, net->frames);
  out.reconstruction = (raw - net->mean) / net->std;
  const int64_t rot = 6 * layout.num_joints;
  out.recon_loss =
      F::mse_loss(out.reconstruction.narrow(2, 0, rot), x.narrow(2, 0, rot)) +
      net->config.position_loss_weight *
          F::mse_loss(out.reconstruction.narrow(2, rot, 3),
                      x.narrow(2, rot, 3));
  if (net->config.spacing == Spacing::kLearned) {
    const torch::Tensor p = torch::softmax(logits, 1);
    out.entropy = -(p * torch::log(p.clamp_min(1e-12))).sum(1).mean();
  } else {
    out.entropy = torch::zeros({});
  }
  return out;
}

torch::Tensor TotalLoss(const ForwardOutput& out, const ModelConfig& config,
                        double entropy_lambda) {
  return out.recon_loss + out.codebook_loss + config.beta * out.commit_loss -
         entropy_lambda * out.entropy;
}

}  // namespace mocapdb::model_internal
