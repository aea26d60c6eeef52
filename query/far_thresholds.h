// The far-query thresholds of a library and model (QueryResult::far),
// cached in a file beside its index files so each is measured once.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "engine/base/status.h"

namespace mocapdb {

struct FarThreshold {
  double value = 0;  // the percentile of the calibration clips' best matches
  int samples = 0;   // calibration clips measured; 0: too few to calibrate
};
// By calibration key (the kind of clip: mode, figure, space, window length).
using FarThresholds = std::map<std::string, FarThreshold>;

// File: JSON {"magic": "mocapdb-far-thresholds", "version": 1, "model_id",
// "windows_hash" (of the windows indexed, so a grown library recalibrates),
// "percentile", "thresholds": {key: {"value", "samples"}}}.
constexpr const char* kFarFileMagic = "mocapdb-far-thresholds";
constexpr int kFarFileVersion = 1;

// "<index dir>/model-<id>-far.json".
std::string FarThresholdFile(const std::string& index_dir,
                             std::int64_t model_id);

// The thresholds the file holds for this model, windows and percentile;
// empty when it is missing, damaged, of another version or stale.
FarThresholds LoadFarThresholds(const std::string& file, std::int64_t model_id,
                                std::uint64_t windows_hash, double percentile);

// Writes them atomically (readers never see half a file).
Status SaveFarThresholds(const std::string& file, std::int64_t model_id,
                         std::uint64_t windows_hash, double percentile,
                         const FarThresholds& thresholds);

// The p-th percentile (0 < p <= 100) of values by nearest rank: the
// smallest value at least p% of them do not exceed. values: not empty.
double NearestRankPercentile(std::vector<double> values, double p);

}  // namespace mocapdb
