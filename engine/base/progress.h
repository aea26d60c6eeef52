// A one-line progress bar on stderr: bar, percent, count, rate and ETA, plus
// a free-form status. Drawn only when enabled (a terminal and not --quiet);
// otherwise every call is a no-op, so piped output stays clean.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace mocapdb {

bool StderrIsTerminal();

class ProgressBar {
 public:
  // total <= 0: unknown; the bar then shows the count and rate only.
  ProgressBar(std::string label, std::int64_t total, std::string unit,
              bool enabled);
  ~ProgressBar();
  // Redraws at most 10 times a second (and always at done == total).
  void Update(std::int64_t done, const std::string& status = "");
  void set_total(std::int64_t total) { total_ = total; }
  // Clears the line (when drawn) so the next output starts clean.
  void Finish();
  bool enabled() const { return enabled_; }

  // "1h02m", "3m05s", "12s".
  static std::string FormatDuration(double seconds);

 private:
  std::string label_, unit_;
  std::int64_t total_;
  bool enabled_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

}  // namespace mocapdb
