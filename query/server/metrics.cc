#include "query/server/metrics.h"

#include <cstdio>

namespace mocapdb::server {

void Metrics::Record(const std::string& route, const std::string& method,
                     int status, double seconds) {
  std::lock_guard<std::mutex> lock(mu_);
  ++requests_[{route, method, status}];
  Histogram& h = latency_[route];
  for (std::size_t i = 0; i < kBuckets.size(); ++i) {
    if (seconds <= kBuckets[i]) ++h.buckets[i];
  }
  ++h.count;
  h.sum += seconds;
}

void Metrics::CountQuery(bool ok) {
  std::lock_guard<std::mutex> lock(mu_);
  ++queries_;
  if (!ok) ++failed_queries_;
}

std::string Metrics::Render(const std::vector<Gauge>& gauges) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::string out;
  char line[512];
  out +=
      "# HELP mocapdb_http_requests_total HTTP requests by route, method and "
      "status.\n# TYPE mocapdb_http_requests_total counter\n";
  for (const auto& [key, n] : requests_) {
    const auto& [route, method, status] = key;
    std::snprintf(line, sizeof line,
                  "mocapdb_http_requests_total{route=\"%s\",method=\"%s\","
                  "status=\"%d\"} %lld\n",
                  route.c_str(), method.c_str(), status,
                  static_cast<long long>(n));
    out += line;
  }
  out +=
      "# HELP mocapdb_http_request_duration_seconds Time from the request "
      "read to the response handed to the socket, by route.\n"
      "# TYPE mocapdb_http_request_duration_seconds histogram\n";
  for (const auto& [route, h] : latency_) {
    for (std::size_t i = 0; i < kBuckets.size(); ++i) {
      std::snprintf(line, sizeof line,
                    "mocapdb_http_request_duration_seconds_bucket{route=\"%s\","
                    "le=\"%g\"} %lld\n",
                    route.c_str(), kBuckets[i],
                    static_cast<long long>(h.buckets[i]));
      out += line;
    }
    std::snprintf(line, sizeof line,
                  "mocapdb_http_request_duration_seconds_bucket{route=\"%s\","
                  "le=\"+Inf\"} %lld\n"
                  "mocapdb_http_request_duration_seconds_sum{route=\"%s\"} "
                  "%.6f\n"
                  "mocapdb_http_request_duration_seconds_count{route=\"%s\"} "
                  "%lld\n",
                  route.c_str(), static_cast<long long>(h.count), route.c_str(),
                  h.sum, route.c_str(), static_cast<long long>(h.count));
    out += line;
  }
  std::snprintf(line, sizeof line,
                "# HELP mocapdb_queries_total Queries run (POST /v1/query).\n"
                "# TYPE mocapdb_queries_total counter\n"
                "mocapdb_queries_total %lld\n"
                "# HELP mocapdb_queries_failed_total Queries refused or "
                "failed.\n"
                "# TYPE mocapdb_queries_failed_total counter\n"
                "mocapdb_queries_failed_total %lld\n",
                static_cast<long long>(queries_),
                static_cast<long long>(failed_queries_));
  out += line;
  for (const Gauge& g : gauges) {
    std::snprintf(line, sizeof line,
                  "# HELP %s %s\n# TYPE %s gauge\n%s %.17g\n", g.name.c_str(),
                  g.help.c_str(), g.name.c_str(), g.name.c_str(), g.value);
    out += line;
  }
  return out;
}

}  // namespace mocapdb::server
