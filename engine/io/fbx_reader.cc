#include "engine/io/fbx_reader.h"

#include <assimp/config.h>
#include <assimp/scene.h>

#include <assimp/Importer.hpp>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <exception>
#include <map>
#include <new>
#include <string>

#include "engine/io/scene_clips.h"
#include "engine/motion/rotations.h"

namespace mocapdb {
namespace {

constexpr std::string_view kFbxBinaryMagic("Kaydara FBX Binary  \0\x1a\0", 23);
constexpr std::string_view kAssimpHelperTag = "_$AssimpFbx$_";

std::string VersionText(int version) {
  return std::to_string(version / 1000) + "." +
         std::to_string(version / 100 % 10);
}

int ParseIntAt(std::string_view s) {
  std::size_t i = 0;
  while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
  int v = 0;
  const auto [p, ec] = std::from_chars(s.data() + i, s.data() + s.size(), v);
  return ec == std::errc() ? v : 0;
}

// Any numeric entry of the scene's metadata (Assimp stores GlobalSettings
// there with types that vary between properties: int32, float, double).
std::optional<double> MetaNumber(const aiMetadata* meta, const char* key) {
  if (meta == nullptr) return std::nullopt;
  for (unsigned i = 0; i < meta->mNumProperties; ++i) {
    if (std::strcmp(meta->mKeys[i].C_Str(), key) != 0) continue;
    const aiMetadataEntry& e = meta->mValues[i];
    if (e.mData == nullptr) return std::nullopt;
    switch (e.mType) {
      case AI_BOOL:
        return *static_cast<const bool*>(e.mData) ? 1.0 : 0.0;
      case AI_INT32:
        return *static_cast<const int32_t*>(e.mData);
      case AI_UINT64:
        return static_cast<double>(*static_cast<const uint64_t*>(e.mData));
      case AI_FLOAT:
        return *static_cast<const float*>(e.mData);
      case AI_DOUBLE:
        return *static_cast<const double*>(e.mData);
      default:
        return std::nullopt;
    }
  }
  return std::nullopt;
}

std::optional<bool> MetaBool(const aiMetadata* meta, const char* key) {
  const std::optional<double> v = MetaNumber(meta, key);
  if (!v) return std::nullopt;
  return *v != 0;
}

// FBX TimeMode (GlobalSettings) to frames per second; 0 for "default",
// whose rate the file does not say.
double TimeModeFps(int mode, double custom) {
  switch (mode) {
    case 1:
      return 120;
    case 2:
      return 100;
    case 3:
      return 60;
    case 4:
      return 50;
    case 5:
      return 48;
    case 6:
    case 7:
      return 30;
    case 8:
    case 9:
      return 30000.0 / 1001.0;
    case 10:
      return 25;
    case 11:
      return 24;
    case 12:
      return 1000;
    case 13:
      return 24000.0 / 1001.0;
    // Blender writes its float rate (120.000481): snapped as BVH rates are.
    case 14:
      return custom > 0 && custom <= 100000 ? FpsFromFrameTime(1 / custom) : 0;
    case 15:
      return 96;
    case 16:
      return 72;
    case 17:
      return 60000.0 / 1001.0;
    case 18:
      return 120000.0 / 1001.0;
    default:
      return 0;
  }
}

Eigen::Quaterniond ToEigen(const aiQuaternion& q) {
  return Eigen::Quaterniond(q.w, q.x, q.y, q.z);
}
Eigen::Vector3d ToEigen(const aiVector3D& v) { return {v.x, v.y, v.z}; }

// The scene's node tree, parents first. Assimp's pivot helpers are marked
// as helpers of the bone their name starts with.
void AddNodes(const aiNode* root, SceneGraph* scene,
              std::map<std::string, int>* by_name) {
  std::vector<std::pair<const aiNode*, int>> stack{{root, -1}};
  while (!stack.empty()) {
    auto [node, parent] = stack.back();
    stack.pop_back();
    SceneNode out;
    out.name = node->mName.C_Str();
    out.parent = parent;
    aiVector3D s, t;
    aiQuaternion r;
    node->mTransformation.Decompose(s, r, t);
    out.translation = ToEigen(t);
    out.rotation = ToEigen(r);
    out.scale = ToEigen(s);
    out.is_mesh = node->mNumMeshes > 0;
    // A model that is not a Null and carries no mesh is a LimbNode (a
    // skeleton bone): cameras and lights are not read.
    const std::optional<bool> is_null = MetaBool(node->mMetaData, "IsNull");
    out.is_bone = !out.is_mesh && is_null.has_value() && !*is_null;
    const std::optional<double> inherit =
        MetaNumber(node->mMetaData, "InheritType");
    out.inherits_scale = !(inherit && *inherit == 2);  // eInheritRrs
    const int index = static_cast<int>(scene->nodes.size());
    scene->nodes.push_back(std::move(out));
    by_name->emplace(scene->nodes.back().name, index);
    for (unsigned c = node->mNumChildren; c-- > 0;)
      if (node->mChildren[c] != nullptr)
        stack.push_back({node->mChildren[c], index});
  }
  for (SceneNode& node : scene->nodes) {
    const std::size_t tag = node.name.find(kAssimpHelperTag);
    if (tag == std::string::npos) continue;
    const auto it = by_name->find(node.name.substr(0, tag));
    if (it != by_name->end()) node.helper_of = it->second;
  }
}

template <typename Key, typename Convert>
KeyTrack MakeTrack(const Key* keys, unsigned n, double ticks_per_s,
                   Convert convert) {
  KeyTrack track;
  if (keys == nullptr || n == 0) return track;
  track.times.reserve(n);
  track.values.reserve(n);
  for (unsigned k = 0; k < n; ++k) {
    track.times.push_back(keys[k].mTime / ticks_per_s);
    track.values.push_back(convert(keys[k].mValue));
  }
  return track;
}

Eigen::Vector4d Vec4(const aiVector3D& v) { return {v.x, v.y, v.z, 0}; }
Eigen::Vector4d Quat4(const aiQuaternion& q) { return {q.x, q.y, q.z, q.w}; }

Status AddClips(const aiScene& sc, const std::map<std::string, int>& by_name,
                std::string_view source, SceneGraph* scene,
                std::vector<std::string>* warnings) {
  for (unsigned a = 0; a < sc.mNumAnimations; ++a) {
    const aiAnimation* anim = sc.mAnimations[a];
    if (anim == nullptr) continue;
    SceneClip clip;
    clip.name = anim->mName.C_Str();
    // "AnimStack::Take 001" in some writers' files: the name after '::'.
    if (const std::size_t p = clip.name.find("::"); p != std::string::npos)
      clip.name = clip.name.substr(p + 2);
    // Assimp's ticks are frames at the file's rate, or seconds (1.0) when
    // its TimeMode is the default.
    const double tps = anim->mTicksPerSecond > 0 ? anim->mTicksPerSecond : 1.0;
    // Key times count from the stack's start; its span may outlast them.
    if (std::isfinite(anim->mDuration) && anim->mDuration > 0 &&
        anim->mDuration / tps < 1e7)
      clip.duration_s = anim->mDuration / tps;
    for (unsigned c = 0; c < anim->mNumChannels; ++c) {
      const aiNodeAnim* ch = anim->mChannels[c];
      if (ch == nullptr) continue;
      const auto it = by_name.find(ch->mNodeName.C_Str());
      if (it == by_name.end()) {
        warnings->push_back(std::string(source) + ": take '" + clip.name +
                            "' animates '" + ch->mNodeName.C_Str() +
                            "', which is not in the scene (ignored)");
        continue;
      }
      NodeTracks tr;
      tr.node = it->second;
      tr.translation =
          MakeTrack(ch->mPositionKeys, ch->mNumPositionKeys, tps, Vec4);
      tr.rotation =
          MakeTrack(ch->mRotationKeys, ch->mNumRotationKeys, tps, Quat4);
      tr.scale = MakeTrack(ch->mScalingKeys, ch->mNumScalingKeys, tps, Vec4);
      clip.tracks.push_back(std::move(tr));
    }
    scene->clips.push_back(std::move(clip));
  }
  return Status::Ok();
}

// GlobalSettings' axes and unit, and the rotation that puts up on +Y.
void ReadGlobalSettings(const aiScene& sc, MotionFile* file,
                        SceneGraph* scene) {
  const aiMetadata* meta = sc.mMetaData;
  const double unit_cm = MetaNumber(meta, "UnitScaleFactor").value_or(1.0);
  file->meters_per_unit = unit_cm > 0 ? unit_cm / 100.0 : 0.01;
  auto axis = [&](const char* key, int fallback) {
    const int v = static_cast<int>(MetaNumber(meta, key).value_or(fallback));
    return v >= 0 && v <= 2 ? v : fallback;
  };
  auto sign = [&](const char* key) {
    return MetaNumber(meta, key).value_or(1.0) < 0 ? -1 : 1;
  };
  file->up_axis = axis("UpAxis", 1);
  file->up_sign = sign("UpAxisSign");
  file->front_axis = axis("FrontAxis", 2);
  file->front_sign = sign("FrontAxisSign");
  const Eigen::Vector3d up =
      Eigen::Vector3d::Unit(file->up_axis) * static_cast<double>(file->up_sign);
  scene->to_y_up =
      Eigen::Quaterniond::FromTwoVectors(up, Eigen::Vector3d::UnitY());
  if (up.y() < -0.5)  // FromTwoVectors is ill-conditioned at 180 degrees
    scene->to_y_up = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX());
  scene->fps =
      TimeModeFps(static_cast<int>(MetaNumber(meta, "FrameRate").value_or(0)),
                  MetaNumber(meta, "CustomFrameRate").value_or(0));
}

Result<MotionFile> ParseWithAssimp(std::string_view bytes,
                                   std::string_view source,
                                   const FbxHeader& header) {
  Assimp::Importer importer;
  // Pivots collapsed into each node's transform and its channels (the
  // channels then hold the pre-rotation: it is never applied again).
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_PRESERVE_PIVOTS, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_MATERIALS, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_ALL_MATERIALS, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_TEXTURES, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_CAMERAS, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_LIGHTS, false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_ALL_GEOMETRY_LAYERS,
                           false);
  importer.SetPropertyBool(AI_CONFIG_IMPORT_FBX_READ_ANIMATIONS, true);
  // No post-processing: no validation step (it refuses armature-only
  // scenes), no mesh work.
  const aiScene* sc =
      importer.ReadFileFromMemory(bytes.data(), bytes.size(), 0, "fbx");
  if (sc == nullptr || sc->mRootNode == nullptr) {
    return ParseError(
        std::string(source) +
        ": the FBX reader (Assimp) failed: " + importer.GetErrorString());
  }
  MotionFile file;
  file.format = MotionFormat::kFbx;
  file.format_detail = "FBX " + VersionText(header.version) +
                       (header.binary ? " binary" : " ASCII");
  SceneGraph scene;
  ReadGlobalSettings(*sc, &file, &scene);
  std::map<std::string, int> by_name;
  AddNodes(sc->mRootNode, &scene, &by_name);
  for (unsigned m = 0; m < sc->mNumMeshes; ++m) {
    const aiMesh* mesh = sc->mMeshes[m];
    if (mesh == nullptr) continue;
    for (unsigned b = 0; b < mesh->mNumBones; ++b) {
      if (mesh->mBones[b] == nullptr) continue;
      const auto it = by_name.find(mesh->mBones[b]->mName.C_Str());
      if (it != by_name.end()) scene.nodes[it->second].is_bone = true;
    }
  }
  if (Status s = AddClips(*sc, by_name, source, &scene, &file.warnings);
      !s.ok())
    return s;
  if (Status s = SampleSceneClips(scene, source, &file); !s.ok()) return s;
  return file;
}

}  // namespace

std::optional<FbxHeader> ReadFbxHeader(std::string_view bytes) {
  if (bytes.substr(0, kFbxBinaryMagic.size()) == kFbxBinaryMagic) {
    if (bytes.size() < 27) return std::nullopt;
    const auto* p = reinterpret_cast<const unsigned char*>(bytes.data() + 23);
    const std::uint32_t v = p[0] | (p[1] << 8) | (p[2] << 16) |
                            (static_cast<std::uint32_t>(p[3]) << 24);
    if (v > 100000) return std::nullopt;
    return FbxHeader{static_cast<int>(v), true};
  }
  const std::string_view head = bytes.substr(0, 1 << 16);
  if (const std::size_t p = head.find("FBXVersion:");
      p != std::string_view::npos) {
    const int v = ParseIntAt(head.substr(p + 11, 16));
    if (v > 0 && v <= 100000) return FbxHeader{v, false};
  }
  // "; FBX 6.1.0 project file"
  if (const std::size_t p = head.find("; FBX "); p != std::string_view::npos) {
    const std::string_view s = head.substr(p + 6, 8);
    if (s.size() >= 3 && std::isdigit(static_cast<unsigned char>(s[0])) &&
        s[1] == '.' && std::isdigit(static_cast<unsigned char>(s[2])))
      return FbxHeader{(s[0] - '0') * 1000 + (s[2] - '0') * 100, false};
  }
  return std::nullopt;
}

namespace {

// The record structure of a binary FBX, walked as Assimp's tokenizer walks
// it (FBXBinaryTokenizer.cpp) but bounds-checked first: Assimp 5.2 checks
// some of these after reading past them, and on others aborts in an
// ai_assert (found by fbx_reader_fuzzer). Rules every FBX writer keeps:
// records nest inside their parent, properties fill their list exactly,
// nested lists end in a zero sentinel record.
class FbxBinaryWalker {
 public:
  FbxBinaryWalker(std::string_view bytes, bool wide)
      : data_(bytes), wide_(wide) {}

  // "" when well formed, else the reason (with its byte offset).
  std::string Walk() {
    std::size_t at = kFbxBinaryHeaderBytes;
    while (at < data_.size()) {
      bool null_record = false;
      if (!Record(&at, data_.size(), 0, &null_record)) return error_;
      if (null_record) break;  // the footer follows; Assimp ignores it
    }
    return "";
  }

 private:
  static constexpr std::size_t kFbxBinaryHeaderBytes = 27;
  static constexpr int kMaxDepth = 64;  // real files nest under 10

  bool Fail(const std::string& why, std::size_t at) {
    error_ = why + " at byte " + std::to_string(at);
    return false;
  }
  bool Word(std::size_t* at, std::size_t end, std::uint64_t* out) {
    const std::size_t n = wide_ ? 8 : 4;
    return Fixed(at, end, n, out);
  }
  bool Fixed(std::size_t* at, std::size_t end, std::size_t n,
             std::uint64_t* out) {
    if (*at > end || end - *at < n) return Fail("a record is cut short", *at);
    std::uint64_t v = 0;
    for (std::size_t b = 0; b < n; ++b)
      v |=
          static_cast<std::uint64_t>(static_cast<unsigned char>(data_[*at + b]))
          << (8 * b);
    *at += n;
    *out = v;
    return true;
  }
  bool Skip(std::size_t* at, std::size_t end, std::uint64_t n) {
    if (*at > end || end - *at < n)
      return Fail("a property runs past its record", *at);
    *at += static_cast<std::size_t>(n);
    return true;
  }

  // One property of a record whose property list ends at `end`.
  bool Property(std::size_t* at, std::size_t end) {
    std::uint64_t type = 0;
    if (!Fixed(at, end, 1, &type)) return false;
    std::uint64_t len = 0, encoding = 0, packed = 0;
    switch (static_cast<char>(type)) {
      case 'C':
        return Skip(at, end, 1);
      case 'Y':
        return Skip(at, end, 2);
      case 'I':
      case 'F':
        return Skip(at, end, 4);
      case 'D':
      case 'L':
        return Skip(at, end, 8);
      case 'S':
      case 'R':
        return Fixed(at, end, 4, &len) && Skip(at, end, len);
      case 'b':  // Assimp takes the rest of the list
        *at = end;
        return true;
      case 'f':
      case 'd':
      case 'l':
      case 'i':
      case 'c': {
        if (!Fixed(at, end, 4, &len) || !Fixed(at, end, 4, &encoding) ||
            !Fixed(at, end, 4, &packed))
          return false;
        const char t = static_cast<char>(type);
        const std::uint64_t stride = t == 'c'                 ? 1
                                     : (t == 'f' || t == 'i') ? 4
                                                              : 8;
        if (encoding == 0 && len * stride != packed)
          return Fail("an array's size differs from its length", *at);
        if (encoding > 1) return Fail("an array has an unknown encoding", *at);
        return Skip(at, end, packed);
      }
      default:
        return Fail(
            "a property has the unknown type code " + std::to_string(type),
            *at - 1);
    }
  }

  // The record at *at, inside a list that ends at `end`.
  bool Record(std::size_t* at, std::size_t end, int depth, bool* null_record) {
    if (depth > kMaxDepth) return Fail("records nest too deep", *at);
    const std::size_t start = *at;
    std::uint64_t record_end = 0, count = 0, list_bytes = 0, name = 0;
    if (!Word(at, end, &record_end)) return false;
    if (record_end == 0) {
      *null_record = true;
      return true;
    }
    if (record_end > end || record_end <= start)
      return Fail("a record's end lies outside its parent", start);
    const std::size_t rend = static_cast<std::size_t>(record_end);
    if (!Word(at, rend, &count) || !Word(at, rend, &list_bytes) ||
        !Fixed(at, rend, 1, &name) || !Skip(at, rend, name))
      return false;
    if (data_.substr(*at - name, name).find('\0') != std::string_view::npos)
      return Fail("a record's name holds a NUL byte", start);
    if (rend - *at < list_bytes)
      return Fail("a record's properties run past it", start);
    const std::size_t list_end = *at + static_cast<std::size_t>(list_bytes);
    for (std::uint64_t i = 0; i < count; ++i) {
      if (*at >= list_end && i < count)
        return Fail("a record has fewer properties than it says", start);
      if (!Property(at, list_end)) return false;
    }
    if (*at != list_end)
      return Fail("a record's properties do not fill their list", start);
    if (*at < rend) {  // nested records, then a zero sentinel record
      const std::size_t sentinel = wide_ ? 25 : 13;
      if (rend - *at < sentinel)
        return Fail("a record ends without its sentinel", start);
      const std::size_t nested_end = rend - sentinel;
      while (*at < nested_end) {
        bool null_child = false;
        if (!Record(at, nested_end, depth + 1, &null_child)) return false;
        if (null_child) return Fail("a nested record list ends early", *at);
      }
      if (*at != nested_end ||
          data_.substr(nested_end, sentinel).find_first_not_of('\0') !=
              std::string_view::npos)
        return Fail("a record's sentinel is not zero", nested_end);
      *at = rend;
    }
    return true;
  }

  std::string_view data_;
  bool wide_;  // FBX 7.5 and later: 64-bit offsets and counts
  std::string error_;
};

}  // namespace

Result<MotionFile> ParseFbx(std::string_view bytes, std::string_view source) {
  const std::string src(source);
  const std::optional<FbxHeader> header = ReadFbxHeader(bytes);
  if (!header) {
    return ParseError(src +
                      ": not an FBX file mocapdb can read: no FBX "
                      "version in its header");
  }
  if (header->version < kMinFbxVersion) {
    return Unsupported(src + ": FBX " + VersionText(header->version) + " (" +
                       std::to_string(header->version) +
                       ") is older than FBX 7.1, the oldest mocapdb reads; "
                       "re-export it as FBX 2011 (7.1) or later");
  }
  if (header->binary) {
    const std::string why =
        FbxBinaryWalker(bytes, header->version >= 7500).Walk();
    if (!why.empty()) return ParseError(src + ": malformed FBX: " + why);
  }
  try {
    return ParseWithAssimp(bytes, source, *header);
  } catch (const std::bad_alloc&) {
    return ParseError(src + ": the FBX reader ran out of memory");
  } catch (const std::exception& e) {
    return ParseError(src + ": the FBX reader (Assimp) failed: " + e.what());
  }
}

}  // namespace mocapdb
