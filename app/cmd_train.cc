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

namespace {

// What the command line asks for.
struct TrainCommand {
  TrainOptions opt;
  std::string variant = "vq", spacing = "learned", trajectory = "absolute";
  bool quiet = false, json = false, activate = false;
  std::string db, name, skeleton_map;
};

// Stage 1: the flags into *cmd. False with *exit_code set after --help or a
// usage error.
bool ParseTrainFlags(int argc, char** argv, TrainCommand* cmd, int* exit_code) {
  ModelConfig& c = cmd->opt.config;
  // The CLI trains with running-mean codes, as the shipped model
  // (docs/model.md: at 72 epochs world MPJPE 6.29 against 7.06 cm). ModelConfig
  // keeps 0, what a config from before the option means.
  c.codebook_ema_decay = 0.99;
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
      po::value<std::vector<std::string>>(&cmd->opt.data_paths)->multitoken(),
      "motion files (BVH, FBX, glTF) or folders")(
      "db", po::value<std::string>(&cmd->db), "train on this library's takes")(
      "session", po::value<std::string>(&cmd->opt.session),
      "with --db: only this session's takes")(
      "activate", po::bool_switch(&cmd->activate),
      "with --db: make the new model the active one")(
      "name", po::value<std::string>(&cmd->name),
      "with --db: the model's name (default variant-spacing-KFkfps)")(
      "out", po::value<std::string>(&cmd->opt.out),
      "model file to write (with --db default LIB.train.mkf)")(
      "variant", po::value<std::string>(&cmd->variant)->default_value("vq"),
      "vq | ae | cnn-vq")(
      "spacing",
      po::value<std::string>(&cmd->spacing)->default_value("learned"),
      "learned | uniform key-frame spacing")(
      "trajectory",
      po::value<std::string>(&cmd->trajectory)->default_value("absolute"),
      "absolute (key poses carry positions) | relative (steps)")(
      "window", po::value<double>(&c.window.window_s)->default_value(4),
      "window seconds")(
      "kfps", po::value<double>(&c.window.keyframes_per_s)->default_value(4),
      "key-frames per second")(
      "fps", po::value<double>(&c.window.fps)->default_value(30),
      "model frame rate")("epochs",
                          po::value<int>(&cmd->opt.epochs)->default_value(0),
                          "epochs (0: use --max-minutes)")(
      "max-minutes", po::value<double>(&cmd->opt.max_minutes)->default_value(0),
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
      "skeleton-map", po::value<std::string>(&cmd->skeleton_map),
      "with --data: JSON part -> joint map for the files' skeleton")(
      "threads", po::value<int>(&cmd->opt.threads)->default_value(2),
      "CPU threads")("seed",
                     po::value<std::uint64_t>(&cmd->opt.seed)->default_value(1),
                     "random seed")("resume", po::bool_switch(&cmd->opt.resume),
                                    "continue from MODEL.ckpt")(
      "quiet,q", po::bool_switch(&cmd->quiet),
      "no progress bar or epoch lines")("json", po::bool_switch(&cmd->json),
                                        "print the training report as JSON");
  po::variables_map vm;
  return ParseCommandLine("train", argc, argv, visible, visible, nullptr, &vm,
                          exit_code);
}

// Stage 2: the named variant, spacing and trajectory into the config, the
// flags' combinations checked and the skeleton map read. Any error is a
// usage error (InvalidArgument).
Status CheckTrainCommand(TrainCommand* cmd) {
  TrainOptions& opt = cmd->opt;
  ModelConfig& c = opt.config;
  Result<EncoderVariant> v = ParseVariant(cmd->variant);
  Result<Spacing> s = ParseSpacing(cmd->spacing);
  Result<Trajectory> t = ParseTrajectory(cmd->trajectory);
  if (!v.ok() || !s.ok() || !t.ok()) {
    return InvalidArgument((!v.ok()   ? v.status()
                            : !s.ok() ? s.status()
                                      : t.status())
                               .message());
  }
  c.trajectory = *t;
  c.variant = *v;
  c.spacing = *s;
  const std::string& db = cmd->db;
  if (!db.empty() && !opt.data_paths.empty()) {
    return InvalidArgument("give --data or --db, not both");
  }
  if (db.empty() &&
      (cmd->activate || !opt.session.empty() || !cmd->name.empty())) {
    return InvalidArgument("--activate, --session and --name need --db");
  }
  if (!db.empty() && opt.out.empty()) opt.out = db + ".train.mkf";
  if ((db.empty() && opt.data_paths.empty()) || opt.out.empty()) {
    return InvalidArgument(
        "give --data DIR --out MODEL, or --db LIB (see --help)");
  }
  if (opt.epochs <= 0 && opt.max_minutes <= 0) {
    return InvalidArgument("give --epochs N or --max-minutes M");
  }
  if (!cmd->skeleton_map.empty()) {
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(cmd->skeleton_map);
    if (!o.ok()) return InvalidArgument(o.status().message());
    opt.map_options.override_map = std::move(*o);
  }
  opt.progress = !cmd->quiet;
  opt.log_epochs = !cmd->quiet;
  return Status::Ok();
}

// Stage 4: registers the written model in the library (active with
// --activate) under --name, or variant-spacing-KFkfps.
int RegisterTrainedModel(TrainCommand* cmd, Library* lib) {
  if (cmd->name.empty()) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%s-%s-%gkfps", cmd->variant.c_str(),
                  cmd->spacing.c_str(), cmd->opt.config.window.keyframes_per_s);
    cmd->name = buf;
  }
  Result<std::int64_t> id =
      RegisterModelFile(lib, cmd->opt.out, cmd->name, cmd->activate);
  if (!id.ok()) {
    std::fprintf(stderr, "mocapdb train: %s\n", id.status().message().c_str());
    return kExitDataError;
  }
  if (!cmd->json) {
    std::printf("registered as model %lld '%s' in %s%s\n",
                static_cast<long long>(*id), cmd->name.c_str(), cmd->db.c_str(),
                cmd->activate ? " (active; run 'mocapdb reindex' to encode "
                                "the library)"
                              : "");
  }
  return kExitOk;
}

}  // namespace

int RunTrain(int argc, char** argv) {
  TrainCommand cmd;
  int exit_code = kExitOk;
  if (!ParseTrainFlags(argc, argv, &cmd, &exit_code)) return exit_code;
  if (Status s = CheckTrainCommand(&cmd); !s.ok()) return Fail("train", s);
  // Stage 3: the training itself, on --data or the library's takes.
  std::unique_ptr<Library> lib;
  if (!cmd.db.empty()) {
    Result<std::unique_ptr<Library>> l =
        Library::Open(cmd.db, LibraryMode::kReadWrite);
    if (!l.ok()) {
      std::fprintf(stderr, "mocapdb train: %s\n", l.status().message().c_str());
      return kExitDataError;
    }
    lib = std::move(l).value();
    cmd.opt.library = lib.get();
  }
  Result<TrainReport> r = TrainModel(cmd.opt);
  if (!r.ok()) {
    std::fprintf(stderr, "mocapdb train: %s\n", r.status().message().c_str());
    return r.status().code() == StatusCode::kInvalidArgument ? kExitUsage
                                                             : kExitDataError;
  }
  for (const std::string& p : r->problems)
    std::fprintf(stderr, "skipped: %s\n", p.c_str());
  std::printf("%s\n", cmd.json ? TrainReportJson(*r).c_str()
                               : TrainSummaryText(*r, cmd.opt.out).c_str());
  if (lib) {
    if (int code = RegisterTrainedModel(&cmd, lib.get()); code != kExitOk)
      return code;
  }
  return r->failed_files > 0 ? kExitDataError : kExitOk;
}

}  // namespace mocapdb::cli
