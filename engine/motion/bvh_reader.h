// BVH reader. Accepts the format as written by real exporters (any channel
// layout per joint, per-joint Euler orders, translation channels on any joint,
// tabs/CRLF/CR/BOM, values wrapped across lines) and reports malformed input
// as "file:line:column: reason" without asserting or over-allocating.
//
// Policies:
//  - One ROOT per file. A second ROOT hierarchy is an error (it usually means
//    props or a second performer, which a single Motion cannot hold).
//  - Frames count: the data must hold exactly Frames x channels values
//    (kStrict, the default). With kTrustData, any whole number of frames is
//    accepted and a warning records the mismatch; a partial trailing frame is
//    an error under both policies.
//  - A take needs at least one frame: `Frames: 0` (or data holding none) is
//    refused unless allow_no_frames (a hierarchy alone: the library's stored
//    skeletons, inspect of a rest-pose file).
//  - Values past engine/motion/value_bounds.h are refused: |angle| > 1e5
//    degrees, |position or OFFSET| > 1e7 units, and non-finite ones.
//  - Keywords are matched case-insensitively; joint names are kept verbatim
//    (the rest of the ROOT/JOINT line, so spaces, ':' and '.' are allowed).
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

struct BvhReadOptions {
  enum class FrameCountPolicy { kStrict, kTrustData };
  FrameCountPolicy frame_count_policy = FrameCountPolicy::kStrict;
  // Accept a hierarchy with no frames (a Motion of num_frames 0).
  bool allow_no_frames = false;
};

// Bounds on what a BVH file may declare; larger values are rejected before
// anything is allocated for them.
constexpr int kBvhMaxJoints = 4096;
constexpr int kBvhMaxDepth = 512;
constexpr long long kBvhMaxFrames = 100'000'000;
constexpr double kBvhMaxFps = 100'000.0;
constexpr std::size_t kBvhMaxFileBytes = std::size_t{4} << 30;

// Parses BVH text. source_name prefixes every error message (usually the
// path). Non-fatal oddities are appended to *warnings when it is non-null.
Result<Motion> ParseBvh(std::string_view text, std::string_view source_name,
                        const BvhReadOptions& options = {},
                        std::vector<std::string>* warnings = nullptr);

// Reads and parses a file; I/O failures are kIoError, bad content kParseError.
Result<Motion> ReadBvhFile(const std::string& path,
                           const BvhReadOptions& options = {},
                           std::vector<std::string>* warnings = nullptr);

// Reads a whole file into memory (bounded by kBvhMaxFileBytes).
Result<std::string> ReadFileToString(const std::string& path);

}  // namespace mocapdb
