#include "engine/io/motion_file.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>

#include "engine/io/fbx_reader.h"
#include "engine/io/gltf_reader.h"
#include "engine/io/isolated_reader.h"

namespace mocapdb {
namespace {

std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view SkipBomAndSpace(std::string_view s) {
  if (s.substr(0, 3) == "\xEF\xBB\xBF") s.remove_prefix(3);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front())))
    s.remove_prefix(1);
  return s;
}

}  // namespace

std::string_view MotionFormatName(MotionFormat format) {
  switch (format) {
    case MotionFormat::kBvh:
      return "bvh";
    case MotionFormat::kFbx:
      return "fbx";
    case MotionFormat::kGltf:
      return "gltf";
  }
  return "unknown";
}

std::optional<MotionFormat> FormatFromExtension(std::string_view path) {
  const std::string ext =
      Lower(std::filesystem::path(std::string(path)).extension().string());
  if (ext == ".bvh") return MotionFormat::kBvh;
  if (ext == ".fbx") return MotionFormat::kFbx;
  if (ext == ".gltf" || ext == ".glb") return MotionFormat::kGltf;
  return std::nullopt;
}

std::optional<MotionFormat> SniffFormat(std::string_view head) {
  if (head.substr(0, 18) == "Kaydara FBX Binary") return MotionFormat::kFbx;
  if (head.substr(0, 4) == "glTF") return MotionFormat::kGltf;
  const std::string_view text = SkipBomAndSpace(head);
  if (Lower(text.substr(0, 9)) == "hierarchy") return MotionFormat::kBvh;
  if (text.substr(0, 5) == "; FBX" ||
      text.find("FBXHeaderExtension") != std::string_view::npos)
    return MotionFormat::kFbx;
  if (!text.empty() && text.front() == '{') return MotionFormat::kGltf;
  return std::nullopt;
}

Result<MotionFile> ParseMotionBytes(std::string_view bytes,
                                    std::string_view source_name,
                                    std::optional<MotionFormat> format,
                                    const MotionReadOptions& options) {
  if (!format) format = SniffFormat(bytes.substr(0, 4096));
  if (!format) {
    return Unsupported(std::string(source_name) +
                       ": not a BVH, FBX or glTF file (its first bytes match "
                       "none of them)");
  }
  MotionFile file;
  file.format = *format;
  if (*format == MotionFormat::kBvh) {
    Result<Motion> m =
        ParseBvh(bytes, source_name, options.bvh, &file.warnings);
    if (!m.ok()) return m.status();
    file.format_detail = "BVH";
    file.clips.push_back(MotionClip{"", std::move(m).value()});
    return file;
  }
  if (options.isolate)
    return ReadIsolated(bytes, source_name, *format, options);
  return ParseInProcess(bytes, source_name, *format, options.base_dir);
}

Result<MotionFile> ParseInProcess(std::string_view bytes,
                                  std::string_view source_name,
                                  MotionFormat format,
                                  const std::string& base_dir) {
  switch (format) {
    case MotionFormat::kFbx:
      return ParseFbx(bytes, source_name);
    case MotionFormat::kGltf:
      return ParseGltf(bytes, source_name, base_dir);
    case MotionFormat::kBvh:
      break;
  }
  return ParseMotionBytes(bytes, source_name, format, MotionReadOptions{});
}

Result<MotionFile> ReadMotionFile(const std::string& path,
                                  const MotionReadOptions& options) {
  Result<std::string> bytes = ReadFileToString(path);
  if (!bytes.ok()) return bytes.status();
  std::optional<MotionFormat> format =
      SniffFormat(std::string_view(*bytes).substr(0, 4096));
  if (!format) format = FormatFromExtension(path);
  if (!options.base_dir.empty())
    return ParseMotionBytes(*bytes, path, format, options);
  MotionReadOptions with_dir = options;
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  with_dir.base_dir = dir.empty() ? "." : dir.string();
  return ParseMotionBytes(*bytes, path, format, with_dir);
}

ClipRef ParseClipRef(const std::string& arg) {
  std::error_code ec;
  const std::size_t hash = arg.rfind('#');
  if (hash == std::string::npos || std::filesystem::exists(arg, ec))
    return ClipRef{arg, ""};
  return ClipRef{arg.substr(0, hash), arg.substr(hash + 1)};
}

Result<const MotionClip*> SelectClip(const MotionFile& file,
                                     std::string_view clip,
                                     std::string_view source_name) {
  auto names = [&] {
    std::string s;
    for (const MotionClip& c : file.clips) {
      if (!s.empty()) s += ", ";
      s += "'" + c.name + "'";
    }
    return s;
  };
  if (clip.empty()) {
    if (file.clips.size() == 1) return &file.clips.front();
    return InvalidArgument(
        std::string(source_name) + " holds " +
        std::to_string(file.clips.size()) +
        " clips; choose one with FILE#CLIP or --clip: " + names());
  }
  for (const MotionClip& c : file.clips)
    if (c.name == clip) return &c;
  for (std::size_t i = 0; i < file.clips.size(); ++i)
    if (std::to_string(i) == clip) return &file.clips[i];
  return NotFound(std::string(source_name) + " has no clip '" +
                  std::string(clip) + "'; its clips: " + names());
}

std::string ClipTakeName(std::string_view file_name, MotionFormat format,
                         std::string_view clip) {
  if (format == MotionFormat::kBvh)
    return std::filesystem::path(std::string(file_name)).stem().string();
  return std::string(file_name) + "#" + std::string(clip);
}

}  // namespace mocapdb
