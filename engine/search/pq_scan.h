// Asymmetric-distance scan over product-quantised windows: a window is KF
// codes into one shared codebook of C-dimensional vectors, and its squared
// distance to a query's continuous latents (KF x C) is the sum of KF entries
// of a per-query lookup table. Exact for the codes space (the distance to
// the window's codebook vectors), from 2 bytes per key-frame.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/search/exact_search.h"

namespace mocapdb::search {

class PqScanner {
 public:
  // codebook: [codebook_size][channels], row-major; copied.
  PqScanner(std::vector<float> codebook, int codebook_size, int channels,
            int keyframes);

  int keyframes() const { return keyframes_; }
  int channels() const { return channels_; }
  int codebook_size() const { return codebook_size_; }
  const float* codebook() const { return codebook_.data(); }

  // [KF][codebook_size] squared distances from each query sub-vector to
  // every code. query: KF x C floats.
  std::vector<float> LookupTable(const float* query) const;

  // One window's squared distance: KF entries of `lut`, one per code.
  float Distance(const float* lut, const std::uint16_t* window_codes) const {
    float d = 0;
    for (int k = 0; k < keyframes_; ++k)
      d += lut[k * codebook_size_ + window_codes[k]];
    return d;
  }

  // The k windows (codes: n x KF, row-major) nearest to the query behind
  // `lut`, scanning on `threads` threads.
  std::vector<Neighbor> Scan(const std::vector<float>& lut,
                             const std::uint16_t* codes, std::size_t n, int k,
                             int threads) const;

  // The k nearest among `points` (window positions into codes).
  std::vector<Neighbor> ScanAmong(const std::vector<float>& lut,
                                  const std::uint16_t* codes,
                                  const std::vector<std::int64_t>& points,
                                  int k) const;

  // The windows' codebook vectors, n x (KF * C): what a float index over the
  // codes space stores.
  std::vector<float> Materialise(const std::uint16_t* codes,
                                 std::size_t n) const;

 private:
  std::vector<float> codebook_;
  int codebook_size_, channels_, keyframes_;
};

// The k windows (codes: n x KF) nearest to query by exact L2 over their
// materialised codebook vectors, in blocks: the codes space's reference.
std::vector<Neighbor> ExactOverCodebookVectors(const PqScanner& scanner,
                                               const std::uint16_t* codes,
                                               std::size_t n,
                                               const float* query, int k);

}  // namespace mocapdb::search
