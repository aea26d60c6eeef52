// The search indexes of one model: one per space.
//  - latent: each window's KF x C continuous latents, concatenated;
//  - codes: each window's codebook vectors, scored from its uint16 codes by
//    an asymmetric-distance scan (PqScanner) of every window, or of the
//    nearest lists of an inverted file (IvfAdcIndex) in large libraries;
//    or, for the benchmark's comparison, by a FLANN index over the
//    materialised codebook vectors (CodesMethod::kFlann).
// FLANN indexes and inverted files live in files next to the library
// (IndexDir); their vectors and codes come from SQLite. A missing, stale or
// corrupt file is rebuilt with a note; windows added since it was saved are
// appended, with a full rebuild once the index has grown past twice its size at
// the last build.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/search/ann_index.h"
#include "engine/search/ivf_adc.h"
#include "engine/search/pq_scan.h"
#include "engine/store/library.h"

namespace mocapdb::search {

enum class Space { kLatent, kCodes };
const char* SpaceName(Space space);
Result<Space> ParseSpace(const std::string& name);

// How the codes space is searched. The first three are recorded in index
// files; kAuto picks the full scan below IndexOptions::ivf_min_scan_codes
// and the inverted file from there.
enum class CodesMethod { kAdc = 0, kFlann = 1, kIvfAdc = 2, kAuto = 3 };

// Index file: "MCDBIDX1", format version (uint32), space (uint32), method
// (uint32), model id (int64), window count (uint64), XXH64 of those windows'
// ids (uint64), payload length (uint64), payload (AnnIndex::Serialize), then
// an XXH64 of everything before it. Little-endian.
constexpr char kIndexMagic[8] = {'M', 'C', 'D', 'B', 'I', 'D', 'X', '1'};
constexpr std::uint32_t kIndexFormatVersion = 1;

struct IndexOptions {
  std::string dir;              // empty: IndexDir(library path)
  bool write = true;            // save built or grown indexes
  double target_recall = 0.97;  // tuned on build, margin over the 0.95 goal
  int tune_queries = 200;
  std::uint64_t seed = 1;
  CodesMethod codes_method = CodesMethod::kAuto;
  // The full ADC scan is exact and needs no file, but reads every code:
  // windows x codes per window. From 800,000 codes (50,000 4 s windows of
  // 16 codes, 100,000 2 s ones of 8) it costs about 1 ms a query window,
  // rising linearly (1.4 ms for 74k 4 s windows, results/query.md), and the
  // inverted file takes over.
  std::size_t ivf_min_scan_codes = 800000;
  AnnParams ann;    // checks are tuned at build
  IvfParams ivf;    // probes are tuned at build
  int threads = 2;  // for the ADC scan
};

// The codes method `options` gives for n windows (kAuto resolved).
CodesMethod ResolveCodesMethod(const IndexOptions& options, std::size_t n,
                               int codes_per_window);

// "<library>.index": where a library's index files are kept; for a
// PostgreSQL library, a folder per database under $MOCAPDB_INDEX_DIR
// (default $XDG_CACHE_HOME/mocapdb or ~/.cache/mocapdb).
std::string IndexDir(const std::string& library_path);
// One file per model, space and window length.
std::string IndexFile(const std::string& dir, std::int64_t model_id,
                      Space space, int window_frames);

struct SpaceHit {
  std::int64_t point = 0;  // window position in ModelWindows
  float distance = 0;      // L2 in the space
};

class SpaceIndex {
 public:
  virtual ~SpaceIndex() = default;
  virtual Space space() const = 0;
  virtual std::string method() const = 0;  // "flann", "adc", "ivf-adc"
  // query: the window's latents, KF x C.
  virtual std::vector<SpaceHit> Search(const float* query, int k) const = 0;
  virtual std::vector<SpaceHit> SearchExact(const float* query,
                                            int k) const = 0;
  // Exact k-NN among `points` only (window positions, each < size()): for
  // filters that allow few windows, where the nearest ones overall may all
  // be filtered out. Costs one distance per point.
  virtual std::vector<SpaceHit> SearchAmong(
      const float* query, int k,
      const std::vector<std::int64_t>& points) const = 0;
  // Exact distances (L2 in the space, as Search gives them) from one query
  // to stored windows: prepared once per query, then one call per window.
  // For aligning a clip's windows with a candidate take's.
  class Distances {
   public:
    virtual ~Distances() = default;
    virtual float operator()(std::int64_t point) const = 0;
  };
  virtual std::unique_ptr<Distances> DistancesFrom(
      const float* query) const = 0;
  virtual std::size_t size() const = 0;
  virtual std::size_t memory_bytes() const = 0;
  // The method, its parameters and how they were measured.
  virtual std::string describe() const = 0;
};

// Opens (loading, growing or rebuilding its file as needed) the index of
// `space` over the model's windows of one length (windows.frames). codebook:
// [1024][C] for the codes space (empty for AE models, which have none). Notes
// say what was rebuilt and why.
Result<std::unique_ptr<SpaceIndex>> OpenSpaceIndex(
    const std::string& library_path, std::int64_t model_id, Space space,
    const ModelWindows& windows, const std::vector<float>& codebook,
    const IndexOptions& options, std::vector<std::string>* notes);

// Below this many windows an added index (BuildAddedIndex) is an exact scan;
// from there a tuned FLANN index (latent) as OpenSpaceIndex builds.
constexpr std::size_t kExactAddedWindows = 4096;

// The index of `space` over windows [from, w.size()) of w (its points
// counted from `from`), in memory only: the windows a reload adds beside an
// index of the ones before them that another engine shares. The codes space
// is always the exact ADC scan; the latent space an exact scan below
// kExactAddedWindows, else FLANN. Distances are those OpenSpaceIndex's
// indexes give (L2 in the space), so hits of both merge by distance.
Result<std::unique_ptr<SpaceIndex>> BuildAddedIndex(
    Space space, const ModelWindows& w, std::size_t from,
    const std::vector<float>& codebook, const IndexOptions& options);

// `base`'s windows, then `added`'s (point p of added is base->size() + p),
// searched together and merged by distance: exact searches stay exact, and
// an approximate one finds at least what each part finds. `base` is shared
// with other engines and is never modified (it is searched concurrently).
std::unique_ptr<SpaceIndex> AppendedIndex(
    std::shared_ptr<const SpaceIndex> base, std::unique_ptr<SpaceIndex> added);

// Brings the model's index files up to date with the library's windows
// (after ingest or reindex): builds missing ones, appends new windows,
// rebuilds stale ones. codebook: as for OpenSpaceIndex. Returns what was
// done, one line each.
Result<std::vector<std::string>> UpdateSearchIndexes(
    const Library& library, std::int64_t model_id,
    const std::vector<float>& codebook, const IndexOptions& options);

}  // namespace mocapdb::search
