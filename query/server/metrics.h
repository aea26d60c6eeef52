// Request counters and latency histograms for GET /v1/metrics, in the
// Prometheus text format. Routes are the API's patterns ("/v1/takes/{id}"),
// never raw paths, so a scan of bad URLs cannot grow the series.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

namespace mocapdb::server {

class Metrics {
 public:
  // Upper bounds of the latency buckets, seconds.
  static constexpr std::array<double, 13> kBuckets = {
      0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10};

  void Record(const std::string& route, const std::string& method, int status,
              double seconds);
  void CountQuery(bool ok);

  // Counters and histograms, then each gauge as `name value` (with a HELP
  // line: {name, help, value}).
  struct Gauge {
    std::string name, help;
    double value = 0;
  };
  std::string Render(const std::vector<Gauge>& gauges) const;

 private:
  struct Histogram {
    std::array<std::int64_t, kBuckets.size()> buckets{};
    std::int64_t count = 0;
    double sum = 0;
  };
  mutable std::mutex mu_;
  std::map<std::tuple<std::string, std::string, int>, std::int64_t> requests_;
  std::map<std::string, Histogram> latency_;
  std::int64_t queries_ = 0, failed_queries_ = 0;
};

}  // namespace mocapdb::server
