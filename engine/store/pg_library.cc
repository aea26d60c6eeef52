// The PostgreSQL backend: a library in a database that several machines
// share. libpq stays in this file.
//
// Concurrency: transactions run at READ COMMITTED, so each statement sees
// what other writers committed before it. Rows another writer adds at the
// same time are met through the unique constraints (INSERT ... ON CONFLICT
// waits for the other transaction, then sees its outcome): the same
// content is kAlreadyExists, a shared skeleton or mapping row is reused. A
// deadlock or serialization failure retries the whole transaction. Every
// committing transaction bumps mocapdb_library.generation just before its
// COMMIT (so the row lock is held for one round trip) and NOTIFYs
// mocapdb_library with the new value.
#include <arpa/inet.h>
#include <libpq-fe.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "engine/store/library.h"
#include "engine/store/library_internal.h"
#include "engine/store/motion_blob.h"

namespace mocapdb {
namespace {
#include "pg_schema_migrations.inc"

// libpq's type oids (server/catalog/pg_type_d.h is not in libpq-dev).
constexpr Oid kPgBool = 16, kPgInt8 = 20, kPgInt2 = 21, kPgInt4 = 23,
              kPgFloat4 = 700, kPgFloat8 = 701;
constexpr int kPgRetries = 5;  // deadlock / serialization failure
constexpr std::int64_t kPgMigrationLock = 0x4D434442;  // advisory lock key

int LatestPgSchemaVersion() {
  int v = 0;
  for (const PgEmbeddedMigration& m : kPgMigrations) v = std::max(v, m.version);
  return v;
}

// The URL without its password, for messages.
std::string RedactUrl(const std::string& url) {
  std::string out = url;
  const auto scheme = out.find("://");
  if (scheme != std::string::npos) {
    const auto at = out.find('@', scheme + 3);
    const auto slash = out.find('/', scheme + 3);
    if (at != std::string::npos && (slash == std::string::npos || at < slash)) {
      const auto colon = out.find(':', scheme + 3);
      if (colon != std::string::npos && colon < at)
        out.replace(colon + 1, at - colon - 1, "***");
    }
  }
  const auto pw = out.find("password=");
  if (pw != std::string::npos) {
    const auto end = out.find('&', pw);
    out.replace(pw + 9,
                end == std::string::npos ? std::string::npos : end - pw - 9,
                "***");
  }
  return out;
}

struct PgResultFree {
  void operator()(PGresult* r) const { PQclear(r); }
};

// One statement's result, read in binary (resultFormat 1): integers and
// floats in network byte order, text and bytea as their bytes.
class PgRows {
 public:
  explicit PgRows(PGresult* r) : r_(r) {}
  PGresult* get() const { return r_.get(); }
  int size() const { return PQntuples(r_.get()); }
  bool IsNull(int row, int col) const {
    return PQgetisnull(r_.get(), row, col) != 0;
  }
  std::int64_t Int(int row, int col) const {
    if (IsNull(row, col)) return 0;
    const char* p = PQgetvalue(r_.get(), row, col);
    switch (PQftype(r_.get(), col)) {
      case kPgBool:
        return p[0] != 0;
      case kPgInt2: {
        std::uint16_t v;
        std::memcpy(&v, p, 2);
        return static_cast<std::int16_t>(ntohs(v));
      }
      case kPgInt4: {
        std::uint32_t v;
        std::memcpy(&v, p, 4);
        return static_cast<std::int32_t>(ntohl(v));
      }
      case kPgInt8:
        return static_cast<std::int64_t>(Be64(p));
      default:
        return static_cast<std::int64_t>(Double(row, col));
    }
  }
  double Double(int row, int col) const {
    if (IsNull(row, col)) return 0;
    const char* p = PQgetvalue(r_.get(), row, col);
    switch (PQftype(r_.get(), col)) {
      case kPgFloat8: {
        const std::uint64_t bits = Be64(p);
        double d;
        std::memcpy(&d, &bits, 8);
        return d;
      }
      case kPgFloat4: {
        std::uint32_t bits;
        std::memcpy(&bits, p, 4);
        bits = ntohl(bits);
        float f;
        std::memcpy(&f, &bits, 4);
        return f;
      }
      default:
        return static_cast<double>(Int(row, col));
    }
  }
  std::string Text(int row, int col) const {
    return std::string(Bytes(row, col));
  }
  std::string_view Bytes(int row, int col) const {
    return std::string_view(PQgetvalue(r_.get(), row, col),
                            PQgetlength(r_.get(), row, col));
  }

 private:
  static std::uint64_t Be64(const char* p) {
    std::uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v = (v << 8) | static_cast<unsigned char>(p[i]);
    return v;
  }
  std::unique_ptr<PGresult, PgResultFree> r_;
};

// Parameters of one statement: text, except bytea (binary).
class PgParams {
 public:
  PgParams& Add(std::int64_t v) { return Push(std::to_string(v), false); }
  PgParams& Add(int v) { return Add(static_cast<std::int64_t>(v)); }
  PgParams& Add(double v) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.17g", v);  // round-trips exactly
    return Push(buf, false);
  }
  PgParams& Add(const std::string& v) { return Push(v, false); }
  PgParams& Add(const char* v) { return Push(v, false); }
  PgParams& Bytes(std::string_view v) { return Push(std::string(v), true); }
  PgParams& Null() {
    values_.emplace_back();
    null_.push_back(true);
    binary_.push_back(false);
    return *this;
  }
  int size() const { return static_cast<int>(values_.size()); }
  // Pointers valid while this object lives and is not changed.
  void Arrays(std::vector<const char*>* v, std::vector<int>* len,
              std::vector<int>* fmt) const {
    for (std::size_t i = 0; i < values_.size(); ++i) {
      v->push_back(null_[i] ? nullptr : values_[i].data());
      len->push_back(static_cast<int>(values_[i].size()));
      fmt->push_back(binary_[i] ? 1 : 0);
    }
  }

 private:
  PgParams& Push(std::string v, bool binary) {
    values_.push_back(std::move(v));
    null_.push_back(false);
    binary_.push_back(binary);
    return *this;
  }
  std::vector<std::string> values_;
  std::vector<bool> null_, binary_;
};

// COPY ... FROM STDIN (FORMAT binary) rows.
class PgCopyRows {
 public:
  PgCopyRows() {
    static const char kHeader[] = "PGCOPY\n\377\r\n";
    buf_.append(kHeader, 11);
    Be32(0);  // flags
    Be32(0);  // header extension length
  }
  void Row(int fields) { Be16(static_cast<std::uint16_t>(fields)); }
  void Int8(std::int64_t v) {
    Be32(8);
    for (int i = 7; i >= 0; --i)
      buf_.push_back(
          static_cast<char>((static_cast<std::uint64_t>(v) >> (8 * i)) & 0xff));
  }
  void Int4(std::int32_t v) {
    Be32(4);
    Be32(static_cast<std::uint32_t>(v));
  }
  void Bytes(const void* p, std::size_t n) {
    Be32(static_cast<std::uint32_t>(n));
    buf_.append(static_cast<const char*>(p), n);
  }
  void Null() { Be32(0xffffffffu); }
  const std::string& Finish() {
    Be16(0xffff);
    return buf_;
  }

 private:
  void Be16(std::uint16_t v) {
    buf_.push_back(static_cast<char>(v >> 8));
    buf_.push_back(static_cast<char>(v & 0xff));
  }
  void Be32(std::uint32_t v) {
    for (int i = 3; i >= 0; --i)
      buf_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  std::string buf_;
};

// A failed statement: the message and SQLSTATE.
struct PgFailure {
  std::string message, sqlstate;
};

void IgnoreNotice(void*, const char*) {}

}  // namespace

class PgLibrary final : public Library {
 public:
  ~PgLibrary() override {
    if (conn_ != nullptr) PQfinish(conn_);
  }
  static Result<std::unique_ptr<Library>> Open(const std::string& url,
                                               LibraryMode mode);
  const char* backend() const override { return "postgresql"; }
  const std::string& path() const override { return path_; }
  int schema_version() const override { return schema_version_; }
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

 private:
  PgLibrary() = default;

  // Runs one statement; rows, or the failure as a Status naming `what`.
  Result<PgRows> Query(const std::string& what, const char* sql,
                       const PgParams& params = {}) const;
  // As Query, but a failure keeps its SQLSTATE (for retries and conflicts).
  Result<PgRows> Run(const char* sql, const PgParams& params,
                     PgFailure* failure) const;
  Status Error(const std::string& what, const PgFailure& f) const;
  // Statements without parameters or rows (several may be in `sql`).
  Status Exec(const std::string& what, const char* sql) const;
  // Runs fn in BEGIN ... (generation bump) COMMIT; rolls back on error and
  // runs it again after a deadlock or serialization failure.
  template <typename Fn>
  Status Transaction(const std::string& what, Fn&& fn);
  Status Migrate();
  Status BackfillMotionHashes();
  Status CheckStoredMotions(std::vector<std::string>* problems) const;
  Status CopyIn(const std::string& what, const char* sql,
                const std::string& rows);
  Result<std::int64_t> EnsureSkeleton(const Skeleton& skeleton,
                                      const StorableMotion& storable);
  Result<std::int64_t> EnsureMapping(std::int64_t skeleton_id,
                                     const SkeletonMapping* mapping,
                                     const std::string& problem);
  Status InsertWindows(std::int64_t model_id, std::int64_t take_id,
                       const TakeEncoding& e);
  Status InsertStoredEncoding(const StoredEncoding& e);
  Status FillTakeDetails(std::vector<TakeInfo>* takes) const;
  Status ModelShape(std::int64_t model_id, int* keyframes, int* channels) const;
  Status AdvanceSequence(const char* table);

  PGconn* conn_ = nullptr;
  std::string url_, path_;
  LibraryMode mode_ = LibraryMode::kReadWrite;
  int schema_version_ = 0;
  // The failure of the transaction's last statement (for its retry).
  mutable PgFailure last_failure_;
  std::map<std::string, std::int64_t> skeleton_ids_;  // committed, by hash
  // Prepared statements by SQL text (statement names s0, s1, ...).
  mutable std::map<std::string, std::string> prepared_;
  mutable std::map<std::int64_t, Skeleton> skeletons_;
};

Result<PgRows> PgLibrary::Run(const char* sql, const PgParams& params,
                              PgFailure* failure) const {
  std::vector<const char*> values;
  std::vector<int> lengths, formats;
  params.Arrays(&values, &lengths, &formats);
  // Prepared once per connection: the server parses and plans each
  // statement once (a query's few look-ups are round trips, not plans).
  auto it = prepared_.find(sql);
  if (it == prepared_.end()) {
    const std::string name = "s" + std::to_string(prepared_.size());
    PgRows made(PQprepare(conn_, name.c_str(), sql, params.size(), nullptr));
    if (made.get() != nullptr &&
        PQresultStatus(made.get()) == PGRES_COMMAND_OK) {
      it = prepared_.emplace(sql, name).first;
    }
  }
  PgRows rows(
      it != prepared_.end()
          ? PQexecPrepared(conn_, it->second.c_str(), params.size(),
                           values.data(), lengths.data(), formats.data(), 1)
          : PQexecParams(conn_, sql, params.size(), nullptr, values.data(),
                         lengths.data(), formats.data(), 1));
  const ExecStatusType st =
      rows.get() ? PQresultStatus(rows.get()) : PGRES_FATAL_ERROR;
  if (st == PGRES_TUPLES_OK || st == PGRES_COMMAND_OK) return rows;
  const char* state =
      rows.get() ? PQresultErrorField(rows.get(), PG_DIAG_SQLSTATE) : nullptr;
  failure->sqlstate = state != nullptr ? state : "";
  const char* primary =
      rows.get() ? PQresultErrorField(rows.get(), PG_DIAG_MESSAGE_PRIMARY)
                 : nullptr;
  failure->message = primary != nullptr ? primary : PQerrorMessage(conn_);
  while (!failure->message.empty() && failure->message.back() == '\n')
    failure->message.pop_back();
  return Status(StatusCode::kIoError, failure->message);
}

Result<PgRows> PgLibrary::Query(const std::string& what, const char* sql,
                                const PgParams& params) const {
  PgFailure f;
  Result<PgRows> r = Run(sql, params, &f);
  if (!r.ok()) {
    last_failure_ = f;
    return Error(what, f);
  }
  return r;
}

Status PgLibrary::Error(const std::string& what, const PgFailure& f) const {
  if (PQstatus(conn_) != CONNECTION_OK) {
    return IoError(path_ + ": " + what +
                   ": lost the connection to the server (" + f.message +
                   "); run the command again when the server is back");
  }
  if (f.sqlstate == "25006") {
    return IoError(path_ + ": " + what + ": the library is opened read-only");
  }
  if (f.sqlstate.rfind("42501", 0) == 0) {
    return IoError(path_ + ": " + what + ": permission denied (" + f.message +
                   "); grant the role access to the database");
  }
  if (f.sqlstate == "53100") {
    return IoError(path_ + ": " + what + ": the server's disk is full");
  }
  return IoError(path_ + ": " + what + ": " + f.message);
}

Status PgLibrary::Exec(const std::string& what, const char* sql) const {
  PgRows r(PQexec(conn_, sql));
  const ExecStatusType st =
      r.get() ? PQresultStatus(r.get()) : PGRES_FATAL_ERROR;
  if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return Status::Ok();
  PgFailure f;
  const char* state =
      r.get() ? PQresultErrorField(r.get(), PG_DIAG_SQLSTATE) : nullptr;
  f.sqlstate = state != nullptr ? state : "";
  const char* primary =
      r.get() ? PQresultErrorField(r.get(), PG_DIAG_MESSAGE_PRIMARY) : nullptr;
  f.message = primary != nullptr ? primary : PQerrorMessage(conn_);
  while (!f.message.empty() && f.message.back() == '\n') f.message.pop_back();
  last_failure_ = f;
  return Error(what, f);
}

template <typename Fn>
Status PgLibrary::Transaction(const std::string& what, Fn&& fn) {
  Status s;
  for (int attempt = 0; attempt < kPgRetries; ++attempt) {
    last_failure_ = {};
    s = Exec(what, "BEGIN");
    if (!s.ok()) return s;
    s = fn();
    if (s.ok()) {
      // Last, so concurrent writers queue on the row for one round trip.
      Result<PgRows> g =
          Query(what,
                "WITH g AS (UPDATE mocapdb_library SET generation = "
                "generation + 1 RETURNING generation) SELECT "
                "pg_notify('mocapdb_library', generation::text) FROM g");
      if (!g.ok()) s = g.status();
    }
    if (s.ok()) s = Exec(what, "COMMIT");
    if (s.ok()) return s;
    const std::string state = last_failure_.sqlstate;
    PQclear(PQexec(conn_, "ROLLBACK"));
    if (state != "40P01" && state != "40001") return s;
    std::this_thread::sleep_for(std::chrono::milliseconds(5 << attempt));
  }
  return s;
}

Status PgLibrary::CopyIn(const std::string& what, const char* sql,
                         const std::string& rows) {
  PgRows start(PQexec(conn_, sql));
  if (PQresultStatus(start.get()) != PGRES_COPY_IN) {
    PgFailure f;
    const char* state = PQresultErrorField(start.get(), PG_DIAG_SQLSTATE);
    f.sqlstate = state ? state : "";
    f.message = PQerrorMessage(conn_);
    last_failure_ = f;
    return Error(what, f);
  }
  bool sent = true;
  // In pieces: PQputCopyData takes an int length.
  constexpr std::size_t kPiece = 1 << 20;
  for (std::size_t at = 0; at < rows.size() && sent; at += kPiece) {
    const std::size_t n = std::min(kPiece, rows.size() - at);
    sent = PQputCopyData(conn_, rows.data() + at, static_cast<int>(n)) == 1;
  }
  sent = PQputCopyEnd(conn_, sent ? nullptr : "client failed") == 1 && sent;
  Status status = Status::Ok();
  while (PGresult* r = PQgetResult(conn_)) {
    PgRows done(r);
    if (PQresultStatus(r) != PGRES_COMMAND_OK && status.ok()) {
      PgFailure f;
      const char* state = PQresultErrorField(r, PG_DIAG_SQLSTATE);
      f.sqlstate = state ? state : "";
      const char* primary = PQresultErrorField(r, PG_DIAG_MESSAGE_PRIMARY);
      f.message = primary ? primary : PQerrorMessage(conn_);
      last_failure_ = f;
      status = Error(what, f);
    }
  }
  if (status.ok() && !sent) {
    return IoError(path_ + ": " + what + ": " + PQerrorMessage(conn_));
  }
  return status;
}

Result<std::unique_ptr<Library>> PgLibrary::Open(const std::string& url,
                                                 LibraryMode mode) {
  std::unique_ptr<PgLibrary> lib(new PgLibrary());
  lib->url_ = url;
  lib->path_ = RedactUrl(url);
  lib->mode_ = mode;
  lib->conn_ = PQconnectdb(url.c_str());
  if (lib->conn_ == nullptr || PQstatus(lib->conn_) != CONNECTION_OK) {
    std::string why = lib->conn_ ? PQerrorMessage(lib->conn_) : "no memory";
    while (!why.empty() && (why.back() == '\n' || why.back() == ' '))
      why.pop_back();
    return IoError(lib->path_ + ": cannot connect to the PostgreSQL server (" +
                   why +
                   "); check the URL, that the server runs and that the "
                   "database exists (createdb)");
  }
  PQsetNoticeProcessor(lib->conn_, &IgnoreNotice, nullptr);
  if (Status s = lib->Exec("configuring",
                           "SET application_name = 'mocapdb'; SET "
                           "client_min_messages = warning");
      !s.ok())
    return s;
  if (Status s = lib->Migrate(); !s.ok()) return s;
  if (mode == LibraryMode::kReadOnly) {
    // The server refuses any write from this connection.
    if (Status s =
            lib->Exec("configuring", "SET default_transaction_read_only = on");
        !s.ok())
      return s;
  }
  return std::unique_ptr<Library>(std::move(lib));
}

Status PgLibrary::Migrate() {
  auto state = [&]() -> Result<std::pair<bool, std::int64_t>> {
    Result<PgRows> r =
        Query("reading the library",
              "SELECT to_regclass('mocapdb_library') IS NOT NULL, (SELECT "
              "count(*) FROM pg_tables WHERE schemaname = current_schema())");
    if (!r.ok()) return r.status();
    return std::make_pair(r->Int(0, 0) != 0, r->Int(0, 1));
  };
  auto version = [&](std::int64_t* app, std::int64_t* v) -> Status {
    Result<PgRows> r =
        Query("reading the library",
              "SELECT application_id, schema_version FROM mocapdb_library");
    if (!r.ok()) return r.status();
    if (r->size() != 1) {
      return Status(StatusCode::kCorrupt, path_ + ": mocapdb_library has " +
                                              std::to_string(r->size()) +
                                              " rows, not 1");
    }
    *app = r->Int(0, 0);
    *v = r->Int(0, 1);
    return Status::Ok();
  };
  Result<std::pair<bool, std::int64_t>> st = state();
  if (!st.ok()) return st.status();
  std::int64_t app = 0, v = 0;
  if (st->first) {
    if (Status s = version(&app, &v); !s.ok()) return s;
    if (app != kLibraryApplicationId) {
      return Status(StatusCode::kCorrupt,
                    path_ +
                        ": a PostgreSQL database, but not a mocapdb "
                        "library (wrong application id)");
    }
  } else if (st->second != 0) {
    return Status(StatusCode::kCorrupt,
                  path_ + ": a PostgreSQL database with " +
                      std::to_string(st->second) +
                      " tables, but not a mocapdb library; give mocapdb an "
                      "empty database of its own");
  } else if (mode_ == LibraryMode::kReadOnly) {
    return NotFound(path_ +
                    ": no library in this database; create one with "
                    "'mocapdb ingest --db " +
                    path_ + " --session NAME FILES...'");
  }
  const int latest = LatestPgSchemaVersion();
  if (v > latest) {
    return Unsupported(path_ + ": made by a newer mocapdb (schema version " +
                       std::to_string(v) + "; this build knows up to " +
                       std::to_string(latest) +
                       "); upgrade mocapdb to open it");
  }
  schema_version_ = static_cast<int>(v);
  if (schema_version_ == latest) return Status::Ok();
  if (mode_ == LibraryMode::kReadOnly) {
    return Unsupported(path_ + ": library schema version " +
                       std::to_string(schema_version_) +
                       " needs upgrading to " + std::to_string(latest) +
                       "; run any writing command on it (e.g. mocapdb ingest)");
  }
  for (const PgEmbeddedMigration& m : kPgMigrations) {
    if (m.version <= schema_version_) continue;
    const std::string what = std::string("applying ") + m.name;
    Status s = Transaction(what, [&]() -> Status {
      // Another process may be creating or upgrading the library now.
      PgParams key;
      key.Add(kPgMigrationLock);
      if (Result<PgRows> r =
              Query(what, "SELECT pg_advisory_xact_lock($1)", key);
          !r.ok())
        return r.status();
      Result<std::pair<bool, std::int64_t>> now = state();
      if (!now.ok()) return now.status();
      std::int64_t now_app = 0, now_v = 0;
      if (now->first) {
        if (Status e = version(&now_app, &now_v); !e.ok()) return e;
      }
      if (now_v >= m.version) return Status::Ok();
      if (Status e = Exec(what, m.sql); !e.ok()) return e;
      if (m.version == 4) {
        if (Status e = BackfillMotionHashes(); !e.ok()) return e;
      }
      PgParams p;
      p.Add(static_cast<std::int64_t>(kLibraryApplicationId)).Add(m.version);
      Result<PgRows> r = Query(
          "setting the schema version",
          "INSERT INTO mocapdb_library(singleton, application_id, "
          "schema_version) VALUES (TRUE, $1, $2) ON CONFLICT (singleton) DO "
          "UPDATE SET schema_version = EXCLUDED.schema_version",
          p);
      return r.ok() ? Status::Ok() : r.status();
    });
    if (!s.ok()) return s;
    schema_version_ = m.version;
  }
  return Status::Ok();
}

// Schema 4 on PostgreSQL: the rows stored before it get their hash here
// (SQLite's dialect calls mocapdb_hash() in SQL; PostgreSQL has no XXH3).
// In batches by take id, inside the migration's transaction.
Status PgLibrary::BackfillMotionHashes() {
  std::int64_t after = 0;
  for (;;) {
    PgParams p;
    p.Add(after);
    Result<PgRows> r =
        Query("hashing stored motion",
              "SELECT take_id, data FROM take_motion WHERE take_id > $1 AND "
              "data_hash IS NULL ORDER BY take_id LIMIT 256",
              p);
    if (!r.ok()) return r.status();
    if (r->size() == 0) return Status::Ok();
    for (int i = 0; i < r->size(); ++i) {
      PgParams u;
      u.Add(ContentHash(r->Bytes(i, 1))).Add(r->Int(i, 0));
      if (Result<PgRows> w = Query(
              "hashing stored motion",
              "UPDATE take_motion SET data_hash = $1 WHERE take_id = $2", u);
          !w.ok())
        return w.status();
      after = r->Int(i, 0);
    }
  }
}

// ---- sessions and takes ---------------------------------------------------

Result<std::int64_t> PgLibrary::EnsureSession(const SessionSpec& spec) {
  if (spec.name.empty()) return InvalidArgument("a session needs a name");
  std::int64_t id = 0;
  Status st = Transaction("saving session " + spec.name, [&]() -> Status {
    PgParams p;
    p.Add(spec.name).Add(spec.subject).Add(spec.capture_date).Add(spec.notes);
    Result<PgRows> r = Query(
        "saving session",
        "INSERT INTO sessions(name, subject, capture_date, notes) VALUES ($1, "
        "$2, $3, $4) ON CONFLICT (name) DO UPDATE SET "
        "subject = CASE WHEN $2 = '' THEN sessions.subject ELSE $2 END, "
        "capture_date = CASE WHEN $3 = '' THEN sessions.capture_date ELSE $3 "
        "END, notes = CASE WHEN $4 = '' THEN sessions.notes ELSE $4 END "
        "RETURNING id",
        p);
    if (!r.ok()) return r.status();
    id = r->Int(0, 0);
    return Status::Ok();
  });
  if (!st.ok()) return st;
  return id;
}

Result<KnownFiles> PgLibrary::LoadKnownFiles() const {
  Result<PgRows> r = Query("listing takes",
                           "SELECT id, content_hash, source_path, session_id, "
                           "name, clip_name, source_hash FROM takes ORDER BY "
                           "id");
  if (!r.ok()) return r.status();
  // In id order: of several takes from one path the newest is kept per path.
  KnownFiles k;
  for (int i = 0; i < r->size(); ++i) {
    k.take_by_hash[r->Text(i, 1)] = r->Int(i, 0);
    k.take_by_source_hash[r->Text(i, 6)] = r->Int(i, 0);
    const KnownFiles::AtPath at{r->Int(i, 0), r->Text(i, 1), r->Int(i, 3),
                                r->Text(i, 4), r->Text(i, 5)};
    k.take_by_path[r->Text(i, 2)] = at;
    k.takes_by_path[r->Text(i, 2)].push_back(at);
  }
  return k;
}

Result<std::int64_t> PgLibrary::EnsureSkeleton(const Skeleton& skeleton,
                                               const StorableMotion& storable) {
  const std::string& hash = storable.hierarchy_hash;
  if (auto it = skeleton_ids_.find(hash); it != skeleton_ids_.end())
    return it->second;
  PgParams p;
  p.Add(hash)
      .Add(store_internal::SkeletonSignatureOf(skeleton))
      .Add(skeleton.num_joints())
      .Add(storable.hierarchy);
  // Waits for a concurrent writer of the same skeleton, then reuses its row.
  Result<PgRows> ins = Query(
      "saving skeleton",
      "INSERT INTO skeletons(hash, signature, num_joints, hierarchy) VALUES "
      "($1, $2, $3, $4) ON CONFLICT (hash) DO NOTHING RETURNING id",
      p);
  if (!ins.ok()) return ins.status();
  if (ins->size() == 1) return ins->Int(0, 0);
  PgParams q;
  q.Add(hash);
  Result<PgRows> r =
      Query("saving skeleton", "SELECT id FROM skeletons WHERE hash = $1", q);
  if (!r.ok()) return r.status();
  if (r->size() != 1)
    return IoError(path_ + ": skeleton " + hash + " vanished");
  return r->Int(0, 0);
}

Result<std::int64_t> PgLibrary::EnsureMapping(std::int64_t skeleton_id,
                                              const SkeletonMapping* mapping,
                                              const std::string& problem) {
  const std::string record =
      mapping != nullptr ? store_internal::MappingRecordOf(*mapping) : "{}";
  const std::string hash =
      ContentHash(std::to_string(skeleton_id) + "\n" + record + "\n" + problem);
  const bool complete = mapping != nullptr && mapping->complete();
  PgParams p;
  p.Add(skeleton_id)
      .Add(hash)
      .Add(complete ? 1 : 0)
      .Add(mapping != nullptr ? mapping->convention : std::string())
      .Add(mapping != nullptr ? mapping->confidence : 0.0)
      .Add(complete ? std::string()
                    : (problem.empty() ? std::string("incomplete") : problem))
      .Add(record);
  Result<PgRows> ins = Query(
      "saving the skeleton mapping",
      "INSERT INTO mappings(skeleton_id, hash, complete, convention, "
      "confidence, problem, record) VALUES ($1, $2, $3, $4, $5, $6, $7) ON "
      "CONFLICT (hash) DO NOTHING RETURNING id",
      p);
  if (!ins.ok()) return ins.status();
  if (ins->size() == 1) return ins->Int(0, 0);
  PgParams q;
  q.Add(hash);
  Result<PgRows> r = Query("saving the skeleton mapping",
                           "SELECT id FROM mappings WHERE hash = $1", q);
  if (!r.ok()) return r.status();
  if (r->size() != 1) return IoError(path_ + ": mapping " + hash + " vanished");
  return r->Int(0, 0);
}

Status PgLibrary::InsertWindows(std::int64_t model_id, std::int64_t take_id,
                                const TakeEncoding& e) {
  const std::size_t c = e.channels;
  for (const WindowClassEncoding& w : e.classes) {
    const std::size_t n = w.num_windows(), kf = w.keyframes;
    if (w.times.size() != n * kf || w.latents.size() != n * kf * c ||
        (!w.codes.empty() && w.codes.size() != n * kf)) {
      return Status(StatusCode::kInternal, "encoding arrays of the wrong size");
    }
  }
  // The encoded_takes row first: it locks (model, take), so two writers
  // encoding one take (reindex beside ingest) replace each other's windows
  // in turn instead of colliding on them.
  PgParams m;
  m.Add(model_id)
      .Add(take_id)
      .Add(e.classes.empty() ? 0 : e.classes.front().stride_frames)
      .Add(e.num_windows());
  if (Result<PgRows> r = Query(
          "storing windows",
          "INSERT INTO encoded_takes(model_id, take_id, stride_frames, "
          "num_windows) VALUES ($1, $2, $3, $4) ON CONFLICT (model_id, "
          "take_id) DO UPDATE SET stride_frames = EXCLUDED.stride_frames, "
          "num_windows = EXCLUDED.num_windows",
          m);
      !r.ok())
    return r.status();
  PgParams d;
  d.Add(model_id).Add(take_id);
  if (Result<PgRows> r =
          Query("replacing windows",
                "DELETE FROM windows WHERE model_id = $1 AND take_id = $2", d);
      !r.ok())
    return r.status();
  if (e.num_windows() == 0) return Status::Ok();
  PgCopyRows rows;
  for (const WindowClassEncoding& w : e.classes) {
    const std::size_t kf = w.keyframes;
    for (int i = 0; i < w.num_windows(); ++i) {
      rows.Row(7);
      rows.Int8(model_id);
      rows.Int8(take_id);
      rows.Int4(w.frames);
      rows.Int4(w.start_frames[i]);
      rows.Bytes(w.times.data() + i * kf, kf * sizeof(float));
      if (w.codes.empty()) {
        rows.Null();
      } else {
        rows.Bytes(w.codes.data() + i * kf, kf * sizeof(std::uint16_t));
      }
      rows.Bytes(w.latents.data() + i * kf * c, kf * c * sizeof(float));
    }
  }
  return CopyIn("storing windows",
                "COPY windows(model_id, take_id, num_frames, start_frame, "
                "times, codes, latents) FROM STDIN (FORMAT binary)",
                rows.Finish());
}

Result<std::int64_t> PgLibrary::InsertTake(const NewTake& t) {
  if (t.motion == nullptr) return InvalidArgument("InsertTake needs a motion");
  std::int64_t take_id = 0, skeleton_id = 0;
  StorableMotion computed;
  if (t.storable == nullptr) computed = MakeStorable(*t.motion);
  const StorableMotion& storable = t.storable ? *t.storable : computed;
  // The take that holds this content (committed by now), as kAlreadyExists.
  auto same_content = [&]() -> Status {
    PgParams p;
    p.Add(t.content_hash);
    Result<PgRows> r = Query("looking up " + t.content_hash,
                             "SELECT t.id, s.name, t.name FROM takes t JOIN "
                             "sessions s ON s.id = t.session_id WHERE "
                             "t.content_hash = $1",
                             p);
    if (!r.ok()) return r.status();
    if (r->size() == 0) return Status::Ok();
    return Status(StatusCode::kAlreadyExists,
                  "same content as take " + std::to_string(r->Int(0, 0)) +
                      " (" + r->Text(0, 1) + "/" + r->Text(0, 2) +
                      ") already in the library");
  };
  Status st = Transaction("storing " + t.source_path, [&]() -> Status {
    std::vector<std::int64_t> gone = t.removes_takes;
    if (t.replaces_take) gone.insert(gone.begin(), *t.replaces_take);
    for (std::int64_t id : gone) {
      PgParams p;
      p.Add(id);
      if (Result<PgRows> r =
              Query("replacing take", "DELETE FROM takes WHERE id = $1", p);
          !r.ok())
        return r.status();
    }
    if (Status s = same_content(); !s.ok()) return s;
    Result<std::int64_t> skel = EnsureSkeleton(t.motion->skeleton, storable);
    if (!skel.ok()) return skel.status();
    skeleton_id = *skel;
    Result<std::int64_t> mapping =
        EnsureMapping(*skel, t.mapping, t.mapping_problem);
    if (!mapping.ok()) return mapping.status();
    // ON CONFLICT without a target: a concurrent writer's take of the same
    // content or name is waited for, then this insert does nothing.
    auto insert = [&](const std::string& name) -> Result<PgRows> {
      PgParams p;
      p.Add(t.session_id)
          .Add(name)
          .Add(t.source_path)
          .Add(t.content_hash)
          .Add(t.source_bytes)
          .Add(*skel)
          .Add(t.motion->fps)
          .Add(t.motion->num_frames)
          .Add(*mapping)
          .Add(t.source_format.empty() ? std::string("bvh") : t.source_format)
          .Add(t.source_detail)
          .Add(t.clip_name)
          .Add(t.source_hash.empty() ? t.content_hash : t.source_hash)
          .Add(t.sampled_fps > 0 ? t.sampled_fps : t.motion->fps);
      return Query("storing take " + name,
                   "INSERT INTO takes(session_id, name, source_path, "
                   "content_hash, source_bytes, skeleton_id, fps, num_frames, "
                   "mapping_id, source_format, source_detail, clip_name, "
                   "source_hash, sampled_fps) VALUES ($1, $2, $3, $4, $5, $6, "
                   "$7, $8, $9, $10, $11, $12, $13, $14) "
                   "ON CONFLICT DO NOTHING RETURNING id",
                   p);
    };
    Result<PgRows> ins = insert(t.name);
    if (!ins.ok()) return ins.status();
    if (ins->size() == 0) {
      if (Status s = same_content(); !s.ok()) return s;
      if (t.name_if_taken.empty() || t.name_if_taken == t.name) {
        return IoError(path_ + ": storing take " + t.name + ": session " +
                       std::to_string(t.session_id) +
                       " has a take of that name");
      }
      ins = insert(t.name_if_taken);
      if (!ins.ok()) return ins.status();
      if (ins->size() == 0) {
        if (Status s = same_content(); !s.ok()) return s;
        return IoError(path_ + ": storing take " + t.name_if_taken +
                       ": the session has a take of that name");
      }
    }
    take_id = ins->Int(0, 0);
    PgParams mot;
    mot.Add(take_id)
        .Bytes(storable.motion_blob)
        .Add(storable.motion_hash.empty() ? ContentHash(storable.motion_blob)
                                          : storable.motion_hash);
    if (Result<PgRows> r = Query("storing motion of " + t.name,
                                 "INSERT INTO take_motion(take_id, data, "
                                 "data_hash) VALUES ($1, $2, $3)",
                                 mot);
        !r.ok())
      return r.status();
    for (const Label& l : t.labels) {
      PgParams p;
      p.Add(take_id).Add(l.key).Add(l.value);
      if (Result<PgRows> r = Query("storing labels of " + t.name,
                                   "INSERT INTO take_labels(take_id, key, "
                                   "value) VALUES ($1, $2, $3) ON CONFLICT "
                                   "DO NOTHING",
                                   p);
          !r.ok())
        return r.status();
    }
    if (t.model_id && t.encoding != nullptr)
      return InsertWindows(*t.model_id, take_id, *t.encoding);
    return Status::Ok();
  });
  if (!st.ok()) return st;
  skeleton_ids_[storable.hierarchy_hash] = skeleton_id;
  return take_id;
}

Result<std::vector<SessionInfo>> PgLibrary::ListSessions() const {
  Result<PgRows> r = Query(
      "listing sessions",
      "SELECT s.id, s.name, s.subject, s.capture_date, s.notes, s.created_at, "
      "count(t.id), coalesce(sum(t.num_frames), 0)::bigint, "
      "coalesce(sum(greatest(t.num_frames - 1, 0) / t.fps), 0)::float8 "
      "FROM sessions s LEFT JOIN takes t ON t.session_id = s.id "
      "GROUP BY s.id ORDER BY s.name COLLATE \"C\"");
  if (!r.ok()) return r.status();
  std::vector<SessionInfo> out;
  for (int i = 0; i < r->size(); ++i) {
    SessionInfo s;
    s.id = r->Int(i, 0);
    s.name = r->Text(i, 1);
    s.subject = r->Text(i, 2);
    s.capture_date = r->Text(i, 3);
    s.notes = r->Text(i, 4);
    s.created_at = r->Text(i, 5);
    s.takes = r->Int(i, 6);
    s.frames = r->Int(i, 7);
    s.seconds = r->Double(i, 8);
    out.push_back(std::move(s));
  }
  Result<PgRows> d =
      Query("listing sessions",
            "SELECT session_id, num_frames, fps FROM takes ORDER BY id");
  if (!d.ok()) return d.status();
  std::vector<store_internal::TakeDuration> durations;
  for (int i = 0; i < d->size(); ++i)
    durations.push_back({d->Int(i, 0), d->Int(i, 1), d->Double(i, 2)});
  store_internal::SumSessionSeconds(durations, &out);
  return out;
}

Status PgLibrary::FillTakeDetails(std::vector<TakeInfo>* takes) const {
  std::map<std::int64_t, TakeInfo*> by_id;
  for (TakeInfo& t : *takes) by_id[t.id] = &t;
  // One take: its rows only; a listing: all rows (one scan each).
  PgParams p;
  const bool one = takes->size() == 1;
  if (one) p.Add(takes->front().id);
  Result<PgRows> l = Query(
      "listing labels",
      one ? "SELECT take_id, key, value FROM take_labels WHERE take_id = $1 "
            "ORDER BY take_id, key COLLATE \"C\", value COLLATE \"C\""
          : "SELECT take_id, key, value FROM take_labels ORDER BY take_id, "
            "key COLLATE \"C\", value COLLATE \"C\"",
      p);
  if (!l.ok()) return l.status();
  for (int i = 0; i < l->size(); ++i) {
    auto it = by_id.find(l->Int(i, 0));
    if (it != by_id.end())
      it->second->labels.push_back({l->Text(i, 1), l->Text(i, 2)});
  }
  Result<PgRows> e = Query(
      "listing encodings",
      one ? "SELECT take_id, model_id FROM encoded_takes WHERE take_id = $1 "
            "ORDER BY model_id"
          : "SELECT take_id, model_id FROM encoded_takes ORDER BY model_id",
      p);
  if (!e.ok()) return e.status();
  for (int i = 0; i < e->size(); ++i) {
    auto it = by_id.find(e->Int(i, 0));
    if (it != by_id.end()) it->second->encoded_by.push_back(e->Int(i, 1));
  }
  return Status::Ok();
}

namespace {
constexpr const char* kPgTakeColumns =
    "SELECT t.id, t.session_id, s.name, t.name, t.source_path, "
    "t.content_hash, t.source_bytes, t.skeleton_id, t.fps, t.num_frames, "
    "t.ingested_at, m.id, m.complete, m.convention, m.confidence, m.problem, "
    "t.source_format, t.source_detail, t.clip_name, t.source_hash, "
    "t.sampled_fps FROM takes t JOIN sessions s ON s.id = t.session_id "
    "LEFT JOIN mappings m ON m.id = t.mapping_id ";

TakeInfo ReadPgTake(const PgRows& r, int i) {
  TakeInfo t;
  t.id = r.Int(i, 0);
  t.session_id = r.Int(i, 1);
  t.session = r.Text(i, 2);
  t.name = r.Text(i, 3);
  t.source_path = r.Text(i, 4);
  t.content_hash = r.Text(i, 5);
  t.source_bytes = r.Int(i, 6);
  t.skeleton_id = r.Int(i, 7);
  t.fps = r.Double(i, 8);
  t.num_frames = static_cast<int>(r.Int(i, 9));
  t.ingested_at = r.Text(i, 10);
  t.source_format = r.Text(i, 16);
  t.source_detail = r.Text(i, 17);
  t.clip_name = r.Text(i, 18);
  t.source_hash = r.Text(i, 19);
  t.sampled_fps = r.Double(i, 20);
  t.mapped = !r.IsNull(i, 11);
  if (t.mapped) {
    t.encodable = r.Int(i, 12) != 0;
    t.convention = r.Text(i, 13);
    t.mapping_confidence = r.Double(i, 14);
    t.mapping_problem = r.Text(i, 15);
  }
  return t;
}
}  // namespace

Result<std::vector<TakeInfo>> PgLibrary::ListTakes(const TakeFilter& f) const {
  // Byte order (COLLATE "C"), as SQLite sorts: one listing on both.
  std::string sql =
      std::string(kPgTakeColumns) + "WHERE ($1 = '' OR s.name = $1)";
  std::string key, value = f.label;
  if (const auto eq = f.label.find('='); eq != std::string::npos) {
    key = f.label.substr(0, eq);
    value = f.label.substr(eq + 1);
  }
  PgParams p;
  p.Add(f.session);
  if (!f.label.empty()) {
    sql +=
        " AND t.id IN (SELECT take_id FROM take_labels WHERE value = $2 AND "
        "($3 = '' OR key = $3))";
    p.Add(value).Add(key);
  }
  sql += " ORDER BY s.name COLLATE \"C\", t.name COLLATE \"C\"";
  Result<PgRows> r = Query("listing takes", sql.c_str(), p);
  if (!r.ok()) return r.status();
  std::vector<TakeInfo> out;
  for (int i = 0; i < r->size(); ++i) out.push_back(ReadPgTake(*r, i));
  if (Status s = FillTakeDetails(&out); !s.ok()) return s;
  return out;
}

Result<TakeInfo> PgLibrary::FindTake(const std::string& ref) const {
  // One statement with the take's labels and encodings (as JSON): a query
  // names its take on every request, so each round trip counts.
  std::string sql = kPgTakeColumns;
  sql.insert(
      sql.find(" FROM takes t"),
      ", (SELECT coalesce(json_agg(json_build_array(l.key, l.value) ORDER BY "
      "l.key COLLATE \"C\", l.value COLLATE \"C\"), '[]')::text FROM "
      "take_labels l WHERE l.take_id = t.id), (SELECT "
      "coalesce(json_agg(e.model_id ORDER BY e.model_id), '[]')::text FROM "
      "encoded_takes e WHERE e.take_id = t.id)");
  PgParams p;
  if (const auto slash = ref.find('/'); slash != std::string::npos) {
    p.Add(ref.substr(0, slash)).Add(ref.substr(slash + 1));
    sql += "WHERE s.name = $1 AND t.name = $2";
  } else {
    // A name first; digits that name no take are an id (ids start at 1).
    const bool digits =
        !ref.empty() && ref.size() < 19 &&
        ref.find_first_not_of("0123456789") == std::string::npos;
    p.Add(ref).Add(digits ? std::int64_t{std::stoll(ref)} : std::int64_t{0});
    sql +=
        "WHERE t.name = $1 OR (t.id = $2 AND NOT EXISTS (SELECT 1 FROM takes "
        "n WHERE n.name = $1))";
  }
  Result<PgRows> r = Query("finding take", sql.c_str(), p);
  if (!r.ok()) return r.status();
  std::vector<TakeInfo> found;
  for (int i = 0; i < r->size(); ++i) {
    TakeInfo t = ReadPgTake(*r, i);
    const nlohmann::json labels =
        nlohmann::json::parse(r->Text(i, 21), nullptr, false);
    const nlohmann::json models =
        nlohmann::json::parse(r->Text(i, 22), nullptr, false);
    if (!labels.is_array() || !models.is_array()) {
      return Status(
          StatusCode::kInternal,
          path_ + ": unreadable details of take " + std::to_string(t.id));
    }
    for (const nlohmann::json& l : labels)
      t.labels.push_back(
          {l.at(0).get<std::string>(), l.at(1).get<std::string>()});
    for (const nlohmann::json& m : models)
      t.encoded_by.push_back(m.get<std::int64_t>());
    found.push_back(std::move(t));
  }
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
  return found.front();
}

Result<Skeleton> PgLibrary::LoadSkeleton(std::int64_t skeleton_id) const {
  if (auto it = skeletons_.find(skeleton_id); it != skeletons_.end())
    return it->second;
  PgParams p;
  p.Add(skeleton_id);
  Result<PgRows> r = Query("reading skeleton",
                           "SELECT hierarchy FROM skeletons WHERE id = $1", p);
  if (!r.ok()) return r.status();
  if (r->size() == 0)
    return NotFound("skeleton " + std::to_string(skeleton_id) + " missing");
  BvhReadOptions hierarchy_only;  // stored as a BVH file of 0 frames
  hierarchy_only.allow_no_frames = true;
  Result<Motion> m = ParseBvh(
      r->Text(0, 0), path_ + ": skeleton " + std::to_string(skeleton_id),
      hierarchy_only);
  if (!m.ok()) return Status(StatusCode::kCorrupt, m.status().message());
  skeletons_[skeleton_id] = m->skeleton;
  return m->skeleton;
}

Result<Motion> PgLibrary::LoadMotion(std::int64_t take_id) const {
  PgParams p;
  p.Add(take_id);
  Result<PgRows> r = Query(
      "reading motion",
      "SELECT t.skeleton_id, t.fps, m.data FROM takes t JOIN take_motion m "
      "ON m.take_id = t.id WHERE t.id = $1",
      p);
  if (!r.ok()) return r.status();
  if (r->size() == 0)
    return NotFound("take " + std::to_string(take_id) + " has no motion");
  Result<Skeleton> skel = LoadSkeleton(r->Int(0, 0));
  if (!skel.ok()) return skel.status();
  Result<Motion> m = DecodeMotionBlob(r->Bytes(0, 2), *skel, r->Double(0, 1));
  if (!m.ok()) {
    return Status(m.status().code(), path_ + ": take " +
                                         std::to_string(take_id) + ": " +
                                         m.status().message());
  }
  return m;
}

Result<SkeletonMapping> PgLibrary::TakeMapping(std::int64_t take_id,
                                               const Motion& motion) const {
  PgParams p;
  p.Add(take_id);
  Result<PgRows> r = Query(
      "reading the mapping",
      "SELECT m.complete, m.problem, m.record FROM takes t JOIN mappings m "
      "ON m.id = t.mapping_id WHERE t.id = $1",
      p);
  if (!r.ok()) return r.status();
  if (r->size() == 0) return MapSkeleton(motion);  // from before mappings
  if (r->Int(0, 0) == 0) {
    return Unsupported("take " + std::to_string(take_id) +
                       ": its skeleton cannot be mapped onto the canonical "
                       "body: " +
                       r->Text(0, 1));
  }
  Result<SkeletonMapping> m = store_internal::ParseMappingRecordOf(
      r->Text(0, 2), path_ + ": take " + std::to_string(take_id));
  if (!m.ok()) return m.status();
  if (m->num_joints != motion.num_joints()) {
    return Status(StatusCode::kCorrupt,
                  path_ + ": take " + std::to_string(take_id) +
                      ": its stored mapping is for another skeleton");
  }
  return m;
}

Status PgLibrary::StoreMapping(std::int64_t take_id,
                               const SkeletonMapping* mapping,
                               const std::string& problem) {
  return Transaction("storing the mapping", [&]() -> Status {
    PgParams p;
    p.Add(take_id);
    Result<PgRows> q = Query("storing the mapping",
                             "SELECT skeleton_id FROM takes WHERE id = $1", p);
    if (!q.ok()) return q.status();
    if (q->size() == 0) return NotFound("no take " + std::to_string(take_id));
    Result<std::int64_t> id = EnsureMapping(q->Int(0, 0), mapping, problem);
    if (!id.ok()) return id.status();
    PgParams u;
    u.Add(*id).Add(take_id);
    Result<PgRows> r =
        Query("storing the mapping",
              "UPDATE takes SET mapping_id = $1 WHERE id = $2", u);
    return r.ok() ? Status::Ok() : r.status();
  });
}

Result<LibraryStats> PgLibrary::Stats() const {
  LibraryStats st;
  // One statement: one snapshot.
  Result<PgRows> r = Query(
      "reading stats",
      "SELECT (SELECT count(*) FROM sessions), count(*), "
      "coalesce(sum(num_frames), 0)::bigint, "
      "coalesce(sum(greatest(num_frames - 1, 0) / fps), 0)::float8, "
      "coalesce(sum(source_bytes), 0)::bigint, "
      "(SELECT count(*) FROM skeletons), (SELECT count(*) FROM models), "
      "(SELECT coalesce(sum(octet_length(data)), 0)::bigint FROM take_motion), "
      "pg_database_size(current_database()) FROM takes");
  if (!r.ok()) return r.status();
  st.sessions = r->Int(0, 0);
  st.takes = r->Int(0, 1);
  st.frames = r->Int(0, 2);
  st.hours = r->Double(0, 3) / 3600.0;
  st.source_bytes = r->Int(0, 4);
  st.skeletons = r->Int(0, 5);
  st.models = r->Int(0, 6);
  st.motion_bytes = r->Int(0, 7);
  st.db_bytes = r->Int(0, 8);
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  st.active_model = *active;
  Result<PgRows> m = Query(
      "reading stats",
      "SELECT m.id, m.name, "
      "(SELECT count(*) FROM encoded_takes e WHERE e.model_id = m.id), "
      "(SELECT count(*) FROM windows w WHERE w.model_id = m.id), "
      "(SELECT coalesce(sum(octet_length(times) + "
      "coalesce(octet_length(codes), 0) + octet_length(latents)), 0)::bigint "
      "FROM windows w WHERE w.model_id = m.id) FROM models m ORDER BY m.id");
  if (!m.ok()) return m.status();
  for (int i = 0; i < m->size(); ++i) {
    st.per_model.push_back({m->Int(i, 0), m->Text(i, 1), m->Int(i, 3),
                            m->Int(i, 2), m->Int(i, 4)});
  }
  return st;
}

// ---- models -----------------------------------------------------------------

Result<std::int64_t> PgLibrary::AddModel(const NewModel& m) {
  std::int64_t id = 0;
  Status st = Transaction("registering model " + m.name, [&]() -> Status {
    PgParams p;
    p.Add(m.name)
        .Add(m.variant)
        .Add(m.spacing)
        .Add(m.fps)
        .Add(m.window_frames)
        .Add(m.keyframes)
        .Add(m.channels)
        .Add(m.skeleton_signature)
        .Add(m.config_json)
        .Add(m.training_stats_json.empty() ? std::string("{}")
                                           : m.training_stats_json)
        .Bytes(m.bytes);
    Result<PgRows> r = Query(
        "registering model",
        "INSERT INTO models(name, variant, spacing, fps, window_frames, "
        "keyframes, channels, skeleton_signature, config, training_stats, "
        "data) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) "
        "RETURNING id",
        p);
    if (!r.ok()) return r.status();
    id = r->Int(0, 0);
    return Status::Ok();
  });
  if (!st.ok()) return st;
  return id;
}

Status PgLibrary::SetActiveModel(std::int64_t model_id) {
  if (Result<ModelRecord> m = GetModel(model_id); !m.ok()) return m.status();
  return Transaction("activating model", [&]() -> Status {
    PgParams p;
    p.Add(std::to_string(model_id));
    Result<PgRows> r =
        Query("activating model",
              "INSERT INTO settings(key, value) VALUES ('active_model', $1) "
              "ON CONFLICT (key) DO UPDATE SET value = EXCLUDED.value",
              p);
    return r.ok() ? Status::Ok() : r.status();
  });
}

Result<std::optional<std::int64_t>> PgLibrary::ActiveModel() const {
  Result<PgRows> r =
      Query("reading settings",
            "SELECT value FROM settings WHERE key = 'active_model'");
  if (!r.ok()) return r.status();
  if (r->size() == 0) return std::optional<std::int64_t>();
  const std::string v = r->Text(0, 0);
  char* end = nullptr;
  const long long id = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0') {
    return Status(StatusCode::kCorrupt,
                  path_ + ": settings.active_model is not an id: '" + v + "'");
  }
  return std::optional<std::int64_t>(id);
}

Result<std::int64_t> PgLibrary::DataVersion() const {
  Result<PgRows> r =
      Query("reading the generation", "SELECT generation FROM mocapdb_library");
  if (!r.ok()) return r.status();
  if (r->size() != 1)
    return Status(StatusCode::kCorrupt, path_ + ": no mocapdb_library row");
  return r->Int(0, 0);
}

namespace {
constexpr const char* kPgModelColumns =
    "SELECT m.id, m.name, m.variant, m.spacing, m.skeleton_signature, "
    "m.config, m.training_stats, m.created_at, m.fps, m.window_frames, "
    "m.keyframes, m.channels, octet_length(m.data), "
    "(SELECT count(*) FROM windows w WHERE w.model_id = m.id), "
    "(SELECT count(*) FROM encoded_takes e WHERE e.model_id = m.id) "
    "FROM models m ";

ModelRecord ReadPgModel(const PgRows& r, int i,
                        std::optional<std::int64_t> active) {
  ModelRecord m;
  m.id = r.Int(i, 0);
  m.name = r.Text(i, 1);
  m.variant = r.Text(i, 2);
  m.spacing = r.Text(i, 3);
  m.skeleton_signature = r.Text(i, 4);
  m.config_json = r.Text(i, 5);
  m.training_stats_json = r.Text(i, 6);
  m.created_at = r.Text(i, 7);
  m.fps = r.Double(i, 8);
  m.window_frames = static_cast<int>(r.Int(i, 9));
  m.keyframes = static_cast<int>(r.Int(i, 10));
  m.channels = static_cast<int>(r.Int(i, 11));
  m.bytes = r.Int(i, 12);
  m.windows = r.Int(i, 13);
  m.encoded_takes = r.Int(i, 14);
  m.active = active && *active == m.id;
  return m;
}
}  // namespace

Result<std::vector<ModelRecord>> PgLibrary::ListModels() const {
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  Result<PgRows> r =
      Query("listing models",
            (std::string(kPgModelColumns) + "ORDER BY m.id").c_str());
  if (!r.ok()) return r.status();
  std::vector<ModelRecord> out;
  for (int i = 0; i < r->size(); ++i)
    out.push_back(ReadPgModel(*r, i, *active));
  return out;
}

Result<ModelRecord> PgLibrary::GetModel(std::int64_t model_id) const {
  Result<std::optional<std::int64_t>> active = ActiveModel();
  if (!active.ok()) return active.status();
  PgParams p;
  p.Add(model_id);
  Result<PgRows> r =
      Query("reading model",
            (std::string(kPgModelColumns) + "WHERE m.id = $1").c_str(), p);
  if (!r.ok()) return r.status();
  if (r->size() == 0) {
    return NotFound("no model " + std::to_string(model_id) +
                    " in the library (see 'mocapdb models')");
  }
  return ReadPgModel(*r, 0, *active);
}

Result<std::string> PgLibrary::ModelBytes(std::int64_t model_id) const {
  PgParams p;
  p.Add(model_id);
  Result<PgRows> r =
      Query("reading model", "SELECT data FROM models WHERE id = $1", p);
  if (!r.ok()) return r.status();
  if (r->size() == 0)
    return NotFound("no model " + std::to_string(model_id) + " in the library");
  return r->Text(0, 0);
}

Result<std::vector<std::int64_t>> PgLibrary::TakesNotEncodedBy(
    std::int64_t model_id) const {
  PgParams p;
  p.Add(model_id);
  Result<PgRows> r = Query(
      "listing takes",
      "SELECT t.id FROM takes t WHERE NOT EXISTS (SELECT 1 FROM "
      "encoded_takes e WHERE e.take_id = t.id AND e.model_id = $1) ORDER BY "
      "t.id",
      p);
  if (!r.ok()) return r.status();
  std::vector<std::int64_t> out;
  for (int i = 0; i < r->size(); ++i) out.push_back(r->Int(i, 0));
  return out;
}

Status PgLibrary::StoreEncoding(std::int64_t model_id, std::int64_t take_id,
                                const TakeEncoding& encoding) {
  return Transaction("storing windows", [&]() {
    return InsertWindows(model_id, take_id, encoding);
  });
}

Status PgLibrary::ModelShape(std::int64_t model_id, int* keyframes,
                             int* channels) const {
  PgParams p;
  p.Add(model_id);
  Result<PgRows> r =
      Query("reading model",
            "SELECT keyframes, channels FROM models WHERE id = $1", p);
  if (!r.ok()) return r.status();
  if (r->size() == 0) {
    return NotFound("no model " + std::to_string(model_id) +
                    " in the library (see 'mocapdb models')");
  }
  *keyframes = static_cast<int>(r->Int(0, 0));
  *channels = static_cast<int>(r->Int(0, 1));
  return Status::Ok();
}

Result<ModelWindows> PgLibrary::LoadModelWindows(
    std::int64_t model_id, int frames, std::int64_t vectors_after_id) const {
  ModelWindows w;
  w.frames = frames;
  int unused_kf = 0;
  if (Status st = ModelShape(model_id, &unused_kf, &w.channels); !st.ok())
    return st;
  PgParams p;
  p.Add(model_id).Add(frames).Add(vectors_after_id);
  // One statement is one snapshot: a concurrent ingest's takes are either
  // wholly in it or not at all.
  Result<PgRows> r = Query(
      "reading windows",
      "SELECT id, take_id, start_frame, CASE WHEN id > $3 THEN codes END, "
      "CASE WHEN id > $3 THEN latents END, octet_length(times), "
      "coalesce(octet_length(codes), 0) FROM windows WHERE model_id = $1 AND "
      "num_frames = $2 ORDER BY id",
      p);
  if (!r.ok()) return r.status();
  const int n = r->size();
  w.window_ids.reserve(n);
  w.take_ids.reserve(n);
  w.start_frames.reserve(n);
  store_internal::WindowRowReader reader(&w);
  for (int i = 0; i < n; ++i) {
    const std::int64_t id = r->Int(i, 0);
    if (!reader.Add(id, r->Int(i, 1), r->Int(i, 2), id > vectors_after_id,
                    r->Bytes(i, 3), r->Bytes(i, 4), r->Int(i, 5),
                    r->Int(i, 6))) {
      return Status(
          StatusCode::kCorrupt,
          path_ + ": window " + std::to_string(id) + " " + reader.error());
    }
  }
  reader.Finish();
  return w;
}

Result<std::vector<int>> PgLibrary::WindowLengths(std::int64_t model_id) const {
  PgParams p;
  p.Add(model_id);
  Result<PgRows> r = Query("reading windows",
                           "SELECT DISTINCT num_frames FROM windows WHERE "
                           "model_id = $1 ORDER BY num_frames DESC",
                           p);
  if (!r.ok()) return r.status();
  std::vector<int> out;
  for (int i = 0; i < r->size(); ++i)
    out.push_back(static_cast<int>(r->Int(i, 0)));
  return out;
}

Result<TakeEncoding> PgLibrary::LoadEncoding(std::int64_t model_id,
                                             std::int64_t take_id) const {
  TakeEncoding e;
  int unused_kf = 0;
  if (Status st = ModelShape(model_id, &unused_kf, &e.channels); !st.ok())
    return st;
  PgParams p;
  p.Add(model_id).Add(take_id);
  Result<PgRows> mark = Query("reading windows",
                              "SELECT stride_frames FROM encoded_takes WHERE "
                              "model_id = $1 AND take_id = $2",
                              p);
  if (!mark.ok()) return mark.status();
  if (mark->size() == 0) {
    return NotFound("take " + std::to_string(take_id) +
                    " is not encoded by model " + std::to_string(model_id) +
                    "; run 'mocapdb reindex' to encode it");
  }
  Result<PgRows> r = Query(
      "reading windows",
      "SELECT num_frames, start_frame, times, codes, latents FROM windows "
      "WHERE model_id = $1 AND take_id = $2 ORDER BY num_frames DESC, "
      "start_frame",
      p);
  if (!r.ok()) return r.status();
  for (int row = 0; row < r->size(); ++row) {
    if (!store_internal::AppendWindowRow(
            static_cast<int>(r->Int(row, 0)), static_cast<int>(r->Int(row, 1)),
            r->Bytes(row, 2), r->Bytes(row, 3), r->Bytes(row, 4), &e)) {
      return Status(StatusCode::kCorrupt, path_ + ": a window of take " +
                                              std::to_string(take_id) +
                                              " has the wrong size");
    }
  }
  store_internal::SetWindowStrides(&e);
  return e;
}

Result<std::vector<std::string>> PgLibrary::CheckConsistency() const {
  // The server keeps its own pages whole (WAL; checksums when initdb -k);
  // foreign keys are always enforced. These are mocapdb's invariants.
  std::vector<std::string> problems;
  for (const store_internal::InvariantCheck& c :
       store_internal::kInvariantChecks) {
    Result<PgRows> r = Query("checking consistency", c.sql);
    if (!r.ok()) return r.status();
    if (const std::int64_t n = r->Int(0, 0); n != 0)
      problems.push_back(std::to_string(n) + " " + c.what);
  }
  if (Status st = CheckStoredMotions(&problems); !st.ok()) return st;
  return problems;
}

// Every take's motion against take_motion.data_hash, then decoded (its own
// checksum, its skeleton's shape); problems named by take. In batches by
// take id, so a large library is not held in memory at once.
Status PgLibrary::CheckStoredMotions(std::vector<std::string>* problems) const {
  std::int64_t after = 0;
  for (;;) {
    PgParams p;
    p.Add(after);
    Result<PgRows> r = Query(
        "checking stored motion",
        "SELECT t.id, se.name, t.name, t.skeleton_id, t.fps, m.data, "
        "m.data_hash FROM takes t JOIN sessions se ON se.id = t.session_id "
        "JOIN take_motion m ON m.take_id = t.id WHERE t.id > $1 ORDER BY t.id "
        "LIMIT 256",
        p);
    if (!r.ok()) return r.status();
    if (r->size() == 0) return Status::Ok();
    for (int i = 0; i < r->size(); ++i) {
      after = r->Int(i, 0);
      const std::string who = "take " + std::to_string(after) + " '" +
                              r->Text(i, 1) + "/" + r->Text(i, 2) + "': ";
      const std::string_view blob = r->Bytes(i, 5);
      if (r->IsNull(i, 6)) {
        problems->push_back(who + "its stored motion has no hash");
        continue;
      }
      if (ContentHash(blob) != r->Text(i, 6)) {
        problems->push_back(who +
                            "its stored motion does not match its hash (the "
                            "bytes were changed after they were written)");
        continue;
      }
      Result<Skeleton> skeleton = LoadSkeleton(r->Int(i, 3));
      if (!skeleton.ok()) {
        problems->push_back(who + skeleton.status().message());
        continue;
      }
      Result<Motion> m = DecodeMotionBlob(blob, *skeleton, r->Double(i, 4));
      if (!m.ok()) {
        problems->push_back(
            who + "its stored motion is unreadable: " + m.status().message());
      }
    }
  }
}

// A server database is backed up by the server's tools: pg_dump takes one
// consistent snapshot of every table (and pg_basebackup/WAL archiving a
// point-in-time copy), which a client-side copy could not match without
// holding one long transaction open. `mocapdb copy` moves it into a file.
Result<Library::BackupReport> PgLibrary::Backup(
    const std::string& out_path) const {
  return Unsupported(
      path_ +
      ": mocapdb backup copies SQLite libraries; back up a PostgreSQL "
      "library with the server's tools (pg_dump --format=custom --file=" +
      out_path +
      ".dump DBNAME, restored with pg_restore), or copy it into an SQLite "
      "file with 'mocapdb copy --from " +
      path_ + " --to " + out_path + "'");
}

// ---- rows as stored ---------------------------------------------------------

Result<StoredTake> PgLibrary::ReadStoredTake(std::int64_t take_id) const {
  PgParams p;
  p.Add(take_id);
  Result<PgRows> r = Query(
      "reading take",
      "SELECT t.id, t.session_id, t.skeleton_id, t.name, t.source_path, "
      "t.content_hash, t.ingested_at, t.source_bytes, t.fps, t.num_frames, "
      "m.data, k.hash, k.signature, k.num_joints, k.hierarchy, p.id, p.hash, "
      "p.complete, p.convention, p.confidence, p.problem, p.record, "
      "t.source_format, t.source_detail, t.clip_name, t.source_hash, "
      "t.sampled_fps, m.data_hash FROM "
      "takes t JOIN take_motion m ON m.take_id = t.id JOIN skeletons k ON "
      "k.id = t.skeleton_id LEFT JOIN mappings p ON p.id = t.mapping_id "
      "WHERE t.id = $1",
      p);
  if (!r.ok()) return r.status();
  if (r->size() == 0) return NotFound("no take " + std::to_string(take_id));
  StoredTake t;
  t.id = r->Int(0, 0);
  t.session_id = r->Int(0, 1);
  t.skeleton_id = r->Int(0, 2);
  t.name = r->Text(0, 3);
  t.source_path = r->Text(0, 4);
  t.content_hash = r->Text(0, 5);
  t.ingested_at = r->Text(0, 6);
  t.source_bytes = r->Int(0, 7);
  t.fps = r->Double(0, 8);
  t.num_frames = static_cast<int>(r->Int(0, 9));
  t.motion = r->Text(0, 10);
  t.skeleton_hash = r->Text(0, 11);
  t.skeleton_signature = r->Text(0, 12);
  t.skeleton_joints = static_cast<int>(r->Int(0, 13));
  t.hierarchy = r->Text(0, 14);
  if (!r->IsNull(0, 15)) {
    t.mapping = StoredMapping{
        r->Int(0, 15),    r->Text(0, 16), r->Int(0, 17) != 0, r->Text(0, 18),
        r->Double(0, 19), r->Text(0, 20), r->Text(0, 21)};
  }
  t.source_format = r->Text(0, 22);
  t.source_detail = r->Text(0, 23);
  t.clip_name = r->Text(0, 24);
  t.source_hash = r->Text(0, 25);
  t.sampled_fps = r->Double(0, 26);
  if (!r->IsNull(0, 27)) t.motion_hash = r->Text(0, 27);
  Result<PgRows> l =
      Query("reading labels",
            "SELECT key, value FROM take_labels WHERE take_id "
            "= $1 ORDER BY key COLLATE \"C\", value COLLATE \"C\"",
            p);
  if (!l.ok()) return l.status();
  for (int i = 0; i < l->size(); ++i)
    t.labels.push_back({l->Text(i, 0), l->Text(i, 1)});
  return t;
}

Result<StoredEncoding> PgLibrary::ReadStoredEncoding(
    std::int64_t model_id, std::int64_t take_id) const {
  StoredEncoding e;
  e.model_id = model_id;
  e.take_id = take_id;
  PgParams p;
  p.Add(model_id).Add(take_id);
  Result<PgRows> m = Query("reading windows",
                           "SELECT stride_frames, num_windows FROM "
                           "encoded_takes WHERE model_id = $1 AND take_id = $2",
                           p);
  if (!m.ok()) return m.status();
  if (m->size() == 0) {
    return NotFound("take " + std::to_string(take_id) +
                    " is not encoded by model " + std::to_string(model_id));
  }
  e.stride_frames = static_cast<int>(m->Int(0, 0));
  e.num_windows = static_cast<int>(m->Int(0, 1));
  Result<PgRows> w = Query(
      "reading windows",
      "SELECT id, num_frames, start_frame, times, codes, latents FROM windows "
      "WHERE model_id = $1 AND take_id = $2 ORDER BY id",
      p);
  if (!w.ok()) return w.status();
  for (int i = 0; i < w->size(); ++i) {
    StoredWindow x;
    x.id = w->Int(i, 0);
    x.num_frames = static_cast<int>(w->Int(i, 1));
    x.start_frame = static_cast<int>(w->Int(i, 2));
    x.times = w->Text(i, 3);
    if (!w->IsNull(i, 4)) x.codes = w->Text(i, 4);
    x.latents = w->Text(i, 5);
    e.windows.push_back(std::move(x));
  }
  return e;
}

// Explicit ids leave the identity sequence behind; the next ingest must not
// collide with them.
Status PgLibrary::AdvanceSequence(const char* table) {
  const std::string sql =
      std::string("SELECT setval(pg_get_serial_sequence('") + table +
      "', 'id'), greatest((SELECT max(id) FROM " + table + "), 1))";
  Result<PgRows> r = Query("copying", sql.c_str());
  return r.ok() ? Status::Ok() : r.status();
}

Status PgLibrary::WriteStoredSession(const SessionInfo& x) {
  return Transaction("copying session " + x.name, [&]() -> Status {
    PgParams p;
    p.Add(x.id)
        .Add(x.name)
        .Add(x.subject)
        .Add(x.capture_date)
        .Add(x.notes)
        .Add(x.created_at);
    Result<PgRows> r =
        Query("copying session " + x.name,
              "INSERT INTO sessions(id, name, subject, capture_date, notes, "
              "created_at) VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (id) DO "
              "NOTHING",
              p);
    if (!r.ok()) return r.status();
    return AdvanceSequence("sessions");
  });
}

Status PgLibrary::WriteStoredModel(const ModelRecord& m,
                                   const std::string& data) {
  return Transaction("copying model " + m.name, [&]() -> Status {
    PgParams p;
    p.Add(m.id)
        .Add(m.name)
        .Add(m.variant)
        .Add(m.spacing)
        .Add(m.fps)
        .Add(m.window_frames)
        .Add(m.keyframes)
        .Add(m.channels)
        .Add(m.skeleton_signature)
        .Add(m.config_json)
        .Add(m.training_stats_json)
        .Bytes(data)
        .Add(m.created_at);
    Result<PgRows> r = Query(
        "copying model " + m.name,
        "INSERT INTO models(id, name, variant, spacing, fps, window_frames, "
        "keyframes, channels, skeleton_signature, config, training_stats, "
        "data, created_at) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, "
        "$11, $12, $13) ON CONFLICT (id) DO NOTHING",
        p);
    if (!r.ok()) return r.status();
    return AdvanceSequence("models");
  });
}

Status PgLibrary::InsertStoredEncoding(const StoredEncoding& e) {
  PgParams m;
  m.Add(e.model_id).Add(e.take_id).Add(e.stride_frames).Add(e.num_windows);
  Result<PgRows> r = Query(
      "copying windows",
      "INSERT INTO encoded_takes(model_id, take_id, stride_frames, "
      "num_windows) VALUES ($1, $2, $3, $4) ON CONFLICT DO NOTHING RETURNING "
      "model_id",
      m);
  if (!r.ok()) return r.status();
  if (r->size() == 0 || e.windows.empty()) return Status::Ok();
  PgCopyRows rows;
  for (const StoredWindow& w : e.windows) {
    rows.Row(8);
    rows.Int8(w.id);
    rows.Int8(e.model_id);
    rows.Int8(e.take_id);
    rows.Int4(w.num_frames);
    rows.Int4(w.start_frame);
    rows.Bytes(w.times.data(), w.times.size());
    if (w.codes) {
      rows.Bytes(w.codes->data(), w.codes->size());
    } else {
      rows.Null();
    }
    rows.Bytes(w.latents.data(), w.latents.size());
  }
  if (Status s = CopyIn("copying windows",
                        "COPY windows(id, model_id, take_id, num_frames, "
                        "start_frame, times, codes, latents) FROM STDIN "
                        "(FORMAT binary)",
                        rows.Finish());
      !s.ok())
    return s;
  return AdvanceSequence("windows");
}

Status PgLibrary::WriteStoredTake(
    const StoredTake& t, const std::vector<StoredEncoding>& encodings) {
  return Transaction("copying take " + t.name, [&]() -> Status {
    PgParams id;
    id.Add(t.id);
    Result<PgRows> have =
        Query("copying take", "SELECT 1 FROM takes WHERE id = $1", id);
    if (!have.ok()) return have.status();
    if (have->size() != 0) {
      return Status(
          StatusCode::kAlreadyExists,
          path_ + ": take " + std::to_string(t.id) + " is present already");
    }
    PgParams k;
    k.Add(t.skeleton_id)
        .Add(t.skeleton_hash)
        .Add(t.skeleton_signature)
        .Add(t.skeleton_joints)
        .Add(t.hierarchy);
    if (Result<PgRows> r =
            Query("copying skeleton",
                  "INSERT INTO skeletons(id, hash, signature, num_joints, "
                  "hierarchy) VALUES ($1, $2, $3, $4, $5) ON CONFLICT (id) DO "
                  "NOTHING",
                  k);
        !r.ok())
      return r.status();
    if (Status s = AdvanceSequence("skeletons"); !s.ok()) return s;
    if (t.mapping) {
      const StoredMapping& m = *t.mapping;
      PgParams p;
      p.Add(m.id)
          .Add(t.skeleton_id)
          .Add(m.hash)
          .Add(m.complete ? 1 : 0)
          .Add(m.convention)
          .Add(m.confidence)
          .Add(m.problem)
          .Add(m.record);
      if (Result<PgRows> r = Query(
              "copying mapping",
              "INSERT INTO mappings(id, skeleton_id, hash, complete, "
              "convention, confidence, problem, record) VALUES ($1, $2, $3, "
              "$4, $5, $6, $7, $8) ON CONFLICT (id) DO NOTHING",
              p);
          !r.ok())
        return r.status();
      if (Status s = AdvanceSequence("mappings"); !s.ok()) return s;
    }
    PgParams p;
    p.Add(t.id)
        .Add(t.session_id)
        .Add(t.name)
        .Add(t.source_path)
        .Add(t.content_hash)
        .Add(t.source_bytes)
        .Add(t.skeleton_id)
        .Add(t.fps)
        .Add(t.num_frames)
        .Add(t.ingested_at);
    if (t.mapping) {
      p.Add(t.mapping->id);
    } else {
      p.Null();
    }
    p.Add(t.source_format)
        .Add(t.source_detail)
        .Add(t.clip_name)
        .Add(t.source_hash)
        .Add(t.sampled_fps);
    if (Result<PgRows> r = Query(
            "copying take " + t.name,
            "INSERT INTO takes(id, session_id, name, source_path, "
            "content_hash, source_bytes, skeleton_id, fps, num_frames, "
            "ingested_at, mapping_id, source_format, source_detail, "
            "clip_name, source_hash, sampled_fps) VALUES ($1, $2, $3, $4, "
            "$5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16)",
            p);
        !r.ok())
      return r.status();
    if (Status s = AdvanceSequence("takes"); !s.ok()) return s;
    PgParams mot;
    mot.Add(t.id).Bytes(t.motion);
    if (t.motion_hash) {
      mot.Add(*t.motion_hash);
    } else {
      mot.Null();
    }
    if (Result<PgRows> r = Query("copying motion of " + t.name,
                                 "INSERT INTO take_motion(take_id, data, "
                                 "data_hash) VALUES ($1, $2, $3)",
                                 mot);
        !r.ok())
      return r.status();
    for (const Label& l : t.labels) {
      PgParams q;
      q.Add(t.id).Add(l.key).Add(l.value);
      if (Result<PgRows> r = Query("copying labels of " + t.name,
                                   "INSERT INTO take_labels(take_id, key, "
                                   "value) VALUES ($1, $2, $3) ON CONFLICT "
                                   "DO NOTHING",
                                   q);
          !r.ok())
        return r.status();
    }
    for (const StoredEncoding& e : encodings) {
      if (Status s = InsertStoredEncoding(e); !s.ok()) return s;
    }
    return Status::Ok();
  });
}

Status PgLibrary::WriteStoredEncoding(const StoredEncoding& e) {
  return Transaction("copying windows",
                     [&]() { return InsertStoredEncoding(e); });
}

namespace store_internal {
Result<std::unique_ptr<Library>> OpenPostgresLibrary(const std::string& url,
                                                     LibraryMode mode) {
  return PgLibrary::Open(url, mode);
}
}  // namespace store_internal

}  // namespace mocapdb
