// Library::Open: a location names its backend.
#include <algorithm>
#include <map>

#include "engine/store/library.h"
#include "engine/store/library_internal.h"

namespace mocapdb {

Library::~Library() = default;

bool IsPostgresLocation(const std::string& location) {
  return location.rfind("postgresql://", 0) == 0 ||
         location.rfind("postgres://", 0) == 0;
}

namespace store_internal {
void SumSessionSeconds(const std::vector<TakeDuration>& takes,
                       std::vector<SessionInfo>* sessions) {
  std::map<std::int64_t, double> seconds;
  for (const TakeDuration& t : takes) {
    if (t.fps > 0)
      seconds[t.session_id] +=
          static_cast<double>(std::max<std::int64_t>(t.frames - 1, 0)) / t.fps;
  }
  for (SessionInfo& s : *sessions) {
    const auto it = seconds.find(s.id);
    s.seconds = it == seconds.end() ? 0 : it->second;
  }
}
}  // namespace store_internal

Result<std::unique_ptr<Library>> Library::Open(const std::string& location,
                                               LibraryMode mode) {
  if (IsPostgresLocation(location))
    return store_internal::OpenPostgresLibrary(location, mode);
  return store_internal::OpenSqliteLibrary(location, mode);
}

}  // namespace mocapdb
