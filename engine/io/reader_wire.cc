// The child reader's answer on the wire (see isolated_reader.h). Little-
// endian on the one machine that writes and reads it; doubles bit-exact, so
// an isolated read equals an in-process one.
#include <cmath>
#include <cstdint>
#include <cstring>

#include "engine/io/isolated_reader.h"
#include "engine/motion/bvh_reader.h"

namespace mocapdb {
namespace {

constexpr std::string_view kWireMagic = "MDBREAD1";
constexpr std::uint32_t kWireVersion = 1;
constexpr std::uint32_t kWireEnd = 0x21444e45;  // "END!"
constexpr std::size_t kMaxWireString = 1 << 20;
constexpr std::uint32_t kMaxWireNotes = 100000;
constexpr std::uint32_t kMaxWireClips = 100000;
// The arrays go as raw memory: 4 and 3 doubles, no padding.
static_assert(sizeof(Eigen::Quaterniond) == 4 * sizeof(double));
static_assert(sizeof(Eigen::Vector3d) == 3 * sizeof(double));
constexpr std::string_view kRequestMagic = "MDBRQST1";
constexpr std::uint32_t kRequestVersion = 1;
constexpr std::size_t kMaxRequestString = 1 << 16;

class Writer {
 public:
  template <typename T>
  void Pod(T v) {
    out_.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  void Str(std::string_view s) {
    const std::size_t n = std::min(s.size(), kMaxWireString);
    Pod<std::uint32_t>(static_cast<std::uint32_t>(n));
    out_.append(s.data(), n);
  }
  void Strs(const std::vector<std::string>& v) {
    const auto n = static_cast<std::uint32_t>(
        std::min<std::size_t>(v.size(), kMaxWireNotes));
    Pod(n);
    for (std::uint32_t i = 0; i < n; ++i) Str(v[i]);
  }
  void Vec(const Eigen::Vector3d& v) {
    for (int i = 0; i < 3; ++i) Pod(v[i]);
  }
  void Bytes(const void* data, std::size_t n) {
    out_.append(static_cast<const char*>(data), n);
  }
  std::string& out() { return out_; }

 private:
  std::string out_;
};

// Reads with every size checked against what is left; the first failure
// sticks and names what was being read.
class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  template <typename T>
  bool Pod(T* v, const char* what) {
    if (!error_.empty()) return false;
    if (in_.size() < sizeof(T))
      return Fail(std::string("truncated at ") + what);
    std::memcpy(v, in_.data(), sizeof(T));
    in_.remove_prefix(sizeof(T));
    return true;
  }
  bool Str(std::string* s, const char* what) {
    std::uint32_t n = 0;
    if (!Pod(&n, what)) return false;
    if (n > kMaxWireString || n > in_.size())
      return Fail(std::string("string too long at ") + what);
    s->assign(in_.data(), n);
    in_.remove_prefix(n);
    return true;
  }
  bool Strs(std::vector<std::string>* v, const char* what) {
    std::uint32_t n = 0;
    if (!Pod(&n, what)) return false;
    if (n > kMaxWireNotes || n > in_.size() / 4)
      return Fail(std::string("too many entries at ") + what);
    v->resize(n);
    for (std::string& s : *v)
      if (!Str(&s, what)) return false;
    return true;
  }
  bool Vec(Eigen::Vector3d* v, const char* what) {
    for (int i = 0; i < 3; ++i)
      if (!Pod(&(*v)[i], what)) return false;
    if (!v->allFinite())
      return Fail(std::string("non-finite value at ") + what);
    return true;
  }
  // n raw bytes into `to` (bulk arrays; the caller checks the values).
  bool Bytes(void* to, std::size_t n, const char* what) {
    if (!error_.empty()) return false;
    if (in_.size() < n) return Fail(std::string("truncated at ") + what);
    std::memcpy(to, in_.data(), n);
    in_.remove_prefix(n);
    return true;
  }
  bool Fail(std::string why) {
    if (error_.empty()) error_ = std::move(why);
    return false;
  }
  std::size_t left() const { return in_.size(); }
  const std::string& error() const { return error_; }

 private:
  std::string_view in_;
  std::string error_;
};

void PutMotion(const Motion& m, Writer* w) {
  w->Pod(m.fps);
  w->Pod<std::int32_t>(m.num_frames);
  const Skeleton& sk = m.skeleton;
  w->Pod<std::uint32_t>(static_cast<std::uint32_t>(sk.joints.size()));
  for (const Joint& j : sk.joints) {
    w->Str(j.name);
    w->Pod<std::int32_t>(j.parent);
    w->Vec(j.offset);
    w->Pod<std::uint8_t>(static_cast<std::uint8_t>(j.channels.size()));
    for (ChannelType c : j.channels)
      w->Pod<std::uint8_t>(static_cast<std::uint8_t>(c));
    w->Pod<std::uint8_t>(static_cast<std::uint8_t>(j.rotation_order));
  }
  w->Pod<std::uint32_t>(static_cast<std::uint32_t>(sk.end_sites.size()));
  for (const EndSite& e : sk.end_sites) {
    w->Pod<std::int32_t>(e.parent);
    w->Vec(e.offset);
  }
  // The arrays as they are in memory (x, y, z, w; x, y, z): one copy each.
  w->Bytes(m.rotations.data(), m.rotations.size() * sizeof(Eigen::Quaterniond));
  w->Bytes(m.translations.data(),
           m.translations.size() * sizeof(Eigen::Vector3d));
}

// Bytes of the wire a motion takes, to size the answer once.
std::size_t MotionWireBytes(const Motion& m) {
  std::size_t n = 64 + m.rotations.size() * (sizeof(Eigen::Quaterniond) +
                                             sizeof(Eigen::Vector3d));
  for (const Joint& j : m.skeleton.joints) n += 48 + j.name.size();
  return n + 28 * m.skeleton.end_sites.size();
}

bool GetJoint(Reader* r, int index, Joint* j) {
  std::int32_t parent = 0;
  std::uint8_t nch = 0, order = 0;
  if (!r->Str(&j->name, "joint name") || !r->Pod(&parent, "joint parent") ||
      !r->Vec(&j->offset, "joint offset") || !r->Pod(&nch, "channel count"))
    return false;
  if ((index == 0) != (parent == -1) || parent >= index || parent < -1)
    return r->Fail("joint " + std::to_string(index) + " has parent " +
                   std::to_string(parent));
  if (nch > 6) return r->Fail("joint with more than 6 channels");
  for (int c = 0; c < nch; ++c) {
    std::uint8_t v = 0;
    if (!r->Pod(&v, "channel")) return false;
    if (v > static_cast<std::uint8_t>(ChannelType::kZrotation))
      return r->Fail("unknown channel type");
    j->channels.push_back(static_cast<ChannelType>(v));
  }
  if (!r->Pod(&order, "rotation order")) return false;
  if (order > static_cast<std::uint8_t>(EulerOrder::kZYX))
    return r->Fail("unknown rotation order");
  j->parent = parent;
  j->rotation_order = static_cast<EulerOrder>(order);
  return true;
}

bool GetMotion(Reader* r, Motion* m) {
  std::int32_t frames = 0;
  std::uint32_t nj = 0, ne = 0;
  if (!r->Pod(&m->fps, "fps") || !r->Pod(&frames, "frame count") ||
      !r->Pod(&nj, "joint count"))
    return false;
  if (!(m->fps > 0 && m->fps <= kBvhMaxFps)) return r->Fail("invalid fps");
  if (frames < 0 || frames > kBvhMaxFrames)
    return r->Fail("invalid frame count");
  if (nj == 0 || nj > static_cast<std::uint32_t>(kBvhMaxJoints))
    return r->Fail("invalid joint count");
  m->skeleton.joints.resize(nj);
  for (std::uint32_t j = 0; j < nj; ++j)
    if (!GetJoint(r, static_cast<int>(j), &m->skeleton.joints[j])) return false;
  if (!r->Pod(&ne, "end site count")) return false;
  if (ne > static_cast<std::uint32_t>(kBvhMaxJoints))
    return r->Fail("too many end sites");
  m->skeleton.end_sites.resize(ne);
  for (EndSite& e : m->skeleton.end_sites) {
    std::int32_t parent = 0;
    if (!r->Pod(&parent, "end site parent") || !r->Vec(&e.offset, "end site"))
      return false;
    if (parent < 0 || parent >= static_cast<std::int32_t>(nj))
      return r->Fail("end site with a missing parent");
    e.parent = parent;
  }
  // 56 bytes a joint-frame must be there before anything is sized for it.
  const std::uint64_t cells = static_cast<std::uint64_t>(frames) * nj;
  if (cells > r->left() / 56)
    return r->Fail("frames past the end of the answer");
  m->num_frames = frames;
  m->rotations.resize(cells);
  m->translations.resize(cells);
  if (!r->Bytes(m->rotations.data(), cells * sizeof(Eigen::Quaterniond),
                "rotations") ||
      !r->Bytes(m->translations.data(), cells * sizeof(Eigen::Vector3d),
                "translations"))
    return false;
  for (const Eigen::Quaterniond& q : m->rotations)
    if (!q.coeffs().allFinite()) return r->Fail("non-finite rotation");
  for (const Eigen::Vector3d& t : m->translations)
    if (!t.allFinite()) return r->Fail("non-finite translation");
  return true;
}

}  // namespace

std::string EncodeReadResult(const Result<MotionFile>& result) {
  Writer w;
  if (result.ok()) {
    std::size_t n = 4096;
    for (const MotionClip& c : result->clips)
      n += c.name.size() + MotionWireBytes(c.motion);
    w.out().reserve(n);
  }
  w.out().append(kWireMagic);
  w.Pod(kWireVersion);
  w.Pod<std::uint8_t>(result.ok() ? 1 : 0);
  if (!result.ok()) {
    w.Pod<std::uint32_t>(static_cast<std::uint32_t>(result.status().code()));
    w.Str(result.status().message());
  } else {
    const MotionFile& f = *result;
    w.Pod<std::uint8_t>(static_cast<std::uint8_t>(f.format));
    w.Str(f.format_detail);
    w.Pod(f.meters_per_unit);
    for (int v : {f.up_axis, f.up_sign, f.front_axis, f.front_sign})
      w.Pod<std::int32_t>(v);
    w.Strs(f.notes);
    w.Strs(f.warnings);
    w.Pod<std::uint32_t>(static_cast<std::uint32_t>(f.clips.size()));
    for (const MotionClip& c : f.clips) {
      w.Str(c.name);
      PutMotion(c.motion, &w);
    }
  }
  w.Pod(kWireEnd);
  return std::move(w.out());
}

Result<MotionFile> DecodeReadResult(std::string_view bytes,
                                    std::string_view source_name) {
  auto bad = [&](const std::string& why) {
    return Status(StatusCode::kInternal,
                  std::string(source_name) +
                      ": the reader process gave a malformed answer (" + why +
                      ")");
  };
  if (bytes.substr(0, kWireMagic.size()) != kWireMagic)
    return bad(bytes.empty() ? "no answer" : "bad magic");
  Reader r(bytes.substr(kWireMagic.size()));
  std::uint32_t version = 0;
  std::uint8_t ok = 0;
  if (!r.Pod(&version, "version")) return bad(r.error());
  if (version != kWireVersion)
    return bad("version " + std::to_string(version) + ", expected " +
               std::to_string(kWireVersion));
  if (!r.Pod(&ok, "status")) return bad(r.error());
  std::uint32_t end = 0;
  if (!ok) {
    std::uint32_t code = 0;
    std::string message;
    if (!r.Pod(&code, "code") || !r.Str(&message, "message") ||
        !r.Pod(&end, "end"))
      return bad(r.error());
    if (code == 0 || code > static_cast<std::uint32_t>(StatusCode::kInternal) ||
        end != kWireEnd)
      return bad("invalid status");
    return Status(static_cast<StatusCode>(code), std::move(message));
  }
  MotionFile f;
  std::uint8_t format = 0;
  std::int32_t axes[4] = {};
  std::uint32_t nclips = 0;
  if (!r.Pod(&format, "format") || !r.Str(&f.format_detail, "format detail") ||
      !r.Pod(&f.meters_per_unit, "units"))
    return bad(r.error());
  for (std::int32_t& a : axes)
    if (!r.Pod(&a, "axes")) return bad(r.error());
  if (!r.Strs(&f.notes, "notes") || !r.Strs(&f.warnings, "warnings") ||
      !r.Pod(&nclips, "clip count"))
    return bad(r.error());
  if (format > static_cast<std::uint8_t>(MotionFormat::kGltf))
    return bad("format");
  if (nclips > kMaxWireClips || nclips > r.left() / 16)
    return bad("clip count");
  f.format = static_cast<MotionFormat>(format);
  f.up_axis = axes[0];
  f.up_sign = axes[1];
  f.front_axis = axes[2];
  f.front_sign = axes[3];
  f.clips.resize(nclips);
  for (MotionClip& c : f.clips)
    if (!r.Str(&c.name, "clip name") || !GetMotion(&r, &c.motion))
      return bad(r.error());
  if (!r.Pod(&end, "end")) return bad(r.error());
  if (end != kWireEnd || r.left() != 0) return bad("trailing bytes");
  return f;
}

std::string EncodeReadRequest(const ReadRequest& request) {
  Writer w;
  w.out().append(kRequestMagic);
  w.Pod(kRequestVersion);
  w.Pod<std::uint8_t>(static_cast<std::uint8_t>(request.format));
  w.Pod<std::int64_t>(request.cpu_s);
  w.Str(request.source.substr(0, kMaxRequestString));
  w.Str(request.base_dir.substr(0, kMaxRequestString));
  w.Str(request.fault.substr(0, kMaxRequestString));
  w.Pod(kWireEnd);
  return std::move(w.out());
}

Result<ReadRequest> DecodeReadRequest(std::string_view bytes) {
  auto bad = [](const std::string& why) {
    return Status(StatusCode::kInternal, "a malformed read request (" + why +
                                             "): mocapdb-reader is a helper "
                                             "of mocapdb, not a command");
  };
  if (bytes.substr(0, kRequestMagic.size()) != kRequestMagic)
    return bad("bad magic");
  Reader r(bytes.substr(kRequestMagic.size()));
  std::uint32_t version = 0, end = 0;
  std::uint8_t format = 0;
  std::int64_t cpu = 0;
  ReadRequest q;
  if (!r.Pod(&version, "version")) return bad(r.error());
  if (version != kRequestVersion)
    return bad("version " + std::to_string(version));
  if (!r.Pod(&format, "format") || !r.Pod(&cpu, "cpu") ||
      !r.Str(&q.source, "source") || !r.Str(&q.base_dir, "base dir") ||
      !r.Str(&q.fault, "fault") || !r.Pod(&end, "end"))
    return bad(r.error());
  if (format != static_cast<std::uint8_t>(MotionFormat::kFbx) &&
      format != static_cast<std::uint8_t>(MotionFormat::kGltf))
    return bad("format");
  if (end != kWireEnd || r.left() != 0) return bad("trailing bytes");
  if (q.source.size() > kMaxRequestString ||
      q.base_dir.size() > kMaxRequestString || cpu < 0 || cpu > 1'000'000)
    return bad("sizes");
  q.format = static_cast<MotionFormat>(format);
  q.cpu_s = cpu;
  return q;
}

}  // namespace mocapdb
