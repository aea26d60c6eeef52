// Shared by the store's backends (library.cc: SQLite, pg_library.cc:
// PostgreSQL); not a public header.
#pragma once

#include <memory>
#include <string>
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

Result<std::unique_ptr<Library>> OpenSqliteLibrary(const std::string& path,
                                                   LibraryMode mode);
// `url` is a postgresql:// URL (libpq's connection URI).
Result<std::unique_ptr<Library>> OpenPostgresLibrary(const std::string& url,
                                                     LibraryMode mode);

}  // namespace mocapdb::store_internal
