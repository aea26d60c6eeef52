// mocapdb copy: a library moved between backends (SQLite <-> PostgreSQL)
// row for row: ids, content hashes, motion bytes, models and windows stay
// identical. One transaction per take (with all of its windows), so a
// killed copy leaves whole takes, and running it again completes it.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "engine/base/status.h"
#include "engine/store/library.h"

namespace mocapdb {

struct CopyOptions {
  bool progress = false;  // a progress bar on stderr
  // Called after each take's transaction commits (tests kill here).
  std::function<void(std::int64_t take_id)> after_take;
};

struct CopyReport {
  std::int64_t sessions = 0, models = 0;
  std::int64_t takes_copied = 0, takes_present = 0;
  std::int64_t encodings_copied = 0;  // (model, take) pairs, with the takes'
  std::int64_t windows_copied = 0;
  std::int64_t bytes = 0;  // motion, model and window bytes written
  double seconds = 0;
};

// Copies everything `from` holds that `to` lacks. `to` must be empty or an
// earlier (possibly interrupted) copy of `from`: a row of `to` with an id
// that `from` lacks or holds otherwise (another take, model or session) is
// an error naming it, before anything is written.
Result<CopyReport> CopyLibrary(const Library& from, Library* to,
                               const CopyOptions& options = {});

}  // namespace mocapdb
