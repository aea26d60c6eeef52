// Ranking quality for label retrieval (search tests and baselines).
// Header-only value code.
#pragma once

#include <algorithm>
#include <vector>

namespace mocapdb {

struct RankingScores {
  double p1 = 0, p5 = 0, p10 = 0;
  double ap = 0;  // average precision over the first `depth` answers
};

// relevant: whether each answer, best first, is relevant; relevant_total:
// how many relevant answers exist (> 0). Precision at k divides by k even
// when fewer answers came back; AP divides by min(relevant_total, depth).
inline RankingScores ScoreRanking(const std::vector<bool>& relevant,
                                  int relevant_total, int depth = 10) {
  RankingScores s;
  const auto precision = [&](std::size_t k) {
    int hits = 0;
    for (std::size_t i = 0; i < k && i < relevant.size(); ++i)
      hits += relevant[i];
    return static_cast<double>(hits) / k;
  };
  s.p1 = precision(1);
  s.p5 = precision(5);
  s.p10 = precision(10);
  int hits = 0;
  for (std::size_t i = 0;
       i < relevant.size() && i < static_cast<std::size_t>(depth); ++i) {
    if (relevant[i]) s.ap += static_cast<double>(++hits) / (i + 1);
  }
  s.ap /= std::max(1, std::min(relevant_total, depth));
  return s;
}

}  // namespace mocapdb
