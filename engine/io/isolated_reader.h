// FBX and glTF parsed in a child process: the helper executable
// `mocapdb-reader`, built beside `mocapdb`, serves read requests on a Unix
// socket (its stdin and stdout): each request passes one file's bytes as a
// memfd, the child parses them in-process under RLIMIT_AS and a per-file
// RLIMIT_CPU and answers in a small versioned binary format. The parent
// kills it past the per-file time limit and turns a crash, hang, allocation
// failure or malformed answer into a Status naming the file and the reason.
//
// Children persist: a pool keeps one idle child per reading thread, so a
// batch pays a process start per thread, not per file. A child that failed
// in any way (a parse error included) is killed, never reused; one that had
// read earlier files and fails is retried once in a fresh child (except on a
// timeout), so a file's verdict never depends on the files before it.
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

// How the pool has served reads since the process started (tests, the
// benchmark).
struct IsolationStats {
  long long spawned = 0;  // children started
  long long reused = 0;   // reads served by a child that had read before
  long long retried = 0;  // failures in a reused child read again afresh
  long long idle = 0;     // children idle in the pool now
};
IsolationStats GetIsolationStats();

// Stops the idle children (the next read starts one, as a new process
// would). Reads in flight are not affected.
void StopIdleReaders();

// One read request to the helper: the bytes travel beside it as a memfd.
struct ReadRequest {
  MotionFormat format = MotionFormat::kFbx;
  std::string source, base_dir;
  long long cpu_s = 0;  // CPU seconds this file may use
  std::string fault;    // tests: MotionReadOptions::child_fault_for_tests
};
std::string EncodeReadRequest(const ReadRequest& request);
Result<ReadRequest> DecodeReadRequest(std::string_view bytes);

// The wire format between child and parent: "MDBREAD1" magic, a version,
// then a Status or a MotionFile; every count and size is checked against
// the bounds of bvh_reader.h and the bytes left before anything is
// allocated. Exposed for tests and the helper.
std::string EncodeReadResult(const Result<MotionFile>& result);
// The child's answer; a malformed answer is kInternal naming what is wrong.
Result<MotionFile> DecodeReadResult(std::string_view bytes,
                                    std::string_view source_name);

// The helper's main: mocapdb-reader --serve [--memory BYTES]. Serves
// requests on fd 0 and answers on fd 1 until the parent closes the socket.
int RunReaderChild(int argc, char** argv);

}  // namespace mocapdb
