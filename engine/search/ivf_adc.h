// Inverted-file asymmetric-distance search over the codes space (IVF-ADC,
// as in product-quantisation search). A coarse k-means, run on a PCA
// projection of the windows' codebook vectors, splits the windows into
// lists; a query scans only the lists whose centroids are nearest to it,
// scoring each window exactly from its uint16 codes (PqScanner's table).
// So the distances are exact; only the choice of lists is approximate, and
// the number probed is tuned on build against the full scan.
//
// Like AnnIndex, Serialize() keeps the projection, the centroids and each
// window's list, not the codes, which come back from SQLite.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/search/ann_index.h"
#include "engine/search/exact_search.h"
#include "engine/search/pq_scan.h"

namespace mocapdb::search {

struct IvfParams {
  int lists = 0;         // 0: about sqrt(n), a power of two in [16, 4096]
  int reduced_dim = 32;  // PCA dimensions the coarse k-means works in
  int probes = 8;        // lists scanned per query; tuned on build
  int kmeans_iterations = 12;
};

class IvfAdcIndex {
 public:
  ~IvfAdcIndex();
  IvfAdcIndex(const IvfAdcIndex&) = delete;
  IvfAdcIndex& operator=(const IvfAdcIndex&) = delete;

  // codes: n x keyframes, row-major, each below the codebook size (copied).
  static Result<std::unique_ptr<IvfAdcIndex>> Build(PqScanner scanner,
                                                    const std::uint16_t* codes,
                                                    std::size_t n,
                                                    const IvfParams& params,
                                                    std::uint64_t seed);
  // Appends windows to their nearest lists; the centroids stay.
  void Add(const std::uint16_t* codes, std::size_t n);

  // Smallest `probes` whose recall@k against the full scan reaches target,
  // on up to `samples` indexed windows, each queried by its continuous
  // latents (latents: size() x keyframes x channels floats) with its own
  // point left out. Sets params().probes.
  AnnTuning Tune(int k, double target, int samples, std::uint64_t seed,
                 const float* latents);

  // query: keyframes x channels continuous latents. Distances are squared
  // L2 to the windows' codebook vectors, exact for the windows scanned.
  std::vector<Neighbor> Search(const float* query, int k) const;
  // Every window scanned (the ADC scan, equal to exact L2 over the
  // codebook vectors, tested).
  std::vector<Neighbor> SearchFull(const float* query, int k) const;
  // The reference: blocked exact L2 over the materialised codebook vectors.
  std::vector<Neighbor> SearchExact(const float* query, int k) const;
  // Exact, among `points` (each < size()) only.
  std::vector<Neighbor> SearchAmong(
      const float* query, int k, const std::vector<std::int64_t>& points) const;

  std::size_t size() const;
  std::size_t size_at_build() const;  // windows when the lists were built
  const PqScanner& scanner() const;
  // The codes of one indexed window (keyframes of them).
  const std::uint16_t* codes(std::size_t point) const;
  const IvfParams& params() const;
  const AnnTuning& tuning() const;
  std::size_t memory_bytes() const;
  // Windows in the fullest list (how balanced the k-means came out).
  std::size_t largest_list() const;

  Result<std::string> Serialize() const;
  // codes: the windows it was serialised over, in order; more may follow
  // and are added as by Add(). Malformed bytes are kCorrupt.
  static Result<std::unique_ptr<IvfAdcIndex>> Deserialize(
      std::string_view bytes, PqScanner scanner, const std::uint16_t* codes,
      std::size_t n);

  struct Impl;

 private:
  explicit IvfAdcIndex(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocapdb::search
