// FBX and glTF parsed in a child process: the helper executable
// `mocapdb-reader`, built beside `mocapdb`, reads the file's bytes from its
// stdin (a memfd), parses them in-process under RLIMIT_AS / RLIMIT_CPU and
// writes the result to a pipe in a small versioned binary format. The parent
// kills it past the time limit and turns a crash, hang, allocation failure or
// malformed answer into a Status naming the file and the reason.
//
// posix_spawn, not fork: the parent is multi-threaded (ingest parses on N
// threads), and only an exec'd child is safe from its locks and state.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"

namespace mocapdb {

constexpr char kReaderHelperName[] = "mocapdb-reader";

// Where the helper may be: $MOCAPDB_READER (a file) if set, else beside the
// running binary, then the build folder it was built into (tests and
// benchmarks run from subfolders of it).
std::vector<std::string> ReaderHelperPaths();

// Parses in a child under options.timeout_s and options.memory_limit_bytes.
Result<MotionFile> ReadIsolated(std::string_view bytes,
                                std::string_view source_name,
                                MotionFormat format,
                                const MotionReadOptions& options);

// The wire format between child and parent: "MDBREAD1" magic, a version,
// then a Status or a MotionFile; every count and size is checked against
// the bounds of bvh_reader.h and the bytes left before anything is
// allocated. Exposed for tests and the helper.
std::string EncodeReadResult(const Result<MotionFile>& result);
// The child's answer; a malformed answer is kInternal naming what is wrong.
Result<MotionFile> DecodeReadResult(std::string_view bytes,
                                    std::string_view source_name);

// The helper's main: mocapdb-reader --format fbx|gltf --source NAME
// [--base-dir DIR] [--memory BYTES] [--cpu SECONDS] [--fault KIND].
int RunReaderChild(int argc, char** argv);

}  // namespace mocapdb
