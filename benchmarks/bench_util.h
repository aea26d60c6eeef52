// Small timing helpers shared by the benchmark programs.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

namespace mocapdb::bench {

using Clock = std::chrono::steady_clock;

// Seconds elapsed since t0.
inline double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Command-line values: the argument after argv[*i] (advancing *i), and
// numbers from it. A missing or malformed value exits 2 naming the flag, so
// a typo never runs a benchmark with a default nobody asked for.
inline std::string NextArg(int argc, char** argv, int* i) {
  if (*i + 1 >= argc) {
    std::fprintf(stderr, "%s needs a value\n", argv[*i]);
    std::exit(2);
  }
  return argv[++*i];
}
inline long long ToInteger(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0') {
    std::fprintf(stderr, "%s: '%s' is not a whole number\n", flag.c_str(),
                 text.c_str());
    std::exit(2);
  }
  return v;
}
inline double ToReal(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0') {
    std::fprintf(stderr, "%s: '%s' is not a number\n", flag.c_str(),
                 text.c_str());
    std::exit(2);
  }
  return v;
}

// The 1-minute load average (-1 when unknown): other work on the machine
// shares its cores, so every result file states it.
inline double LoadAverage() {
  std::ifstream in("/proc/loadavg");
  double load = -1;
  in >> load;
  return load;
}

// A field of /proc/PID/status in kB ("VmRSS:", "VmHWM:"); -1 when absent.
inline std::int64_t StatusKb(pid_t pid, const char* key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0)
      return std::stoll(line.substr(line.find(':') + 1));
  }
  return -1;
}

}  // namespace mocapdb::bench
