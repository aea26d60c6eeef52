#include "engine/io/gltf_reader.h"

#include <cstring>
#include <exception>
#include <filesystem>
#include <new>
#include <system_error>

#include "engine/io/scene_clips.h"
#include "engine/io/tinygltf_config.h"
#include "engine/motion/bvh_reader.h"

namespace mocapdb {
namespace {

// Images are never decoded: tinygltf hands their bytes here.
bool SkipImage(tinygltf::Image*, const int, std::string*, std::string*, int,
               int, const unsigned char*, int, void*) {
  return true;
}

// External files: only regular files inside the .gltf's folder, never
// images, never past kBvhMaxFileBytes (a .gltf naming /dev/zero or
// ../../etc/passwd reads nothing).
struct Jail {
  std::string base;  // empty: no external file at all
};

bool InJail(const std::string& path, const Jail& jail, std::string* why) {
  if (jail.base.empty()) {
    *why =
        "external files are not read here (an upload must embed its "
        "buffers)";
    return false;
  }
  std::error_code ec;
  const std::filesystem::path base =
      std::filesystem::weakly_canonical(jail.base, ec);
  const std::filesystem::path p = std::filesystem::weakly_canonical(path, ec);
  if (ec) {
    *why = "cannot resolve it";
    return false;
  }
  const std::string b = base.string(), s = p.string();
  if (s.compare(0, b.size(), b) != 0 ||
      (s.size() > b.size() && s[b.size()] != '/')) {
    *why = "it is outside the file's folder";
    return false;
  }
  if (!std::filesystem::is_regular_file(p, ec)) {
    *why = "it is not a regular file";
    return false;
  }
  std::string ext = p.extension().string();
  for (char& c : ext)
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* image :
       {".png", ".jpg", ".jpeg", ".webp", ".ktx2", ".dds", ".basis"})
    if (ext == image) {
      *why = "images are not read";
      return false;
    }
  return true;
}

bool JailExists(const std::string& path, void* user) {
  std::string why;
  return InJail(path, *static_cast<Jail*>(user), &why);
}
std::string JailExpand(const std::string& path, void*) { return path; }
bool JailRead(std::vector<unsigned char>* out, std::string* err,
              const std::string& path, void* user) {
  std::string why;
  if (!InJail(path, *static_cast<Jail*>(user), &why)) {
    if (err) *err += "'" + path + "' not read: " + why + "\n";
    return false;
  }
  Result<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) {
    if (err) *err += bytes.status().message() + "\n";
    return false;
  }
  out->assign(bytes->begin(), bytes->end());
  return true;
}
bool JailWrite(std::string* err, const std::string&,
               const std::vector<unsigned char>&, void*) {
  if (err) *err += "writing is not allowed\n";
  return false;
}

int ComponentSize(int type) {
  switch (type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
      return 1;
    case TINYGLTF_COMPONENT_TYPE_SHORT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT:
      return 2;
    case TINYGLTF_COMPONENT_TYPE_FLOAT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
      return 4;
    default:
      return 0;
  }
}

// One component as a double; normalised integers per the glTF spec
// (signed: max(c / (2^(n-1) - 1), -1)).
double Component(const unsigned char* p, int type, bool normalized) {
  switch (type) {
    case TINYGLTF_COMPONENT_TYPE_FLOAT: {
      float f;
      std::memcpy(&f, p, 4);
      return f;
    }
    case TINYGLTF_COMPONENT_TYPE_BYTE: {
      const double c = static_cast<signed char>(*p);
      return normalized ? std::max(c / 127.0, -1.0) : c;
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE:
      return normalized ? *p / 255.0 : *p;
    case TINYGLTF_COMPONENT_TYPE_SHORT: {
      std::int16_t v;
      std::memcpy(&v, p, 2);
      return normalized ? std::max(v / 32767.0, -1.0) : v;
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
      std::uint16_t v;
      std::memcpy(&v, p, 2);
      return normalized ? v / 65535.0 : v;
    }
    default:
      return 0;
  }
}

// An accessor of `width` components per element, every offset and size
// checked against its buffer view and buffer before reading.
Status ReadAccessor(const tinygltf::Model& model, int index, int width,
                    bool rotation, const std::string& where,
                    std::vector<Eigen::Vector4d>* out) {
  if (index < 0 || index >= static_cast<int>(model.accessors.size()))
    return ParseError(where + ": accessor " + std::to_string(index) +
                      " does not exist");
  const tinygltf::Accessor& acc = model.accessors[index];
  const std::string at = where + " (accessor " + std::to_string(index) + ")";
  if (acc.sparse.isSparse)
    return Unsupported(at + ": sparse accessors are not read");
  const int want_type = width == 1   ? TINYGLTF_TYPE_SCALAR
                        : width == 3 ? TINYGLTF_TYPE_VEC3
                                     : TINYGLTF_TYPE_VEC4;
  if (acc.type != want_type)
    return ParseError(at + ": expected " + std::to_string(width) +
                      " components per element");
  const int csize = ComponentSize(acc.componentType);
  const bool is_float = acc.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT;
  // Rotations may be normalised integers (glTF 2.0, animation samplers).
  const bool ok_int = rotation && acc.normalized && csize > 0 && csize <= 2;
  if (csize == 0 || (!is_float && !ok_int))
    return ParseError(
        at + ": component type " + std::to_string(acc.componentType) +
        " is not allowed here (float" +
        (rotation ? ", or normalised 8/16-bit integers" : "") + ")");
  out->clear();
  if (acc.count == 0) return Status::Ok();
  if (acc.bufferView < 0 ||
      acc.bufferView >= static_cast<int>(model.bufferViews.size()))
    return ParseError(at + ": no buffer view");
  const tinygltf::BufferView& view = model.bufferViews[acc.bufferView];
  if (view.buffer < 0 || view.buffer >= static_cast<int>(model.buffers.size()))
    return ParseError(at + ": its buffer view names a missing buffer");
  const std::vector<unsigned char>& data = model.buffers[view.buffer].data;
  if (view.byteOffset > data.size() ||
      view.byteLength > data.size() - view.byteOffset)
    return ParseError(at + ": its buffer view runs past its buffer (" +
                      std::to_string(data.size()) + " bytes)");
  const std::size_t elem = static_cast<std::size_t>(csize) * width;
  const std::size_t stride = view.byteStride ? view.byteStride : elem;
  if (stride < elem || stride > 252 + elem)
    return ParseError(at + ": byte stride " + std::to_string(stride) +
                      " is invalid");
  // count * stride may overflow: compare through division first.
  if (acc.byteOffset > view.byteLength ||
      acc.count - 1 > (view.byteLength - acc.byteOffset) / stride ||
      acc.byteOffset + (acc.count - 1) * stride + elem > view.byteLength)
    return ParseError(at + ": " + std::to_string(acc.count) +
                      " elements run past its buffer view (" +
                      std::to_string(view.byteLength) + " bytes)");
  const unsigned char* base = data.data() + view.byteOffset + acc.byteOffset;
  out->resize(acc.count, Eigen::Vector4d::Zero());
  for (std::size_t i = 0; i < acc.count; ++i) {
    const unsigned char* p = base + i * stride;
    for (int c = 0; c < width; ++c)
      (*out)[i][c] =
          Component(p + c * csize, acc.componentType, acc.normalized);
  }
  return Status::Ok();
}

// Parents first: a depth-first walk from the nodes nobody names as a child.
// A node with two parents or a cycle is an error.
Status OrderNodes(const tinygltf::Model& model, const std::string& src,
                  std::vector<int>* order, std::vector<int>* parent) {
  const int n = static_cast<int>(model.nodes.size());
  parent->assign(n, -1);
  for (int i = 0; i < n; ++i)
    for (int c : model.nodes[i].children) {
      if (c < 0 || c >= n)
        return ParseError(src + ": node " + std::to_string(i) +
                          " has a missing child " + std::to_string(c));
      if ((*parent)[c] >= 0 || c == i)
        return ParseError(src + ": node " + std::to_string(c) +
                          " has more than one parent");
      (*parent)[c] = i;
    }
  order->clear();
  std::vector<int> stack;
  for (int i = n - 1; i >= 0; --i)
    if ((*parent)[i] < 0) stack.push_back(i);
  while (!stack.empty()) {
    const int i = stack.back();
    stack.pop_back();
    order->push_back(i);
    const std::vector<int>& ch = model.nodes[i].children;
    for (auto it = ch.rbegin(); it != ch.rend(); ++it) stack.push_back(*it);
  }
  if (static_cast<int>(order->size()) != n)
    return ParseError(src + ": the node hierarchy has a cycle");
  return Status::Ok();
}

Status NodeTransform(const tinygltf::Node& node, const std::string& where,
                     SceneNode* out) {
  if (node.matrix.size() == 16) {
    Eigen::Matrix4d m;
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) m(r, c) = node.matrix[c * 4 + r];
    if (!m.allFinite()) return ParseError(where + ": its matrix is not finite");
    out->translation = m.block<3, 1>(0, 3);
    Eigen::Matrix3d lin = m.block<3, 3>(0, 0);
    for (int c = 0; c < 3; ++c) {
      out->scale[c] = lin.col(c).norm();
      if (out->scale[c] > 1e-12) lin.col(c) /= out->scale[c];
    }
    if (lin.determinant() < 0) {
      out->scale[0] = -out->scale[0];
      lin.col(0) = -lin.col(0);
    }
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(
        lin, Eigen::ComputeFullU | Eigen::ComputeFullV);
    out->rotation =
        Eigen::Quaterniond(svd.matrixU() * svd.matrixV().transpose());
    out->rotation.normalize();
    return Status::Ok();
  }
  if (!node.matrix.empty())
    return ParseError(where + ": matrix needs 16 numbers");
  if (node.translation.size() == 3)
    out->translation = {node.translation[0], node.translation[1],
                        node.translation[2]};
  else if (!node.translation.empty())
    return ParseError(where + ": translation needs 3 numbers");
  if (node.rotation.size() == 4)
    out->rotation = Eigen::Quaterniond(node.rotation[3], node.rotation[0],
                                       node.rotation[1], node.rotation[2]);
  else if (!node.rotation.empty())
    return ParseError(where + ": rotation needs 4 numbers");
  if (node.scale.size() == 3)
    out->scale = {node.scale[0], node.scale[1], node.scale[2]};
  else if (!node.scale.empty())
    return ParseError(where + ": scale needs 3 numbers");
  return Status::Ok();
}

Status AddAnimations(const tinygltf::Model& model, const std::string& src,
                     const std::vector<int>& new_index, SceneGraph* scene,
                     std::vector<std::string>* warnings) {
  for (std::size_t a = 0; a < model.animations.size(); ++a) {
    const tinygltf::Animation& anim = model.animations[a];
    SceneClip clip;
    clip.name = anim.name;
    const std::string label = anim.name.empty() ? std::to_string(a) : anim.name;
    std::vector<int> track_of(scene->nodes.size(), -1);
    bool weights_warned = false;
    for (std::size_t c = 0; c < anim.channels.size(); ++c) {
      const tinygltf::AnimationChannel& ch = anim.channels[c];
      const std::string where =
          src + ": animation '" + label + "', channel " + std::to_string(c);
      if (ch.target_path == "weights") {
        if (!weights_warned)
          warnings->push_back(src + ": animation '" + label +
                              "': morph target weights are not read");
        weights_warned = true;
        continue;
      }
      if (ch.target_node < 0 ||
          ch.target_node >= static_cast<int>(new_index.size()))
        return ParseError(where + " targets a missing node");
      if (ch.sampler < 0 ||
          ch.sampler >= static_cast<int>(anim.samplers.size()))
        return ParseError(where + " names a missing sampler");
      const tinygltf::AnimationSampler& sm = anim.samplers[ch.sampler];
      KeyTrack track;
      if (sm.interpolation.empty() || sm.interpolation == "LINEAR")
        track.interpolation = KeyInterpolation::kLinear;
      else if (sm.interpolation == "STEP")
        track.interpolation = KeyInterpolation::kStep;
      else if (sm.interpolation == "CUBICSPLINE")
        track.interpolation = KeyInterpolation::kCubicSpline;
      else
        return ParseError(where + ": unknown interpolation '" +
                          sm.interpolation + "'");
      const bool rotation = ch.target_path == "rotation";
      if (!rotation && ch.target_path != "translation" &&
          ch.target_path != "scale")
        return ParseError(where + ": unknown target path '" + ch.target_path +
                          "'");
      std::vector<Eigen::Vector4d> times;
      if (Status s =
              ReadAccessor(model, sm.input, 1, false, where + " input", &times);
          !s.ok())
        return s;
      if (Status s = ReadAccessor(model, sm.output, rotation ? 4 : 3, rotation,
                                  where + " output", &track.values);
          !s.ok())
        return s;
      track.times.reserve(times.size());
      for (const Eigen::Vector4d& t : times) track.times.push_back(t[0]);
      const std::size_t per_key =
          track.interpolation == KeyInterpolation::kCubicSpline ? 3 : 1;
      if (track.values.size() != track.times.size() * per_key)
        return ParseError(where + ": " + std::to_string(track.times.size()) +
                          " key times but " +
                          std::to_string(track.values.size()) + " values");
      const int node = new_index[ch.target_node];
      if (track_of[node] < 0) {
        track_of[node] = static_cast<int>(clip.tracks.size());
        clip.tracks.push_back(NodeTracks{node, {}, {}, {}});
      }
      NodeTracks& tr = clip.tracks[track_of[node]];
      KeyTrack& slot = rotation                          ? tr.rotation
                       : ch.target_path == "translation" ? tr.translation
                                                         : tr.scale;
      if (!slot.empty())
        warnings->push_back(where + ": a second " + ch.target_path +
                            " channel for one node; the last is used");
      slot = std::move(track);
    }
    scene->clips.push_back(std::move(clip));
  }
  return Status::Ok();
}

Result<MotionFile> Convert(const tinygltf::Model& model, const std::string& src,
                           bool binary, std::vector<std::string> warnings) {
  MotionFile file;
  file.format = MotionFormat::kGltf;
  file.format_detail =
      std::string("glTF 2.0 (") + (binary ? ".glb" : ".gltf") + ")";
  file.meters_per_unit = 1.0;  // glTF: metres, +Y up, +Z front
  file.warnings = std::move(warnings);
  if (model.asset.version.substr(0, 2) != "2.")
    return Unsupported(src + ": glTF " + model.asset.version +
                       " is not read (glTF 2.0 only)");
  std::vector<int> order, parent;
  if (Status s = OrderNodes(model, src, &order, &parent); !s.ok()) return s;
  std::vector<int> new_index(model.nodes.size(), -1);
  SceneGraph scene;
  for (int old : order) {
    const tinygltf::Node& node = model.nodes[old];
    SceneNode out;
    out.name = node.name;
    out.parent = parent[old] >= 0 ? new_index[parent[old]] : -1;
    out.is_mesh = node.mesh >= 0;
    if (Status s =
            NodeTransform(node, src + ": node " + std::to_string(old), &out);
        !s.ok())
      return s;
    new_index[old] = static_cast<int>(scene.nodes.size());
    scene.nodes.push_back(std::move(out));
  }
  for (const tinygltf::Skin& skin : model.skins)
    for (int j : skin.joints) {
      if (j < 0 || j >= static_cast<int>(new_index.size()))
        return ParseError(src + ": a skin names a missing joint node " +
                          std::to_string(j));
      scene.nodes[new_index[j]].is_bone = true;
    }
  if (Status s = AddAnimations(model, src, new_index, &scene, &file.warnings);
      !s.ok())
    return s;
  if (Status s = SampleSceneClips(scene, src, &file); !s.ok()) return s;
  return file;
}

}  // namespace

Result<MotionFile> ParseGltf(std::string_view bytes, std::string_view source,
                             const std::string& base_dir) {
  const std::string src(source);
  if (bytes.size() > 0xFFFFFFF0u)
    return Unsupported(src +
                       ": larger than 4 GB, past what the glTF reader takes");
  try {
    tinygltf::TinyGLTF loader;
    loader.SetImageLoader(SkipImage, nullptr);
    Jail jail{base_dir};
    loader.SetFsCallbacks(tinygltf::FsCallbacks{JailExists, JailExpand,
                                                JailRead, JailWrite, &jail});
    tinygltf::Model model;
    std::string err, warn;
    const bool binary = bytes.substr(0, 4) == "glTF";
    const bool ok =
        binary ? loader.LoadBinaryFromMemory(
                     &model, &err, &warn,
                     reinterpret_cast<const unsigned char*>(bytes.data()),
                     static_cast<unsigned>(bytes.size()), base_dir)
               : loader.LoadASCIIFromString(&model, &err, &warn, bytes.data(),
                                            static_cast<unsigned>(bytes.size()),
                                            base_dir);
    if (!ok) {
      while (!err.empty() && (err.back() == '\n' || err.back() == ' '))
        err.pop_back();
      for (char& c : err)
        if (c == '\n') c = ';';
      return ParseError(src + ": the glTF reader (tinygltf) failed: " +
                        (err.empty() ? std::string("no reason given") : err));
    }
    std::vector<std::string> warnings;
    std::size_t start = 0;
    while (start < warn.size()) {
      std::size_t end = warn.find('\n', start);
      if (end == std::string::npos) end = warn.size();
      if (end > start && warnings.size() < 20)
        warnings.push_back(src + ": " + warn.substr(start, end - start));
      start = end + 1;
    }
    return Convert(model, src, binary, std::move(warnings));
  } catch (const std::bad_alloc&) {
    return ParseError(src + ": the glTF reader ran out of memory");
  } catch (const std::exception& e) {
    return ParseError(src + ": the glTF reader (tinygltf) failed: " + e.what());
  }
}

}  // namespace mocapdb
