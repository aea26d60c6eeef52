#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "indexer/train.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunTrain(int argc, char** argv) {
  TrainOptions opt;
  ModelConfig& c = opt.config;
  std::string variant = "vq", spacing = "learned";
  bool quiet = false, json = false;
  po::options_description visible(
      "usage: mocapdb train --data DIR... --out MODEL [options]\n\n"
      "Trains a key-framing model on the BVH takes under DIR (recursive) and\n"
      "writes MODEL. Takes are resampled to --fps, cut into --window second\n"
      "windows, and split 80/20 by subject (CMU-style names) or by take.\n"
      "A checkpoint MODEL.ckpt is written every epoch; --resume continues "
      "it.\n\n"
      "options");
  visible.add_options()("help,h", "show this help")(
      "data",
      po::value<std::vector<std::string>>(&opt.data_paths)->multitoken(),
      "BVH files or folders")("out", po::value<std::string>(&opt.out),
                              "model file to write")(
      "variant", po::value<std::string>(&variant)->default_value("vq"),
      "vq | ae | cnn-vq")(
      "spacing", po::value<std::string>(&spacing)->default_value("learned"),
      "learned | uniform key-frame spacing")(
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
      "learning rate")(
      "stride",
      po::value<double>(&c.train_stride_s)->default_value(c.train_stride_s),
      "window stride in seconds when cutting training data")(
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
  if (!v.ok() || !s.ok()) {
    std::fprintf(stderr, "mocapdb train: %s\n",
                 (!v.ok() ? v.status() : s.status()).message().c_str());
    return kExitUsage;
  }
  c.variant = *v;
  c.spacing = *s;
  if (opt.data_paths.empty() || opt.out.empty()) {
    std::fprintf(stderr,
                 "mocapdb train: --data and --out are required (see --help)\n");
    return kExitUsage;
  }
  if (opt.epochs <= 0 && opt.max_minutes <= 0) {
    std::fprintf(stderr, "mocapdb train: give --epochs N or --max-minutes M\n");
    return kExitUsage;
  }
  opt.progress = !quiet;
  opt.log_epochs = !quiet;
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
    std::printf(
        "wrote %s: %d epochs, %lld steps in %.0f s (%.0f windows/s); "
        "validation recon %.4f; "
        "codes used %d/%d (perplexity %.1f)\n",
        opt.out.c_str(), r->epochs, static_cast<long long>(r->steps),
        r->seconds, r->windows_per_s, r->validation.recon, r->usage.used,
        r->usage.size, r->usage.perplexity);
  }
  return r->failed_files > 0 ? kExitDataError : kExitOk;
}

}  // namespace mocapdb::cli
