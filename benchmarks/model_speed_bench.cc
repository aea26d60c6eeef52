// Training and encoding throughput of every model variant on real Bandai
// windows (4 s at 30 fps, 4 kf/s: T = 120, KF = 16), on N threads.
//
//   build/benchmarks/model_speed_bench [--threads 2] [--seconds 5]
//                                      [--variants vq,ae,cnn-vq] [--batch B]
//                                      [--code-usage-weight W]
//                                      [--codebook-ema D] [--out FILE.md]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/bvh_reader.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::Since;

namespace {}  // namespace

int main(int argc, char** argv) {
  int threads = 2;
  double seconds = 5;
  std::string variants = "vq,ae,cnn-vq";
  int batch = 0;                 // 0: the config's default
  double code_usage_weight = 0;  // the VQ variants' code-usage term
  double codebook_ema = 0;       // the VQ variants' running-mean codes
  std::string out =
      std::string(MOCAPDB_SOURCE_DIR) + "/benchmarks/results/model_speed.md";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc)
      threads = std::atoi(argv[++i]);
    else if (a == "--seconds" && i + 1 < argc)
      seconds = std::atof(argv[++i]);
    else if (a == "--variants" && i + 1 < argc)
      variants = argv[++i];
    else if (a == "--out" && i + 1 < argc)
      out = argv[++i];
    else if (a == "--batch" && i + 1 < argc)
      batch = std::atoi(argv[++i]);
    else if (a == "--code-usage-weight" && i + 1 < argc)
      code_usage_weight = std::atof(argv[++i]);
    else if (a == "--codebook-ema" && i + 1 < argc)
      codebook_ema = std::atof(argv[++i]);
    else {
      std::fprintf(
          stderr,
          "usage: %s [--threads N] [--seconds S] [--variants LIST] [--batch B] "
          "[--code-usage-weight W] [--codebook-ema D] [--out FILE.md]\n",
          argv[0]);
      return 2;
    }
  }
  SetModelThreads(threads);
  // Real windows: every Bandai take, stride 0.5 s.
  ModelConfig base;
  if (batch > 0) base.batch_size = batch;
  base.code_usage_weight = code_usage_weight;  // AE: no codebook, no effect
  base.codebook_ema_decay = codebook_ema;
  const int t = base.window.frames();
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(std::string(MOCAPDB_DATA_DIR) +
                                              "/bandai1/data")) {
    if (e.path().extension() == ".bvh") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  std::vector<float> data;
  int n = 0;
  for (const auto& f : files) {
    Result<Motion> m = ReadBvhFile(f);
    if (!m.ok()) continue;
    Result<PreparedTake> take = PrepareMotion(*m, base.window.fps);
    if (!take.ok()) continue;
    for (int s : WindowStarts(take->num_frames, t, 15)) {
      data.resize(static_cast<std::size_t>(n + 1) * t * kFeatureDim);
      ExtractWindow(*take, s, t,
                    &data[static_cast<std::size_t>(n) * t * kFeatureDim]);
      ++n;
    }
  }
  if (n < 256) {
    std::fprintf(stderr, "only %d windows found under %s\n", n,
                 MOCAPDB_DATA_DIR);
    return 1;
  }
  const FeatureStats stats = ComputeFeatureStats(
      data.data(), static_cast<std::int64_t>(n) * t, kFeatureDim);
  const std::size_t wf = static_cast<std::size_t>(t) * kFeatureDim;
  const auto refs = [&](int offset, int b, int frames) {
    std::vector<WindowRef> r(b);
    for (int i = 0; i < b; ++i) r[i] = {&data[(offset + i) * wf], frames};
    return r;
  };

  std::ostringstream table;
  // Training at batch 1, the configured batch (64 unless --batch) and 256.
  const int train_batches[3] = {1, base.batch_size, 256};
  table << "| variant | spacing | train batch 1 | train batch "
        << base.batch_size
        << " | train batch 256 | encode batch 1 | encode batch 64 | encode "
           "batch 256 |\n|---|---|---:|---:|---:|---:|---:|---:|\n";
  std::stringstream vs(variants);
  std::string vname;
  while (std::getline(vs, vname, ',')) {
    for (Spacing sp : {Spacing::kLearned, Spacing::kUniform}) {
      ModelConfig c = base;
      Result<EncoderVariant> v = ParseVariant(vname);
      if (!v.ok()) {
        std::fprintf(stderr, "%s\n", v.status().message().c_str());
        return 2;
      }
      c.variant = *v;
      c.spacing = sp;
      auto model = KeyframeModel::Create(c, stats, 1);
      if (!model.ok()) {
        std::fprintf(stderr, "%s\n", model.status().message().c_str());
        return 1;
      }
      // Training (windows/s over `seconds` at each batch size).
      double train_rate[3];
      int offset = 0;
      auto t0 = Clock::now();
      for (int k = 0; k < 3; ++k) {
        long long trained = 0;
        offset = 0;
        t0 = Clock::now();
        while (Since(t0) < seconds) {
          const int b = train_batches[k];
          if (offset + b > n) offset = 0;
          if (!(*model)->TrainStep(refs(offset, b, t), 0.01).ok()) return 1;
          offset += b;
          trained += b;
        }
        train_rate[k] = trained / Since(t0);
      }
      double enc[3];
      const int batches[3] = {1, 64, 256};
      for (int k = 0; k < 3; ++k) {
        long long encoded = 0;
        t0 = Clock::now();
        offset = 0;
        while (Since(t0) < seconds / 2) {
          const int b = batches[k];
          if (offset + b > n) offset = 0;
          if (!(*model)->Encode(&data[offset * wf], b, t, b).ok()) return 1;
          offset += b;
          encoded += b;
        }
        enc[k] = encoded / Since(t0);
      }
      char row[256];
      std::snprintf(row, sizeof row,
                    "| %s | %s | %.0f | %.0f | %.0f | %.0f | %.0f | %.0f |\n",
                    vname.c_str(), SpacingName(sp).c_str(), train_rate[0],
                    train_rate[1], train_rate[2], enc[0], enc[1], enc[2]);
      std::fputs(row, stdout);
      std::fflush(stdout);
      table << row;
    }
  }
  std::ostringstream report;
  report << "# Model speed\n\nMade by `build/benchmarks/model_speed_bench "
            "--threads "
         << threads << " --seconds " << seconds
         << (variants != "vq,ae,cnn-vq" ? " --variants " + variants : "")
         << (batch > 0 ? " --batch " + std::to_string(batch) : "");
  if (code_usage_weight > 0)
    report << " --code-usage-weight " << code_usage_weight;
  if (codebook_ema > 0) report << " --codebook-ema " << codebook_ema;
  report << "` (Release), on " << n
         << " real Bandai windows (4 s, 30 fps, 4 kf/s: T = " << t
         << ", KF = " << base.window.keyframes() << ", D = " << kFeatureDim
         << "), " << threads << " threads, LibTorch CPU.\n\n"
         << table.str()
         << "\nTargets (default model, transformer-VQ): encoding >= 5,000 "
            "windows/s, "
            "training >= 1,000 windows/s (at the default batch, 64), on 2 "
            "cores.\n";
  std::ofstream(out) << report.str();
  std::printf("\nwritten to %s\n", out.c_str());
  return 0;
}
