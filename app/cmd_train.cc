#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "indexer/encode.h"
#include "indexer/train.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunTrain(int argc, char** argv) {
  TrainOptions opt;
  ModelConfig& c = opt.config;
  // The CLI trains with running-mean codes, as the shipped model (README: at
  // 72 epochs world MPJPE 6.29 against 7.06 cm). ModelConfig keeps 0, what a
  // config from before the option means.
  c.codebook_ema_decay = 0.99;
  std::string variant = "vq", spacing = "learned", trajectory = "absolute";
  bool quiet = false, json = false, activate = false;
  std::string db, name, skeleton_map;
  po::options_description visible(
      "usage: mocapdb train --data DIR... --out MODEL [options]\n"
      "       mocapdb train --db LIB [--session S] [--activate] [options]\n\n"
      "Trains a key-framing model on the takes under DIR (recursive: BVH,\n"
      "and every clip of an FBX or glTF file), or\n"
      "on the library's takes, and writes MODEL. With --db the model is also\n"
      "registered in the library (and made active with --activate).\n"
      "Takes are resampled to --fps, cut into --window second windows, and\n"
      "split 80/20 by subject (session subject or CMU-style names) or take.\n"
      "A checkpoint MODEL.ckpt is written every epoch; --resume continues "
      "it.\n\n"
      "options");
  visible.add_options()("help,h", "show this help")(
      "data",
      po::value<std::vector<std::string>>(&opt.data_paths)->multitoken(),
      "motion files (BVH, FBX, glTF) or folders")(
      "db", po::value<std::string>(&db), "train on this library's takes")(
      "session", po::value<std::string>(&opt.session),
      "with --db: only this session's takes")(
      "activate", po::bool_switch(&activate),
      "with --db: make the new model the active one")(
      "name", po::value<std::string>(&name),
      "with --db: the model's name (default variant-spacing-KFkfps)")(
      "out", po::value<std::string>(&opt.out),
      "model file to write (with --db default LIB.train.mkf)")(
      "variant", po::value<std::string>(&variant)->default_value("vq"),
      "vq | ae | cnn-vq")(
      "spacing", po::value<std::string>(&spacing)->default_value("learned"),
      "learned | uniform key-frame spacing")(
      "trajectory",
      po::value<std::string>(&trajectory)->default_value("absolute"),
      "absolute (key poses carry positions) | relative (steps)")(
      "window", po::value<double>(&c.window.window_s)->default_value(4),
      "window seconds")(
      "kfps", po::value<double>(&c.window.keyframes_per_s)->default_value(4),
      "key-frames per second")(
      "fps", po::value<double>(&c.window.fps)->default_value(30),
      "model frame rate")("epochs",
                          po::value<int>(&opt.epochs)->default_value(0),
                          "epochs (0: use --max-minutes)")(
      "max-minutes", po::value<double>(&opt.max_minutes)->default_value(0),
      "stop after this many minutes")(
      "batch", po::value<int>(&c.batch_size)->default_value(c.batch_size),
      "batch size")(
      "lr", po::value<double>(&c.learning_rate)->default_value(c.learning_rate),
      "learning rate")("stride",
                       po::value<double>(&c.train_stride_s)
                           ->default_value(c.train_stride_s, "0.1"),
                       "window stride in seconds when cutting training data")(
      "position-weight",
      po::value<double>(&c.position_loss_weight)
          ->default_value(c.position_loss_weight),
      "weight of the part-position term of the reconstruction loss")(
      "weight-decay",
      po::value<double>(&c.weight_decay)->default_value(c.weight_decay),
      "Adam's L2 penalty")("mirror",
                           po::value<double>(&c.mirror_probability)
                               ->default_value(c.mirror_probability),
                           "share of training windows mirrored left/right")(
      "code-usage-weight",
      po::value<double>(&c.code_usage_weight)
          ->default_value(c.code_usage_weight),
      "VQ: weight of the code-usage term (confident tokens, spread batch)")(
      "code-temperature",
      po::value<double>(&c.code_temperature)
          ->default_value(c.code_temperature, "0.1"),
      "VQ: soft-assignment temperature, a share of the mean nearest "
      "distance")(
      "codebook-ema",
      po::value<double>(&c.codebook_ema_decay)
          ->default_value(c.codebook_ema_decay, "0.99"),
      "VQ: codes as running means of their latents, decayed by this per "
      "step (0: moved by the codebook loss's gradient)")(
      "rare-code-share",
      po::value<double>(&c.rare_code_share)->default_value(c.rare_code_share),
      "VQ: at each dead-code restart also re-seed codes chosen fewer times "
      "than this share of an even split (0: only unused codes)")(
      "skeleton-map", po::value<std::string>(&skeleton_map),
      "with --data: JSON part -> joint map for the files' skeleton")(
      "threads", po::value<int>(&opt.threads)->default_value(2), "CPU threads")(
      "seed", po::value<std::uint64_t>(&opt.seed)->default_value(1),
      "random seed")("resume", po::bool_switch(&opt.resume),
                     "continue from MODEL.ckpt")(
      "quiet,q", po::bool_switch(&quiet), "no progress bar or epoch lines")(
      "json", po::bool_switch(&json), "print the training report as JSON");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("train", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  Result<EncoderVariant> v = ParseVariant(variant);
  Result<Spacing> s = ParseSpacing(spacing);
  Result<Trajectory> t = ParseTrajectory(trajectory);
  if (!v.ok() || !s.ok() || !t.ok()) {
    std::fprintf(stderr, "mocapdb train: %s\n",
                 (!v.ok()   ? v.status()
                  : !s.ok() ? s.status()
                            : t.status())
                     .message()
                     .c_str());
    return kExitUsage;
  }
  c.trajectory = *t;
  c.variant = *v;
  c.spacing = *s;
  if (!db.empty() && !opt.data_paths.empty()) {
    std::fprintf(stderr, "mocapdb train: give --data or --db, not both\n");
    return kExitUsage;
  }
  if (db.empty() && (activate || !opt.session.empty() || !name.empty())) {
    std::fprintf(stderr,
                 "mocapdb train: --activate, --session and --name need --db\n");
    return kExitUsage;
  }
  if (!db.empty() && opt.out.empty()) opt.out = db + ".train.mkf";
  if ((db.empty() && opt.data_paths.empty()) || opt.out.empty()) {
    std::fprintf(stderr,
                 "mocapdb train: give --data DIR --out MODEL, or --db LIB "
                 "(see --help)\n");
    return kExitUsage;
  }
  if (opt.epochs <= 0 && opt.max_minutes <= 0) {
    std::fprintf(stderr, "mocapdb train: give --epochs N or --max-minutes M\n");
    return kExitUsage;
  }
  if (!skeleton_map.empty()) {
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(skeleton_map);
    if (!o.ok()) {
      std::fprintf(stderr, "mocapdb train: %s\n", o.status().message().c_str());
      return kExitUsage;
    }
    opt.map_options.override_map = std::move(*o);
  }
  opt.progress = !quiet;
  opt.log_epochs = !quiet;
  std::unique_ptr<Library> lib;
  if (!db.empty()) {
    Result<std::unique_ptr<Library>> l =
        Library::Open(db, LibraryMode::kReadWrite);
    if (!l.ok()) {
      std::fprintf(stderr, "mocapdb train: %s\n", l.status().message().c_str());
      return kExitDataError;
    }
    lib = std::move(l).value();
    opt.library = lib.get();
  }
  Result<TrainReport> r = TrainModel(opt);
  if (!r.ok()) {
    std::fprintf(stderr, "mocapdb train: %s\n", r.status().message().c_str());
    return r.status().code() == StatusCode::kInvalidArgument ? kExitUsage
                                                             : kExitDataError;
  }
  for (const std::string& p : r->problems)
    std::fprintf(stderr, "skipped: %s\n", p.c_str());
  if (json) {
    std::printf("%s\n", TrainReportJson(*r).c_str());
  } else {
    char codes[96] = "", last_codes[48] = "";  // none for the AE
    if (r->usage.size > 0) {
      std::snprintf(codes, sizeof codes, ", codes used %d/%d (perplexity %.1f)",
                    r->usage.used, r->usage.size, r->usage.perplexity);
      std::snprintf(last_codes, sizeof last_codes, ", codes used %d",
                    r->last.usage.used);
    }
    std::printf(
        "wrote %s: the best of %d epochs, epoch %d: validation recon %.4f%s; "
        "last epoch: validation recon %.4f%s; %lld steps in %.0f s (%.0f "
        "windows/s)",
        opt.out.c_str(), r->epochs, r->best_epoch, r->validation.recon, codes,
        r->last.validation.recon, last_codes, static_cast<long long>(r->steps),
        r->seconds, r->windows_per_s);
    if (r->divergences > 0) {
      std::printf("; %d divergence(s) restored (learning rate x%.3g)",
                  r->divergences, r->lr_scale);
    }
    std::printf("\n");
  }
  if (lib) {
    Result<std::unique_ptr<KeyframeModel>> model = KeyframeModel::Load(opt.out);
    if (!model.ok()) {
      std::fprintf(stderr, "mocapdb train: %s\n",
                   model.status().message().c_str());
      return kExitDataError;
    }
    if (name.empty()) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%s-%s-%gkfps", variant.c_str(),
                    spacing.c_str(), c.window.keyframes_per_s);
      name = buf;
    }
    Result<std::int64_t> id = RegisterModel(lib.get(), **model, name);
    if (!id.ok()) {
      std::fprintf(stderr, "mocapdb train: %s\n",
                   id.status().message().c_str());
      return kExitDataError;
    }
    if (activate) {
      if (Status s = lib->SetActiveModel(*id); !s.ok()) {
        std::fprintf(stderr, "mocapdb train: %s\n", s.message().c_str());
        return kExitDataError;
      }
    }
    if (!json) {
      std::printf("registered as model %lld '%s' in %s%s\n",
                  static_cast<long long>(*id), name.c_str(), db.c_str(),
                  activate ? " (active; run 'mocapdb reindex' to encode the "
                             "library)"
                           : "");
    }
  }
  return r->failed_files > 0 ? kExitDataError : kExitOk;
}

}  // namespace mocapdb::cli
