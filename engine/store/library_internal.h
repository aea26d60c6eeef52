// Shared by the store's backends (library.cc: SQLite, pg_library.cc:
// PostgreSQL); not a public header.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "engine/store/library.h"

namespace mocapdb::store_internal {

// The skeletons table's signature column: "J:<count>:<fnv1a64 hex>".
std::string SkeletonSignatureOf(const Skeleton& s);
// A mapping as stored in mappings.record (JSON), and back.
std::string MappingRecordOf(const SkeletonMapping& m);
Result<SkeletonMapping> ParseMappingRecordOf(const std::string& text,
                                             const std::string& where);

// A session's seconds: the sum over its takes, in take id order, of
// max(frames - 1, 0) / fps. Summed here rather than by SQL so that both
// backends give the same double (SQLite's sum() compensates, PostgreSQL's
// does not, and their join orders differ).
struct TakeDuration {
  std::int64_t session_id = 0;
  std::int64_t frames = 0;
  double fps = 0;
};
void SumSessionSeconds(const std::vector<TakeDuration>& takes_in_id_order,
                       std::vector<SessionInfo>* sessions);

// One row of the windows table (ordered by num_frames DESC, start_frame)
// appended to `e`, a class per window length; false when its BLOBs' sizes
// do not fit its class (a corrupt row). Both backends store the same bytes.
bool AppendWindowRow(int frames, int start_frame, std::string_view times,
                     std::string_view codes, std::string_view latents,
                     TakeEncoding* e);
// Each class's stride, from its first two windows, once every row is in.
void SetWindowStrides(TakeEncoding* e);

// Rows of LoadModelWindows (ordered by id) into a ModelWindows whose
// channels are set: with_vectors for the windows whose codes and latents
// were selected; false when a row's sizes do not fit (error() says how).
class WindowRowReader {
 public:
  explicit WindowRowReader(ModelWindows* w) : w_(w) {}
  bool Add(std::int64_t id, std::int64_t take_id, std::int64_t start_frame,
           bool with_vectors, std::string_view codes, std::string_view latents,
           std::int64_t times_bytes, std::int64_t codes_bytes);
  // Call after the last row: windows with no vectors read end the list.
  void Finish();
  const char* error() const { return error_; }

 private:
  ModelWindows* w_;
  std::size_t kf_ = 0, kfc_ = 0;
  bool has_codes_ = true, vectors_ = false;
  const char* error_ = "";
};

// mocapdb's own invariants, as queries both dialects accept: each counts
// the rows that break `what` (0 when the library is consistent).
struct InvariantCheck {
  const char* what;
  const char* sql;
};
inline constexpr InvariantCheck kInvariantChecks[] = {
    {"takes without motion",
     "SELECT count(*) FROM takes t WHERE NOT EXISTS (SELECT 1 FROM "
     "take_motion m WHERE m.take_id = t.id)"},
    {"encoded takes whose window count differs",
     "SELECT count(*) FROM encoded_takes e WHERE e.num_windows != (SELECT "
     "count(*) FROM windows w WHERE w.model_id = e.model_id AND w.take_id = "
     "e.take_id)"},
    {"windows of takes not marked encoded",
     "SELECT count(*) FROM windows w WHERE NOT EXISTS (SELECT 1 FROM "
     "encoded_takes e WHERE e.model_id = w.model_id AND e.take_id = "
     "w.take_id)"},
};

Result<std::unique_ptr<Library>> OpenSqliteLibrary(const std::string& path,
                                                   LibraryMode mode);
// `url` is a postgresql:// URL (libpq's connection URI).
Result<std::unique_ptr<Library>> OpenPostgresLibrary(const std::string& url,
                                                     LibraryMode mode);

}  // namespace mocapdb::store_internal
