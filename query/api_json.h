// JSON shapes shared by the CLI's --json output, the HTTP API of
// `mocapdb serve` and the offline page of `browse --html`, so that one
// object has one shape wherever it is printed.
#pragma once

#include <nlohmann/json.hpp>
#include <vector>

#include "engine/store/library.h"
#include "query/browse.h"
#include "query/player.h"
#include "query/search_query.h"

namespace mocapdb {

// Labels as {"key": ["value", ...]}.
nlohmann::json LabelsJson(const std::vector<Label>& labels);

// `mocapdb query --json` and POST /v1/query: hits (each with its `match`,
// what ranked it, and `match_by`), far (true/false; null when unknown),
// far_threshold ({value, percentile, samples, calibration} or null),
// clip_seconds, window_s, query_windows, candidates, notes and timings_ms
// (load, encode, search, vote, align, refine, total).
nlohmann::json QueryResultJson(const QueryResult& result);

// `mocapdb browse --take --json` and GET /v1/takes/{id}/keyframes: take,
// model, windows, window_starts, stride_frames, keyframes, keyframes_per_s,
// mpjpe.
nlohmann::json TakeSummaryJson(const TakeSummary& summary);

// One take in the API's listings: id, session, session_id, name,
// duration_s, fps, frames, skeleton_id, convention, mapping_confidence,
// encodable, mapping_problem, labels, encoded_by.
nlohmann::json TakeJson(const TakeInfo& take);

// A player's skeleton: {"names", "bones": [[from, to, side]], "reference"}
// (side 0 centre, 1 left, 2 right).
nlohmann::json PlayerSkeletonJson(const PlayerSkeleton& skeleton);

// Positions as one flat array [frame][point][xyz], rounded to 0.01 units.
nlohmann::json PlayerPositionsJson(const PlayerMotion& motion);

// GET /v1/takes/{id}/motion: {"take_id", "fps", "start_frame", "frames",
// "points", "skeleton", "positions"}; start_frame is at the output fps.
nlohmann::json PlayerMotionJson(std::int64_t take_id,
                                const PlayerSkeleton& skeleton,
                                const PlayerMotion& motion, int start_frame);

// The key-frame summary for the UI: TakeSummaryJson plus "player":
// {"skeleton", "key_poses" (one frame per key-frame), "reconstruction"
// ({"fps", "frames", "positions"})}, all Y-up on the take's skeleton.
nlohmann::json KeyframesPlayerJson(const TakeSummary& summary);

}  // namespace mocapdb
