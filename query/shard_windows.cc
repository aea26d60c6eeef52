#include "query/shard_windows.h"

#include <charconv>

namespace mocapdb {

std::string ShardSpec::Name() const {
  return std::to_string(index) + "/" + std::to_string(count);
}

Result<ShardSpec> ParseShardSpec(const std::string& text) {
  const auto bad = [&text] {
    return InvalidArgument("--shard " + text +
                           ": give i/N, the shard's number i from 0 to N-1 "
                           "of N shards (N at most " +
                           std::to_string(kMaxShards) + "), e.g. 0/4");
  };
  const std::size_t slash = text.find('/');
  if (slash == std::string::npos) return bad();
  ShardSpec s;
  const char* b = text.data();
  const char* e = b + text.size();
  auto r1 = std::from_chars(b, b + slash, s.index);
  auto r2 = std::from_chars(b + slash + 1, e, s.count);
  if (r1.ec != std::errc() || r1.ptr != b + slash || r2.ec != std::errc() ||
      r2.ptr != e || slash == 0 || s.count < 1 || s.count > kMaxShards ||
      s.index < 0 || s.index >= s.count) {
    return bad();
  }
  return s;
}

int ShardOfHash(const std::string& content_hash, int count) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : content_hash) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return static_cast<int>(h % static_cast<std::uint64_t>(count));
}

bool InShard(const TakeInfo& take, const ShardSpec& shard) {
  return shard.whole() ||
         ShardOfHash(take.content_hash, shard.count) == shard.index;
}

}  // namespace mocapdb
