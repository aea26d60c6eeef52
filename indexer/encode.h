// Encoding library takes with a model: resample to the model's rate, cut
// windows at the library stride, encode. Shared by ingest and reindex.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "engine/base/status.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/motion.h"
#include "engine/store/library.h"

namespace mocapdb {

// Library windows start every 0.5 s unless a command says otherwise.
constexpr double kDefaultLibraryStrideS = 0.5;

// Stride in frames at the model's fps (at least 1).
int LibraryStrideFrames(const KeyframeModel& model, double stride_s);

// All windows of the take. A take shorter than the model's window gives an
// encoding with no windows; a skeleton the model does not fit is an error.
Result<TakeEncoding> EncodeTake(const KeyframeModel& model,
                                const Motion& motion, double stride_s);

// The model stored in the library under this id.
Result<std::unique_ptr<KeyframeModel>> LoadLibraryModel(const Library& library,
                                                        std::int64_t model_id);

// Registers a model file's contents in the library; returns its id.
Result<std::int64_t> RegisterModel(Library* library, const KeyframeModel& model,
                                   const std::string& name);
// Loads the .mkf at path, registers it under name and, when asked, makes it
// the active model. Returns its id.
Result<std::int64_t> RegisterModelFile(Library* library,
                                       const std::string& path,
                                       const std::string& name, bool activate);

struct ReindexOptions {
  std::optional<std::int64_t> model_id;  // default: the active model
  double stride_s = kDefaultLibraryStrideS;
  int threads = 2;
  bool progress = true;
};

struct ReindexReport {
  std::int64_t model_id = 0;
  int already_encoded = 0, encoded = 0, too_short = 0, other_skeleton = 0;
  std::int64_t windows = 0, frames = 0;
  double seconds = 0;
  std::vector<std::string> problems;
  std::vector<std::string> index_notes;  // search indexes built or grown
};

// Encodes every take the model has not encoded yet, one transaction per
// take, so an interrupted run resumes where it stopped.
Result<ReindexReport> Reindex(Library* library, const ReindexOptions& options);

}  // namespace mocapdb
