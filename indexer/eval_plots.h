// PNG figures of an evaluation (cairo), after thesis figures 4.4 and 4.10.
#pragma once

#include <string>
#include <vector>

#include "engine/base/status.h"
#include "indexer/evaluate.h"

namespace mocapdb {

// Writes into dir (created if needed):
//  - speed_histograms.png: extremity-joint speed histograms on a log scale,
//    ground truth against the model and uniform subsampling (regular
//    spacing of the true poses), with KL in the legend; model_name should
//    say the model's variant and spacing;
//  - keyframe_speeds.png: hand and heel speed over one evaluated window,
//    truth and reconstruction, with the model's key-frame times marked.
// Returns the files written.
Result<std::vector<std::string>> WriteEvalPlots(const EvalReport& report,
                                                const std::string& model_name,
                                                const std::string& dir);

}  // namespace mocapdb
