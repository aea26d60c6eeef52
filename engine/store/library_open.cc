// Library::Open: a location names its backend.
#include "engine/store/library.h"
#include "engine/store/library_internal.h"

namespace mocapdb {

Library::~Library() = default;

bool IsPostgresLocation(const std::string& location) {
  return location.rfind("postgresql://", 0) == 0 ||
         location.rfind("postgres://", 0) == 0;
}

Result<std::unique_ptr<Library>> Library::Open(const std::string& location,
                                               LibraryMode mode) {
  if (IsPostgresLocation(location))
    return store_internal::OpenPostgresLibrary(location, mode);
  return store_internal::OpenSqliteLibrary(location, mode);
}

}  // namespace mocapdb
