// AlignSequences (search_query.h): dynamic time warping with the symmetric
// step weights (a diagonal step counts its distance twice, a horizontal or
// vertical one once), normalised by the path's weight (p + the span of the
// longer sequence it covers), so costs of paths of different lengths
// compare. Header-only: the distance is a template argument.
#pragma once

#include <algorithm>
#include <limits>
#include <vector>

namespace mocapdb {

template <typename Distance>
Alignment AlignSequences(int n, int m, MatchMode mode, Distance&& d) {
  Alignment out;
  if (n <= 0 || m <= 0) {
    out.cost = std::numeric_limits<double>::infinity();
    return out;
  }
  // The shorter sequence is matched whole; in part mode the longer one only
  // over the stretch that fits best.
  const bool swap = mode == MatchMode::kPart && n > m;
  out.query_longer = swap;
  const int p = swap ? m : n, q = swap ? n : m;
  auto dist = [&](int i, int j) {
    return swap ? static_cast<double>(d(j, i)) : static_cast<double>(d(i, j));
  };
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> cost(static_cast<std::size_t>(p) * q, inf);
  std::vector<int> begin(cost.size(), 0);
  auto at = [q](int i, int j) { return static_cast<std::size_t>(i) * q + j; };
  for (int i = 0; i < p; ++i) {
    for (int j = 0; j < q; ++j) {
      const double dij = dist(i, j);
      double best = inf;
      int from = j;
      if (i == 0 && (mode == MatchMode::kPart || j == 0)) {
        best = 2 * dij;  // a path may start here
        from = j;
      }
      if (i > 0 && j > 0 && cost[at(i - 1, j - 1)] + 2 * dij < best) {
        best = cost[at(i - 1, j - 1)] + 2 * dij;
        from = begin[at(i - 1, j - 1)];
      }
      if (i > 0 && cost[at(i - 1, j)] + dij < best) {
        best = cost[at(i - 1, j)] + dij;
        from = begin[at(i - 1, j)];
      }
      if (j > 0 && cost[at(i, j - 1)] + dij < best) {
        best = cost[at(i, j - 1)] + dij;
        from = begin[at(i, j - 1)];
      }
      cost[at(i, j)] = best;
      begin[at(i, j)] = from;
    }
  }
  const auto normalised = [&](int j) {
    return cost[at(p - 1, j)] / (p + (j - begin[at(p - 1, j)] + 1));
  };
  int end = q - 1;
  if (mode == MatchMode::kPart) {
    for (int j = 0; j < q; ++j) {
      if (normalised(j) < normalised(end)) end = j;
    }
  }
  out.cost = normalised(end);
  out.begin = begin[at(p - 1, end)];
  out.end = end;
  return out;
}

}  // namespace mocapdb
