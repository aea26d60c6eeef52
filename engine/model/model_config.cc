#include "engine/model/model_config.h"

#include <nlohmann/json.hpp>

namespace mocapdb {

std::string VariantName(EncoderVariant v) {
  switch (v) {
    case EncoderVariant::kTransformerVq:
      return "vq";
    case EncoderVariant::kTransformerAe:
      return "ae";
    case EncoderVariant::kCnnVq:
      return "cnn-vq";
  }
  return "?";
}
std::string SpacingName(Spacing s) {
  return s == Spacing::kLearned ? "learned" : "uniform";
}
std::string TrajectoryName(Trajectory t) {
  return t == Trajectory::kRelative ? "relative" : "absolute";
}
Result<EncoderVariant> ParseVariant(const std::string& name) {
  if (name == "vq") return EncoderVariant::kTransformerVq;
  if (name == "ae") return EncoderVariant::kTransformerAe;
  if (name == "cnn-vq") return EncoderVariant::kCnnVq;
  return InvalidArgument("unknown variant '" + name +
                         "' (expected vq, ae or cnn-vq)");
}
Result<Spacing> ParseSpacing(const std::string& name) {
  if (name == "learned") return Spacing::kLearned;
  if (name == "uniform") return Spacing::kUniform;
  return InvalidArgument("unknown spacing '" + name +
                         "' (expected learned or uniform)");
}
Result<Trajectory> ParseTrajectory(const std::string& name) {
  if (name == "relative") return Trajectory::kRelative;
  if (name == "absolute") return Trajectory::kAbsolute;
  return InvalidArgument("unknown trajectory '" + name +
                         "' (expected relative or absolute)");
}

Status ValidateConfig(const ModelConfig& c) {
  auto bad = [](const std::string& m) { return InvalidArgument(m); };
  if (!(c.window.fps >= 1 && c.window.fps <= 1000))
    return bad("fps must be in 1..1000");
  if (!(c.window.window_s > 0 && c.window.window_s <= 60))
    return bad("window must be in (0, 60] seconds");
  if (!(c.window.keyframes_per_s > 0)) return bad("kf/s must be positive");
  if (!(c.window.min_window_s > 0 &&
        c.window.min_window_s <= c.window.window_s))
    return bad("the shortest window must be in (0, window] seconds");
  const int t = c.window.frames(), kf = c.window.keyframes();
  if (kf < 2) return bad("a window needs at least 2 key-frames");
  if (t <= kf) {
    return bad("the window has " + std::to_string(t) + " frames but " +
               std::to_string(kf) + " key-frames; lower kf/s or raise fps");
  }
  if (c.channels < 4 || c.channels > 1024)
    return bad("channels must be 4..1024");
  if (c.channels % c.self_heads != 0 || c.channels % c.cross_heads != 0)
    return bad("channels must be divisible by the number of heads");
  if (c.self_layers < 1 || c.self_layers > 16) return bad("self_layers 1..16");
  if (c.codebook_size < 2 || c.codebook_size > 65536)
    return bad("codebook_size must be 2..65536 (codes are stored as uint16)");
  if (c.decoder_kernel < 1 || c.decoder_kernel % 2 == 0)
    return bad("decoder_kernel must be odd");
  if (!(c.learning_rate > 0)) return bad("learning rate must be positive");
  if (!(c.warmup_fraction >= 0 && c.warmup_fraction < 1))
    return bad("warm-up fraction must be in [0, 1)");
  if (!(c.min_lr_fraction >= 0 && c.min_lr_fraction <= 1))
    return bad("minimum learning-rate fraction must be in [0, 1]");
  if (!(c.grad_clip >= 0)) return bad("gradient clip must be >= 0");
  if (!(c.divergence_factor == 0 || c.divergence_factor > 1))
    return bad("divergence factor must be 0 (off) or above 1");
  if (!(c.lr_backoff > 0 && c.lr_backoff < 1))
    return bad("learning-rate back-off must be in (0, 1)");
  if (c.batch_size < 1) return bad("batch size must be at least 1");
  if (!(c.train_stride_s > 0)) return bad("train stride must be positive");
  if (c.entropy_lambda < 0) return bad("entropy lambda must be >= 0");
  if (!(c.position_loss_weight >= 0))
    return bad("position loss weight must be >= 0");
  if (!(c.full_window_fraction >= 0 && c.full_window_fraction <= 1))
    return bad("full-window fraction must be in [0, 1]");
  if (!(c.mirror_probability >= 0 && c.mirror_probability <= 1))
    return bad("mirror probability must be in [0, 1]");
  if (!(c.weight_decay >= 0)) return bad("weight decay must be >= 0");
  if (!(c.code_usage_weight >= 0)) return bad("code-usage weight must be >= 0");
  if (!(c.code_temperature > 0)) return bad("code temperature must be > 0");
  if (!(c.codebook_ema_decay >= 0 && c.codebook_ema_decay < 1))
    return bad("codebook EMA decay must be in [0, 1)");
  if (!(c.rare_code_share >= 0 && c.rare_code_share < 1))
    return bad("rare-code share must be in [0, 1)");
  return Status::Ok();
}

std::string ConfigToJson(const ModelConfig& c) {
  nlohmann::json j = {
      {"variant", VariantName(c.variant)},
      {"spacing", SpacingName(c.spacing)},
      {"trajectory", TrajectoryName(c.trajectory)},
      {"fps", c.window.fps},
      {"window_s", c.window.window_s},
      {"keyframes_per_s", c.window.keyframes_per_s},
      {"min_window_s", c.window.min_window_s},
      {"full_window_fraction", c.full_window_fraction},
      {"mirror_probability", c.mirror_probability},
      {"weight_decay", c.weight_decay},
      {"channels", c.channels},
      {"cross_heads", c.cross_heads},
      {"self_heads", c.self_heads},
      {"self_layers", c.self_layers},
      {"feedforward", c.feedforward},
      {"decoder_hidden", c.decoder_hidden},
      {"decoder_kernel", c.decoder_kernel},
      {"codebook_size", c.codebook_size},
      {"beta", c.beta},
      {"position_loss_weight", c.position_loss_weight},
      {"entropy_lambda", c.entropy_lambda},
      {"entropy_decay_fraction", c.entropy_decay_fraction},
      {"learning_rate", c.learning_rate},
      {"warmup_fraction", c.warmup_fraction},
      {"min_lr_fraction", c.min_lr_fraction},
      {"grad_clip", c.grad_clip},
      {"divergence_factor", c.divergence_factor},
      {"lr_backoff", c.lr_backoff},
      {"batch_size", c.batch_size},
      {"train_stride_s", c.train_stride_s},
      {"dead_code_restart_steps", c.dead_code_restart_steps},
      {"code_usage_weight", c.code_usage_weight},
      {"code_temperature", c.code_temperature},
      {"codebook_ema_decay", c.codebook_ema_decay},
      {"rare_code_share", c.rare_code_share},
  };
  return j.dump();
}

Result<ModelConfig> ConfigFromJson(const std::string& text) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    return Status(StatusCode::kCorrupt, "model config is not a JSON object");
  }
  ModelConfig c;
  try {
    Result<EncoderVariant> v = ParseVariant(j.at("variant").get<std::string>());
    if (!v.ok()) return v.status();
    c.variant = *v;
    Result<Spacing> s = ParseSpacing(j.at("spacing").get<std::string>());
    if (!s.ok()) return s.status();
    c.spacing = *s;
    // Absent in format 2 files, which all decode absolute paths.
    Result<Trajectory> t =
        ParseTrajectory(j.value("trajectory", std::string("absolute")));
    if (!t.ok()) return t.status();
    c.trajectory = *t;
    c.window.fps = j.at("fps").get<double>();
    c.window.window_s = j.at("window_s").get<double>();
    c.window.keyframes_per_s = j.at("keyframes_per_s").get<double>();
    c.window.min_window_s = j.at("min_window_s").get<double>();
    c.full_window_fraction = j.at("full_window_fraction").get<double>();
    c.mirror_probability = j.at("mirror_probability").get<double>();
    c.weight_decay = j.at("weight_decay").get<double>();
    c.channels = j.at("channels").get<int>();
    c.cross_heads = j.at("cross_heads").get<int>();
    c.self_heads = j.at("self_heads").get<int>();
    c.self_layers = j.at("self_layers").get<int>();
    c.feedforward = j.at("feedforward").get<int>();
    c.decoder_hidden = j.at("decoder_hidden").get<int>();
    c.decoder_kernel = j.at("decoder_kernel").get<int>();
    c.codebook_size = j.at("codebook_size").get<int>();
    c.beta = j.at("beta").get<double>();
    c.position_loss_weight = j.at("position_loss_weight").get<double>();
    c.entropy_lambda = j.at("entropy_lambda").get<double>();
    c.entropy_decay_fraction = j.at("entropy_decay_fraction").get<double>();
    c.learning_rate = j.at("learning_rate").get<double>();
    c.warmup_fraction = j.at("warmup_fraction").get<double>();
    c.min_lr_fraction = j.at("min_lr_fraction").get<double>();
    c.grad_clip = j.at("grad_clip").get<double>();
    c.divergence_factor = j.at("divergence_factor").get<double>();
    c.lr_backoff = j.at("lr_backoff").get<double>();
    c.batch_size = j.at("batch_size").get<int>();
    c.train_stride_s = j.at("train_stride_s").get<double>();
    c.dead_code_restart_steps = j.at("dead_code_restart_steps").get<int>();
    // Absent in models trained before the code-usage term.
    c.code_usage_weight = j.value("code_usage_weight", 0.0);
    c.code_temperature = j.value("code_temperature", 0.1);
    // Absent in models trained before running-mean codes.
    c.codebook_ema_decay = j.value("codebook_ema_decay", 0.0);
    // Absent in models trained before rare-code restarts.
    c.rare_code_share = j.value("rare_code_share", 0.0);
  } catch (const nlohmann::json::exception& e) {
    return Status(StatusCode::kCorrupt,
                  std::string("model config: ") + e.what());
  }
  if (Status st = ValidateConfig(c); !st.ok()) {
    return Status(StatusCode::kCorrupt, "model config: " + st.message());
  }
  return c;
}

}  // namespace mocapdb
