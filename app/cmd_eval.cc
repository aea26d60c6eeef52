// mocapdb eval: reconstruction metrics of a model next to the references.
#include <boost/program_options.hpp>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "indexer/encode.h"
#include "indexer/eval_plots.h"
#include "indexer/evaluate.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunEval(int argc, char** argv) {
  std::string model_arg, db, session, split = "test", plots, skeleton_map;
  std::vector<std::string> data;
  EvalOptions opt;
  bool json_out = false, quiet = false;
  std::uint64_t seed = 0;
  po::options_description visible(
      "usage: mocapdb eval --model MODEL (--data DIR... | --db LIB [--session "
      "S])\n"
      "                    [--split test|all] [--json] [--plots DIR]\n\n"
      "Reconstructs windows with the model and, on the same windows and\n"
      "key-frame count, with uniform subsampling of the true poses, with the\n"
      "best placement of true poses (dynamic programming; the ceiling of any\n"
      "key-frame representation with SLERP) and with the mean pose. Reports\n"
      "ADE and MPJPE in cm (world, and pose relative to the pelvis), speed\n"
      "and angular-speed histogram KL on the elbows, hands, knees and heels,\n"
      "and key-frame gaps. --split test evaluates the\n"
      "takes training held out (same data, seed and fraction).\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "model", po::value<std::string>(&model_arg)->required(),
      "model file (.mkf), or with --db a model id")(
      "data", po::value<std::vector<std::string>>(&data)->multitoken(),
      "BVH files or folders")("db", po::value<std::string>(&db),
                              "evaluate on the library's takes")(
      "session", po::value<std::string>(&session), "with --db: one session")(
      "split", po::value<std::string>(&split)->default_value("test"),
      "test (held-out takes) or all")(
      "seed", po::value<std::uint64_t>(&seed),
      "split seed (default: the one the model was trained with)")(
      "stride", po::value<double>(&opt.stride_s)->default_value(1.0),
      "seconds between evaluated windows")(
      "window", po::value<double>(&opt.window_s)->default_value(0),
      "evaluated window length in seconds (0: the model's longest)")(
      "skeleton-map", po::value<std::string>(&skeleton_map),
      "with --data: JSON part -> joint map for the files' skeleton")(
      "max-windows", po::value<int>(&opt.max_windows)->default_value(0),
      "evaluate at most N windows (0: all)")(
      "threads", po::value<int>(&opt.threads)->default_value(2), "CPU threads")(
      "plots", po::value<std::string>(&plots),
      "write speed_histograms.png and keyframe_speeds.png into this folder")(
      "json", po::bool_switch(&json_out), "print JSON")(
      "quiet,q", po::bool_switch(&quiet), "no progress bar");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("eval", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (data.empty() == db.empty()) {
    std::fprintf(stderr, "mocapdb eval: give --data DIR... or --db LIB\n");
    return kExitUsage;
  }
  if (split != "test" && split != "all") {
    std::fprintf(stderr, "mocapdb eval: --split must be test or all\n");
    return kExitUsage;
  }
  if (!(opt.stride_s > 0)) {
    std::fprintf(stderr, "mocapdb eval: --stride must be > 0 seconds\n");
    return kExitUsage;
  }
  if (!skeleton_map.empty()) {
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(skeleton_map);
    if (!o.ok()) {
      std::fprintf(stderr, "mocapdb eval: %s\n", o.status().message().c_str());
      return kExitUsage;
    }
    opt.map_options.override_map = std::move(*o);
  }
  opt.test_split = split == "test";
  opt.progress = !quiet;
  opt.data_paths = data;
  opt.session = session;
  std::unique_ptr<Library> library;
  if (!db.empty()) {
    Result<std::unique_ptr<Library>> lib =
        Library::Open(db, LibraryMode::kReadOnly);
    if (!lib.ok()) {
      std::fprintf(stderr, "mocapdb eval: %s\n",
                   lib.status().message().c_str());
      return ExitCodeFor(lib.status().code());
    }
    library = std::move(*lib);
    opt.library = library.get();
  }
  Result<std::unique_ptr<KeyframeModel>> model =
      Status(StatusCode::kNotFound, "");
  if (library && !std::filesystem::exists(model_arg) &&
      model_arg.find_first_not_of("0123456789") == std::string::npos) {
    model = LoadLibraryModel(*library, std::stoll(model_arg));
  } else {
    model = KeyframeModel::Load(model_arg);
  }
  if (!model.ok()) {
    std::fprintf(stderr, "mocapdb eval: %s\n",
                 model.status().message().c_str());
    return ExitCodeFor(model.status().code());
  }
  const auto stats =
      nlohmann::json::parse((*model)->training_stats(), nullptr, false);
  opt.seed = vm.count("seed")    ? seed
             : stats.is_object() ? stats.value("seed", std::uint64_t{1})
                                 : 1;
  if (stats.is_object()) opt.test_fraction = stats.value("test_fraction", 0.2);
  Result<EvalReport> r = EvaluateModel(**model, opt);
  if (!r.ok()) {
    std::fprintf(stderr, "mocapdb eval: %s\n", r.status().message().c_str());
    return ExitCodeFor(r.status().code());
  }
  std::vector<std::string> written;
  if (!plots.empty()) {
    const ModelConfig& mc = (*model)->config();
    Result<std::vector<std::string>> w =
        WriteEvalPlots(*r,
                       std::filesystem::path(model_arg).filename().string() +
                           ": " + VariantName(mc.variant) + ", " +
                           SpacingName(mc.spacing) + " spacing",
                       plots);
    if (!w.ok()) {
      std::fprintf(stderr, "mocapdb eval: %s\n", w.status().message().c_str());
      return ExitCodeFor(w.status().code());
    }
    written = *w;
  }
  if (json_out) {
    auto j = nlohmann::json::parse(EvalReportJson(*r));
    j["plots"] = written;
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    for (const std::string& p : r->problems)
      std::fprintf(stderr, "skipped: %s\n", p.c_str());
    std::printf("%s", EvalReportText(*r).c_str());
    for (const std::string& f : written) std::printf("wrote %s\n", f.c_str());
  }
  return kExitOk;
}

}  // namespace mocapdb::cli
