// FBX (binary and ASCII, 7.1 and later) through Assimp 5.2: the only file
// that includes Assimp is fbx_reader.cc. In-process: callers that take
// untrusted files go through ReadMotionFile, which isolates this parser.
#pragma once

#include <optional>
#include <string_view>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"

namespace mocapdb {

// The version an FBX file states in its header (7400 for 7.4), read by
// mocapdb itself: binary files carry it after the magic, ASCII files in
// "FBXVersion:" (or the "; FBX 7.4.0 project file" comment).
struct FbxHeader {
  int version = 0;
  bool binary = false;
};
std::optional<FbxHeader> ReadFbxHeader(std::string_view bytes);

// The oldest FBX mocapdb reads (Assimp's FBX reader starts at FBX 2011).
constexpr int kMinFbxVersion = 7100;

// Every animation stack with keys as a clip, sampled at the file's frame
// rate; units and axes as GlobalSettings states them.
Result<MotionFile> ParseFbx(std::string_view bytes, std::string_view source);

}  // namespace mocapdb
