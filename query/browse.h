// `mocapdb browse`: what the library holds, and a take's key-frame summary:
// one timeline merged from the take's overlapping windows, the key poses on
// the take's skeleton, their reconstruction, and exports of all three.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"
#include "engine/motion/skeleton_map.h"
#include "engine/plot/canvas.h"
#include "engine/store/library.h"

namespace mocapdb {

struct SessionListing {
  SessionInfo session;
  std::vector<TakeInfo> takes;
};

struct LibraryListing {
  std::vector<SessionListing> sessions;
  std::vector<ModelRecord> models;  // to name the models in encoded_by
};

// Sessions with their takes (only `session` when it is not empty; an unknown
// session is kNotFound).
Result<LibraryListing> BrowseLibrary(const Library& library,
                                     const std::string& session);

// One key-frame of the take-level timeline.
struct TakeKeyframe {
  double time_s = 0;     // seconds from the take's first frame
  int frame = 0;         // at the model's fps
  int source_frame = 0;  // nearest frame at the take's own fps
  int code = -1;         // codebook index of the pose shown; -1 for AE models
  // The windows (indices into TakeSummary::window_starts) that placed a
  // key-frame here; pose_window is the one whose pose is shown: the window in
  // which this key-frame sits most centrally (most context on both sides).
  std::vector<int> windows;
  int pose_window = 0;
  int pose_keyframe = 0;  // its key-frame index within that window
};

struct TakeSummary {
  TakeInfo take;
  ModelRecord model;
  double fps = 0;  // the model's frame rate; frames below are at this rate
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();  // the model's up axis
  int window_frames = 0, window_keyframes = 0, stride_frames = 0;
  std::vector<int> window_starts;
  // The windows' key-frames merged into one timeline: peaks of their density
  // over the take, at least 0.6 nominal spacings apart; each window
  // key-frame joins the nearest peak, and the key-frame sits at the frame of
  // the pose shown. The take's first and last frames are always key-frames.
  std::vector<TakeKeyframe> keyframes;
  double keyframes_per_s = 0;  // achieved: key-frames / take duration
  double model_keyframes_per_s = 0;
  // Mean per-joint position error of `reconstruction` against `truth`, in
  // the data's units, over every frame and joint.
  double mpjpe = 0;
  Motion truth;  // the take at the model's fps
  // One frame per key-frame: the take's own pose at the key-frame's frame
  // (the model chooses the frames; the take gives the poses).
  Motion key_poses;
  Motion reconstruction;  // InterpolateKeyPoses of key_poses at their frames
  // True after MoveSummaryToCanonicalBody: the three motions above are on
  // the canonical body, not the take's skeleton.
  bool on_canonical_body = false;
  std::vector<int> key_frames() const;
};

// The key-frame summary of a take (id, session/name or name) under a model
// (default: the active model). A take the model has not encoded is
// kNotFound with a message saying how to encode it.
Result<TakeSummary> SummarizeTake(const Library& library,
                                  const std::string& take_ref,
                                  std::optional<std::int64_t> model_id);

// The merge, key poses, reconstruction and MPJPE from one length of the
// take's windows (their start frames and key-frame times). s->take, truth,
// fps and window_frames must be set. Torch-free.
Status AssembleTakeSummary(const WindowClassEncoding& enc, TakeSummary* s);

// Key poses, reconstruction and MPJPE from s->truth at s->keyframes' frames
// (the last stage of AssembleTakeSummary).
Status PoseKeyframes(TakeSummary* s);

// The summary on the canonical body (`--canonical`): truth, key poses and
// reconstruction retargeted by `mapping` (made for the take's skeleton),
// MPJPE in canonical cm; times, frames and codes unchanged.
Status MoveSummaryToCanonicalBody(const SkeletonMapping& mapping,
                                  TakeSummary* s);

// ---- exports ---------------------------------------------------------------
// Key-frame export: OUT.bvh holds the key poses, one BVH frame per key-frame
// on the take's skeleton (its Frame Time is the model's frame time, but the
// frames are not evenly spaced); the sidecar OUT.keyframes.json ("stem" +
// ".keyframes.json" next to it) gives each pose's time in seconds and frames.
// Animation tools key the poses at those frames; SLERP of local rotations
// and lerp of translations between them (InterpolateKeyPoses) gives the
// same motion as --reconstruction-bvh.
Status WriteKeyframeExport(const TakeSummary& summary,
                           const std::string& bvh_path);
std::string KeyframeSidecarPath(const std::string& bvh_path);

struct KeyframeExport {
  Motion key_poses;
  std::vector<int> frames;  // at fps
  std::vector<double> times_s;
  double fps = 0;
  int num_frames = 0;  // of the whole take at fps
};
// Reads an export back (both files), validating the sidecar against the BVH.
Result<KeyframeExport> ReadKeyframeExport(const std::string& bvh_path);

// Creates the folder an output file goes in (an error names it), and
// writes a text file there.
Status PrepareOutputPath(const std::string& path);
Status WriteTextFile(const std::string& path, const std::string& text);

Status WriteReconstructionBvh(const TakeSummary& summary,
                              const std::string& path);

// The same two exports as glTF 2.0 binary (.glb; metres, Y up): the key
// poses keyed at their real times (frame / fps s, uneven; an importer's
// LINEAR interpolation between them is the reconstruction), and the
// reconstruction at every frame. Units and up axis come from `mapping` (the
// take's, as Library::TakeMapping gives it; null: guessed from the motion),
// or are the canonical body's after MoveSummaryToCanonicalBody.
Status WriteKeyframeGlb(const TakeSummary& summary,
                        const SkeletonMapping* mapping,
                        const std::string& path);
Status WriteReconstructionGlb(const TakeSummary& summary,
                              const SkeletonMapping* mapping,
                              const std::string& path);

// The contact sheet: key poses as stick figures in rows (same camera and
// scale, ground line, time and code under each), then the hands' and feet's
// speeds over the take with the key-frame times marked. Width is fixed
// (kContactSheetWidth); height grows with the number of rows.
constexpr int kContactSheetWidth = 1600;
constexpr int kContactSheetMaxPoses = 96;  // beyond: evenly chosen, said so
Status WriteContactSheet(const TakeSummary& summary, const std::string& path);

// The speed plot's legend on the sheet: which joints it plots (-1: none
// found), labelled by body part with the joint's own name, and where each
// entry goes, in rows right of the plot's title (rows after the first
// push the plot down by row_height each). Measured with the canvas' font,
// so long names (mixamorig:LeftHand) wrap instead of overlapping.
struct ContactSheetLegendLayout {
  std::vector<int> joints;          // left hand, right hand, left, right foot
  std::vector<std::string> labels;  // of the entries drawn, "key-frame" last
  std::vector<LegendBox> boxes;     // baselines from 0 (the first row)
  int rows = 0;
  static constexpr double kRowHeight = 20, kLabelSize = 13;
};
ContactSheetLegendLayout LayoutContactSheetLegend(const Skeleton& skeleton);

// A self-contained HTML page (no network): the key poses and a playback of
// the reconstruction next to the original, drawn on a canvas.
Status WriteHtmlPage(const TakeSummary& summary, const std::string& path);

}  // namespace mocapdb
