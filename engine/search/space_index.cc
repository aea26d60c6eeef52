#include "engine/search/space_index.h"

#include <xxhash.h>

#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "engine/base/file_io.h"
#include "engine/store/library.h"

namespace mocapdb::search {

const char* SpaceName(Space space) {
  return space == Space::kLatent ? "latent" : "codes";
}

Result<Space> ParseSpace(const std::string& name) {
  if (name == "latent") return Space::kLatent;
  if (name == "codes") return Space::kCodes;
  return InvalidArgument("unknown space '" + name +
                         "' (expected latent, codes or both)");
}

std::string IndexDir(const std::string& library_path) {
  if (!IsPostgresLocation(library_path)) return library_path + ".index";
  // A PostgreSQL library has no folder of its own: each machine keeps its
  // indexes in its cache, named by host, port and database (no password).
  std::string url = library_path;
  const auto scheme = url.find("://");
  const auto at = url.find('@', scheme + 3);
  const auto colon = url.find(':', scheme + 3);
  if (at != std::string::npos && colon < at) url.erase(colon, at - colon);
  std::string name;
  for (char ch : url.substr(scheme + 3))
    name += std::isalnum(static_cast<unsigned char>(ch)) ? ch : '_';
  if (name.size() > 80) name.resize(80);
  const char* dir = std::getenv("MOCAPDB_INDEX_DIR");
  const char* xdg = std::getenv("XDG_CACHE_HOME");
  const char* home = std::getenv("HOME");
  const std::string root =
      dir != nullptr && *dir != '\0'     ? std::string(dir)
      : xdg != nullptr && *xdg != '\0'   ? std::string(xdg) + "/mocapdb"
      : home != nullptr && *home != '\0' ? std::string(home) + "/.cache/mocapdb"
                                         : std::string("/tmp/mocapdb-index");
  return root + "/" + name + "-" + ContentHash(url).substr(0, 12) + ".index";
}

std::string IndexFile(const std::string& dir, std::int64_t model_id,
                      Space space, int window_frames) {
  return dir + "/model-" + std::to_string(model_id) + "-" + SpaceName(space) +
         "-" + std::to_string(window_frames) + "f.idx";
}

namespace {

std::uint64_t IdsHash(const std::vector<std::int64_t>& ids, std::size_t n) {
  return XXH64(ids.data(), n * sizeof(std::int64_t), 0);
}

template <typename T>
void Put(std::string* out, const T& v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof v);
}
template <typename T>
T Get(std::string_view in, std::size_t at) {
  T v;
  std::memcpy(&v, in.data() + at, sizeof v);
  return v;
}

struct FileHeader {
  std::uint32_t version = 0, space = 0, method = 0;
  std::int64_t model_id = 0;
  std::uint64_t windows = 0, ids_hash = 0;
  std::string_view payload;
};
constexpr std::size_t kHeaderBytes = 8 + 4 * 3 + 8 * 4;

// The file's header and payload, or why it cannot be used.
Result<FileHeader> ParseIndexFile(std::string_view bytes) {
  if (bytes.size() < kHeaderBytes + 8 ||
      std::memcmp(bytes.data(), kIndexMagic, 8) != 0) {
    return Status(StatusCode::kCorrupt, "not a mocapdb index file");
  }
  const std::uint64_t stored = Get<std::uint64_t>(bytes, bytes.size() - 8);
  if (XXH64(bytes.data(), bytes.size() - 8, 0) != stored) {
    return Status(StatusCode::kCorrupt, "checksum mismatch (damaged file)");
  }
  FileHeader h;
  h.version = Get<std::uint32_t>(bytes, 8);
  if (h.version != kIndexFormatVersion) {
    return Status(StatusCode::kUnsupported,
                  "index format version " + std::to_string(h.version) +
                      ", this mocapdb reads " +
                      std::to_string(kIndexFormatVersion));
  }
  h.space = Get<std::uint32_t>(bytes, 12);
  h.method = Get<std::uint32_t>(bytes, 16);
  h.model_id = Get<std::int64_t>(bytes, 20);
  h.windows = Get<std::uint64_t>(bytes, 28);
  h.ids_hash = Get<std::uint64_t>(bytes, 36);
  const std::uint64_t length = Get<std::uint64_t>(bytes, 44);
  if (length != bytes.size() - kHeaderBytes - 8) {
    return Status(StatusCode::kCorrupt, "payload length mismatch");
  }
  h.payload = bytes.substr(kHeaderBytes, length);
  return h;
}

std::vector<SpaceHit> ToHits(const std::vector<Neighbor>& n) {
  std::vector<SpaceHit> out;
  out.reserve(n.size());
  for (const Neighbor& x : n)
    out.push_back({x.point, std::sqrt(x.distance_sq)});
  return out;
}

// L2 to the vectors an AnnIndex holds (latents, or materialised codebook
// vectors).
class VectorDistances : public SpaceIndex::Distances {
 public:
  VectorDistances(const AnnIndex& ann, const float* query)
      : ann_(ann), query_(query, query + ann.dim()) {}
  float operator()(std::int64_t point) const override {
    const float* v = ann_.vector(static_cast<std::size_t>(point));
    float sum = 0;
    for (std::size_t i = 0; i < query_.size(); ++i) {
      const float d = v[i] - query_[i];
      sum += d * d;
    }
    return std::sqrt(sum);
  }

 private:
  const AnnIndex& ann_;
  std::vector<float> query_;
};

// Asymmetric distance from one query's lookup table to windows' codes.
class CodeDistances : public SpaceIndex::Distances {
 public:
  CodeDistances(const PqScanner& scanner, const float* query,
                std::function<const std::uint16_t*(std::int64_t)> codes)
      : scanner_(scanner),
        lut_(scanner.LookupTable(query)),
        codes_(std::move(codes)) {}
  float operator()(std::int64_t point) const override {
    return std::sqrt(
        std::max(0.0f, scanner_.Distance(lut_.data(), codes_(point))));
  }

 private:
  const PqScanner& scanner_;
  std::vector<float> lut_;
  std::function<const std::uint16_t*(std::int64_t)> codes_;
};

class FlannSpaceIndex : public SpaceIndex {
 public:
  FlannSpaceIndex(Space space, std::unique_ptr<AnnIndex> ann)
      : space_(space), ann_(std::move(ann)) {}
  Space space() const override { return space_; }
  std::string method() const override { return "flann"; }
  std::vector<SpaceHit> Search(const float* q, int k) const override {
    return ToHits(ann_->Search(q, k));
  }
  std::vector<SpaceHit> SearchExact(const float* q, int k) const override {
    return ToHits(ann_->SearchExact(q, k));
  }
  std::vector<SpaceHit> SearchAmong(
      const float* q, int k,
      const std::vector<std::int64_t>& points) const override {
    return ToHits(ann_->SearchAmong(q, k, points));
  }
  std::unique_ptr<Distances> DistancesFrom(const float* q) const override {
    return std::make_unique<VectorDistances>(*ann_, q);
  }
  std::size_t size() const override { return ann_->size(); }
  std::size_t memory_bytes() const override { return ann_->memory_bytes(); }
  std::string describe() const override {
    const AnnParams& p = ann_->params();
    const AnnTuning& t = ann_->tuning();
    std::ostringstream s;
    s << "FLANN kd-trees " << p.trees << ", checks " << p.checks << ", "
      << (p.reduced_dim > 0 ? "PCA " + std::to_string(p.reduced_dim) + " of " +
                                  std::to_string(ann_->dim())
                            : "all " + std::to_string(ann_->dim())) +
             " dims, re-rank "
      << p.rerank << "k; recall@" << t.k << " " << t.recall << " on "
      << t.sample_queries << " sample queries";
    return s.str();
  }
  AnnIndex& ann() { return *ann_; }

 private:
  Space space_;
  std::unique_ptr<AnnIndex> ann_;
};

class AdcSpaceIndex : public SpaceIndex {
 public:
  AdcSpaceIndex(PqScanner scanner, std::vector<std::uint16_t> codes,
                int threads)
      : scanner_(std::move(scanner)),
        codes_(std::move(codes)),
        threads_(threads) {}
  Space space() const override { return Space::kCodes; }
  std::string method() const override { return "adc"; }
  std::vector<SpaceHit> Search(const float* q, int k) const override {
    return ToHits(scanner_.Scan(scanner_.LookupTable(q), codes_.data(), size(),
                                k, threads_));
  }
  // The reference: blocked exact L2 over the materialised codebook vectors.
  std::vector<SpaceHit> SearchExact(const float* q, int k) const override {
    return ToHits(
        ExactOverCodebookVectors(scanner_, codes_.data(), size(), q, k));
  }
  std::vector<SpaceHit> SearchAmong(
      const float* q, int k,
      const std::vector<std::int64_t>& points) const override {
    return ToHits(
        scanner_.ScanAmong(scanner_.LookupTable(q), codes_.data(), points, k));
  }
  std::unique_ptr<Distances> DistancesFrom(const float* q) const override {
    const int kf = scanner_.keyframes();
    return std::make_unique<CodeDistances>(
        scanner_, q, [this, kf](std::int64_t p) {
          return codes_.data() + static_cast<std::size_t>(p) * kf;
        });
  }
  std::size_t size() const override {
    return codes_.size() / scanner_.keyframes();
  }
  std::size_t memory_bytes() const override {
    return codes_.size() * sizeof(std::uint16_t) +
           static_cast<std::size_t>(scanner_.codebook_size()) *
               scanner_.channels() * sizeof(float);
  }
  std::string describe() const override {
    return "asymmetric-distance scan of " +
           std::to_string(scanner_.keyframes()) +
           " uint16 codes a window (exact)";
  }

 private:
  PqScanner scanner_;
  std::vector<std::uint16_t> codes_;
  int threads_;
};

class IvfSpaceIndex : public SpaceIndex {
 public:
  explicit IvfSpaceIndex(std::unique_ptr<IvfAdcIndex> ivf)
      : ivf_(std::move(ivf)) {}
  Space space() const override { return Space::kCodes; }
  std::string method() const override { return "ivf-adc"; }
  std::vector<SpaceHit> Search(const float* q, int k) const override {
    return ToHits(ivf_->Search(q, k));
  }
  std::vector<SpaceHit> SearchExact(const float* q, int k) const override {
    return ToHits(ivf_->SearchExact(q, k));
  }
  std::vector<SpaceHit> SearchAmong(
      const float* q, int k,
      const std::vector<std::int64_t>& points) const override {
    return ToHits(ivf_->SearchAmong(q, k, points));
  }
  std::unique_ptr<Distances> DistancesFrom(const float* q) const override {
    return std::make_unique<CodeDistances>(
        ivf_->scanner(), q, [this](std::int64_t p) {
          return ivf_->codes(static_cast<std::size_t>(p));
        });
  }
  std::size_t size() const override { return ivf_->size(); }
  std::size_t memory_bytes() const override { return ivf_->memory_bytes(); }
  std::string describe() const override {
    const IvfParams& p = ivf_->params();
    const AnnTuning& t = ivf_->tuning();
    std::ostringstream s;
    s << "inverted file, " << p.lists << " lists (k-means on PCA "
      << p.reduced_dim << "), " << p.probes
      << " probed, asymmetric-distance scan of their codes; recall@" << t.k
      << " " << t.recall << " on " << t.sample_queries << " sample queries";
    return s.str();
  }

 private:
  std::unique_ptr<IvfAdcIndex> ivf_;
};

// One index kind's part in the file life cycle: load a payload over all n
// windows (returning the window count at its last build), build afresh, or
// serialise what is held.
struct IndexKind {
  std::function<Result<std::size_t>(std::string_view payload)> load;
  std::function<Status()> build;
  std::function<Result<std::string>()> serialize;
};

// Loads `file` when it is this model's and space's, current and not grown
// past twice its build size; otherwise builds. Saves what changed.
Status LoadOrBuild(const std::string& file, const std::string& what,
                   Space space, std::uint32_t method, std::int64_t model_id,
                   const ModelWindows& w, const IndexOptions& o,
                   const IndexKind& kind, std::vector<std::string>* notes) {
  const std::size_t n = w.size();
  bool loaded = false, must_save = false;
  std::size_t saved_windows = 0;
  std::ifstream in(file, std::ios::binary);
  if (in) {
    std::string bytes((std::istreambuf_iterator<char>(in)),
                      std::istreambuf_iterator<char>());
    Result<FileHeader> h = ParseIndexFile(bytes);
    std::string problem;
    if (!h.ok()) {
      problem = h.status().message();
    } else if (h->space != static_cast<std::uint32_t>(space) ||
               h->model_id != model_id || h->method != method) {
      problem = "it belongs to another model, space or method";
    } else if (h->windows > n ||
               IdsHash(w.window_ids, h->windows) != h->ids_hash) {
      problem = "stale: windows were replaced or removed since it was built";
    } else {
      Result<std::size_t> built = kind.load(h->payload);
      if (!built.ok()) {
        problem = built.status().message();
      } else if (n > 2 * *built) {
        problem = "grown from " + std::to_string(*built) + " to " +
                  std::to_string(n) + " windows since its last build";
      } else {
        loaded = true;
        saved_windows = h->windows;
      }
    }
    if (!loaded)
      notes->push_back(file + ": " + problem + "; rebuilding the " + what);
  } else {
    notes->push_back("building the " + what + " (" + std::to_string(n) +
                     " windows)");
  }
  if (!loaded) {
    if (Status s = kind.build(); !s.ok()) return s;
    must_save = true;
  } else if (n > saved_windows) {
    must_save = true;  // the windows added since were appended on load
  }
  if (must_save && o.write) {
    Result<std::string> payload = kind.serialize();
    if (!payload.ok()) return payload.status();
    std::string out(kIndexMagic, 8);
    Put<std::uint32_t>(&out, kIndexFormatVersion);
    Put<std::uint32_t>(&out, static_cast<std::uint32_t>(space));
    Put<std::uint32_t>(&out, method);
    Put<std::int64_t>(&out, model_id);
    Put<std::uint64_t>(&out, n);
    Put<std::uint64_t>(&out, IdsHash(w.window_ids, n));
    Put<std::uint64_t>(&out, payload->size());
    out += *payload;
    Put<std::uint64_t>(&out, XXH64(out.data(), out.size(), 0));
    if (Status s = WriteFileAtomically(file, out); !s.ok()) {
      notes->push_back(s.message() + "; the index is kept in memory only");
    }
  }
  return Status::Ok();
}

}  // namespace

CodesMethod ResolveCodesMethod(const IndexOptions& o, std::size_t n,
                               int codes_per_window) {
  if (o.codes_method != CodesMethod::kAuto) return o.codes_method;
  const std::size_t scan =
      n * static_cast<std::size_t>(std::max(codes_per_window, 1));
  return scan >= o.ivf_min_scan_codes ? CodesMethod::kIvfAdc
                                      : CodesMethod::kAdc;
}

Result<std::unique_ptr<SpaceIndex>> OpenSpaceIndex(
    const std::string& library_path, std::int64_t model_id, Space space,
    const ModelWindows& w, const std::vector<float>& codebook,
    const IndexOptions& o, std::vector<std::string>* notes) {
  const int kf = w.keyframes, c = w.channels, dim = kf * c;
  const std::size_t n = w.size();
  if (n == 0) {
    return NotFound("model " + std::to_string(model_id) +
                    " has encoded no windows yet; run 'mocapdb reindex'");
  }
  if (w.vectors_from != 0)
    return InvalidArgument("the windows' vectors are not all loaded");
  const std::string dir = o.dir.empty() ? IndexDir(library_path) : o.dir;
  const std::string file = IndexFile(dir, model_id, space, w.frames);
  const std::string what = std::string(SpaceName(space)) + " index of model " +
                           std::to_string(model_id) + " (" +
                           std::to_string(w.frames) + "-frame windows)";
  // Latent indexes are always FLANN; codes ones record the method.
  const CodesMethod codes_method = ResolveCodesMethod(o, n, w.keyframes);
  const std::uint32_t method = static_cast<std::uint32_t>(
      space == Space::kLatent ? CodesMethod::kFlann : codes_method);

  std::vector<float> materialised;
  const std::vector<float>* vectors = &w.latents;
  if (space == Space::kCodes) {
    if (codebook.empty() || w.codes.empty()) {
      return Unsupported("model " + std::to_string(model_id) +
                         " has no codebook (an AE model): use --space latent");
    }
    const int cb_size = static_cast<int>(codebook.size() / c);
    for (std::uint16_t code : w.codes) {
      if (code >= cb_size) {
        return Status(StatusCode::kCorrupt,
                      library_path + ": a window has code " +
                          std::to_string(code) + ", outside the codebook");
      }
    }
    PqScanner scanner(codebook, cb_size, c, kf);
    if (codes_method == CodesMethod::kAdc) {
      return std::unique_ptr<SpaceIndex>(
          new AdcSpaceIndex(std::move(scanner), w.codes, o.threads));
    }
    if (codes_method == CodesMethod::kIvfAdc) {
      std::unique_ptr<IvfAdcIndex> ivf;
      IndexKind kind;
      kind.load = [&](std::string_view payload) -> Result<std::size_t> {
        auto r = IvfAdcIndex::Deserialize(payload, scanner, w.codes.data(), n);
        if (!r.ok()) return r.status();
        ivf = std::move(*r);
        return ivf->size_at_build();
      };
      kind.build = [&]() -> Status {
        auto r = IvfAdcIndex::Build(scanner, w.codes.data(), n, o.ivf, o.seed);
        if (!r.ok()) return r.status();
        ivf = std::move(*r);
        // Tuned with the windows' own latents as queries: a query is a
        // window's continuous latents, not its codebook vectors.
        ivf->Tune(10, o.target_recall, o.tune_queries, o.seed,
                  w.latents.data());
        return Status::Ok();
      };
      kind.serialize = [&]() { return ivf->Serialize(); };
      if (Status s = LoadOrBuild(file, what, space, method, model_id, w, o,
                                 kind, notes);
          !s.ok()) {
        return s;
      }
      return std::unique_ptr<SpaceIndex>(new IvfSpaceIndex(std::move(ivf)));
    }
    materialised = scanner.Materialise(w.codes.data(), n);
    vectors = &materialised;
  }

  std::unique_ptr<AnnIndex> ann;
  IndexKind kind;
  kind.load = [&](std::string_view payload) -> Result<std::size_t> {
    auto r = AnnIndex::Deserialize(payload, vectors->data(), n, dim);
    if (!r.ok()) return r.status();
    ann = std::move(*r);
    return ann->size_at_build();
  };
  kind.build = [&]() -> Status {
    auto r = AnnIndex::Build(vectors->data(), n, dim, o.ann, o.seed);
    if (!r.ok()) return r.status();
    ann = std::move(*r);
    Result<AnnTuning> t =
        ann->Tune(10, o.target_recall, o.tune_queries, o.seed);
    return t.ok() ? Status::Ok() : t.status();
  };
  kind.serialize = [&]() { return ann->Serialize(); };
  if (Status s =
          LoadOrBuild(file, what, space, method, model_id, w, o, kind, notes);
      !s.ok()) {
    return s;
  }
  return std::unique_ptr<SpaceIndex>(
      new FlannSpaceIndex(space, std::move(ann)));
}

namespace {

// Exact k-NN over a few vectors held in memory: the windows a reload adds.
class ExactSpaceIndex : public SpaceIndex {
 public:
  ExactSpaceIndex(Space space, std::vector<float> vectors, int dim)
      : space_(space),
        dim_(dim),
        vectors_(std::move(vectors)),
        norms_(SquaredNorms(vectors_.data(), vectors_.size() / dim, dim)) {}
  Space space() const override { return space_; }
  std::string method() const override { return "exact"; }
  std::vector<SpaceHit> Search(const float* q, int k) const override {
    return SearchExact(q, k);
  }
  std::vector<SpaceHit> SearchExact(const float* q, int k) const override {
    return ToHits(
        ExactKnn(vectors_.data(), norms_.data(), size(), dim_, q, 1, k)[0]);
  }
  std::vector<SpaceHit> SearchAmong(
      const float* q, int k,
      const std::vector<std::int64_t>& points) const override {
    TopK top(k);
    for (std::int64_t p : points) top.Push(p, SquaredDistance(p, q));
    return ToHits(top.Take());
  }
  std::unique_ptr<Distances> DistancesFrom(const float* q) const override {
    struct D : Distances {
      const ExactSpaceIndex* index;
      const float* query;
      float operator()(std::int64_t p) const override {
        return std::sqrt(index->SquaredDistance(p, query));
      }
    };
    auto d = std::make_unique<D>();
    d->index = this;
    d->query = q;
    return d;
  }
  std::size_t size() const override { return norms_.size(); }
  std::size_t memory_bytes() const override {
    return (vectors_.size() + norms_.size()) * sizeof(float);
  }
  std::string describe() const override {
    return "exact scan of " + std::to_string(size()) + " windows";
  }
  float SquaredDistance(std::int64_t p, const float* q) const {
    const float* v = vectors_.data() + static_cast<std::size_t>(p) * dim_;
    float sum = 0;
    for (int i = 0; i < dim_; ++i) sum += (v[i] - q[i]) * (v[i] - q[i]);
    return sum;
  }

 private:
  Space space_;
  int dim_;
  std::vector<float> vectors_;
  std::vector<float> norms_;
};

// Two sorted hit lists, the first's points before the second's (shifted by
// `offset`): the k nearest of both, ties to the lower point.
std::vector<SpaceHit> MergeHits(const std::vector<SpaceHit>& a,
                                const std::vector<SpaceHit>& b,
                                std::int64_t offset, int k) {
  std::vector<SpaceHit> out;
  out.reserve(std::min<std::size_t>(a.size() + b.size(), std::max(k, 0)));
  std::size_t i = 0, j = 0;
  while (static_cast<int>(out.size()) < k && (i < a.size() || j < b.size())) {
    if (j == b.size() || (i < a.size() && a[i].distance <= b[j].distance)) {
      out.push_back(a[i++]);
    } else {
      out.push_back({b[j].point + offset, b[j].distance});
      ++j;
    }
  }
  return out;
}

class AppendedSpaceIndex : public SpaceIndex {
 public:
  AppendedSpaceIndex(std::shared_ptr<const SpaceIndex> base,
                     std::unique_ptr<SpaceIndex> added)
      : base_(std::move(base)),
        added_(std::move(added)),
        offset_(static_cast<std::int64_t>(base_->size())) {}
  Space space() const override { return base_->space(); }
  std::string method() const override { return base_->method(); }
  std::vector<SpaceHit> Search(const float* q, int k) const override {
    return MergeHits(base_->Search(q, k), added_->Search(q, k), offset_, k);
  }
  std::vector<SpaceHit> SearchExact(const float* q, int k) const override {
    return MergeHits(base_->SearchExact(q, k), added_->SearchExact(q, k),
                     offset_, k);
  }
  std::vector<SpaceHit> SearchAmong(
      const float* q, int k,
      const std::vector<std::int64_t>& points) const override {
    std::vector<std::int64_t> in_base, in_added;
    for (std::int64_t p : points) {
      if (p < offset_) {
        in_base.push_back(p);
      } else {
        in_added.push_back(p - offset_);
      }
    }
    return MergeHits(base_->SearchAmong(q, k, in_base),
                     added_->SearchAmong(q, k, in_added), offset_, k);
  }
  std::unique_ptr<Distances> DistancesFrom(const float* q) const override {
    struct D : Distances {
      std::unique_ptr<Distances> base, added;
      std::int64_t offset = 0;
      float operator()(std::int64_t p) const override {
        return p < offset ? (*base)(p) : (*added)(p - offset);
      }
    };
    auto d = std::make_unique<D>();
    d->base = base_->DistancesFrom(q);
    d->added = added_->DistancesFrom(q);
    d->offset = offset_;
    return d;
  }
  std::size_t size() const override { return base_->size() + added_->size(); }
  // The shared part counts here and in every engine that holds it.
  std::size_t memory_bytes() const override {
    return base_->memory_bytes() + added_->memory_bytes();
  }
  std::string describe() const override {
    return base_->describe() + "; " + std::to_string(added_->size()) +
           " windows added since: " + added_->describe();
  }

 private:
  std::shared_ptr<const SpaceIndex> base_;
  std::unique_ptr<SpaceIndex> added_;
  std::int64_t offset_;
};

}  // namespace

Result<std::unique_ptr<SpaceIndex>> BuildAddedIndex(
    Space space, const ModelWindows& w, std::size_t from,
    const std::vector<float>& codebook, const IndexOptions& o) {
  const int kf = w.keyframes, c = w.channels, dim = kf * c;
  const std::size_t n = w.size();
  if (from >= n) return InvalidArgument("no windows added to index");
  if (from < w.vectors_from)
    return InvalidArgument("the added windows' vectors are not loaded");
  const std::size_t added = n - from;
  const std::size_t loaded = n - w.vectors_from;   // windows with vectors
  const std::size_t skip = from - w.vectors_from;  // of those, not added
  if (space == Space::kCodes) {
    if (codebook.empty() || w.codes.size() != loaded * kf) {
      return Unsupported(
          "model has no codebook (an AE model): use --space "
          "latent");
    }
    const int cb_size = static_cast<int>(codebook.size() / c);
    std::vector<std::uint16_t> codes(w.codes.begin() + skip * kf,
                                     w.codes.end());
    for (std::uint16_t code : codes) {
      if (code >= cb_size) {
        return Status(StatusCode::kCorrupt, "a window has code " +
                                                std::to_string(code) +
                                                ", outside the codebook");
      }
    }
    return std::unique_ptr<SpaceIndex>(new AdcSpaceIndex(
        PqScanner(codebook, cb_size, c, kf), std::move(codes), o.threads));
  }
  if (w.latents.size() != loaded * static_cast<std::size_t>(dim)) {
    return InvalidArgument("the windows' latents are not loaded");
  }
  const float* first = w.latents.data() + skip * dim;
  if (added < kExactAddedWindows) {
    return std::unique_ptr<SpaceIndex>(new ExactSpaceIndex(
        space, std::vector<float>(first, first + added * dim), dim));
  }
  Result<std::unique_ptr<AnnIndex>> ann =
      AnnIndex::Build(first, added, dim, o.ann, o.seed);
  if (!ann.ok()) return ann.status();
  Result<AnnTuning> t =
      (*ann)->Tune(10, o.target_recall, o.tune_queries, o.seed);
  if (!t.ok()) return t.status();
  return std::unique_ptr<SpaceIndex>(
      new FlannSpaceIndex(space, std::move(*ann)));
}

std::unique_ptr<SpaceIndex> AppendedIndex(
    std::shared_ptr<const SpaceIndex> base, std::unique_ptr<SpaceIndex> added) {
  return std::make_unique<AppendedSpaceIndex>(std::move(base),
                                              std::move(added));
}

Result<std::vector<std::string>> UpdateSearchIndexes(
    const Library& library, std::int64_t model_id,
    const std::vector<float>& codebook, const IndexOptions& options) {
  Result<std::vector<int>> lengths = library.WindowLengths(model_id);
  if (!lengths.ok()) return lengths.status();
  std::vector<std::string> notes;
  for (int frames : *lengths) {
    Result<ModelWindows> w = library.LoadModelWindows(model_id, frames);
    if (!w.ok()) return w.status();
    if (w->size() == 0) continue;
    // The full ADC scan has no file: it reads the codes as they are.
    std::vector<Space> spaces = {Space::kLatent};
    if (ResolveCodesMethod(options, w->size(), w->keyframes) !=
            CodesMethod::kAdc &&
        !codebook.empty() && !w->codes.empty()) {
      spaces.push_back(Space::kCodes);
    }
    for (Space space : spaces) {
      Result<std::unique_ptr<SpaceIndex>> index = OpenSpaceIndex(
          library.path(), model_id, space, *w, codebook, options, &notes);
      if (!index.ok()) return index.status();
    }
  }
  return notes;
}

}  // namespace mocapdb::search
