#include "engine/store/library.h"

#include <sqlite3.h>
#include <xxhash.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/store/library_internal.h"
#include "engine/store/motion_blob.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {
#include "schema_migrations.inc"

// Identifies a skeleton's joint names and hierarchy (the skeletons table's
// signature column). Format: "J:<count>:<fnv1a64 hex>".
std::string SkeletonSignature(const Skeleton& s) {
  std::uint64_t h = 1469598103934665603ull;  // FNV-1a 64
  auto mix = [&h](const void* data, std::size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  };
  for (const Joint& j : s.joints) {
    mix(j.name.data(), j.name.size());
    const std::int32_t parent = j.parent;
    mix(&parent, sizeof parent);
  }
  char buf[64];
  std::snprintf(buf, sizeof buf, "J:%d:%016llx", s.num_joints(),
                static_cast<unsigned long long>(h));
  return buf;
}

// A mapping as stored in mappings.record: every field of SkeletonMapping.
std::string MappingRecord(const SkeletonMapping& m) {
  nlohmann::json parts = nlohmann::json::array();
  for (const PartSource& p : m.parts) {
    parts.push_back({{"joint", p.joint},
                     {"blend_joint", p.blend_joint},
                     {"blend", p.blend},
                     {"method", p.method},
                     {"confidence", p.confidence}});
  }
  return nlohmann::json{{"parts", parts},
                        {"confidence", m.confidence},
                        {"convention", m.convention},
                        {"skipped", m.skipped},
                        {"warnings", m.warnings},
                        {"up_axis", m.up_axis},
                        {"up_sign", m.up_sign},
                        {"leg_length", m.leg_length},
                        {"units_to_m", m.units_to_m},
                        {"num_joints", m.num_joints}}
      .dump();
}

Result<SkeletonMapping> ParseMappingRecord(const std::string& text,
                                           const std::string& where) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  SkeletonMapping m;
  try {
    const auto& parts = j.at("parts");
    if (!parts.is_array() || parts.size() != m.parts.size()) {
      return Status(
          StatusCode::kCorrupt,
          where + ": mapping has " + std::to_string(parts.size()) + " parts");
    }
    for (std::size_t i = 0; i < m.parts.size(); ++i) {
      PartSource& p = m.parts[i];
      p.joint = parts[i].at("joint").get<int>();
      p.blend_joint = parts[i].at("blend_joint").get<int>();
      p.blend = parts[i].at("blend").get<double>();
      p.method = parts[i].at("method").get<std::string>();
      p.confidence = parts[i].at("confidence").get<double>();
    }
    m.confidence = j.at("confidence").get<double>();
    m.convention = j.at("convention").get<std::string>();
    m.skipped = j.at("skipped").get<std::vector<std::string>>();
    m.warnings = j.at("warnings").get<std::vector<std::string>>();
    m.up_axis = j.at("up_axis").get<int>();
    m.up_sign = j.at("up_sign").get<int>();
    m.leg_length = j.at("leg_length").get<double>();
    m.units_to_m = j.at("units_to_m").get<double>();
    m.num_joints = j.at("num_joints").get<int>();
  } catch (const nlohmann::json::exception& e) {
    return Status(StatusCode::kCorrupt,
                  where + ": unreadable mapping (" + e.what() + ")");
  }
  if (m.up_axis < 0 || m.up_axis > 2) {
    return Status(StatusCode::kCorrupt, where + ": mapping up axis");
  }
  return m;
}

int LatestSchemaVersion() {
  int v = 0;
  for (const EmbeddedMigration& m : kMigrations) v = std::max(v, m.version);
  return v;
}

// A prepared statement; finalized on scope exit.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql) {
    prepare_rc_ = rc_ = sqlite3_prepare_v2(db, sql, -1, &s_, nullptr);
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  bool prepared() const { return prepare_rc_ == SQLITE_OK; }
  Stmt& Bind(int i, std::int64_t v) {
    sqlite3_bind_int64(s_, i, v);
    return *this;
  }
  Stmt& Bind(int i, int v) { return Bind(i, static_cast<std::int64_t>(v)); }
  Stmt& Bind(int i, double v) {
    sqlite3_bind_double(s_, i, v);
    return *this;
  }
  Stmt& Bind(int i, const std::string& v) {
    sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()),
                      SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& Bind(int i, const char* v) { return Bind(i, std::string(v)); }
  Stmt& BindBlob(int i, const void* data, std::size_t n) {
    sqlite3_bind_blob64(s_, i, n == 0 ? "" : data, n, SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindNull(int i) {
    sqlite3_bind_null(s_, i);
    return *this;
  }
  // SQLITE_ROW, SQLITE_DONE or an error code.
  int Step() { return rc_ = prepared() ? sqlite3_step(s_) : rc_; }
  void Reset() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
  }
  int rc() const { return rc_; }
  std::int64_t Int(int c) const { return sqlite3_column_int64(s_, c); }
  double Double(int c) const { return sqlite3_column_double(s_, c); }
  bool IsNull(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
  std::string Text(int c) const {
    const auto* p = sqlite3_column_text(s_, c);
    return p ? std::string(reinterpret_cast<const char*>(p),
                           sqlite3_column_bytes(s_, c))
             : std::string();
  }
  std::string_view Blob(int c) const {
    const void* p = sqlite3_column_blob(s_, c);
    return p ? std::string_view(static_cast<const char*>(p),
                                sqlite3_column_bytes(s_, c))
             : std::string_view();
  }

 private:
  sqlite3_stmt* s_ = nullptr;
  int prepare_rc_, rc_;
};

}  // namespace

// The SQLite backend: one library file, one connection.
class SqliteLibrary final : public Library {
 public:
  static Result<std::unique_ptr<Library>> Open(const std::string& path,
                                               LibraryMode mode);
  ~SqliteLibrary() override;
  const char* backend() const override { return "sqlite"; }
  const std::string& path() const override;
  int schema_version() const override;
  Result<std::int64_t> EnsureSession(const SessionSpec& spec) override;
  Result<KnownFiles> LoadKnownFiles() const override;
  Result<std::int64_t> InsertTake(const NewTake& take) override;
  Result<std::vector<SessionInfo>> ListSessions() const override;
  Result<std::vector<TakeInfo>> ListTakes(
      const TakeFilter& filter) const override;
  Result<TakeInfo> FindTake(const std::string& ref) const override;
  Result<Motion> LoadMotion(std::int64_t take_id) const override;
  Result<SkeletonMapping> TakeMapping(std::int64_t take_id,
                                      const Motion& motion) const override;
  Status StoreMapping(std::int64_t take_id, const SkeletonMapping* mapping,
                      const std::string& problem) override;
  Result<Skeleton> LoadSkeleton(std::int64_t skeleton_id) const override;
  Result<LibraryStats> Stats() const override;
  Result<std::int64_t> AddModel(const NewModel& model) override;
  Status SetActiveModel(std::int64_t model_id) override;
  Result<std::optional<std::int64_t>> ActiveModel() const override;
  Result<std::vector<ModelRecord>> ListModels() const override;
  Result<ModelRecord> GetModel(std::int64_t model_id) const override;
  Result<std::string> ModelBytes(std::int64_t model_id) const override;
  Result<std::vector<std::int64_t>> TakesNotEncodedBy(
      std::int64_t model_id) const override;
  Status StoreEncoding(std::int64_t model_id, std::int64_t take_id,
                       const TakeEncoding& encoding) override;
  Result<TakeEncoding> LoadEncoding(std::int64_t model_id,
                                    std::int64_t take_id) const override;
  Result<ModelWindows> LoadModelWindows(
      std::int64_t model_id, int frames,
      std::int64_t vectors_after_id) const override;
  Result<std::vector<int>> WindowLengths(std::int64_t model_id) const override;
  Result<std::int64_t> DataVersion() const override;
  Result<std::vector<std::string>> CheckConsistency() const override;
  Result<BackupReport> Backup(const std::string& out_path) const override;
  Result<StoredTake> ReadStoredTake(std::int64_t take_id) const override;
  Result<StoredEncoding> ReadStoredEncoding(
      std::int64_t model_id, std::int64_t take_id) const override;
  Status WriteStoredSession(const SessionInfo& session) override;
  Status WriteStoredModel(const ModelRecord& model,
                          const std::string& data) override;
  Status WriteStoredTake(const StoredTake& take,
                         const std::vector<StoredEncoding>& encodings) override;
  Status WriteStoredEncoding(const StoredEncoding& encoding) override;

  struct Impl;

 private:
  explicit SqliteLibrary(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct SqliteLibrary::Impl {
  sqlite3* db = nullptr;
  std::string path;
  LibraryMode mode = LibraryMode::kReadWrite;
  int schema_version = 0;

  ~Impl() {
    cache.clear();  // finalize before closing
    if (db != nullptr) sqlite3_close_v2(db);
  }

  // SQLite's busy handler: called while another connection holds the lock
  // (count = calls so far in this wait). Sleeps a little longer each time,
  // says once after a few seconds that it is waiting, gives up at the
  // timeout (SQLITE_BUSY then reaches Error above).
  static int WaitWhileBusy(void* self, int count) {
    auto* impl = static_cast<Impl*>(self);
    const auto now = std::chrono::steady_clock::now();
    if (count == 0) {
      impl->busy_since = now;
      impl->busy_said = false;
    }
    const double waited =
        std::chrono::duration<double>(now - impl->busy_since).count();
    if (waited > kBusyTimeoutSeconds) return 0;
    if (waited > kBusyMessageSeconds && !impl->busy_said) {
      std::fprintf(stderr,
                   "mocapdb: %s is busy: another process is writing to it; "
                   "waiting (up to %.0f s)\n",
                   impl->path.c_str(), kBusyTimeoutSeconds);
      impl->busy_said = true;
    }
    std::this_thread::sleep_for(
        std::chrono::milliseconds(std::min(1 + count, 50)));
    return 1;
  }
  std::chrono::steady_clock::time_point busy_since;
  bool busy_said = false;

  // An error naming the library and SQLite's reason, with a code a caller
  // can branch on.
  Status Error(const std::string& what, int rc) const {
    const int primary = rc & 0xff;
    std::string reason =
        db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
    if (primary == SQLITE_NOTADB) {
      return Status(StatusCode::kCorrupt,
                    path + ": not a mocapdb library (not an SQLite database)");
    }
    if (primary == SQLITE_CORRUPT) {
      return Status(StatusCode::kCorrupt,
                    path + ": the library file is damaged (" + reason +
                        "); restore it from a backup");
    }
    if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED) {
      char waited[200];
      std::snprintf(waited, sizeof waited,
                    ": another process kept the library locked for over %.0f "
                    "s (%s); try again when it has finished",
                    kBusyTimeoutSeconds, reason.c_str());
      return IoError(path + ": " + what + waited);
    }
    if (primary == SQLITE_READONLY) {
      return IoError(path + ": " + what + ": the library is read-only (" +
                     reason + ")");
    }
    if (primary == SQLITE_FULL) {
      return IoError(path + ": " + what + ": disk full");
    }
    return IoError(path + ": " + what + ": " + reason);
  }

  // Key-frames and channels of a model: the shape of its windows.
  Status ModelShape(std::int64_t model_id, int* keyframes,
                    int* channels) const {
    Stmt m(db, "SELECT keyframes, channels FROM models WHERE id = ?1");
    m.Bind(1, model_id);
    const int rc = m.Step();
    if (rc == SQLITE_DONE) {
      return NotFound("no model " + std::to_string(model_id) +
                      " in the library (see 'mocapdb models')");
    }
    if (rc != SQLITE_ROW) return Error("reading model", rc);
    *keyframes = static_cast<int>(m.Int(0));
    *channels = static_cast<int>(m.Int(1));
    return Status::Ok();
  }

  Status Exec(const char* sql, const std::string& what) {
    char* err = nullptr;
    const int rc = sqlite3_exec(db, sql, nullptr, nullptr, &err);
    sqlite3_free(err);
    return rc == SQLITE_OK ? Status::Ok() : Error(what, rc);
  }

  Result<std::int64_t> QueryInt(const char* sql,
                                const std::string& what) const {
    Stmt s(db, sql);
    const int rc = s.Step();
    if (rc == SQLITE_ROW) return s.Int(0);
    if (rc == SQLITE_DONE) return std::int64_t{0};
    return Error(what, rc);
  }

  // Runs fn inside BEGIN IMMEDIATE ... COMMIT; rolls back on any error.
  template <typename Fn>
  Status Transaction(const std::string& what, Fn&& fn) {
    if (Status s = Exec("BEGIN IMMEDIATE", what); !s.ok()) return s;
    Status s = fn();
    if (s.ok()) s = Exec("COMMIT", what);
    if (!s.ok()) sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
    return s;
  }

  // Statements of the ingest hot path, prepared once per connection.
  std::map<const char*, std::unique_ptr<Stmt>> cache;
  Stmt& Cached(const char* sql) {
    std::unique_ptr<Stmt>& s = cache[sql];
    if (!s) s = std::make_unique<Stmt>(db, sql);
    s->Reset();
    return *s;
  }

  Status Migrate();
  Result<std::int64_t> EnsureSkeleton(const Skeleton& skeleton,
                                      const StorableMotion& storable);
  std::map<std::string, std::int64_t> skeleton_ids;  // by hierarchy hash
  // Parsed hierarchies by id: skeleton rows are never changed, and every
  // LoadMotion needs one.
  std::map<std::int64_t, Skeleton> skeletons;
  Status InsertWindows(std::int64_t model_id, std::int64_t take_id,
                       const TakeEncoding& e);
  Status DeleteTake(std::int64_t take_id);
  Status FillTakeDetails(std::vector<TakeInfo>* takes) const;
  // The mappings row for this skeleton and mapping (or failure), made once.
  Result<std::int64_t> EnsureMapping(std::int64_t skeleton_id,
                                     const SkeletonMapping* mapping,
                                     const std::string& problem);
};

namespace {

std::string HierarchyText(const Skeleton& skeleton) {
  Motion empty;
  empty.skeleton = skeleton;
  empty.fps = 30;
  empty.Resize(0);
  return WriteBvh(empty);
}

// mocapdb_hash(blob): ContentHash of its bytes, for migrations that hash
// stored rows (schema/004). Deterministic, so SQLite may reuse its results.
void SqlContentHash(sqlite3_context* ctx, int, sqlite3_value** argv);

Status RegisterSqlFunctions(sqlite3* db, const std::string& path);

// Every take's motion BLOB against take_motion.data_hash, then decoded
// (its own checksum, its skeleton's shape); problems named by take.
Status CheckStoredMotions(const Library& library, sqlite3* db,
                          std::vector<std::string>* problems);

}  // namespace

namespace store_internal {
// The file-local helpers above, for the PostgreSQL backend (one format of
// skeleton signature and mapping record for both backends).
std::string SkeletonSignatureOf(const Skeleton& s) {
  return SkeletonSignature(s);
}
std::string MappingRecordOf(const SkeletonMapping& m) {
  return MappingRecord(m);
}
Result<SkeletonMapping> ParseMappingRecordOf(const std::string& text,
                                             const std::string& where) {
  return ParseMappingRecord(text, where);
}
Result<std::unique_ptr<Library>> OpenSqliteLibrary(const std::string& path,
                                                   LibraryMode mode) {
  return SqliteLibrary::Open(path, mode);
}

bool AppendWindowRow(int frames, int start_frame, std::string_view times,
                     std::string_view codes, std::string_view latents,
                     TakeEncoding* e) {
  if (e->classes.empty() || e->classes.back().frames != frames) {
    WindowClassEncoding k;
    k.frames = frames;
    k.keyframes = static_cast<int>(times.size() / 4);
    e->classes.push_back(std::move(k));
  }
  WindowClassEncoding& w = e->classes.back();
  const std::size_t kf = w.keyframes;
  const std::size_t c = e->channels;
  if (kf == 0 || times.size() != kf * 4 || latents.size() != kf * c * 4 ||
      (!codes.empty() && codes.size() != kf * 2))
    return false;
  w.start_frames.push_back(start_frame);
  const std::size_t i = w.start_frames.size() - 1;
  w.times.resize((i + 1) * kf);
  std::memcpy(w.times.data() + i * kf, times.data(), times.size());
  w.latents.resize((i + 1) * kf * c);
  std::memcpy(w.latents.data() + i * kf * c, latents.data(), latents.size());
  if (!codes.empty()) {
    w.codes.resize((i + 1) * kf);
    std::memcpy(w.codes.data() + i * kf, codes.data(), codes.size());
  }
  return true;
}

bool WindowRowReader::Add(std::int64_t id, std::int64_t take_id,
                          std::int64_t start_frame, bool with_vectors,
                          std::string_view codes, std::string_view latents,
                          std::int64_t times_bytes, std::int64_t codes_bytes) {
  ModelWindows& w = *w_;
  if (w.window_ids.empty()) {
    kf_ = static_cast<std::size_t>(std::max<std::int64_t>(0, times_bytes)) / 4;
    kfc_ = kf_ * static_cast<std::size_t>(w.channels);
    w.keyframes = static_cast<int>(kf_);
    has_codes_ = codes_bytes > 0;
  }
  if (kf_ == 0 || static_cast<std::size_t>(times_bytes) != kf_ * 4 ||
      (codes_bytes != 0 && static_cast<std::size_t>(codes_bytes) != kf_ * 2) ||
      (with_vectors &&
       (latents.size() != kfc_ * 4 ||
        codes.size() != static_cast<std::size_t>(codes_bytes)))) {
    error_ = "has the wrong size";
    return false;
  }
  if (has_codes_ != (codes_bytes > 0)) {
    error_ = "lacks the codes its model's other windows have";
    return false;
  }
  if (with_vectors && !vectors_) {
    vectors_ = true;
    w.vectors_from = w.window_ids.size();
  } else if (!with_vectors && vectors_) {
    error_ = "is out of id order";  // the caller's query is wrong
    return false;
  }
  w.window_ids.push_back(id);
  w.take_ids.push_back(take_id);
  w.start_frames.push_back(static_cast<int>(start_frame));
  if (with_vectors) {
    const std::size_t at = w.latents.size();
    w.latents.resize(at + kfc_);
    std::memcpy(w.latents.data() + at, latents.data(), latents.size());
    if (has_codes_) {
      const std::size_t c = w.codes.size();
      w.codes.resize(c + kf_);
      std::memcpy(w.codes.data() + c, codes.data(), codes.size());
    }
  }
  return true;
}

void WindowRowReader::Finish() {
  if (!vectors_) w_->vectors_from = w_->window_ids.size();
}

void SetWindowStrides(TakeEncoding* e) {
  for (WindowClassEncoding& w : e->classes) {
    w.stride_frames =
        w.num_windows() > 1 ? w.start_frames[1] - w.start_frames[0] : 0;
  }
}
}  // namespace store_internal

std::string ContentHash(std::string_view bytes) {
  const XXH128_hash_t h = XXH3_128bits(bytes.data(), bytes.size());
  char buf[33];
  std::snprintf(buf, sizeof buf, "%016llx%016llx",
                static_cast<unsigned long long>(h.high64),
                static_cast<unsigned long long>(h.low64));
  return buf;
}

Status SqliteLibrary::Impl::Migrate() {
  Result<std::int64_t> app =
      QueryInt("PRAGMA application_id", "reading header");
  if (!app.ok()) return app.status();
  Result<std::int64_t> version =
      QueryInt("PRAGMA user_version", "reading header");
  if (!version.ok()) return version.status();
  Result<std::int64_t> tables =
      QueryInt("SELECT count(*) FROM sqlite_schema WHERE type = 'table'",
               "reading schema");
  if (!tables.ok()) return tables.status();
  const bool empty = *tables == 0 && *version == 0 && *app == 0;
  if (!empty && static_cast<std::uint32_t>(*app) != kLibraryApplicationId) {
    return Status(StatusCode::kCorrupt,
                  path + ": an SQLite database, but not a mocapdb library");
  }
  const int latest = LatestSchemaVersion();
  if (*version > latest) {
    return Unsupported(path + ": made by a newer mocapdb (schema version " +
                       std::to_string(*version) + "; this build knows up to " +
                       std::to_string(latest) +
                       "); upgrade mocapdb to open it");
  }
  schema_version = static_cast<int>(*version);
  if (schema_version == latest) return Status::Ok();
  if (mode == LibraryMode::kReadOnly) {
    return Unsupported(path + ": library schema version " +
                       std::to_string(schema_version) + " needs upgrading to " +
                       std::to_string(latest) +
                       "; run any writing command on it (e.g. mocapdb ingest)");
  }
  for (const EmbeddedMigration& m : kMigrations) {
    if (m.version <= schema_version) continue;
    Status s = Transaction(std::string("applying ") + m.name, [&]() {
      // Another process may have applied it while this one waited for the
      // write lock (two commands creating one library at once).
      Result<std::int64_t> now =
          QueryInt("PRAGMA user_version", "reading header");
      if (!now.ok()) return now.status();
      if (*now >= m.version) return Status::Ok();
      if (Status e = Exec(m.sql, std::string("applying ") + m.name); !e.ok())
        return e;
      const std::string bump =
          "PRAGMA user_version = " + std::to_string(m.version) +
          "; PRAGMA application_id = " + std::to_string(kLibraryApplicationId);
      return Exec(bump.c_str(), "setting the schema version");
    });
    if (!s.ok()) return s;
    schema_version = m.version;
  }
  return Status::Ok();
}

SqliteLibrary::SqliteLibrary(std::unique_ptr<Impl> impl)
    : impl_(std::move(impl)) {}
SqliteLibrary::~SqliteLibrary() = default;
const std::string& SqliteLibrary::path() const { return impl_->path; }
int SqliteLibrary::schema_version() const { return impl_->schema_version; }

Result<std::unique_ptr<Library>> SqliteLibrary::Open(const std::string& path,
                                                     LibraryMode mode) {
  auto impl = std::make_unique<Impl>();
  impl->path = path;
  impl->mode = mode;
  std::error_code ec;
  if (mode == LibraryMode::kReadOnly && !fs::exists(path, ec)) {
    return NotFound(path +
                    ": no library here; create one with 'mocapdb ingest --db " +
                    path + " --session NAME FILES...'");
  }
  if (fs::is_directory(path, ec)) {
    return InvalidArgument(path + ": is a folder; --db needs a library file");
  }
  const int flags = mode == LibraryMode::kReadOnly
                        ? SQLITE_OPEN_READONLY
                        : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
  const int rc = sqlite3_open_v2(path.c_str(), &impl->db,
                                 flags | SQLITE_OPEN_NOMUTEX, nullptr);
  if (rc != SQLITE_OK) return impl->Error("opening", rc);
  sqlite3_extended_result_codes(impl->db, 1);
  sqlite3_busy_handler(impl->db, &Impl::WaitWhileBusy, impl.get());
  if (Status s = RegisterSqlFunctions(impl->db, path); !s.ok()) return s;
  // The header check first: anything but an SQLite file fails here, before
  // any pragma could write to it.
  if (Result<std::int64_t> r = impl->QueryInt(
          "SELECT count(*) FROM sqlite_schema", "reading header");
      !r.ok()) {
    return r.status();
  }
  if (Status s = impl->Exec("PRAGMA foreign_keys = ON", "configuring");
      !s.ok()) {
    return s;
  }
  if (Status s = impl->Migrate(); !s.ok()) return s;
  if (mode == LibraryMode::kReadWrite) {
    // Page size and WAL auto-checkpoint stay at SQLite's defaults (4 KB,
    // 1000 pages): 8 and 16 KB pages were slower for ingest (every commit
    // appends each touched index page to the WAL; benchmarks/ingest_bench).
    if (Status s =
            impl->Exec("PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL",
                       "configuring");
        !s.ok()) {
      return s;
    }
  }
  return std::unique_ptr<Library>(new SqliteLibrary(std::move(impl)));
}

Result<std::int64_t> SqliteLibrary::EnsureSession(const SessionSpec& spec) {
  if (spec.name.empty()) return InvalidArgument("a session needs a name");
  std::int64_t id = 0;
  Status st = impl_->Transaction("saving session " + spec.name, [&]() {
    Stmt ins(impl_->db,
             "INSERT INTO sessions(name, subject, capture_date, notes) "
             "VALUES (?1, ?2, ?3, ?4) ON CONFLICT(name) DO UPDATE SET "
             "subject = CASE WHEN ?2 = '' THEN subject ELSE ?2 END, "
             "capture_date = CASE WHEN ?3 = '' THEN capture_date ELSE ?3 END, "
             "notes = CASE WHEN ?4 = '' THEN notes ELSE ?4 END");
    ins.Bind(1, spec.name)
        .Bind(2, spec.subject)
        .Bind(3, spec.capture_date)
        .Bind(4, spec.notes);
    if (int rc = ins.Step(); rc != SQLITE_DONE)
      return impl_->Error("saving session", rc);
    Stmt q(impl_->db, "SELECT id FROM sessions WHERE name = ?1");
    q.Bind(1, spec.name);
    if (int rc = q.Step(); rc != SQLITE_ROW)
      return impl_->Error("saving session", rc);
    id = q.Int(0);
    return Status::Ok();
  });
  if (!st.ok()) return st;
  return id;
}

Result<KnownFiles> SqliteLibrary::LoadKnownFiles() const {
  KnownFiles k;
  // In id order, so that of several takes from one path (keep-both) the
  // newest is the one kept per path.
  Stmt s(impl_->db,
         "SELECT id, content_hash, source_path, session_id, name, "
         "clip_name, source_hash FROM takes ORDER BY id");
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) {
    k.take_by_hash[s.Text(1)] = s.Int(0);
    k.take_by_source_hash[s.Text(6)] = s.Int(0);
    const KnownFiles::AtPath at{s.Int(0), s.Text(1), s.Int(3), s.Text(4),
                                s.Text(5)};
    k.take_by_path[s.Text(2)] = at;
    k.takes_by_path[s.Text(2)].push_back(at);
  }
  if (rc != SQLITE_DONE) return impl_->Error("listing takes", rc);
  return k;
}

StorableMotion MakeStorable(const Motion& motion) {
  StorableMotion s;
  s.motion_blob = EncodeMotionBlob(motion);
  s.hierarchy = HierarchyText(motion.skeleton);
  s.hierarchy_hash = ContentHash(s.hierarchy);
  s.motion_hash = ContentHash(s.motion_blob);
  return s;
}

Result<std::int64_t> SqliteLibrary::Impl::EnsureSkeleton(
    const Skeleton& skeleton, const StorableMotion& storable) {
  const std::string& text = storable.hierarchy;
  const std::string& hash = storable.hierarchy_hash;
  // Only committed ids are cached (see InsertTake), so a rolled-back take
  // cannot leave a dangling one here.
  if (auto it = skeleton_ids.find(hash); it != skeleton_ids.end())
    return it->second;
  Stmt q(db, "SELECT id FROM skeletons WHERE hash = ?1");
  q.Bind(1, hash);
  int rc = q.Step();
  if (rc == SQLITE_ROW) return q.Int(0);
  if (rc != SQLITE_DONE) return Error("saving skeleton", rc);
  Stmt ins(db,
           "INSERT INTO skeletons(hash, signature, num_joints, hierarchy) "
           "VALUES (?1, ?2, ?3, ?4)");
  ins.Bind(1, hash)
      .Bind(2, SkeletonSignature(skeleton))
      .Bind(3, skeleton.num_joints())
      .Bind(4, text);
  if ((rc = ins.Step()) != SQLITE_DONE) return Error("saving skeleton", rc);
  return sqlite3_last_insert_rowid(db);
}

Status SqliteLibrary::Impl::InsertWindows(std::int64_t model_id,
                                          std::int64_t take_id,
                                          const TakeEncoding& e) {
  const std::size_t c = e.channels;
  for (const WindowClassEncoding& w : e.classes) {
    const std::size_t n = w.num_windows(), kf = w.keyframes;
    if (w.times.size() != n * kf || w.latents.size() != n * kf * c ||
        (!w.codes.empty() && w.codes.size() != n * kf)) {
      return Status(StatusCode::kInternal, "encoding arrays of the wrong size");
    }
  }
  Stmt& del =
      Cached("DELETE FROM windows WHERE model_id = ?1 AND take_id = ?2");
  del.Bind(1, model_id).Bind(2, take_id);
  if (int rc = del.Step(); rc != SQLITE_DONE)
    return Error("replacing windows", rc);
  Stmt& ins = Cached(
      "INSERT INTO windows(model_id, take_id, num_frames, start_frame, times, "
      "codes, latents) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
  for (const WindowClassEncoding& w : e.classes) {
    const std::size_t kf = w.keyframes;
    for (int i = 0; i < w.num_windows(); ++i) {
      ins.Bind(1, model_id)
          .Bind(2, take_id)
          .Bind(3, w.frames)
          .Bind(4, w.start_frames[i]);
      ins.BindBlob(5, w.times.data() + i * kf, kf * sizeof(float));
      if (w.codes.empty()) {
        ins.BindNull(6);
      } else {
        ins.BindBlob(6, w.codes.data() + i * kf, kf * sizeof(std::uint16_t));
      }
      ins.BindBlob(7, w.latents.data() + i * kf * c, kf * c * sizeof(float));
      if (int rc = ins.Step(); rc != SQLITE_DONE)
        return Error("storing windows", rc);
      ins.Reset();
    }
  }
  Stmt& mark = Cached(
      "INSERT OR REPLACE INTO encoded_takes(model_id, take_id, "
      "stride_frames, num_windows) VALUES (?1, ?2, ?3, ?4)");
  mark.Bind(1, model_id)
      .Bind(2, take_id)
      .Bind(3, e.classes.empty() ? 0 : e.classes.front().stride_frames)
      .Bind(4, e.num_windows());
  if (int rc = mark.Step(); rc != SQLITE_DONE)
    return Error("storing windows", rc);
  return Status::Ok();
}

Result<std::int64_t> SqliteLibrary::Impl::EnsureMapping(
    std::int64_t skeleton_id, const SkeletonMapping* mapping,
    const std::string& problem) {
  const std::string record =
      mapping != nullptr ? MappingRecord(*mapping) : "{}";
  const std::string hash =
      ContentHash(std::to_string(skeleton_id) + "\n" + record + "\n" + problem);
  Stmt& q = Cached("SELECT id FROM mappings WHERE hash = ?1");
  q.Bind(1, hash);
  int rc = q.Step();
  if (rc == SQLITE_ROW) {
    const std::int64_t id = q.Int(0);
    q.Reset();
    return id;
  }
  if (rc != SQLITE_DONE) return Error("saving the skeleton mapping", rc);
  Stmt& ins = Cached(
      "INSERT INTO mappings(skeleton_id, hash, complete, convention, "
      "confidence, problem, record) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
  const bool complete = mapping != nullptr && mapping->complete();
  ins.Bind(1, skeleton_id)
      .Bind(2, hash)
      .Bind(3, complete ? 1 : 0)
      .Bind(4, mapping != nullptr ? mapping->convention : std::string())
      .Bind(5, mapping != nullptr ? mapping->confidence : 0.0)
      .Bind(6, complete
                   ? std::string()
                   : (problem.empty() ? std::string("incomplete") : problem))
      .Bind(7, record);
  if ((rc = ins.Step()) != SQLITE_DONE)
    return Error("saving the skeleton mapping", rc);
  return sqlite3_last_insert_rowid(db);
}

Status SqliteLibrary::Impl::DeleteTake(std::int64_t take_id) {
  Stmt del(db, "DELETE FROM takes WHERE id = ?1");
  del.Bind(1, take_id);
  if (int rc = del.Step(); rc != SQLITE_DONE)
    return Error("replacing take", rc);
  return Status::Ok();
}

Result<std::int64_t> SqliteLibrary::InsertTake(const NewTake& t) {
  if (t.motion == nullptr) return InvalidArgument("InsertTake needs a motion");
  std::int64_t take_id = 0;
  StorableMotion computed;
  if (t.storable == nullptr) computed = MakeStorable(*t.motion);
  const StorableMotion& storable = t.storable ? *t.storable : computed;
  const std::string& blob = storable.motion_blob;
  std::int64_t skeleton_id = 0;
  Status st = impl_->Transaction("storing " + t.source_path, [&]() -> Status {
    if (t.replaces_take) {
      if (Status s = impl_->DeleteTake(*t.replaces_take); !s.ok()) return s;
    }
    for (std::int64_t gone : t.removes_takes) {
      if (Status s = impl_->DeleteTake(gone); !s.ok()) return s;
    }
    // Inside the write lock: what another writer stored meanwhile counts.
    Stmt& same = impl_->Cached(
        "SELECT t.id, s.name, t.name FROM takes t JOIN sessions s ON "
        "s.id = t.session_id WHERE t.content_hash = ?1");
    same.Bind(1, t.content_hash);
    if (int rc = same.Step(); rc == SQLITE_ROW) {
      const std::string msg =
          "same content as take " + std::to_string(same.Int(0)) + " (" +
          same.Text(1) + "/" + same.Text(2) + ") already in the library";
      same.Reset();
      return Status(StatusCode::kAlreadyExists, msg);
    } else if (rc != SQLITE_DONE) {
      return impl_->Error("looking up " + t.content_hash, rc);
    }
    std::string name = t.name;
    if (!t.name_if_taken.empty()) {
      Stmt& taken = impl_->Cached(
          "SELECT 1 FROM takes WHERE session_id = ?1 AND name = ?2");
      taken.Bind(1, t.session_id).Bind(2, t.name);
      if (taken.Step() == SQLITE_ROW) name = t.name_if_taken;
      taken.Reset();
    }
    Result<std::int64_t> skel =
        impl_->EnsureSkeleton(t.motion->skeleton, storable);
    if (!skel.ok()) return skel.status();
    skeleton_id = *skel;
    Result<std::int64_t> mapping =
        impl_->EnsureMapping(*skel, t.mapping, t.mapping_problem);
    if (!mapping.ok()) return mapping.status();
    Stmt& ins = impl_->Cached(
        "INSERT INTO takes(session_id, name, source_path, content_hash, "
        "source_bytes, skeleton_id, fps, num_frames, mapping_id, "
        "source_format, source_detail, clip_name, source_hash, sampled_fps) "
        "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, "
        "?14)");
    ins.Bind(1, t.session_id)
        .Bind(2, name)
        .Bind(3, t.source_path)
        .Bind(4, t.content_hash)
        .Bind(5, t.source_bytes)
        .Bind(6, *skel)
        .Bind(7, t.motion->fps)
        .Bind(8, t.motion->num_frames)
        .Bind(9, *mapping)
        .Bind(10,
              t.source_format.empty() ? std::string("bvh") : t.source_format)
        .Bind(11, t.source_detail)
        .Bind(12, t.clip_name)
        .Bind(13, t.source_hash.empty() ? t.content_hash : t.source_hash)
        .Bind(14, t.sampled_fps > 0 ? t.sampled_fps : t.motion->fps);
    if (int rc = ins.Step(); rc != SQLITE_DONE)
      return impl_->Error("storing take " + t.name, rc);
    take_id = sqlite3_last_insert_rowid(impl_->db);
    Stmt& mot = impl_->Cached(
        "INSERT INTO take_motion(take_id, data, data_hash) VALUES (?1, ?2, "
        "?3)");
    mot.Bind(1, take_id).BindBlob(2, blob.data(), blob.size());
    mot.Bind(3, storable.motion_hash.empty() ? ContentHash(blob)
                                             : storable.motion_hash);
    if (int rc = mot.Step(); rc != SQLITE_DONE)
      return impl_->Error("storing motion of " + t.name, rc);
    Stmt& lab = impl_->Cached(
        "INSERT OR IGNORE INTO take_labels(take_id, key, value) "
        "VALUES (?1, ?2, ?3)");
    for (const Label& l : t.labels) {
      lab.Bind(1, take_id).Bind(2, l.key).Bind(3, l.value);
      if (int rc = lab.Step(); rc != SQLITE_DONE)
        return impl_->Error("storing labels of " + t.name, rc);
      lab.Reset();
    }
    if (t.model_id && t.encoding != nullptr) {
      return impl_->InsertWindows(*t.model_id, take_id, *t.encoding);
    }
    return Status::Ok();
  });
  if (!st.ok()) return st;
  impl_->skeleton_ids[storable.hierarchy_hash] = skeleton_id;
  return take_id;
}

Result<std::vector<SessionInfo>> SqliteLibrary::ListSessions() const {
  Stmt s(impl_->db,
         "SELECT s.id, s.name, s.subject, s.capture_date, s.notes, "
         "s.created_at, count(t.id), coalesce(sum(t.num_frames), 0), "
         "coalesce(sum(max(t.num_frames - 1, 0) / t.fps), 0) "
         "FROM sessions s LEFT JOIN takes t ON t.session_id = s.id "
         "GROUP BY s.id ORDER BY s.name");
  std::vector<SessionInfo> out;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) {
    SessionInfo i;
    i.id = s.Int(0);
    i.name = s.Text(1);
    i.subject = s.Text(2);
    i.capture_date = s.Text(3);
    i.notes = s.Text(4);
    i.created_at = s.Text(5);
    i.takes = s.Int(6);
    i.frames = s.Int(7);
    i.seconds = s.Double(8);
    out.push_back(std::move(i));
  }
  if (rc != SQLITE_DONE) return impl_->Error("listing sessions", rc);
  std::vector<store_internal::TakeDuration> durations;
  Stmt d(impl_->db,
         "SELECT session_id, num_frames, fps FROM takes ORDER BY id");
  while ((rc = d.Step()) == SQLITE_ROW)
    durations.push_back({d.Int(0), d.Int(1), d.Double(2)});
  if (rc != SQLITE_DONE) return impl_->Error("listing sessions", rc);
  store_internal::SumSessionSeconds(durations, &out);
  return out;
}

Status SqliteLibrary::Impl::FillTakeDetails(
    std::vector<TakeInfo>* takes) const {
  std::map<std::int64_t, TakeInfo*> by_id;
  for (TakeInfo& t : *takes) by_id[t.id] = &t;
  Stmt l(db,
         "SELECT take_id, key, value FROM take_labels ORDER BY take_id, key, "
         "value");
  int rc;
  while ((rc = l.Step()) == SQLITE_ROW) {
    auto it = by_id.find(l.Int(0));
    if (it != by_id.end()) it->second->labels.push_back({l.Text(1), l.Text(2)});
  }
  if (rc != SQLITE_DONE) return Error("listing labels", rc);
  Stmt e(db, "SELECT take_id, model_id FROM encoded_takes ORDER BY model_id");
  while ((rc = e.Step()) == SQLITE_ROW) {
    auto it = by_id.find(e.Int(0));
    if (it != by_id.end()) it->second->encoded_by.push_back(e.Int(1));
  }
  if (rc != SQLITE_DONE) return Error("listing encodings", rc);
  return Status::Ok();
}

namespace {
constexpr const char* kTakeColumns =
    "SELECT t.id, t.session_id, s.name, t.name, t.source_path, "
    "t.content_hash, t.source_bytes, t.skeleton_id, t.fps, t.num_frames, "
    "t.ingested_at, m.id, m.complete, m.convention, m.confidence, m.problem, "
    "t.source_format, t.source_detail, t.clip_name, t.source_hash, "
    "t.sampled_fps FROM takes t JOIN sessions s ON s.id = t.session_id "
    "LEFT JOIN mappings m ON m.id = t.mapping_id ";

TakeInfo ReadTake(const Stmt& s) {
  TakeInfo t;
  t.id = s.Int(0);
  t.session_id = s.Int(1);
  t.session = s.Text(2);
  t.name = s.Text(3);
  t.source_path = s.Text(4);
  t.content_hash = s.Text(5);
  t.source_bytes = s.Int(6);
  t.skeleton_id = s.Int(7);
  t.fps = s.Double(8);
  t.num_frames = static_cast<int>(s.Int(9));
  t.ingested_at = s.Text(10);
  t.source_format = s.Text(16);
  t.source_detail = s.Text(17);
  t.clip_name = s.Text(18);
  t.source_hash = s.Text(19);
  t.sampled_fps = s.Double(20);
  t.mapped = !s.IsNull(11);
  if (t.mapped) {
    t.encodable = s.Int(12) != 0;
    t.convention = s.Text(13);
    t.mapping_confidence = s.Double(14);
    t.mapping_problem = s.Text(15);
  }
  return t;
}
}  // namespace

Result<std::vector<TakeInfo>> SqliteLibrary::ListTakes(
    const TakeFilter& f) const {
  std::string sql =
      std::string(kTakeColumns) + "WHERE (?1 = '' OR s.name = ?1)";
  std::string key, value = f.label;
  if (const auto eq = f.label.find('='); eq != std::string::npos) {
    key = f.label.substr(0, eq);
    value = f.label.substr(eq + 1);
  }
  if (!f.label.empty()) {
    sql +=
        " AND t.id IN (SELECT take_id FROM take_labels WHERE value = ?2 AND "
        "(?3 = '' OR key = ?3))";
  }
  sql += " ORDER BY s.name, t.name";
  Stmt s(impl_->db, sql.c_str());
  s.Bind(1, f.session);
  if (!f.label.empty()) s.Bind(2, value).Bind(3, key);
  std::vector<TakeInfo> out;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) out.push_back(ReadTake(s));
  if (rc != SQLITE_DONE) return impl_->Error("listing takes", rc);
  if (Status st = impl_->FillTakeDetails(&out); !st.ok()) return st;
  return out;
}

Result<TakeInfo> SqliteLibrary::FindTake(const std::string& ref) const {
  std::vector<TakeInfo> found;
  auto run = [&](const std::string& where, auto bind) -> Status {
    Stmt s(impl_->db, (std::string(kTakeColumns) + where).c_str());
    bind(s);
    int rc;
    while ((rc = s.Step()) == SQLITE_ROW) found.push_back(ReadTake(s));
    return rc == SQLITE_DONE ? Status::Ok() : impl_->Error("finding take", rc);
  };
  Status st;
  if (const auto slash = ref.find('/'); slash != std::string::npos) {
    st = run("WHERE s.name = ?1 AND t.name = ?2", [&](Stmt& s) {
      s.Bind(1, ref.substr(0, slash)).Bind(2, ref.substr(slash + 1));
    });
  } else {
    st = run("WHERE t.name = ?1", [&](Stmt& s) { s.Bind(1, ref); });
    if (st.ok() && found.empty() && !ref.empty() &&
        ref.find_first_not_of("0123456789") == std::string::npos &&
        ref.size() < 19) {
      st = run("WHERE t.id = ?1",
               [&](Stmt& s) { s.Bind(1, std::int64_t{std::stoll(ref)}); });
    }
  }
  if (!st.ok()) return st;
  if (found.empty()) {
    return NotFound("no take '" + ref +
                    "' in the library (see 'mocapdb takes'; use SESSION/NAME "
                    "or the take id)");
  }
  if (found.size() > 1) {
    std::string sessions;
    for (const TakeInfo& t : found) sessions += " " + t.session + "/" + t.name;
    return InvalidArgument("take name '" + ref +
                           "' is in several sessions; say which:" + sessions);
  }
  if (Status s = impl_->FillTakeDetails(&found); !s.ok()) return s;
  return found.front();
}

Result<Skeleton> SqliteLibrary::LoadSkeleton(std::int64_t skeleton_id) const {
  if (auto it = impl_->skeletons.find(skeleton_id);
      it != impl_->skeletons.end()) {
    return it->second;
  }
  Stmt s(impl_->db, "SELECT hierarchy FROM skeletons WHERE id = ?1");
  s.Bind(1, skeleton_id);
  const int rc = s.Step();
  if (rc == SQLITE_DONE)
    return NotFound("skeleton " + std::to_string(skeleton_id) + " missing");
  if (rc != SQLITE_ROW) return impl_->Error("reading skeleton", rc);
  BvhReadOptions hierarchy_only;  // stored as a BVH file of 0 frames
  hierarchy_only.allow_no_frames = true;
  Result<Motion> m = ParseBvh(
      s.Text(0), impl_->path + ": skeleton " + std::to_string(skeleton_id),
      hierarchy_only);
  if (!m.ok()) return Status(StatusCode::kCorrupt, m.status().message());
  impl_->skeletons[skeleton_id] = m->skeleton;
  return m->skeleton;
}

Result<Motion> SqliteLibrary::LoadMotion(std::int64_t take_id) const {
  Stmt s(impl_->db,
         "SELECT t.skeleton_id, t.fps, m.data FROM takes t JOIN take_motion m "
         "ON m.take_id = t.id WHERE t.id = ?1");
  s.Bind(1, take_id);
  const int rc = s.Step();
  if (rc == SQLITE_DONE)
    return NotFound("take " + std::to_string(take_id) + " has no motion");
  if (rc != SQLITE_ROW) return impl_->Error("reading motion", rc);
  Result<Skeleton> skel = LoadSkeleton(s.Int(0));
  if (!skel.ok()) return skel.status();
  Result<Motion> m = DecodeMotionBlob(s.Blob(2), *skel, s.Double(1));
  if (!m.ok()) {
    return Status(m.status().code(), impl_->path + ": take " +
                                         std::to_string(take_id) + ": " +
                                         m.status().message());
  }
  return m;
}

Result<LibraryStats> SqliteLibrary::Stats() const {
  LibraryStats st;
  {
    Stmt s(impl_->db,
           "SELECT (SELECT count(*) FROM sessions), count(*), "
           "coalesce(sum(num_frames), 0), "
           "coalesce(sum(max(num_frames - 1, 0) / fps), 0), "
           "coalesce(sum(source_bytes), 0), "
           "(SELECT count(*) FROM skeletons), (SELECT count(*) FROM models), "
           "(SELECT coalesce(sum(length(data)), 0) FROM take_motion) "
           "FROM takes");
    if (int rc = s.Step(); rc != SQLITE_ROW)
      return impl_->Error("reading stats", rc);
    st.sessions = s.Int(0);
    st.takes = s.Int(1);
    st.frames = s.Int(2);
    st.hours = s.Double(3) / 3600.0;
    st.source_bytes = s.Int(4);
    st.skeletons = s.Int(5);
    st.models = s.Int(6);
    st.motion_bytes = s.Int(7);
  }
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  st.active_model = *active;
  Stmt m(impl_->db,
         "SELECT m.id, m.name, "
         "(SELECT count(*) FROM encoded_takes e WHERE e.model_id = m.id), "
         "(SELECT count(*) FROM windows w WHERE w.model_id = m.id), "
         "(SELECT coalesce(sum(length(times) + coalesce(length(codes), 0) + "
         "length(latents)), 0) FROM windows w WHERE w.model_id = m.id) "
         "FROM models m ORDER BY m.id");
  int rc;
  while ((rc = m.Step()) == SQLITE_ROW) {
    st.per_model.push_back({m.Int(0), m.Text(1), m.Int(3), m.Int(2), m.Int(4)});
  }
  if (rc != SQLITE_DONE) return impl_->Error("reading stats", rc);
  std::error_code ec;
  for (const char* suffix : {"", "-wal"}) {
    const auto n = fs::file_size(impl_->path + suffix, ec);
    if (!ec) st.db_bytes += static_cast<std::int64_t>(n);
  }
  return st;
}

// ---- models -------------------------------------------------------------

Result<std::int64_t> SqliteLibrary::AddModel(const NewModel& m) {
  std::int64_t id = 0;
  Status st = impl_->Transaction("registering model " + m.name, [&]() {
    Stmt s(impl_->db,
           "INSERT INTO models(name, variant, spacing, fps, window_frames, "
           "keyframes, channels, skeleton_signature, config, training_stats, "
           "data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)");
    s.Bind(1, m.name)
        .Bind(2, m.variant)
        .Bind(3, m.spacing)
        .Bind(4, m.fps)
        .Bind(5, m.window_frames)
        .Bind(6, m.keyframes)
        .Bind(7, m.channels)
        .Bind(8, m.skeleton_signature)
        .Bind(9, m.config_json)
        .Bind(10, m.training_stats_json.empty() ? std::string("{}")
                                                : m.training_stats_json)
        .BindBlob(11, m.bytes.data(), m.bytes.size());
    if (int rc = s.Step(); rc != SQLITE_DONE)
      return impl_->Error("registering model", rc);
    id = sqlite3_last_insert_rowid(impl_->db);
    return Status::Ok();
  });
  if (!st.ok()) return st;
  return id;
}

Status SqliteLibrary::SetActiveModel(std::int64_t model_id) {
  if (Result<ModelRecord> m = GetModel(model_id); !m.ok()) return m.status();
  return impl_->Transaction("activating model", [&]() {
    Stmt s(impl_->db,
           "INSERT OR REPLACE INTO settings(key, value) VALUES "
           "('active_model', ?1)");
    s.Bind(1, std::to_string(model_id));
    const int rc = s.Step();
    return rc == SQLITE_DONE ? Status::Ok()
                             : impl_->Error("activating model", rc);
  });
}

Result<std::optional<std::int64_t>> SqliteLibrary::ActiveModel() const {
  Stmt s(impl_->db, "SELECT value FROM settings WHERE key = 'active_model'");
  const int rc = s.Step();
  if (rc == SQLITE_DONE) return std::optional<std::int64_t>();
  if (rc != SQLITE_ROW) return impl_->Error("reading settings", rc);
  const std::string v = s.Text(0);
  char* end = nullptr;
  const long long id = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0') {
    return Status(
        StatusCode::kCorrupt,
        impl_->path + ": settings.active_model is not an id: '" + v + "'");
  }
  return std::optional<std::int64_t>(id);
}

Result<std::int64_t> SqliteLibrary::DataVersion() const {
  Stmt s(impl_->db, "PRAGMA data_version");
  const int rc = s.Step();
  if (rc != SQLITE_ROW) return impl_->Error("reading the data version", rc);
  return s.Int(0);
}

namespace {
constexpr const char* kModelColumns =
    "SELECT m.id, m.name, m.variant, m.spacing, m.skeleton_signature, "
    "m.config, m.training_stats, m.created_at, m.fps, m.window_frames, "
    "m.keyframes, m.channels, length(m.data), "
    "(SELECT count(*) FROM windows w WHERE w.model_id = m.id), "
    "(SELECT count(*) FROM encoded_takes e WHERE e.model_id = m.id) "
    "FROM models m ";

ModelRecord ReadModel(const Stmt& s, std::optional<std::int64_t> active) {
  ModelRecord r;
  r.id = s.Int(0);
  r.name = s.Text(1);
  r.variant = s.Text(2);
  r.spacing = s.Text(3);
  r.skeleton_signature = s.Text(4);
  r.config_json = s.Text(5);
  r.training_stats_json = s.Text(6);
  r.created_at = s.Text(7);
  r.fps = s.Double(8);
  r.window_frames = static_cast<int>(s.Int(9));
  r.keyframes = static_cast<int>(s.Int(10));
  r.channels = static_cast<int>(s.Int(11));
  r.bytes = s.Int(12);
  r.windows = s.Int(13);
  r.encoded_takes = s.Int(14);
  r.active = active && *active == r.id;
  return r;
}
}  // namespace

Result<std::vector<ModelRecord>> SqliteLibrary::ListModels() const {
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  Stmt s(impl_->db, (std::string(kModelColumns) + "ORDER BY m.id").c_str());
  std::vector<ModelRecord> out;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) out.push_back(ReadModel(s, *active));
  if (rc != SQLITE_DONE) return impl_->Error("listing models", rc);
  return out;
}

Result<ModelRecord> SqliteLibrary::GetModel(std::int64_t model_id) const {
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  Stmt s(impl_->db, (std::string(kModelColumns) + "WHERE m.id = ?1").c_str());
  s.Bind(1, model_id);
  const int rc = s.Step();
  if (rc == SQLITE_DONE) {
    return NotFound("no model " + std::to_string(model_id) +
                    " in the library (see 'mocapdb models')");
  }
  if (rc != SQLITE_ROW) return impl_->Error("reading model", rc);
  return ReadModel(s, *active);
}

Result<std::string> SqliteLibrary::ModelBytes(std::int64_t model_id) const {
  Stmt s(impl_->db, "SELECT data FROM models WHERE id = ?1");
  s.Bind(1, model_id);
  const int rc = s.Step();
  if (rc == SQLITE_DONE)
    return NotFound("no model " + std::to_string(model_id) + " in the library");
  if (rc != SQLITE_ROW) return impl_->Error("reading model", rc);
  return std::string(s.Blob(0));
}

Result<std::vector<std::int64_t>> SqliteLibrary::TakesNotEncodedBy(
    std::int64_t model_id) const {
  Stmt s(impl_->db,
         "SELECT t.id FROM takes t WHERE NOT EXISTS (SELECT 1 FROM "
         "encoded_takes e WHERE e.take_id = t.id AND e.model_id = ?1) "
         "ORDER BY t.id");
  s.Bind(1, model_id);
  std::vector<std::int64_t> out;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) out.push_back(s.Int(0));
  if (rc != SQLITE_DONE) return impl_->Error("listing takes", rc);
  return out;
}

Status SqliteLibrary::StoreEncoding(std::int64_t model_id, std::int64_t take_id,
                                    const TakeEncoding& encoding) {
  return impl_->Transaction("storing windows", [&]() {
    return impl_->InsertWindows(model_id, take_id, encoding);
  });
}

Result<ModelWindows> SqliteLibrary::LoadModelWindows(
    std::int64_t model_id, int frames, std::int64_t vectors_after_id) const {
  ModelWindows w;
  w.frames = frames;
  int unused_kf = 0;
  if (Status st = impl_->ModelShape(model_id, &unused_kf, &w.channels);
      !st.ok())
    return st;
  int rc;
  // One statement is one read transaction: a concurrent ingest's takes are
  // either wholly in it or not at all.
  Stmt s(impl_->db,
         "SELECT id, take_id, start_frame, CASE WHEN id > ?3 THEN codes END, "
         "CASE WHEN id > ?3 THEN latents END, length(times), "
         "coalesce(length(codes), 0) FROM windows WHERE model_id = ?1 AND "
         "num_frames = ?2 ORDER BY id");
  s.Bind(1, model_id).Bind(2, frames).Bind(3, vectors_after_id);
  store_internal::WindowRowReader reader(&w);
  while ((rc = s.Step()) == SQLITE_ROW) {
    if (!reader.Add(s.Int(0), s.Int(1), s.Int(2), s.Int(0) > vectors_after_id,
                    s.Blob(3), s.Blob(4), s.Int(5), s.Int(6))) {
      return Status(StatusCode::kCorrupt, impl_->path + ": window " +
                                              std::to_string(s.Int(0)) + " " +
                                              reader.error());
    }
  }
  if (rc != SQLITE_DONE) return impl_->Error("reading windows", rc);
  reader.Finish();
  return w;
}

Result<std::vector<int>> SqliteLibrary::WindowLengths(
    std::int64_t model_id) const {
  Stmt s(impl_->db,
         "SELECT DISTINCT num_frames FROM windows WHERE model_id = ?1 ORDER "
         "BY num_frames DESC");
  s.Bind(1, model_id);
  std::vector<int> out;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW)
    out.push_back(static_cast<int>(s.Int(0)));
  if (rc != SQLITE_DONE) return impl_->Error("reading windows", rc);
  return out;
}

// ---- rows as stored ------------------------------------------------------

Result<StoredTake> SqliteLibrary::ReadStoredTake(std::int64_t take_id) const {
  Stmt s(impl_->db,
         "SELECT t.id, t.session_id, t.skeleton_id, t.name, t.source_path, "
         "t.content_hash, t.ingested_at, t.source_bytes, t.fps, t.num_frames, "
         "m.data, k.hash, k.signature, k.num_joints, k.hierarchy, p.id, "
         "p.hash, p.complete, p.convention, p.confidence, p.problem, p.record, "
         "t.source_format, t.source_detail, t.clip_name, t.source_hash, "
         "t.sampled_fps, m.data_hash "
         "FROM takes t JOIN take_motion m ON m.take_id = t.id JOIN skeletons k "
         "ON k.id = t.skeleton_id LEFT JOIN mappings p ON p.id = t.mapping_id "
         "WHERE t.id = ?1");
  s.Bind(1, take_id);
  int rc = s.Step();
  if (rc == SQLITE_DONE) return NotFound("no take " + std::to_string(take_id));
  if (rc != SQLITE_ROW) return impl_->Error("reading take", rc);
  StoredTake t;
  t.id = s.Int(0);
  t.session_id = s.Int(1);
  t.skeleton_id = s.Int(2);
  t.name = s.Text(3);
  t.source_path = s.Text(4);
  t.content_hash = s.Text(5);
  t.ingested_at = s.Text(6);
  t.source_bytes = s.Int(7);
  t.fps = s.Double(8);
  t.num_frames = static_cast<int>(s.Int(9));
  t.motion = std::string(s.Blob(10));
  t.skeleton_hash = s.Text(11);
  t.skeleton_signature = s.Text(12);
  t.skeleton_joints = static_cast<int>(s.Int(13));
  t.hierarchy = s.Text(14);
  if (!s.IsNull(15)) {
    t.mapping =
        StoredMapping{s.Int(15),    s.Text(16), s.Int(17) != 0, s.Text(18),
                      s.Double(19), s.Text(20), s.Text(21)};
  }
  t.source_format = s.Text(22);
  t.source_detail = s.Text(23);
  t.clip_name = s.Text(24);
  t.source_hash = s.Text(25);
  t.sampled_fps = s.Double(26);
  if (!s.IsNull(27)) t.motion_hash = s.Text(27);
  Stmt l(impl_->db,
         "SELECT key, value FROM take_labels WHERE take_id = ?1 ORDER BY key, "
         "value");
  l.Bind(1, take_id);
  while ((rc = l.Step()) == SQLITE_ROW)
    t.labels.push_back({l.Text(0), l.Text(1)});
  if (rc != SQLITE_DONE) return impl_->Error("reading labels", rc);
  return t;
}

Result<StoredEncoding> SqliteLibrary::ReadStoredEncoding(
    std::int64_t model_id, std::int64_t take_id) const {
  StoredEncoding e;
  e.model_id = model_id;
  e.take_id = take_id;
  Stmt m(impl_->db,
         "SELECT stride_frames, num_windows FROM encoded_takes WHERE "
         "model_id = ?1 AND take_id = ?2");
  m.Bind(1, model_id).Bind(2, take_id);
  int rc = m.Step();
  if (rc == SQLITE_DONE) {
    return NotFound("take " + std::to_string(take_id) +
                    " is not encoded by model " + std::to_string(model_id));
  }
  if (rc != SQLITE_ROW) return impl_->Error("reading windows", rc);
  e.stride_frames = static_cast<int>(m.Int(0));
  e.num_windows = static_cast<int>(m.Int(1));
  Stmt w(impl_->db,
         "SELECT id, num_frames, start_frame, times, codes, latents FROM "
         "windows WHERE model_id = ?1 AND take_id = ?2 ORDER BY id");
  w.Bind(1, model_id).Bind(2, take_id);
  while ((rc = w.Step()) == SQLITE_ROW) {
    StoredWindow x;
    x.id = w.Int(0);
    x.num_frames = static_cast<int>(w.Int(1));
    x.start_frame = static_cast<int>(w.Int(2));
    x.times = std::string(w.Blob(3));
    if (!w.IsNull(4)) x.codes = std::string(w.Blob(4));
    x.latents = std::string(w.Blob(5));
    e.windows.push_back(std::move(x));
  }
  if (rc != SQLITE_DONE) return impl_->Error("reading windows", rc);
  return e;
}

Status SqliteLibrary::WriteStoredSession(const SessionInfo& x) {
  return impl_->Transaction("copying session " + x.name, [&]() {
    Stmt s(impl_->db,
           "INSERT INTO sessions(id, name, subject, capture_date, notes, "
           "created_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6) ON CONFLICT(id) DO "
           "NOTHING");
    s.Bind(1, x.id)
        .Bind(2, x.name)
        .Bind(3, x.subject)
        .Bind(4, x.capture_date)
        .Bind(5, x.notes)
        .Bind(6, x.created_at);
    const int rc = s.Step();
    return rc == SQLITE_DONE ? Status::Ok()
                             : impl_->Error("copying session " + x.name, rc);
  });
}

Status SqliteLibrary::WriteStoredModel(const ModelRecord& m,
                                       const std::string& data) {
  return impl_->Transaction("copying model " + m.name, [&]() {
    Stmt s(impl_->db,
           "INSERT INTO models(id, name, variant, spacing, fps, window_frames, "
           "keyframes, channels, skeleton_signature, config, training_stats, "
           "data, created_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, "
           "?10, ?11, ?12, ?13) ON CONFLICT(id) DO NOTHING");
    s.Bind(1, m.id)
        .Bind(2, m.name)
        .Bind(3, m.variant)
        .Bind(4, m.spacing)
        .Bind(5, m.fps)
        .Bind(6, m.window_frames)
        .Bind(7, m.keyframes)
        .Bind(8, m.channels)
        .Bind(9, m.skeleton_signature)
        .Bind(10, m.config_json)
        .Bind(11, m.training_stats_json)
        .BindBlob(12, data.data(), data.size())
        .Bind(13, m.created_at);
    const int rc = s.Step();
    return rc == SQLITE_DONE ? Status::Ok()
                             : impl_->Error("copying model " + m.name, rc);
  });
}

namespace {
// The encoded_takes row and windows of one stored encoding, unless the
// target has that take's encoding by that model already.
Status InsertStoredEncoding(SqliteLibrary::Impl* impl,
                            const StoredEncoding& e) {
  Stmt mark(impl->db,
            "INSERT INTO encoded_takes(model_id, take_id, stride_frames, "
            "num_windows) VALUES (?1, ?2, ?3, ?4) ON CONFLICT DO NOTHING");
  mark.Bind(1, e.model_id)
      .Bind(2, e.take_id)
      .Bind(3, e.stride_frames)
      .Bind(4, e.num_windows);
  if (int rc = mark.Step(); rc != SQLITE_DONE)
    return impl->Error("copying windows", rc);
  if (sqlite3_changes(impl->db) == 0) return Status::Ok();
  Stmt& ins = impl->Cached(
      "INSERT INTO windows(id, model_id, take_id, num_frames, start_frame, "
      "times, codes, latents) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)");
  for (const StoredWindow& w : e.windows) {
    ins.Bind(1, w.id)
        .Bind(2, e.model_id)
        .Bind(3, e.take_id)
        .Bind(4, w.num_frames)
        .Bind(5, w.start_frame)
        .BindBlob(6, w.times.data(), w.times.size());
    if (w.codes) {
      ins.BindBlob(7, w.codes->data(), w.codes->size());
    } else {
      ins.BindNull(7);
    }
    ins.BindBlob(8, w.latents.data(), w.latents.size());
    if (int rc = ins.Step(); rc != SQLITE_DONE)
      return impl->Error("copying windows", rc);
    ins.Reset();
  }
  return Status::Ok();
}
}  // namespace

Status SqliteLibrary::WriteStoredTake(
    const StoredTake& t, const std::vector<StoredEncoding>& encodings) {
  Impl* impl = impl_.get();
  return impl->Transaction("copying take " + t.name, [&]() -> Status {
    Stmt have(impl->db, "SELECT content_hash FROM takes WHERE id = ?1");
    have.Bind(1, t.id);
    if (int rc = have.Step(); rc == SQLITE_ROW) {
      return Status(StatusCode::kAlreadyExists, impl->path + ": take " +
                                                    std::to_string(t.id) +
                                                    " is present already");
    } else if (rc != SQLITE_DONE) {
      return impl->Error("copying take " + t.name, rc);
    }
    Stmt k(impl->db,
           "INSERT INTO skeletons(id, hash, signature, num_joints, hierarchy) "
           "VALUES (?1, ?2, ?3, ?4, ?5) ON CONFLICT(id) DO NOTHING");
    k.Bind(1, t.skeleton_id)
        .Bind(2, t.skeleton_hash)
        .Bind(3, t.skeleton_signature)
        .Bind(4, t.skeleton_joints)
        .Bind(5, t.hierarchy);
    if (int rc = k.Step(); rc != SQLITE_DONE)
      return impl->Error("copying skeleton", rc);
    if (t.mapping) {
      const StoredMapping& m = *t.mapping;
      Stmt p(impl->db,
             "INSERT INTO mappings(id, skeleton_id, hash, complete, "
             "convention, confidence, problem, record) VALUES (?1, ?2, ?3, "
             "?4, ?5, ?6, ?7, ?8) ON CONFLICT(id) DO NOTHING");
      p.Bind(1, m.id)
          .Bind(2, t.skeleton_id)
          .Bind(3, m.hash)
          .Bind(4, m.complete ? 1 : 0)
          .Bind(5, m.convention)
          .Bind(6, m.confidence)
          .Bind(7, m.problem)
          .Bind(8, m.record);
      if (int rc = p.Step(); rc != SQLITE_DONE)
        return impl->Error("copying mapping", rc);
    }
    Stmt ins(impl->db,
             "INSERT INTO takes(id, session_id, name, source_path, "
             "content_hash, source_bytes, skeleton_id, fps, num_frames, "
             "ingested_at, mapping_id, source_format, source_detail, "
             "clip_name, source_hash, sampled_fps) VALUES (?1, ?2, ?3, ?4, "
             "?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)");
    ins.Bind(1, t.id)
        .Bind(2, t.session_id)
        .Bind(3, t.name)
        .Bind(4, t.source_path)
        .Bind(5, t.content_hash)
        .Bind(6, t.source_bytes)
        .Bind(7, t.skeleton_id)
        .Bind(8, t.fps)
        .Bind(9, t.num_frames)
        .Bind(10, t.ingested_at);
    if (t.mapping) {
      ins.Bind(11, t.mapping->id);
    } else {
      ins.BindNull(11);
    }
    ins.Bind(12, t.source_format)
        .Bind(13, t.source_detail)
        .Bind(14, t.clip_name)
        .Bind(15, t.source_hash)
        .Bind(16, t.sampled_fps);
    if (int rc = ins.Step(); rc != SQLITE_DONE)
      return impl->Error("copying take " + t.name, rc);
    Stmt mot(impl->db,
             "INSERT INTO take_motion(take_id, data, data_hash) VALUES (?1, "
             "?2, ?3)");
    mot.Bind(1, t.id).BindBlob(2, t.motion.data(), t.motion.size());
    if (t.motion_hash) {
      mot.Bind(3, *t.motion_hash);
    } else {
      mot.BindNull(3);
    }
    if (int rc = mot.Step(); rc != SQLITE_DONE)
      return impl->Error("copying motion of " + t.name, rc);
    Stmt lab(impl->db,
             "INSERT OR IGNORE INTO take_labels(take_id, key, value) VALUES "
             "(?1, ?2, ?3)");
    for (const Label& l : t.labels) {
      lab.Bind(1, t.id).Bind(2, l.key).Bind(3, l.value);
      if (int rc = lab.Step(); rc != SQLITE_DONE)
        return impl->Error("copying labels of " + t.name, rc);
      lab.Reset();
    }
    for (const StoredEncoding& e : encodings) {
      if (Status s = InsertStoredEncoding(impl, e); !s.ok()) return s;
    }
    return Status::Ok();
  });
}

Status SqliteLibrary::WriteStoredEncoding(const StoredEncoding& e) {
  return impl_->Transaction("copying windows", [&]() {
    return InsertStoredEncoding(impl_.get(), e);
  });
}

Result<SkeletonMapping> SqliteLibrary::TakeMapping(std::int64_t take_id,
                                                   const Motion& motion) const {
  Stmt s(impl_->db,
         "SELECT m.complete, m.problem, m.record FROM takes t JOIN mappings m "
         "ON m.id = t.mapping_id WHERE t.id = ?1");
  s.Bind(1, take_id);
  const int rc = s.Step();
  if (rc == SQLITE_DONE) return MapSkeleton(motion);  // from before mappings
  if (rc != SQLITE_ROW) return impl_->Error("reading the mapping", rc);
  if (s.Int(0) == 0) {
    return Unsupported("take " + std::to_string(take_id) +
                       ": its skeleton cannot be mapped onto the canonical "
                       "body: " +
                       s.Text(1));
  }
  Result<SkeletonMapping> m = ParseMappingRecord(
      s.Text(2), impl_->path + ": take " + std::to_string(take_id));
  if (!m.ok()) return m.status();
  if (m->num_joints != motion.num_joints()) {
    return Status(StatusCode::kCorrupt,
                  impl_->path + ": take " + std::to_string(take_id) +
                      ": its stored mapping is for another skeleton");
  }
  return m;
}

Status SqliteLibrary::StoreMapping(std::int64_t take_id,
                                   const SkeletonMapping* mapping,
                                   const std::string& problem) {
  return impl_->Transaction("storing the mapping", [&]() -> Status {
    Stmt q(impl_->db, "SELECT skeleton_id FROM takes WHERE id = ?1");
    q.Bind(1, take_id);
    const int rc = q.Step();
    if (rc == SQLITE_DONE)
      return NotFound("no take " + std::to_string(take_id));
    if (rc != SQLITE_ROW) return impl_->Error("storing the mapping", rc);
    Result<std::int64_t> id = impl_->EnsureMapping(q.Int(0), mapping, problem);
    if (!id.ok()) return id.status();
    Stmt u(impl_->db, "UPDATE takes SET mapping_id = ?1 WHERE id = ?2");
    u.Bind(1, *id).Bind(2, take_id);
    if (int r = u.Step(); r != SQLITE_DONE)
      return impl_->Error("storing the mapping", r);
    return Status::Ok();
  });
}

Result<TakeEncoding> SqliteLibrary::LoadEncoding(std::int64_t model_id,
                                                 std::int64_t take_id) const {
  // Only the shape: GetModel would also count the model's windows, which
  // is linear in the library and wrong for a per-take read.
  TakeEncoding e;
  int unused_kf = 0;
  if (Status st = impl_->ModelShape(model_id, &unused_kf, &e.channels);
      !st.ok())
    return st;
  {
    Stmt s(impl_->db,
           "SELECT stride_frames FROM encoded_takes WHERE model_id = ?1 AND "
           "take_id = ?2");
    s.Bind(1, model_id).Bind(2, take_id);
    const int rc = s.Step();
    if (rc == SQLITE_DONE) {
      return NotFound("take " + std::to_string(take_id) +
                      " is not encoded by model " + std::to_string(model_id) +
                      "; run 'mocapdb reindex' to encode it");
    }
    if (rc != SQLITE_ROW) return impl_->Error("reading windows", rc);
  }
  Stmt s(impl_->db,
         "SELECT num_frames, start_frame, times, codes, latents FROM windows "
         "WHERE model_id = ?1 AND take_id = ?2 ORDER BY num_frames DESC, "
         "start_frame");
  s.Bind(1, model_id).Bind(2, take_id);
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) {
    if (!store_internal::AppendWindowRow(static_cast<int>(s.Int(0)),
                                         static_cast<int>(s.Int(1)), s.Blob(2),
                                         s.Blob(3), s.Blob(4), &e)) {
      return Status(StatusCode::kCorrupt, impl_->path + ": a window of take " +
                                              std::to_string(take_id) +
                                              " has the wrong size");
    }
  }
  if (rc != SQLITE_DONE) return impl_->Error("reading windows", rc);
  store_internal::SetWindowStrides(&e);
  return e;
}

Result<std::vector<std::string>> SqliteLibrary::CheckConsistency() const {
  std::vector<std::string> problems;
  {
    Stmt s(impl_->db, "PRAGMA integrity_check");
    int rc;
    while ((rc = s.Step()) == SQLITE_ROW) {
      if (s.Text(0) != "ok") problems.push_back("integrity: " + s.Text(0));
    }
    if (rc != SQLITE_DONE) return impl_->Error("checking integrity", rc);
  }
  // SQLite enforces foreign keys per connection: check them too.
  std::vector<store_internal::InvariantCheck> checks(
      std::begin(store_internal::kInvariantChecks),
      std::end(store_internal::kInvariantChecks));
  checks.push_back({"foreign key violations",
                    "SELECT count(*) FROM pragma_foreign_key_check"});
  for (const store_internal::InvariantCheck& c : checks) {
    Result<std::int64_t> n = impl_->QueryInt(c.sql, "checking consistency");
    if (!n.ok()) return n.status();
    if (*n != 0) problems.push_back(std::to_string(*n) + " " + c.what);
  }
  if (Status st = CheckStoredMotions(*this, impl_->db, &problems); !st.ok())
    return st;
  return problems;
}

// ---- integrity and backups ---------------------------------------------

namespace {

void SqlContentHash(sqlite3_context* ctx, int, sqlite3_value** argv) {
  const void* p = sqlite3_value_blob(argv[0]);
  const int n = sqlite3_value_bytes(argv[0]);
  const std::string h = ContentHash(std::string_view(
      p ? static_cast<const char*>(p) : "", static_cast<std::size_t>(n)));
  sqlite3_result_text(ctx, h.data(), static_cast<int>(h.size()),
                      SQLITE_TRANSIENT);
}

Status RegisterSqlFunctions(sqlite3* db, const std::string& path) {
  const int rc = sqlite3_create_function(
      db, "mocapdb_hash", 1, SQLITE_UTF8 | SQLITE_DETERMINISTIC, nullptr,
      &SqlContentHash, nullptr, nullptr);
  if (rc != SQLITE_OK) {
    return IoError(path + ": registering mocapdb_hash: " + sqlite3_errmsg(db));
  }
  return Status::Ok();
}

Status CheckStoredMotions(const Library& library, sqlite3* db,
                          std::vector<std::string>* problems) {
  Stmt s(db,
         "SELECT t.id, se.name, t.name, t.skeleton_id, t.fps, m.data, "
         "m.data_hash FROM takes t JOIN sessions se ON se.id = t.session_id "
         "JOIN take_motion m ON m.take_id = t.id ORDER BY t.id");
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) {
    const std::string who = "take " + std::to_string(s.Int(0)) + " '" +
                            s.Text(1) + "/" + s.Text(2) + "': ";
    const std::string_view blob = s.Blob(5);
    if (s.IsNull(6)) {
      problems->push_back(who + "its stored motion has no hash");
      continue;
    }
    if (ContentHash(blob) != s.Text(6)) {
      problems->push_back(who +
                          "its stored motion does not match its hash (the "
                          "BLOB was changed after it was written)");
      continue;
    }
    Result<Skeleton> skeleton = library.LoadSkeleton(s.Int(3));
    if (!skeleton.ok()) {
      problems->push_back(who + skeleton.status().message());
      continue;
    }
    Result<Motion> m = DecodeMotionBlob(blob, *skeleton, s.Double(4));
    if (!m.ok()) {
      problems->push_back(
          who + "its stored motion is unreadable: " + m.status().message());
    }
  }
  if (rc != SQLITE_DONE) {
    return IoError(library.path() +
                   ": checking stored motion: " + sqlite3_errmsg(db));
  }
  return Status::Ok();
}

}  // namespace

Result<Library::BackupReport> SqliteLibrary::Backup(
    const std::string& out_path) const {
  const auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  if (fs::exists(out_path, ec)) {
    return Status(StatusCode::kAlreadyExists,
                  out_path + ": exists; back up to a new file");
  }
  const std::string tmp = out_path + ".partial";
  for (const char* suffix : {"", "-journal", "-wal", "-shm"})
    fs::remove(tmp + suffix, ec);
  sqlite3* dest = nullptr;
  int rc = sqlite3_open_v2(tmp.c_str(), &dest,
                           SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  const auto fail = [&](const std::string& what) -> Status {
    const std::string reason =
        dest != nullptr ? sqlite3_errmsg(dest) : sqlite3_errstr(rc);
    sqlite3_close_v2(dest);
    dest = nullptr;
    for (const char* suffix : {"", "-journal", "-wal", "-shm"})
      fs::remove(tmp + suffix, ec);
    return IoError(out_path + ": " + what + ": " + reason);
  };
  if (rc != SQLITE_OK) return fail("creating the backup");
  // The copy need not be durable page by page: it is fsynced by its last
  // step and only renamed into place once whole.
  sqlite3_exec(dest, "PRAGMA synchronous = OFF", nullptr, nullptr, nullptr);
  sqlite3_backup* b = sqlite3_backup_init(dest, "main", impl_->db, "main");
  if (b == nullptr) return fail("starting the backup");
  // All pages in one step: one read transaction on the source, so the copy
  // is one snapshot; a writer on another connection (WAL) is not blocked.
  // Stepping a few pages at a time would restart whenever another process
  // commits, which under a steady ingest may never finish.
  do {
    rc = sqlite3_backup_step(b, -1);
    if (rc == SQLITE_BUSY || rc == SQLITE_LOCKED)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
  } while (rc == SQLITE_BUSY || rc == SQLITE_LOCKED || rc == SQLITE_OK);
  const int step_rc = rc;
  rc = sqlite3_backup_finish(b);
  if (step_rc != SQLITE_DONE) {
    rc = step_rc;
    return fail("copying " + impl_->path);
  }
  if (rc != SQLITE_OK) return fail("finishing the backup");
  BackupReport report;
  {
    Stmt q(dest, "PRAGMA quick_check");
    if (q.Step() != SQLITE_ROW || q.Text(0) != "ok")
      return fail("the copy fails SQLite's quick_check");
    Stmt n(dest,
           "SELECT (SELECT count(*) FROM takes), (SELECT count(*) FROM "
           "models)");
    if (n.Step() != SQLITE_ROW) return fail("counting the copy's takes");
    report.takes = n.Int(0);
    report.models = n.Int(1);
  }
  if ((rc = sqlite3_close(dest)) != SQLITE_OK) {
    return fail("closing the backup");
  }
  dest = nullptr;
  fs::rename(tmp, out_path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return IoError(out_path +
                   ": renaming the finished backup: " + ec.message());
  }
  report.bytes = static_cast<std::int64_t>(fs::file_size(out_path, ec));
  report.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  return report;
}

}  // namespace mocapdb
