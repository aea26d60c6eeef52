// Helpers for tests that build libraries and drive the mocapdb binary.
#pragma once

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "engine/store/library.h"
#include "indexer/synth.h"

namespace mocapdb {

// Trials of kill -9 during `mocapdb ingest` (ingest_test.cc); with_model
// needs a build that runs LibTorch.
void KillTrials(const std::string& name, int trials, bool with_model);

namespace testing_support {

inline std::string FreshDir(const std::string& name) {
  const std::filesystem::path dir =
      std::filesystem::path(::testing::TempDir()) / "mocapdb_ingest_tests" /
      name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

inline std::string SynthDir(const std::string& name, int takes,
                            std::uint64_t seed, double min_s = 4,
                            double max_s = 10) {
  const std::string dir = FreshDir(name + "_data");
  SynthOptions o;
  o.takes = takes;
  o.seed = seed;
  o.min_seconds = min_s;
  o.max_seconds = max_s;
  auto r = WriteSynthTakes(dir, o);
  EXPECT_TRUE(r.ok()) << r.status().message();
  return dir;
}

inline std::unique_ptr<Library> LibraryAt(
    const std::string& path, LibraryMode mode = LibraryMode::kReadWrite) {
  auto lib = Library::Open(path, mode);
  EXPECT_TRUE(lib.ok()) << lib.status().message();
  return lib.ok() ? std::move(lib).value() : nullptr;
}

// Starts the mocapdb binary with args, output to /dev/null.
inline pid_t Spawn(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  std::string bin = MOCAPDB_BINARY;
  argv.push_back(bin.data());
  std::vector<std::string> copy = args;
  for (std::string& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::fflush(stdout);  // or the child's freopen would flush our buffer
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    execv(bin.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

// SIGKILLs the command `ms` milliseconds after `started` first returns
// true (polled every millisecond; give it a no-op to count from the spawn).
template <typename Started>
void RunAndKill(const std::vector<std::string>& args, int ms,
                Started&& started) {
  const pid_t pid = Spawn(args);
  int status = 0;
  while (!started()) {
    if (waitpid(pid, &status, WNOHANG) == pid) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(ms));
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
}

struct RunResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

inline RunResult RunBinary(const std::vector<std::string>& args) {
  std::string cmd = MOCAPDB_BINARY;
  for (const std::string& a : args) cmd += " '" + a + "'";
  cmd += " 2>&1";
  RunResult r;
  FILE* pipe = popen(cmd.c_str(), "r");
  if (pipe == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, pipe)) > 0)
    r.output.append(buf, n);
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// An empty library at db; with_model registers and activates an untrained
// model that fits the synth skeleton (random weights still encode, which
// is all the consistency tests need).
void PrepareLibrary(const std::string& db, const std::string& data,
                    bool with_model);

// A fixture whose cases share one library, made by the first case to run
// (Derived::MakeShared(), returning whether it worked) rather than in
// SetUpTestSuite: a failure there makes gtest report every case as skipped,
// which ctest counts as passed. Derived::TearDownTestSuite checks Made().
template <class Derived>
class SharedLibraryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!made_) {
      made_ = true;
      suite_ok_ = Derived::MakeShared() && !HasFailure();
    }
    ASSERT_TRUE(suite_ok_) << "the fixture's library could not be made";
  }
  static bool Made() { return made_; }

 private:
  static inline bool made_ = false;
  static inline bool suite_ok_ = false;
};

}  // namespace testing_support
}  // namespace mocapdb
