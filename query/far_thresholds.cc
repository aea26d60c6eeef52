#include "query/far_thresholds.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "engine/base/file_io.h"
#include "engine/motion/bvh_reader.h"

namespace mocapdb {

using nlohmann::json;

std::string FarThresholdFile(const std::string& index_dir,
                             std::int64_t model_id) {
  return index_dir + "/model-" + std::to_string(model_id) + "-far.json";
}

FarThresholds LoadFarThresholds(const std::string& file, std::int64_t model_id,
                                std::uint64_t windows_hash, double percentile) {
  FarThresholds out;
  Result<std::string> bytes = ReadFileToString(file);
  if (!bytes.ok()) return out;
  const json j = json::parse(*bytes, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object() || j.value("magic", "") != kFarFileMagic ||
      j.value("version", 0) != kFarFileVersion ||
      j.value("model_id", std::int64_t{0}) != model_id ||
      j.value("windows_hash", std::uint64_t{0}) != windows_hash ||
      j.value("percentile", 0.0) != percentile) {
    return out;
  }
  const auto t = j.find("thresholds");
  if (t == j.end() || !t->is_object()) return out;
  for (const auto& [key, v] : t->items()) {
    if (!v.is_object() || !v.contains("value") || !v["value"].is_number() ||
        !v.contains("samples") || !v["samples"].is_number_integer()) {
      return {};
    }
    FarThreshold f{v["value"].get<double>(), v["samples"].get<int>()};
    if (!std::isfinite(f.value) || f.samples < 0) return {};
    out[key] = f;
  }
  return out;
}

Status SaveFarThresholds(const std::string& file, std::int64_t model_id,
                         std::uint64_t windows_hash, double percentile,
                         const FarThresholds& thresholds) {
  json t = json::object();
  for (const auto& [key, f] : thresholds)
    t[key] = {{"value", f.value}, {"samples", f.samples}};
  const json j = {{"magic", kFarFileMagic},   {"version", kFarFileVersion},
                  {"model_id", model_id},     {"windows_hash", windows_hash},
                  {"percentile", percentile}, {"thresholds", t}};
  return WriteFileAtomically(file, j.dump(1) + "\n");
}

double NearestRankPercentile(std::vector<double> values, double p) {
  std::sort(values.begin(), values.end());
  const double rank = std::ceil(p / 100.0 * static_cast<double>(values.size()));
  const std::size_t at = static_cast<std::size_t>(
      std::clamp(rank, 1.0, static_cast<double>(values.size())));
  return values[at - 1];
}

}  // namespace mocapdb
