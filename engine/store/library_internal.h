// Shared by the store's backends (library.cc: SQLite, pg_library.cc:
// PostgreSQL); not a public header.
#pragma once

#include <memory>
#include <string>

#include "engine/store/library.h"

namespace mocapdb::store_internal {

// The skeletons table's signature column: "J:<count>:<fnv1a64 hex>".
std::string SkeletonSignatureOf(const Skeleton& s);
// A mapping as stored in mappings.record (JSON), and back.
std::string MappingRecordOf(const SkeletonMapping& m);
Result<SkeletonMapping> ParseMappingRecordOf(const std::string& text,
                                             const std::string& where);

Result<std::unique_ptr<Library>> OpenSqliteLibrary(const std::string& path,
                                                   LibraryMode mode);
// `url` is a postgresql:// URL (libpq's connection URI).
Result<std::unique_ptr<Library>> OpenPostgresLibrary(const std::string& url,
                                                     LibraryMode mode);

}  // namespace mocapdb::store_internal
