// Approximate k-NN over float vectors: FLANN randomised kd-trees, optionally
// on a PCA projection, with the candidates re-scored by their exact distance
// in the full space. FLANN stays behind the pimpl; its exceptions come back
// as Status.
//
// The index owns a copy of the vectors (FLANN keeps pointers into them);
// Serialize() writes the parameters, the projection and FLANN's trees, not
// the vectors, which the caller keeps elsewhere (SQLite) and hands back to
// Deserialize().
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/search/exact_search.h"

namespace mocapdb::search {

struct AnnParams {
  // PCA dimensions FLANN searches (0: all). 32 measured best on real
  // latents grown to 100k windows (results/query.md): recall@10 0.978 at
  // 0.66 ms, against 0.928 for all 512 and 0.980 at 1.38 ms for 64.
  int reduced_dim = 32;
  int trees = 4;    // randomised kd-trees
  int checks = 64;  // leaves visited per query (FLANN "checks")
  int rerank = 4;   // candidates re-scored exactly: rerank * k
};

// What Tune() measured, kept in the index file.
struct AnnTuning {
  int sample_queries = 0;
  double target_recall = 0, recall = 0;  // recall@k against ExactKnn
  int k = 0;
};

class AnnIndex {
 public:
  ~AnnIndex();
  AnnIndex(const AnnIndex&) = delete;
  AnnIndex& operator=(const AnnIndex&) = delete;

  // n vectors of dim floats, row-major (copied). seed fixes FLANN's trees.
  static Result<std::unique_ptr<AnnIndex>> Build(const float* vectors,
                                                 std::size_t n, int dim,
                                                 const AnnParams& params,
                                                 std::uint64_t seed);
  // Appends points (copied) to the trees without rebuilding them.
  Status Add(const float* vectors, std::size_t n);

  // Smallest `checks` (doubling from 16) whose recall@k against the exact
  // answer reaches target on up to `samples` of the indexed points used as
  // queries (each query's own point left out). Sets params().checks.
  Result<AnnTuning> Tune(int k, double target, int samples, std::uint64_t seed);

  // Approximate and exact k-NN; distances are exact squared L2 in the full
  // space either way.
  std::vector<Neighbor> Search(const float* query, int k) const;
  std::vector<Neighbor> SearchExact(const float* query, int k) const;
  // Exact, among `points` (each < size()) only.
  std::vector<Neighbor> SearchAmong(
      const float* query, int k, const std::vector<std::int64_t>& points) const;

  std::size_t size() const;
  int dim() const;
  std::size_t size_at_build() const;  // points when the trees were built
  const AnnParams& params() const;
  void set_checks(int checks);
  const AnnTuning& tuning() const;
  void set_tuning(const AnnTuning& t);
  // Bytes held: vectors, projection and FLANN's trees.
  std::size_t memory_bytes() const;
  const float* vector(std::size_t point) const;

  // Parameters, projection and trees (not the vectors).
  Result<std::string> Serialize() const;
  // vectors must be the ones the index was serialised over, in order; more
  // may follow them and are added as by Add(). Malformed bytes are kCorrupt.
  static Result<std::unique_ptr<AnnIndex>> Deserialize(std::string_view bytes,
                                                       const float* vectors,
                                                       std::size_t n, int dim);

  struct Impl;

 private:
  explicit AnnIndex(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocapdb::search
