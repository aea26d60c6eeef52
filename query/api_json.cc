#include "query/api_json.h"

#include <cmath>

namespace mocapdb {

using nlohmann::json;

json LabelsJson(const std::vector<Label>& labels) {
  json j = json::object();
  for (const Label& l : labels) {
    if (!j.contains(l.key)) j[l.key] = json::array();
    j[l.key].push_back(l.value);
  }
  return j;
}

json QueryResultJson(const QueryResult& r) {
  json hits = json::array();
  for (const QueryHit& h : r.hits) {
    json j = {{"rank", h.rank},
              {"session", h.session},
              {"take", h.take},
              {"take_id", h.take_id},
              {"start_s", h.start_s},
              {"end_s", h.end_s},
              {"start_frame", h.start_frame},
              {"end_frame", h.end_frame},
              {"match", h.match},
              {"match_by", h.match_by},
              {"distance", h.distance},
              {"score", h.score},
              {"space", h.space}};
    if (h.motion_distance >= 0) j["motion_distance"] = h.motion_distance;
    if (h.frame_distance >= 0) j["frame_distance"] = h.frame_distance;
    if (!h.exported.empty()) j["exported"] = h.exported;
    hits.push_back(j);
  }
  json far = nullptr, far_threshold = nullptr;
  if (r.far) {
    far = r.far->far;
    far_threshold = {{"value", r.far->threshold},
                     {"percentile", r.far->percentile},
                     {"samples", r.far->samples},
                     {"calibration", r.far->calibration}};
  }
  return {{"hits", hits},
          {"far", far},
          {"far_threshold", far_threshold},
          {"clip_seconds", r.clip_seconds},
          {"window_s", r.window_seconds},
          {"query_windows", r.query_windows},
          {"candidates", r.candidates},
          {"placed", r.placed},
          {"notes", r.notes},
          {"timings_ms",
           {{"load", r.timings.load_ms},
            {"encode", r.timings.encode_ms},
            {"search", r.timings.search_ms},
            {"vote", r.timings.vote_ms},
            {"align", r.timings.align_ms},
            {"refine", r.timings.refine_ms},
            {"far", r.timings.far_ms},
            {"total", r.timings.total_ms}}},
          {"far_calibrated", r.timings.far_calibrated}};
}

json TakeSummaryJson(const TakeSummary& s) {
  json keys = json::array();
  for (const TakeKeyframe& k : s.keyframes) {
    keys.push_back({{"time_s", k.time_s},
                    {"frame", k.frame},
                    {"source_frame", k.source_frame},
                    {"code", k.code},
                    {"windows", k.windows},
                    {"pose_window", k.pose_window}});
  }
  return {{"take",
           {{"id", s.take.id},
            {"session", s.take.session},
            {"name", s.take.name},
            {"duration_s", s.take.duration_s()},
            {"fps", s.take.fps},
            {"frames", s.take.num_frames},
            {"labels", LabelsJson(s.take.labels)}}},
          {"model",
           {{"id", s.model.id},
            {"name", s.model.name},
            {"variant", s.model.variant},
            {"spacing", s.model.spacing},
            {"fps", s.fps},
            {"window_frames", s.window_frames},
            {"keyframes_per_window", s.window_keyframes},
            {"keyframes_per_s", s.model_keyframes_per_s}}},
          {"windows", s.window_starts.size()},
          {"window_starts", s.window_starts},
          {"stride_frames", s.stride_frames},
          {"keyframes", keys},
          {"keyframes_per_s", s.keyframes_per_s},
          {"mpjpe", s.mpjpe},
          {"skeleton", s.on_canonical_body ? "canonical" : "take"}};
}

json TakeJson(const TakeInfo& t) {
  return {{"id", t.id},
          {"session", t.session},
          {"session_id", t.session_id},
          {"name", t.name},
          {"duration_s", t.duration_s()},
          {"fps", t.fps},
          {"frames", t.num_frames},
          {"skeleton_id", t.skeleton_id},
          {"convention", t.convention},
          {"mapping_confidence", t.mapping_confidence},
          {"encodable", t.encodable},
          {"mapping_problem", t.mapping_problem},
          {"labels", LabelsJson(t.labels)},
          {"encoded_by", t.encoded_by}};
}

json PlayerSkeletonJson(const PlayerSkeleton& s) {
  json bones = json::array();
  for (const StickBone& b : s.bones)
    bones.push_back({b.from, b.to, static_cast<int>(b.side)});
  return {{"names", s.names}, {"bones", bones}, {"reference", s.reference}};
}

json PlayerPositionsJson(const PlayerMotion& m) {
  json a = json::array();
  for (float v : m.xyz) a.push_back(std::round(v * 100.0) / 100.0);
  return a;
}

json PlayerMotionJson(std::int64_t take_id, const PlayerSkeleton& skeleton,
                      const PlayerMotion& motion, int start_frame) {
  return {{"take_id", take_id},
          {"fps", motion.fps},
          {"start_frame", start_frame},
          {"frames", motion.num_frames},
          {"points", motion.points},
          {"skeleton", PlayerSkeletonJson(skeleton)},
          {"positions", PlayerPositionsJson(motion)}};
}

json KeyframesPlayerJson(const TakeSummary& s) {
  json j = TakeSummaryJson(s);
  const PlayerMotion keys = MakePlayerMotion(s.key_poses, s.up);
  const PlayerMotion recon = MakePlayerMotion(s.reconstruction, s.up);
  j["player"] = {
      {"skeleton", PlayerSkeletonJson(MakePlayerSkeleton(s.truth.skeleton))},
      {"points", keys.points},
      {"key_poses", PlayerPositionsJson(keys)},
      {"reconstruction",
       {{"fps", s.fps},
        {"frames", recon.num_frames},
        {"positions", PlayerPositionsJson(recon)}}}};
  return j;
}

}  // namespace mocapdb
