// A shard of a library's search: the takes whose content hash falls in one
// of N hash ranges (`serve --shard i/N`). Every take is on exactly one
// shard, on any backend and in any process, because the shard is a pure
// function of the take's content hash (stable across re-ingest and copy).
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>

#include "engine/base/status.h"
#include "engine/store/library.h"

namespace mocapdb {

struct ShardSpec {
  int index = 0;  // 0 .. count-1
  int count = 1;
  bool whole() const { return count == 1; }
  std::string Name() const;  // "i/N"
};

// "i/N" with 0 <= i < N <= kMaxShards.
constexpr int kMaxShards = 1024;
Result<ShardSpec> ParseShardSpec(const std::string& text);

// FNV-1a (64 bit) of the content hash's text, then modulo `count`.
int ShardOfHash(const std::string& content_hash, int count);
bool InShard(const TakeInfo& take, const ShardSpec& shard);

// Keeps only the windows whose take `keep` accepts, in their order.
template <typename Keep>
void KeepWindows(ModelWindows* w, Keep&& keep) {
  const std::size_t kf = static_cast<std::size_t>(w->keyframes);
  const std::size_t lat = kf * static_cast<std::size_t>(w->channels);
  const bool codes = !w->codes.empty();
  const std::size_t from = w->vectors_from;  // window i's vectors at i - from
  std::size_t out = 0, out_from = 0;
  for (std::size_t i = 0; i < w->size(); ++i) {
    if (!keep(w->take_ids[i])) continue;
    if (i < from) ++out_from;
    if (out != i) {
      w->window_ids[out] = w->window_ids[i];
      w->take_ids[out] = w->take_ids[i];
      w->start_frames[out] = w->start_frames[i];
    }
    if (i >= from && out - out_from != i - from) {
      const std::size_t src = i - from, dst = out - out_from;
      std::copy_n(w->latents.begin() + src * lat, lat,
                  w->latents.begin() + dst * lat);
      if (codes) {
        std::copy_n(w->codes.begin() + src * kf, kf,
                    w->codes.begin() + dst * kf);
      }
    }
    ++out;
  }
  w->vectors_from = out_from;
  w->window_ids.resize(out);
  w->take_ids.resize(out);
  w->start_frames.resize(out);
  w->latents.resize((out - out_from) * lat);
  if (codes) w->codes.resize((out - out_from) * kf);
  w->window_ids.shrink_to_fit();
  w->take_ids.shrink_to_fit();
  w->start_frames.shrink_to_fit();
  w->latents.shrink_to_fit();
  w->codes.shrink_to_fit();
}

}  // namespace mocapdb
