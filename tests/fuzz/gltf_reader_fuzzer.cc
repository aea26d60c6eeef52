// libFuzzer target for the glTF adapter in-process, tinygltf included (it is
// compiled here, so instrumented). No base folder: external files refused.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/io/gltf_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data,
                                      std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  mocapdb::Result<mocapdb::MotionFile> f =
      mocapdb::ParseGltf(bytes, "fuzz.glb", "");
  if (f.ok() && f->clips.empty()) __builtin_trap();  // clips or an error
  return 0;
}
