// libFuzzer target for the FBX adapter in-process (Assimp 5.2 is not
// instrumented: crashes inside it are found, coverage is mocapdb's only).
// Any bytes must give clips or an error, never a crash or sanitizer report.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/io/fbx_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data,
                                      std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  mocapdb::Result<mocapdb::MotionFile> f = mocapdb::ParseFbx(bytes, "fuzz.fbx");
  if (f.ok() && f->clips.empty()) __builtin_trap();  // clips or an error
  return 0;
}
