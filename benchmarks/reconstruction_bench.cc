// The thesis grid (tables 4.4/4.5): train and evaluate transformer-VQ,
// transformer-AE and the 1D-CNN VQ-VAE, each with regular (uniform) and
// irregular (learned) key-frame spacing, on 4 s windows:
//  - bandai2 (with bandai1, the shipped model's data) at 30 Hz, 4 kf/s;
//  - bandai1 at 30 Hz, at 2, 4 and 6 kf/s;
//  - cmu131 at 120 Hz, at 4 kf/s.
// Each model trains for a stated number of epochs (--epochs) or time budget
// (--minutes, at most 30) on the 80/20 split, and is evaluated on its held-out
// takes with the non-learned references on the same windows (`mocapdb eval`'s
// code).
//
//   build/benchmarks/reconstruction_bench [--epochs N | --minutes M] [--configs
//       bandai2:4,bandai:2,bandai:4,bandai:6,cmu:4] [--variants vq,ae,cnn-vq]
//       [--bandai2 DIR] [--out FILE.md] [--quick] [--code-usage-weight W]
//       [--codebook-ema D]
//
// --bandai2: the unpacked dataset 2 (default build/data/bandai2/data, where
// scripts/unpack-bandai2.sh puts it). --quick: one epoch per model, bandai1
// at 4 kf/s only, 20 windows: CI-sized. --code-usage-weight: the VQ models'
// code-usage term (train's flag; default 0). --codebook-ema: the VQ models'
// running-mean codes (train's flag; default 0, gradient-moved codes).
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "indexer/evaluate.h"
#include "indexer/train.h"

namespace fs = std::filesystem;
using namespace mocapdb;

namespace {

struct GridConfig {
  std::string dataset;  // bandai2, bandai or cmu
  double kfps = 4;
};

struct Dataset {
  std::string title;
  std::vector<std::string> paths;
  double fps = 30;
  double train_stride_s = 0.1;
  int max_windows = 0;  // evaluated windows (0: all)
};

// The thesis' LAFAN1 figures at 4 s (tables 4.4 and 4.5), reg / irreg.
struct Thesis {
  double ade_reg, ade_irr, mpjpe_reg, mpjpe_irr;
};
const std::map<std::string, std::map<int, Thesis>> kThesis = {
    {"cnn-vq",
     {{2, {53.53, 46.55, 7.80, 7.21}},
      {4, {32.55, 32.75, 5.10, 5.18}},
      {6, {27.10, 27.93, 4.31, 4.45}}}},
    {"ae",
     {{2, {37.94, 36.30, 5.64, 5.45}},
      {4, {23.45, 22.17, 3.61, 3.41}},
      {6, {17.08, 16.56, 2.73, 2.64}}}},
    {"vq",
     {{2, {44.03, 44.11, 6.64, 6.65}},
      {4, {30.78, 30.40, 4.81, 4.79}},
      {6, {25.75, 24.87, 4.04, 3.91}}}},
};

std::string FormatMinutes(double m) {
  char b[32];
  std::snprintf(b, sizeof b, "%g minute%s", m, m == 1 ? "" : "s");
  return b;
}

const MethodMetrics& Find(const EvalReport& r, const std::string& name) {
  for (const MethodMetrics& m : r.methods)
    if (m.name == name) return m;
  return r.methods.front();
}

}  // namespace

int main(int argc, char** argv) {
  double minutes = 10;
  int epochs_budget = 0;  // 0: --minutes
  bool quick = false;
  double code_usage_weight = 0;  // VQ variants' code-usage term
  double codebook_ema = 0;       // VQ variants' running-mean codes
  std::string out, configs_arg = "bandai:2,bandai:4,bandai:6,cmu:4";
  std::string variants_arg = "cnn-vq,ae,vq",
              bandai2 = "build/data/bandai2/data";
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    if (k == "--minutes")
      minutes = bench::ToReal(k, bench::NextArg(argc, argv, &i));
    else if (k == "--epochs")
      epochs_budget =
          static_cast<int>(bench::ToInteger(k, bench::NextArg(argc, argv, &i)));
    else if (k == "--configs")
      configs_arg = bench::NextArg(argc, argv, &i);
    else if (k == "--variants")
      variants_arg = bench::NextArg(argc, argv, &i);
    else if (k == "--bandai2")
      bandai2 = bench::NextArg(argc, argv, &i);
    else if (k == "--out")
      out = bench::NextArg(argc, argv, &i);
    else if (k == "--quick")
      quick = true;
    else if (k == "--code-usage-weight")
      code_usage_weight = bench::ToReal(k, bench::NextArg(argc, argv, &i));
    else if (k == "--codebook-ema")
      codebook_ema = bench::ToReal(k, bench::NextArg(argc, argv, &i));
    else {
      std::fprintf(
          stderr,
          "usage: reconstruction_bench [--epochs N | --minutes M] [--configs "
          "bandai2:4,bandai:2,...] [--variants vq,ae,cnn-vq] "
          "[--bandai2 DIR] [--out FILE.md] [--quick] "
          "[--code-usage-weight W] [--codebook-ema D]\n");
      return 2;
    }
  }
  if (!(minutes > 0) || minutes > 30 || epochs_budget < 0 ||
      epochs_budget > 200) {
    std::fprintf(stderr, "--minutes must be in (0, 30], --epochs in 1..200\n");
    return 2;
  }
  std::vector<std::string> variants;
  {
    std::stringstream s(variants_arg);
    for (std::string v; std::getline(s, v, ',');) {
      if (!ParseVariant(v).ok()) {
        std::fprintf(stderr, "unknown variant '%s' (vq, ae, cnn-vq)\n",
                     v.c_str());
        return 2;
      }
      variants.push_back(v);
    }
  }
  std::vector<GridConfig> configs;
  {
    std::stringstream s(quick ? std::string("bandai:4") : configs_arg);
    for (std::string item; std::getline(s, item, ',');) {
      const std::size_t colon = item.find(':');
      if (colon == std::string::npos) {
        std::fprintf(stderr, "bad config '%s' (dataset:kfps)\n", item.c_str());
        return 2;
      }
      GridConfig g{item.substr(0, colon),
                   bench::ToReal(item, item.substr(colon + 1))};
      if (g.dataset != "bandai2" && g.dataset != "bandai" &&
          g.dataset != "cmu") {
        std::fprintf(stderr, "unknown dataset '%s' (bandai2, bandai, cmu)\n",
                     g.dataset.c_str());
        return 2;
      }
      if (g.dataset == "bandai2" && !fs::is_directory(bandai2)) {
        std::fprintf(stderr,
                     "%s: no such folder (bash scripts/unpack-bandai2.sh, or "
                     "--bandai2 DIR)\n",
                     bandai2.c_str());
        return 2;
      }
      configs.push_back(g);
    }
  }
  const std::string shared = MOCAPDB_DATA_DIR;
  const auto dataset = [&](const std::string& name) {
    if (name == "cmu") return Dataset{"cmu131", {shared + "/cmu131"}, 120};
    if (name == "bandai") return Dataset{"bandai1", {shared + "/bandai1/data"}};
    // As scripts/train-default-model.sh: both datasets, windows every 0.2 s,
    // 2,000 evaluated windows.
    return Dataset{"bandai2 + bandai1",
                   {bandai2, shared + "/bandai1/data"},
                   30,
                   0.2,
                   2000};
  };
  std::string cmd = "build/benchmarks/reconstruction_bench";
  for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
  const std::string dir =
      (fs::temp_directory_path() / "mocapdb_reconstruction_bench").string();
  fs::create_directories(dir);

  std::ostringstream md;
  md << "# Reconstruction: the thesis grid\n\nMade by `" << cmd
     << "` (Release, 2 threads). Every model trains for "
     << (quick               ? std::string("one epoch (--quick)")
         : epochs_budget > 0 ? std::to_string(epochs_budget) + " epochs"
                             : FormatMinutes(minutes) + " (wall clock)")
     << " on the 80/20 split (seed 1) and is evaluated on the held-out takes' "
        "4 s windows every 1 s; the references are computed on the same "
        "windows with the same key-frame count. ADE and MPJPE (world: the "
        "path integrated from each window's first frame) and pose MPJPE "
        "(relative to the pelvis, in its heading frame) in centimetres. "
        "Reg = uniform spacing, Irreg = learned. The thesis columns are its "
        "LAFAN1 4 s figures (tables 4.4/4.5, cm, world MPJPE): other data, "
        "other training budgets; context, not a like-for-like comparison.\n\n";
  for (const GridConfig& g : configs) {
    const Dataset d = dataset(g.dataset);
    md << "## " << d.title << ", " << d.fps << " Hz, 4 s, " << g.kfps
       << " kf/s\n\n"
       << "| model | ADE Reg | ADE Irreg | MPJPE Reg | MPJPE Irreg | pose "
          "Reg | pose Irreg | KL vel Reg | KL vel Irreg | epochs Reg/Irreg | "
          "thesis ADE Reg/Irreg | thesis MPJPE Reg/Irreg |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    EvalReport refs;
    for (const std::string& variant : variants) {
      MethodMetrics result[2];  // uniform, learned
      int epochs[2] = {0, 0};
      for (int learned = 0; learned < 2; ++learned) {
        TrainOptions t;
        t.data_paths = d.paths;
        t.out = dir + "/" + g.dataset + "_" + variant +
                (learned ? "_learned" : "_uniform") + ".mkf";
        t.config.window.fps = d.fps;
        t.config.train_stride_s = d.train_stride_s;
        t.config.window.window_s = 4;
        t.config.window.keyframes_per_s = g.kfps;
        auto v = ParseVariant(variant);
        auto sp = ParseSpacing(learned ? "learned" : "uniform");
        if (!v.ok() || !sp.ok()) return 2;
        t.config.variant = *v;
        t.config.spacing = *sp;
        if (t.config.uses_vq()) {
          t.config.code_usage_weight = code_usage_weight;
          t.config.codebook_ema_decay = codebook_ema;
        }
        if (quick) {
          t.epochs = 1;
        } else if (epochs_budget > 0) {
          t.epochs = epochs_budget;
        } else {
          t.max_minutes = minutes;
        }
        t.threads = 2;
        t.progress = false;
        t.log_epochs = false;
        std::fprintf(stderr, "training %s %s at %.0f kf/s on %s...\n",
                     variant.c_str(), learned ? "learned" : "uniform", g.kfps,
                     g.dataset.c_str());
        auto trained = TrainModel(t);
        if (!trained.ok()) {
          std::fprintf(stderr, "%s\n", trained.status().message().c_str());
          return 1;
        }
        auto model = KeyframeModel::Load(t.out);
        if (!model.ok()) return 1;
        EvalOptions e;
        e.data_paths = d.paths;
        e.progress = false;
        e.max_windows = quick ? 20 : d.max_windows;
        auto r = EvaluateModel(**model, e);
        if (!r.ok()) {
          std::fprintf(stderr, "%s\n", r.status().message().c_str());
          return 1;
        }
        result[learned] = Find(*r, "model");
        epochs[learned] = trained->epochs;
        refs = *r;
        std::fprintf(stderr, "  %d epochs, MPJPE %.2f\n", trained->epochs,
                     result[learned].mpjpe);
      }
      const auto th = kThesis.at(variant).find(static_cast<int>(g.kfps));
      char row[512], thesis[128] = "—", thesis2[64] = "—";
      if (th != kThesis.at(variant).end()) {
        std::snprintf(thesis, sizeof thesis, "%.2f / %.2f", th->second.ade_reg,
                      th->second.ade_irr);
        std::snprintf(thesis2, sizeof thesis2, "%.2f / %.2f",
                      th->second.mpjpe_reg, th->second.mpjpe_irr);
      }
      std::snprintf(row, sizeof row,
                    "| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.3f | "
                    "%.3f | %d / %d | %s | %s |\n",
                    variant.c_str(), result[0].ade, result[1].ade,
                    result[0].mpjpe, result[1].mpjpe, result[0].pose_mpjpe,
                    result[1].pose_mpjpe, result[0].kl_velocity,
                    result[1].kl_velocity, epochs[0], epochs[1], thesis,
                    thesis2);
      md << row;
      std::fputs(row, stdout);
    }
    const MethodMetrics& u = Find(refs, "uniform");
    const MethodMetrics& b = Find(refs, "best placement (DP)");
    char r1[256], r2[256];
    std::snprintf(r1, sizeof r1,
                  "| uniform true poses + SLERP (reference) | %.2f | | %.2f | "
                  "| %.2f | | %.3f | | | | |\n",
                  u.ade, u.mpjpe, u.pose_mpjpe, u.kl_velocity);
    std::snprintf(r2, sizeof r2,
                  "| best placement of true poses, DP (ceiling) | | %.2f | | "
                  "%.2f | | %.2f | | %.3f | | | |\n",
                  b.ade, b.mpjpe, b.pose_mpjpe, b.kl_velocity);
    md << r1 << r2 << "\n"
       << refs.windows << " test windows from " << refs.takes
       << " takes (split by " << refs.split_by << ").\n\n";
  }
  std::printf("%s", md.str().c_str());
  if (!out.empty()) std::ofstream(out) << md.str();
  return 0;
}
