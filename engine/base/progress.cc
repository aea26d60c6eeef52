#include "engine/base/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace mocapdb {

bool StderrIsTerminal() { return isatty(STDERR_FILENO) == 1; }

ProgressBar::ProgressBar(std::string label, std::int64_t total,
                         std::string unit, bool enabled)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      enabled_(enabled),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::seconds(1)) {}

ProgressBar::~ProgressBar() { Finish(); }

std::string ProgressBar::FormatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  const long total = std::lround(s);
  if (total >= 3600) {
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", total / 3600,
                  (total / 60) % 60);
  } else if (total >= 60) {
    std::snprintf(buf, sizeof buf, "%ldm%02lds", total / 60, total % 60);
  } else {
    std::snprintf(buf, sizeof buf, "%lds", total);
  }
  return buf;
}

void ProgressBar::Update(std::int64_t done, const std::string& status) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (now - last_draw_ < std::chrono::milliseconds(100) &&
      !(total_ > 0 && done >= total_)) {
    return;
  }
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double rate = elapsed > 0 ? done / elapsed : 0;
  char line[512];
  if (total_ > 0) {
    const double frac = std::min(1.0, static_cast<double>(done) / total_);
    char bar[21];
    const int filled = static_cast<int>(frac * 20);
    for (int i = 0; i < 20; ++i) bar[i] = i < filled ? '#' : '.';
    bar[20] = 0;
    const double eta = rate > 0 ? (total_ - done) / rate : NAN;
    std::snprintf(line, sizeof line,
                  "\r%s [%s] %3.0f%% %lld/%lld %s, %.0f/s, ETA %s %s",
                  label_.c_str(), bar, 100 * frac, static_cast<long long>(done),
                  static_cast<long long>(total_), unit_.c_str(), rate,
                  FormatDuration(eta).c_str(), status.c_str());
  } else {
    std::snprintf(line, sizeof line, "\r%s %lld %s, %.0f/s, %s elapsed %s",
                  label_.c_str(), static_cast<long long>(done), unit_.c_str(),
                  rate, FormatDuration(elapsed).c_str(), status.c_str());
  }
  std::fprintf(stderr, "%s\033[K", line);
  std::fflush(stderr);
  drawn_ = true;
}

void ProgressBar::Finish() {
  if (drawn_) {
    std::fprintf(stderr, "\r\033[K");
    std::fflush(stderr);
    drawn_ = false;
  }
}

}  // namespace mocapdb
