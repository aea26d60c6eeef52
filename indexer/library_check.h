// `mocapdb stats --check`: everything that can be verified about a library
// without its source files.
#pragma once

#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/store/library.h"

namespace mocapdb {

// Library::CheckConsistency (SQLite's integrity check, the invariants, every
// take's stored motion against its hash) and every model file's checksum,
// one line per problem naming the take or model by id and name. Empty:
// healthy. An error only when the check itself could not run.
Result<std::vector<std::string>> CheckLibrary(const Library& library);

}  // namespace mocapdb
