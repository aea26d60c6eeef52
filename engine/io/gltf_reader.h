// glTF 2.0 (.gltf with embedded or external buffers, .glb) through
// tinygltf 2.7: the only file that includes tinygltf is gltf_reader.cc.
// In-process: untrusted files go through ReadMotionFile, which isolates it.
#pragma once

#include <string>
#include <string_view>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"

namespace mocapdb {

// Every animation with keys as a clip on the skeleton (the skins' joints and
// the nodes above them); metres, Y up. `base_dir` is where external buffers
// are read from: empty, only embedded (data: URI, GLB) buffers are allowed.
// Images are never decoded, external images never read.
Result<MotionFile> ParseGltf(std::string_view bytes, std::string_view source,
                             const std::string& base_dir);

}  // namespace mocapdb
