#include "engine/store/motion_blob.h"

#include <xxhash.h>

#include <cstring>

namespace mocapdb {
namespace {

constexpr std::size_t kHeaderBytes = 4 + 4 * 4;

bool IsTranslated(const Skeleton& s, int j) {
  return j == 0 || s.joints[j].num_position_channels() > 0;
}

int CountTranslated(const Skeleton& s) {
  int n = 0;
  for (int j = 0; j < s.num_joints(); ++j) n += IsTranslated(s, j) ? 1 : 0;
  return n;
}

template <typename T>
void Put(std::string* out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}

template <typename T>
T Get(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

}  // namespace

std::string EncodeMotionBlob(const Motion& m) {
  const int nj = m.num_joints();
  std::vector<int> translated;
  std::vector<std::uint8_t> animated;
  for (int j = 0; j < nj; ++j) {
    if (!IsTranslated(m.skeleton, j)) continue;
    translated.push_back(j);
    bool moves = false;
    for (int f = 1; f < m.num_frames && !moves; ++f) {
      moves = m.translation(f, j).cast<float>() !=
              m.translation(0, j).cast<float>();
    }
    animated.push_back(moves ? 1 : 0);
  }
  int na = 0;
  for (std::uint8_t a : animated) na += a;
  const std::size_t floats_per_frame = 4 * nj + 3 * na;
  std::string out;
  out.reserve(kHeaderBytes + translated.size() * 13 +
              m.num_frames * floats_per_frame * 4 + 8);
  out.append(kMotionBlobMagic, 4);
  Put<std::uint32_t>(&out, kMotionBlobVersion);
  Put<std::uint32_t>(&out, static_cast<std::uint32_t>(m.num_frames));
  Put<std::uint32_t>(&out, static_cast<std::uint32_t>(nj));
  Put<std::uint32_t>(&out, static_cast<std::uint32_t>(translated.size()));
  out.append(reinterpret_cast<const char*>(animated.data()), animated.size());
  for (std::size_t k = 0; k < translated.size(); ++k) {
    if (animated[k]) continue;
    const Eigen::Vector3d t = m.num_frames > 0
                                  ? m.translation(0, translated[k])
                                  : m.skeleton.joints[translated[k]].offset;
    for (int c = 0; c < 3; ++c) Put<float>(&out, static_cast<float>(t[c]));
  }
  std::vector<float> frame(floats_per_frame);
  for (int f = 0; f < m.num_frames; ++f) {
    float* p = frame.data();
    for (int j = 0; j < nj; ++j) {
      const Eigen::Quaterniond& q = m.rotation(f, j);
      *p++ = static_cast<float>(q.w());
      *p++ = static_cast<float>(q.x());
      *p++ = static_cast<float>(q.y());
      *p++ = static_cast<float>(q.z());
    }
    for (std::size_t k = 0; k < translated.size(); ++k) {
      if (!animated[k]) continue;
      const Eigen::Vector3d& t = m.translation(f, translated[k]);
      for (int c = 0; c < 3; ++c) *p++ = static_cast<float>(t[c]);
    }
    out.append(reinterpret_cast<const char*>(frame.data()),
               frame.size() * sizeof(float));
  }
  Put<std::uint64_t>(&out, XXH64(out.data(), out.size(), 0));
  return out;
}

Result<Motion> DecodeMotionBlob(std::string_view blob, const Skeleton& skeleton,
                                double fps) {
  auto corrupt = [](const std::string& why) {
    return Status(StatusCode::kCorrupt, "stored motion is corrupt: " + why);
  };
  if (blob.size() < kHeaderBytes + 8) return corrupt("too short");
  if (std::memcmp(blob.data(), kMotionBlobMagic, 4) != 0)
    return corrupt("bad magic");
  const auto version = Get<std::uint32_t>(blob.data() + 4);
  if (version != kMotionBlobVersion) {
    return corrupt("format version " + std::to_string(version) +
                   " (this build reads " + std::to_string(kMotionBlobVersion) +
                   ")");
  }
  const std::uint64_t stored =
      Get<std::uint64_t>(blob.data() + blob.size() - 8);
  if (XXH64(blob.data(), blob.size() - 8, 0) != stored)
    return corrupt("checksum mismatch");
  const auto frames = Get<std::uint32_t>(blob.data() + 8);
  const auto nj = Get<std::uint32_t>(blob.data() + 12);
  const auto nt = Get<std::uint32_t>(blob.data() + 16);
  if (static_cast<int>(nj) != skeleton.num_joints() ||
      static_cast<int>(nt) != CountTranslated(skeleton)) {
    return corrupt("joint counts do not match its skeleton");
  }
  const std::size_t body = blob.size() - kHeaderBytes - 8;
  if (body < nt) return corrupt("truncated");
  const auto* flags =
      reinterpret_cast<const std::uint8_t*>(blob.data() + kHeaderBytes);
  std::size_t na = 0;
  for (std::uint32_t k = 0; k < nt; ++k) {
    if (flags[k] > 1) return corrupt("bad translation flag");
    na += flags[k];
  }
  const std::size_t constants_bytes = (nt - na) * 3 * 4;
  const std::size_t floats_per_frame = 4 * std::size_t{nj} + 3 * na;
  // Sizes are checked against the blob before anything is allocated.
  if (body != nt + constants_bytes + frames * floats_per_frame * 4)
    return corrupt("size does not match its frame count");
  Motion m;
  m.skeleton = skeleton;
  m.fps = fps;
  m.Resize(static_cast<int>(frames));
  std::vector<int> translated;
  for (int j = 0; j < static_cast<int>(nj); ++j) {
    if (IsTranslated(skeleton, j)) translated.push_back(j);
  }
  const char* p = blob.data() + kHeaderBytes + nt;
  for (std::uint32_t k = 0; k < nt; ++k) {
    if (flags[k]) continue;
    const Eigen::Vector3d t(Get<float>(p), Get<float>(p + 4),
                            Get<float>(p + 8));
    p += 12;
    for (std::uint32_t f = 0; f < frames; ++f)
      m.translation(f, translated[k]) = t;
  }
  std::vector<float> frame(floats_per_frame);
  for (std::uint32_t f = 0; f < frames; ++f) {
    std::memcpy(frame.data(), p, floats_per_frame * 4);
    p += floats_per_frame * 4;
    const float* v = frame.data();
    for (std::uint32_t j = 0; j < nj; ++j, v += 4) {
      m.rotation(f, j) =
          Eigen::Quaterniond(v[0], v[1], v[2], v[3]).normalized();
    }
    for (std::uint32_t k = 0; k < nt; ++k) {
      if (!flags[k]) continue;
      m.translation(f, translated[k]) = Eigen::Vector3d(v[0], v[1], v[2]);
      v += 3;
    }
  }
  return m;
}

}  // namespace mocapdb
