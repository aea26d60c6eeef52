// Single-threaded BVH parse throughput over every shared file, into the
// engine's Motion. Baselines in the same run: an iostream value scan of the
// same MOTION sections (what an iostream-based parser costs at least) and a
// bare std::from_chars scan (the float-parsing ceiling).
//
//   build/benchmarks/bvh_parse_bench [--repeats N] [--out FILE.md]
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "engine/motion/bvh_reader.h"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

struct File {
  std::string path;
  std::string text;
  std::size_t motion_offset;  // first byte after "Frame Time: x"
};

std::vector<File> LoadAll(const std::string& data_dir) {
  std::vector<File> files;
  for (const char* sub : {"bandai1/data", "cmu131"}) {
    std::vector<std::string> paths;
    for (const auto& e : fs::directory_iterator(data_dir + "/" + sub)) {
      if (e.path().extension() == ".bvh") paths.push_back(e.path().string());
    }
    std::sort(paths.begin(), paths.end());
    for (const auto& p : paths) {
      auto text = mocapdb::ReadFileToString(p);
      if (!text.ok()) continue;
      const std::size_t ft = text->find("Frame Time:");
      const std::size_t nl = text->find('\n', ft);
      files.push_back({p, std::move(text).value(), nl + 1});
    }
  }
  return files;
}

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

template <typename Fn>
double BestOf(int repeats, Fn&& fn) {
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = Clock::now();
    fn();
    best = std::min(best, Seconds(t0, Clock::now()));
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 5;
  std::string out =
      std::string(MOCAPDB_SOURCE_DIR) + "/benchmarks/results/bvh_parse.md";
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc)
      repeats = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--out") && i + 1 < argc)
      out = argv[++i];
    else {
      std::fprintf(stderr, "usage: %s [--repeats N] [--out FILE.md]\n",
                   argv[0]);
      return 2;
    }
  }
  const std::vector<File> files = LoadAll(MOCAPDB_DATA_DIR);
  if (files.empty()) {
    std::fprintf(stderr, "no BVH files under %s\n", MOCAPDB_DATA_DIR);
    return 1;
  }
  std::size_t bytes = 0, motion_bytes = 0;
  long long frames = 0;
  for (const File& f : files) {
    bytes += f.text.size();
    motion_bytes += f.text.size() - f.motion_offset;
    auto m = mocapdb::ParseBvh(f.text, f.path);
    if (!m.ok()) {
      std::fprintf(stderr, "%s\n", m.status().message().c_str());
      return 1;
    }
    frames += m->num_frames;
  }

  long long sink = 0;  // printed at the end so the work is not optimised away
  const double t_parse = BestOf(repeats, [&] {
    for (const File& f : files)
      sink += mocapdb::ParseBvh(f.text, f.path)->num_frames;
  });
  const double t_from_chars = BestOf(repeats, [&] {
    double sum = 0;
    for (const File& f : files) {
      const char* p = f.text.data() + f.motion_offset;
      const char* e = f.text.data() + f.text.size();
      while (p < e) {
        while (p < e && (*p == ' ' || *p == '\t' || *p == '\n' || *p == '\r'))
          ++p;
        if (p >= e) break;
        double v;
        p = std::from_chars(p, e, v).ptr;
        sum += v;
      }
    }
    sink += static_cast<long long>(sum);
  });
  const double t_iostream = BestOf(std::min(repeats, 2), [&] {
    double sum = 0;
    for (const File& f : files) {
      std::istringstream in(f.text.substr(f.motion_offset));
      double v;
      while (in >> v) sum += v;
    }
    sink += static_cast<long long>(sum);
  });

  const double mb = bytes / 1e6;
  const double parse_mbs = mb / t_parse;
  const double from_chars_mbs = motion_bytes / 1e6 / t_from_chars;
  const double iostream_mbs = motion_bytes / 1e6 / t_iostream;
  char report[4096];
  std::snprintf(
      report, sizeof report,
      "# BVH parse throughput\n\n"
      "Made by `build/benchmarks/bvh_parse_bench` (Release build; "
      "`cmake --build build --target bvh_parse_bench`), best of %d runs, one "
      "thread, files already in memory.\n\n"
      "Data: %zu files of ../shared/data (bandai1 + cmu131), %.1f MB, %lld "
      "frames.\n\n"
      "| what | MB/s | frames/s | vs iostream |\n"
      "|---|---:|---:|---:|\n"
      "| mocapdb ParseBvh, whole file into Motion (quaternions) | %.0f | %.0f "
      "| "
      "%.1fx |\n"
      "| baseline: iostream `>> double` over the MOTION values only | %.0f | | "
      "1.0x |\n"
      "| ceiling: std::from_chars over the MOTION values only | %.0f | | %.1fx "
      "|\n\n"
      "Target: >= 300 MB/s for ParseBvh. ParseBvh / from_chars ceiling = "
      "%.2f.\n",
      repeats, files.size(), mb, frames, parse_mbs, frames / t_parse,
      parse_mbs / iostream_mbs, iostream_mbs, from_chars_mbs,
      from_chars_mbs / iostream_mbs, parse_mbs / from_chars_mbs);
  std::fputs(report, stdout);
  std::ofstream(out) << report;
  std::printf("\nwritten to %s\n", out.c_str());
  std::printf("(checksum %lld)\n", sink);
  return 0;
}
