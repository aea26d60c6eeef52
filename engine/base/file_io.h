// Whole-file writes that readers never see half done.
#pragma once

#include <string>

#include "engine/base/status.h"

namespace mocapdb {

// Writes bytes to a temporary file next to `path` (named for this process,
// so two processes writing the same file do not share it) and renames it
// over `path`. Creates the parent folder. Errors name the file.
Status WriteFileAtomically(const std::string& path, const std::string& bytes);

}  // namespace mocapdb
