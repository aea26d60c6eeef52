// Reading any motion file mocapdb supports: BVH, FBX (binary and ASCII 7.1+,
// through Assimp) and glTF 2.0 (.gltf, .glb). A file holds clips: one for a
// BVH, one per animation stack (FBX) or animation (glTF) with keys. Each clip
// comes out as a Motion on the file's own skeleton, sampled at a fixed rate.
//
// Third-party parsers are untrusted code on untrusted files: FBX and glTF are
// parsed in a child process with a time and memory limit (`isolate`), so a
// crash, hang or runaway allocation fails that file only, with the reason.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion.h"

namespace mocapdb {

enum class MotionFormat { kBvh, kFbx, kGltf };  // .gltf and .glb are kGltf

// "bvh", "fbx", "gltf": the take's recorded source format.
std::string_view MotionFormatName(MotionFormat format);

// By extension, case-insensitive: .bvh, .fbx, .gltf, .glb; nullopt otherwise.
std::optional<MotionFormat> FormatFromExtension(std::string_view path);

// By the first bytes of a file (an upload has no trustworthy name): BVH's
// "HIERARCHY", FBX's "Kaydara FBX Binary" or an ASCII FBX header, glTF's
// "glTF" magic or a JSON object. nullopt when none matches.
std::optional<MotionFormat> SniffFormat(std::string_view head);

struct MotionClip {
  // Empty for a BVH; else the clip's name in the file, or its index in the
  // file ("0", "1", ...) when it has none.
  std::string name;
  Motion motion;  // sampled at motion.fps frames per second
};

struct MotionFile {
  MotionFormat format = MotionFormat::kBvh;
  std::string format_detail;  // "BVH", "FBX 7400 binary", "glTF 2.0 (.glb)"
  // What the file states about its units (0 when it states nothing):
  // metres per unit of Motion translations.
  double meters_per_unit = 0;
  // The axes the file states (0 = X, 1 = Y, 2 = Z, with signs): FBX's
  // GlobalSettings, glTF's +Y up and +Z front. Clips come out Y up: a file
  // stating another up axis has its root rotated so that up is +Y.
  int up_axis = 1, up_sign = 1, front_axis = 2, front_sign = 1;
  std::vector<MotionClip> clips;  // file order; a BVH has exactly one
  // Clips skipped and why ("'RESET': one key"), "skeleton, no animation".
  std::vector<std::string> notes;
  std::vector<std::string> warnings;
};

struct MotionReadOptions {
  BvhReadOptions bvh;
  // FBX and glTF are parsed in a child process under these limits; off only
  // for tests and fuzzers that exercise the adapters in-process.
  bool isolate = true;
  double timeout_s = 60;
  std::size_t memory_limit_bytes = std::size_t{4} << 30;
  // Where a .gltf's external buffers are looked up (ReadMotionFile sets it
  // to the file's folder); empty: only embedded buffers are read (uploads).
  std::string base_dir;
  // Tests only: the child misbehaves ("crash", "hang", "oom", "garbage",
  // "exit") so that its failure handling can be checked.
  std::string child_fault_for_tests;
};

// Reads a file of any supported format, chosen by its bytes (then by its
// extension). I/O failures are kIoError; malformed content kParseError with
// "file:line:column: reason" (BVH) or "file: reason"; a format or version
// mocapdb does not read (FBX 6.1, a foreign file) kUnsupported naming it. A
// file whose clips are all skipped is an error naming why.
Result<MotionFile> ReadMotionFile(const std::string& path,
                                  const MotionReadOptions& options = {});

// The same for bytes in memory (an upload); `source_name` prefixes errors.
// With no format given it is sniffed.
Result<MotionFile> ParseMotionBytes(std::string_view bytes,
                                    std::string_view source_name,
                                    std::optional<MotionFormat> format = {},
                                    const MotionReadOptions& options = {});

// FBX or glTF parsed in this process whatever the options say (the reader
// child, fuzzers, and the isolation benchmark's baseline). A BVH is parsed as
// ParseMotionBytes does.
Result<MotionFile> ParseInProcess(std::string_view bytes,
                                  std::string_view source_name,
                                  MotionFormat format,
                                  const std::string& base_dir = "");

// "dir/a.fbx#run" -> {"dir/a.fbx", "run"}. The text after the last '#' is a
// clip name only when the whole argument is not an existing file.
struct ClipRef {
  std::string path, clip;
};
ClipRef ParseClipRef(const std::string& arg);

// The clip named `clip` (or whose index it is). An empty name picks the only
// clip, and is an error listing the clip names when the file has several.
Result<const MotionClip*> SelectClip(const MotionFile& file,
                                     std::string_view clip,
                                     std::string_view source_name);

// The take name of a clip: `bvh_stem` for a BVH ("walk_03"), else the file
// name and the clip ("mannequiny.glb#run").
std::string ClipTakeName(std::string_view file_name, MotionFormat format,
                         std::string_view clip);

}  // namespace mocapdb
