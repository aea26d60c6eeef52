// The JSON of an exact front's rounds (query/server/front.cc) with its
// shards (the POST /v1/shard/... routes of query/server/server.cc): the
// pipeline's intermediate values, numbers written so that they read back
// bit for bit (nlohmann writes the shortest text that parses back to the
// same double, and a float widened to a double narrows back exactly).
#pragma once

#include <nlohmann/json.hpp>

#include "engine/base/status.h"
#include "query/search_query.h"

namespace mocapdb::server {

nlohmann::json CandidateJson(const QueryCandidate& c);
Result<QueryCandidate> CandidateFromJson(const nlohmann::json& j);
nlohmann::json CandidatesJson(const std::vector<QueryCandidate>& cs);
Result<std::vector<QueryCandidate>> CandidatesFromJson(const nlohmann::json& j);

nlohmann::json PlanJson(const RefinePlan& plan);
Result<RefinePlan> PlanFromJson(const nlohmann::json& j);

// Round 1's answer; `takes` adds nothing here (the listing of hits comes
// with round 2's).
nlohmann::json NeighboursJson(const ShardNeighbours& n);
Result<ShardNeighbours> NeighboursFromJson(const nlohmann::json& j);

// A take's listing as Suppress reads it (session, name, fps, frames).
nlohmann::json TakeListingJson(const TakeInfo& t);
Result<TakeInfo> TakeListingFromJson(const nlohmann::json& j);

}  // namespace mocapdb::server
