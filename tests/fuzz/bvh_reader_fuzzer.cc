// libFuzzer target for the BVH reader: any bytes must give a Motion or a
// ParseError, never a crash, leak, hang or sanitizer report. Parsed motions
// are also written back and re-read, which must succeed.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data,
                                      std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  for (auto policy : {mocapdb::BvhReadOptions::FrameCountPolicy::kStrict,
                      mocapdb::BvhReadOptions::FrameCountPolicy::kTrustData}) {
    // Also as the library reads its stored skeletons (a hierarchy alone).
    for (bool hierarchy_only : {false, true}) {
      mocapdb::BvhReadOptions options;
      options.frame_count_policy = policy;
      options.allow_no_frames = hierarchy_only;
      std::vector<std::string> warnings;
      mocapdb::Result<mocapdb::Motion> m =
          mocapdb::ParseBvh(text, "fuzz.bvh", options, &warnings);
      if (m.ok() && m->num_frames == 0 && !hierarchy_only) __builtin_trap();
      if (m.ok() && m->num_frames < 10000) {
        mocapdb::BvhReadOptions reread;
        reread.allow_no_frames = hierarchy_only;
        const auto again =
            mocapdb::ParseBvh(mocapdb::WriteBvh(*m), "rewritten", reread);
        if (!again.ok()) __builtin_trap();
      }
    }
  }
  return 0;
}
