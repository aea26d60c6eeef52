// The alignment stage's dynamic time warping (query/align_sequences.inl).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "query/search_query.h"

namespace mocapdb {
namespace {

double Dist(double a, double b) { return std::abs(a - b); }

Alignment Align(const std::vector<double>& q, const std::vector<double>& t,
                MatchMode mode) {
  return AlignSequences(static_cast<int>(q.size()), static_cast<int>(t.size()),
                        mode, [&](int i, int j) { return Dist(q[i], t[j]); });
}

TEST(AlignSequences, AnExactStretchIsFoundAtItsPlaceAtNoCost) {
  const std::vector<double> take = {9, 8, 1, 2, 3, 4, 7, 7, 6};
  const Alignment a = Align({1, 2, 3, 4}, take, MatchMode::kPart);
  EXPECT_DOUBLE_EQ(a.cost, 0.0);
  EXPECT_EQ(a.begin, 2);
  EXPECT_EQ(a.end, 5);
  EXPECT_FALSE(a.query_longer);
  // Whole matching must also cover the ends, which do not match.
  const Alignment w = Align({1, 2, 3, 4}, take, MatchMode::kWhole);
  EXPECT_GT(w.cost, 0.5);
  EXPECT_EQ(w.begin, 0);
  EXPECT_EQ(w.end, 8);
}

TEST(AlignSequences, TimeStretchingCostsNothing) {
  // The same motion at half speed: every element twice.
  const Alignment a =
      Align({1, 2, 3, 4}, {1, 1, 2, 2, 3, 3, 4, 4}, MatchMode::kWhole);
  EXPECT_DOUBLE_EQ(a.cost, 0.0);
}

TEST(AlignSequences, CostIsTheMeanDistanceAlongADiagonalPath) {
  // Every element off by 0.5: the diagonal path's mean distance.
  const Alignment a = Align({1, 2, 3}, {1.5, 2.5, 3.5}, MatchMode::kWhole);
  EXPECT_NEAR(a.cost, 0.5, 1e-12);
  // A closer take ranks first.
  const Alignment b = Align({1, 2, 3}, {1.1, 2.1, 3.1}, MatchMode::kWhole);
  EXPECT_LT(b.cost, a.cost);
}

TEST(AlignSequences, AQueryLongerThanTheTakeMatchesTheTakeInsideIt) {
  const Alignment a = Align({5, 5, 1, 2, 3, 5}, {1, 2, 3}, MatchMode::kPart);
  EXPECT_TRUE(a.query_longer);
  EXPECT_DOUBLE_EQ(a.cost, 0.0);
  EXPECT_EQ(a.begin, 2);
  EXPECT_EQ(a.end, 4);
}

TEST(AlignSequences, EmptySequencesCostInfinity) {
  EXPECT_TRUE(std::isinf(Align({}, {1, 2}, MatchMode::kPart).cost));
  EXPECT_TRUE(std::isinf(Align({1}, {}, MatchMode::kWhole).cost));
}

}  // namespace
}  // namespace mocapdb
