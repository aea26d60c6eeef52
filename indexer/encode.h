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

// Library windows of the longest length start every 0.5 s unless a command
// says otherwise; shorter windows every quarter of their length when that is
// less (4 and 2 s windows every 0.5 s, 1 s every 0.25 s, 0.5 s every 0.125 s).
constexpr double kDefaultLibraryStrideS = 0.5;

// Stride in frames at the model's fps of library windows `frames` long
// (at least 1).
int ClassStrideFrames(const WindowSpec& spec, int frames, double stride_s);

// All windows of the take, of every length of spec.ClassFrames() it holds,
// from the take on the canonical body (`mapping`, made for its skeleton). A
// take shorter than the shortest window gives an encoding with no windows.
Result<TakeEncoding> EncodeTake(const KeyframeModel& model,
                                const Motion& motion,
                                const SkeletonMapping& mapping,
                                double stride_s);
// The same from a take already prepared at the model's rate.
Result<TakeEncoding> EncodePrepared(const KeyframeModel& model,
                                    const PreparedTake& take, double stride_s);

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
  // other_skeleton: takes whose skeleton cannot be mapped (not encodable).
  int already_encoded = 0, encoded = 0, too_short = 0, other_skeleton = 0;
  std::int64_t windows = 0, frames = 0;
  double seconds = 0;
  std::vector<std::string> problems;
  std::vector<std::string> notes;        // e.g. the default model registered
  std::vector<std::string> index_notes;  // search indexes built or grown
};

// Encodes every take the model has not encoded yet, one transaction per
// take, so an interrupted run resumes where it stopped.
Result<ReindexReport> Reindex(Library* library, const ReindexOptions& options);

}  // namespace mocapdb
