// The library: sessions, takes and their raw motion, skeletons, labels,
// models and per-(model, window) encodings, behind one interface with two
// backends: an SQLite file (library.cc, the embedded default) and a
// PostgreSQL database a studio's machines share (pg_library.cc), chosen by
// the location given to Open. sqlite3 and libpq stay behind it; every error
// comes back as a Status naming the library.
//
// Durability: one transaction per take (its row, motion, labels and, when
// encoded, all of its windows), so a crash or kill leaves either all of a
// take or none. SQLite: WAL, synchronous=NORMAL, foreign keys on.
//
// A Library (one connection) is used by one thread at a time; other
// threads and processes open their own. SQLite writers queue: a transaction
// that finds the file locked waits (saying so on stderr after
// kBusyMessageSeconds) up to kBusyTimeoutSeconds, then fails with a message.
// PostgreSQL writers run concurrently; a take another writer stored
// meanwhile is kAlreadyExists on both.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"

namespace mocapdb {

constexpr std::uint32_t kLibraryApplicationId = 0x4D434442;  // 'MCDB'
constexpr double kBusyMessageSeconds = 3;
constexpr double kBusyTimeoutSeconds = 120;

enum class LibraryMode {
  kReadWrite,  // creates the file and applies migrations as needed
  kReadOnly,   // never writes; the file must exist and be current
};

struct SessionSpec {
  std::string name;
  // Empty fields leave an existing session's value unchanged.
  std::string subject, capture_date, notes;
};

struct SessionInfo {
  std::int64_t id = 0;
  std::string name, subject, capture_date, notes, created_at;
  std::int64_t takes = 0, frames = 0;
  double seconds = 0;  // sum of take durations
};

struct Label {
  std::string key, value;
  bool operator==(const Label&) const = default;
};

struct TakeInfo {
  std::int64_t id = 0, session_id = 0, skeleton_id = 0;
  std::string session, name, source_path, content_hash, ingested_at;
  std::int64_t source_bytes = 0;
  // Where in which file it came from (schema 003): "bvh", "fbx", "gltf";
  // the reader's detail ("FBX 7400 binary"; '' before 003); the clip's name
  // ('' for a BVH); the hash of the whole file (content_hash identifies the
  // take); the rate the clip was sampled at when read.
  std::string source_format, source_detail, clip_name, source_hash;
  double sampled_fps = 0;
  double fps = 0;
  int num_frames = 0;
  double duration_s() const {
    return num_frames > 1 ? (num_frames - 1) / fps : 0;
  }
  std::vector<Label> labels;
  std::vector<std::int64_t> encoded_by;  // model ids
  // Its skeleton on the canonical body. `mapped` is false for a take
  // ingested before mappings were stored (mapped when next encoded).
  bool mapped = false;
  bool encodable = true;   // false: the skeleton cannot be mapped
  std::string convention;  // "bandai", "cmu", ..., "unknown"
  double mapping_confidence = 0;
  std::string mapping_problem;  // why it is not encodable
};

// Windows of one length of one take under one model.
struct WindowClassEncoding {
  int frames = 0;                    // window length, at the model's fps
  int stride_frames = 0;             // between window starts
  int keyframes = 0;                 // of each window
  std::vector<int> start_frames;     // [window]
  std::vector<float> times;          // [window][KF]
  std::vector<std::uint16_t> codes;  // [window][KF]; empty for AE models
  std::vector<float> latents;        // [window][KF][C]
  int num_windows() const { return static_cast<int>(start_frames.size()); }
};

// Windows of one take under one model, as the indexer computed them: one
// class per window length the take holds, longest first.
struct TakeEncoding {
  int channels = 0;
  std::vector<WindowClassEncoding> classes;
  int num_windows() const {
    int n = 0;
    for (const WindowClassEncoding& c : classes) n += c.num_windows();
    return n;
  }
  // The class of windows `frames` long, or null.
  const WindowClassEncoding* Class(int frames) const {
    for (const WindowClassEncoding& c : classes)
      if (c.frames == frames) return &c;
    return nullptr;
  }
};

// Every window of one length of one model in window-id order, which is
// insertion order: windows of takes ingested later come last. The search
// indexes are built from this.
struct ModelWindows {
  int frames = 0;  // window length at the model's fps
  int keyframes = 0, channels = 0;
  std::vector<std::int64_t> window_ids, take_ids;
  std::vector<int> start_frames;  // at the model's fps
  // Vectors of windows [vectors_from, size()): a reload reads only those of
  // the windows it has not indexed (Library::LoadModelWindows).
  std::size_t vectors_from = 0;
  std::vector<float> latents;        // [window - vectors_from][KF][C]
  std::vector<std::uint16_t> codes;  // [window - vectors_from][KF]; empty
                                     // for AE models
  std::size_t size() const { return window_ids.size(); }
};

// The CPU-heavy part of storing a take (motion BLOB, skeleton text and
// hash), computable on any thread before the write.
struct StorableMotion {
  std::string motion_blob, hierarchy, hierarchy_hash;
  std::string motion_hash;  // ContentHash(motion_blob): take_motion.data_hash
};
StorableMotion MakeStorable(const Motion& motion);

struct NewTake {
  std::int64_t session_id = 0;
  std::string name, source_path, content_hash;
  // Used instead of `name` when the session has a take of that name by the
  // time the transaction runs (another writer may have added one).
  std::string name_if_taken;
  std::int64_t source_bytes = 0;
  // As in TakeInfo. An empty source_format is "bvh", an empty source_hash
  // is content_hash (a BVH); a zero sampled_fps is the motion's fps.
  std::string source_format, source_detail, clip_name, source_hash;
  double sampled_fps = 0;
  const Motion* motion = nullptr;  // not owned
  // Optional precomputed MakeStorable(*motion); computed when null.
  const StorableMotion* storable = nullptr;
  std::vector<Label> labels;
  // When set, this take (a changed file at a known path) is deleted in the
  // same transaction.
  std::optional<std::int64_t> replaces_take;
  // Takes deleted in the same transaction besides (clips gone from a
  // changed file).
  std::vector<std::int64_t> removes_takes;
  // When set, the encoding is stored in the same transaction.
  std::optional<std::int64_t> model_id;
  const TakeEncoding* encoding = nullptr;
  // How the skeleton maps onto the canonical body; when null, why it does
  // not (mapping_problem) - the take is then stored but not encodable.
  const SkeletonMapping* mapping = nullptr;
  std::string mapping_problem;
};

struct NewModel {
  std::string name, variant, spacing, skeleton_signature, config_json,
      training_stats_json;
  double fps = 0;
  int window_frames = 0, keyframes = 0, channels = 0;
  std::string bytes;  // the model file
};

struct ModelRecord {
  std::int64_t id = 0;
  std::string name, variant, spacing, skeleton_signature, config_json,
      training_stats_json, created_at;
  double fps = 0;
  int window_frames = 0, keyframes = 0, channels = 0;
  std::int64_t bytes = 0;
  bool active = false;
  std::int64_t windows = 0, encoded_takes = 0;
};

struct LibraryStats {
  std::int64_t sessions = 0, takes = 0, frames = 0, skeletons = 0, models = 0;
  double hours = 0;
  std::int64_t db_bytes = 0;      // main file + WAL on disk
  std::int64_t motion_bytes = 0;  // raw motion BLOBs
  std::int64_t source_bytes = 0;  // the ingested BVH files
  std::optional<std::int64_t> active_model;
  struct PerModel {
    std::int64_t model_id = 0;
    std::string name;
    std::int64_t windows = 0, encoded_takes = 0, encoding_bytes = 0;
  };
  std::vector<PerModel> per_model;
};

struct TakeFilter {
  std::string session;  // exact session name; empty: all
  std::string label;    // "value" or "key=value"; empty: all
};

// What ingest needs to know up front to skip work: content hashes and source
// paths already in the library.
struct KnownFiles {
  std::map<std::string, std::int64_t> take_by_hash;  // by content_hash
  // A take from each file's bytes (source_hash), whatever its clips.
  std::map<std::string, std::int64_t> take_by_source_hash;
  struct AtPath {
    std::int64_t take_id;
    std::string content_hash;
    std::int64_t session_id;
    std::string name;
    std::string clip_name;  // '' for a BVH
  };
  std::map<std::string, AtPath> take_by_path;  // the newest take per path
  // Every take per path in id order: a clip file has one per clip.
  std::map<std::string, std::vector<AtPath>> takes_by_path;
};

// Rows exactly as stored (bytes, ids, timestamps), for copying a library
// between backends (mocapdb copy) without changing a byte.
struct StoredMapping {
  std::int64_t id = 0;
  std::string hash;
  bool complete = false;
  std::string convention;
  double confidence = 0;
  std::string problem, record;
};
struct StoredTake {
  std::int64_t id = 0, session_id = 0, skeleton_id = 0;
  std::string name, source_path, content_hash, ingested_at;
  std::int64_t source_bytes = 0;
  double fps = 0;
  int num_frames = 0;
  // Schema 003's source columns, as in TakeInfo.
  std::string source_format, source_detail, clip_name, source_hash;
  double sampled_fps = 0;
  std::string motion;  // the motion BLOB (engine/store/motion_blob.h)
  // take_motion.data_hash (schema 004); none where a damaged row lost it.
  std::optional<std::string> motion_hash;
  std::vector<Label> labels;
  // Its skeletons row.
  std::string skeleton_hash, skeleton_signature, hierarchy;
  int skeleton_joints = 0;
  // Its mappings row; none for a take from before mappings were stored.
  std::optional<StoredMapping> mapping;
};
struct StoredWindow {
  std::int64_t id = 0;
  int num_frames = 0, start_frame = 0;
  std::string times, latents;
  std::optional<std::string> codes;  // none for AE models
};
// A take's encoding by a model: its encoded_takes row and windows rows.
struct StoredEncoding {
  std::int64_t model_id = 0, take_id = 0;
  int stride_frames = 0, num_windows = 0;
  std::vector<StoredWindow> windows;  // in id order
};

class Library {
 public:
  virtual ~Library();
  Library(const Library&) = delete;
  Library& operator=(const Library&) = delete;

  // `location` is a file path (SQLite) or a postgresql:// (postgres://)
  // URL. A non-SQLite file, another application's database, a library from
  // a newer mocapdb, or a damaged file is an error (kCorrupt /
  // kUnsupported), and the library is left untouched.
  static Result<std::unique_ptr<Library>> Open(const std::string& location,
                                               LibraryMode mode);
  // "sqlite" or "postgresql".
  virtual const char* backend() const = 0;
  // The file, or the URL without its password: for messages.
  virtual const std::string& path() const = 0;
  virtual int schema_version() const = 0;

  // ---- sessions and takes ---------------------------------------------
  // Creates the session, or updates the non-empty fields of an existing one.
  virtual Result<std::int64_t> EnsureSession(const SessionSpec& spec) = 0;
  virtual Result<KnownFiles> LoadKnownFiles() const = 0;
  // One transaction: skeleton (deduplicated), take, motion, labels and the
  // optional encoding. Returns the take id. The same content already in the
  // library (checked inside the transaction, so a concurrent writer's take
  // counts) is kAlreadyExists, naming that take; nothing is written.
  virtual Result<std::int64_t> InsertTake(const NewTake& take) = 0;
  virtual Result<std::vector<SessionInfo>> ListSessions() const = 0;
  virtual Result<std::vector<TakeInfo>> ListTakes(
      const TakeFilter& filter = {}) const = 0;
  // By id, by "session/name", or by a name unique in the library.
  virtual Result<TakeInfo> FindTake(const std::string& ref) const = 0;
  virtual Result<Motion> LoadMotion(std::int64_t take_id) const = 0;
  // The take's stored mapping; for a take from before mappings were stored,
  // MapSkeleton on `motion` (its motion, loaded by the caller). A take whose
  // skeleton cannot be mapped is kUnsupported with the stored reason.
  virtual Result<SkeletonMapping> TakeMapping(std::int64_t take_id,
                                              const Motion& motion) const = 0;
  // Stores the mapping (or, when null, the reason it failed) for the take.
  virtual Status StoreMapping(std::int64_t take_id,
                              const SkeletonMapping* mapping,
                              const std::string& problem) = 0;
  virtual Result<Skeleton> LoadSkeleton(std::int64_t skeleton_id) const = 0;
  virtual Result<LibraryStats> Stats() const = 0;

  // ---- models and encodings --------------------------------------------
  virtual Result<std::int64_t> AddModel(const NewModel& model) = 0;
  virtual Status SetActiveModel(std::int64_t model_id) = 0;
  virtual Result<std::optional<std::int64_t>> ActiveModel() const = 0;
  virtual Result<std::vector<ModelRecord>> ListModels() const = 0;
  virtual Result<ModelRecord> GetModel(std::int64_t model_id) const = 0;
  virtual Result<std::string> ModelBytes(std::int64_t model_id) const = 0;
  // Takes without a complete encoding by this model, in id order.
  virtual Result<std::vector<std::int64_t>> TakesNotEncodedBy(
      std::int64_t model_id) const = 0;
  // Replaces the take's windows for this model, in one transaction.
  virtual Status StoreEncoding(std::int64_t model_id, std::int64_t take_id,
                               const TakeEncoding& encoding) = 0;
  virtual Result<TakeEncoding> LoadEncoding(std::int64_t model_id,
                                            std::int64_t take_id) const = 0;
  // All of the model's windows of one length, read in one snapshot
  // (consistent while another process ingests); the vectors only of the
  // windows whose id is above vectors_after_id (0: all).
  virtual Result<ModelWindows> LoadModelWindows(
      std::int64_t model_id, int frames,
      std::int64_t vectors_after_id) const = 0;
  Result<ModelWindows> LoadModelWindows(std::int64_t model_id,
                                        int frames) const {
    return LoadModelWindows(model_id, frames, 0);
  }
  // The window lengths the model has stored, longest first.
  virtual Result<std::vector<int>> WindowLengths(
      std::int64_t model_id) const = 0;

  // A number that changes whenever another connection (this process or
  // another) commits: a cheap poll for "the library changed". SQLite: PRAGMA
  // data_version (not changed by this connection's own writes).
  // PostgreSQL: the library's generation, a counter every committing
  // transaction bumps (and announces with NOTIFY mocapdb_library), so it
  // also moves for this connection's own writes.
  virtual Result<std::int64_t> DataVersion() const = 0;

  // The backend's own integrity check (SQLite: PRAGMA integrity_check)
  // plus mocapdb's invariants (every take has its motion, every encoded take
  // has exactly its windows, no orphan windows), and every take's stored
  // motion against its hash and its own checksum, named by take id and
  // session/name. An empty list means healthy. (Model files are checked by
  // CheckLibrary, indexer/check.h.)
  virtual Result<std::vector<std::string>> CheckConsistency() const = 0;

  // A consistent copy of the library at out_path (which must not exist).
  // SQLite: by its online backup API, one read snapshot, so it holds whole
  // takes only while other processes ingest or serve; written beside
  // out_path and renamed into place once it passes SQLite's quick_check.
  // PostgreSQL: kUnsupported, naming pg_dump and `mocapdb copy` (a server
  // database is backed up by the server's own tools).
  struct BackupReport {
    std::int64_t takes = 0, models = 0, bytes = 0;
    double seconds = 0;
  };
  virtual Result<BackupReport> Backup(const std::string& out_path) const = 0;

  // ---- rows as stored (mocapdb copy) -------------------------------------
  virtual Result<StoredTake> ReadStoredTake(std::int64_t take_id) const = 0;
  virtual Result<StoredEncoding> ReadStoredEncoding(
      std::int64_t model_id, std::int64_t take_id) const = 0;
  // Each writes its rows with their ids in one transaction. A row whose id
  // is present already is left as it is: the caller (copy) checks that it
  // is the same row. Session, model and take rows must come before the
  // rows that reference them.
  virtual Status WriteStoredSession(const SessionInfo& session) = 0;
  virtual Status WriteStoredModel(const ModelRecord& model,
                                  const std::string& data) = 0;
  virtual Status WriteStoredTake(
      const StoredTake& take, const std::vector<StoredEncoding>& encodings) = 0;
  virtual Status WriteStoredEncoding(const StoredEncoding& encoding) = 0;

 protected:
  Library() = default;
};

// True for a postgresql:// or postgres:// location.
bool IsPostgresLocation(const std::string& location);

// XXH3-128 of bytes, as 32 lowercase hex digits.
std::string ContentHash(std::string_view bytes);

}  // namespace mocapdb
