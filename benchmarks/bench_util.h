// Small timing helpers shared by the benchmark programs.
#pragma once

#include <chrono>

namespace mocapdb::bench {

using Clock = std::chrono::steady_clock;

// Seconds elapsed since t0.
inline double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace mocapdb::bench
