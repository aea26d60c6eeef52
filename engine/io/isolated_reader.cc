#include "engine/io/isolated_reader.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <new>
#include <thread>

#include "engine/motion/bvh_reader.h"

extern char** environ;

#ifndef MOCAPDB_READER_DIR
#define MOCAPDB_READER_DIR ""
#endif

namespace mocapdb {
namespace {

using Clock = std::chrono::steady_clock;

std::string FormatSeconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", s);
  return buf;
}

std::string SignalName(int sig) {
  const char* abbrev = sigabbrev_np(sig);
  return "signal " + std::to_string(sig) +
         (abbrev ? std::string(", SIG") + abbrev : std::string());
}

std::string ParserName(MotionFormat format) {
  return format == MotionFormat::kFbx ? "the FBX parser" : "the glTF parser";
}

class Fd {
 public:
  explicit Fd(int fd = -1) : fd_(fd) {}
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() { Close(); }
  int get() const { return fd_; }
  void Close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_;
};

bool WriteAll(int fd, const char* data, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, data, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    data += w;
    n -= static_cast<std::size_t>(w);
  }
  return true;
}

// The file's bytes in an anonymous memory file: the child's stdin, with no
// pipe to feed (so no deadlock) and no temporary file on disk.
Result<int> BytesToMemfd(std::string_view bytes) {
  const int fd = ::memfd_create("mocapdb-reader-input", MFD_CLOEXEC);
  if (fd < 0)
    return IoError(std::string("memfd_create: ") + std::strerror(errno));
  if (!WriteAll(fd, bytes.data(), bytes.size()) ||
      ::lseek(fd, 0, SEEK_SET) != 0) {
    const int err = errno;
    ::close(fd);
    return IoError(std::string("writing the reader's input: ") +
                   std::strerror(err));
  }
  return fd;
}

struct ChildOutcome {
  std::string out, err_tail;
  int wait_status = 0;
  bool timed_out = false;
  bool too_big = false;
};

// Reads the child's stdout and stderr until both close, or kills it at the
// deadline; then reaps it (a child that closes its output and lingers is
// killed at the deadline too).
ChildOutcome Supervise(pid_t pid, int out_fd, int err_fd, double timeout_s,
                       std::size_t max_out) {
  ChildOutcome o;
  const auto deadline =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(timeout_s));
  pollfd fds[2] = {{out_fd, POLLIN, 0}, {err_fd, POLLIN, 0}};
  char buf[1 << 16];
  int open_fds = 2;
  while (open_fds > 0 && !o.timed_out) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - Clock::now());
    if (left.count() <= 0) {
      o.timed_out = true;
      break;
    }
    const int r = ::poll(
        fds, 2, static_cast<int>(std::min<long long>(left.count(), 1000)));
    if (r < 0 && errno != EINTR) break;
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || !(fds[i].revents & (POLLIN | POLLHUP | POLLERR)))
        continue;
      const ssize_t n = ::read(fds[i].fd, buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        fds[i].fd = -1;
        --open_fds;
        continue;
      }
      if (i == 0) {
        if (o.out.size() + static_cast<std::size_t>(n) > max_out) {
          o.too_big = true;
          o.timed_out = false;
          open_fds = 0;
          break;
        }
        o.out.append(buf, static_cast<std::size_t>(n));
      } else {
        o.err_tail.append(buf, static_cast<std::size_t>(n));
        if (o.err_tail.size() > 4096)
          o.err_tail.erase(0, o.err_tail.size() - 4096);
      }
    }
  }
  if (o.timed_out || o.too_big) ::kill(pid, SIGKILL);
  while (true) {
    const pid_t w = ::waitpid(pid, &o.wait_status, WNOHANG);
    if (w == pid || (w < 0 && errno != EINTR)) break;
    if (Clock::now() >= deadline && !o.timed_out) {
      o.timed_out = true;
      ::kill(pid, SIGKILL);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return o;
}

std::string LastLine(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
  const std::size_t nl = s.rfind('\n');
  return nl == std::string::npos ? s : s.substr(nl + 1);
}

Result<MotionFile> Interpret(const ChildOutcome& o, std::string_view source,
                             MotionFormat format,
                             const MotionReadOptions& opt) {
  const std::string src(source);
  const std::string who = ParserName(format);
  if (o.timed_out)
    return ParseError(src + ": " + who + " took longer than " +
                      FormatSeconds(opt.timeout_s) + " s (stopped)");
  if (o.too_big)
    return ParseError(src + ": " + who +
                      "'s answer grew past the memory limit");
  if (WIFSIGNALED(o.wait_status)) {
    const int sig = WTERMSIG(o.wait_status);
    if (sig == SIGXCPU)
      return ParseError(src + ": " + who + " used more than " +
                        FormatSeconds(std::ceil(opt.timeout_s)) +
                        " s of CPU (stopped)");
    std::string tail = LastLine(o.err_tail);
    return ParseError(src + ": " + who + " crashed (" + SignalName(sig) + ")" +
                      (tail.empty() ? "" : ": " + tail));
  }
  if (!o.out.empty() || WEXITSTATUS(o.wait_status) == 0) {
    Result<MotionFile> r = DecodeReadResult(o.out, source);
    if (r.ok() || r.status().code() != StatusCode::kInternal ||
        WEXITSTATUS(o.wait_status) == 0)
      return r;
  }
  std::string tail = LastLine(o.err_tail);
  return ParseError(src + ": " + who + " exited with code " +
                    std::to_string(WEXITSTATUS(o.wait_status)) +
                    (tail.empty() ? "" : ": " + tail));
}

Result<std::string> FindHelper() {
  std::string tried;
  for (const std::string& p : ReaderHelperPaths()) {
    if (::access(p.c_str(), X_OK) == 0) return p;
    tried += "\n  " + p;
  }
  return NotFound(std::string("the reader helper '") + kReaderHelperName +
                  "' was not found; looked at:" + tried +
                  "\nset MOCAPDB_READER to its path");
}

}  // namespace

std::vector<std::string> ReaderHelperPaths() {
  if (const char* env = std::getenv("MOCAPDB_READER"); env && *env)
    return {env};
  std::vector<std::string> paths;
  std::error_code ec;
  const std::filesystem::path exe =
      std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) paths.push_back((exe.parent_path() / kReaderHelperName).string());
  if (*MOCAPDB_READER_DIR)
    paths.push_back(std::string(MOCAPDB_READER_DIR) + "/" + kReaderHelperName);
  return paths;
}

Result<MotionFile> ReadIsolated(std::string_view bytes, std::string_view source,
                                MotionFormat format,
                                const MotionReadOptions& options) {
  Result<std::string> helper = FindHelper();
  if (!helper.ok()) return helper.status();
  Result<int> memfd = BytesToMemfd(bytes);
  if (!memfd.ok())
    return Status(memfd.status().code(),
                  std::string(source) + ": " + memfd.status().message());
  Fd input(*memfd);
  int out_pipe[2], err_pipe[2];
  if (::pipe2(out_pipe, O_CLOEXEC) != 0)
    return IoError(std::string("pipe: ") + std::strerror(errno));
  Fd out_r(out_pipe[0]), out_w(out_pipe[1]);
  if (::pipe2(err_pipe, O_CLOEXEC) != 0)
    return IoError(std::string("pipe: ") + std::strerror(errno));
  Fd err_r(err_pipe[0]), err_w(err_pipe[1]);

  std::vector<std::string> args = {
      *helper,
      "--format",
      std::string(MotionFormatName(format)),
      "--source",
      std::string(source),
      "--memory",
      std::to_string(options.memory_limit_bytes),
      "--cpu",
      std::to_string(static_cast<long long>(std::ceil(options.timeout_s)) + 1)};
  if (!options.base_dir.empty())
    args.insert(args.end(), {"--base-dir", options.base_dir});
  if (!options.child_fault_for_tests.empty())
    args.insert(args.end(), {"--fault", options.child_fault_for_tests});
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, input.get(), 0);
  posix_spawn_file_actions_adddup2(&actions, out_w.get(), 1);
  posix_spawn_file_actions_adddup2(&actions, err_w.get(), 2);
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, helper->c_str(), &actions, nullptr,
                               argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0)
    return IoError(std::string(source) + ": cannot start the reader helper " +
                   *helper + ": " + std::strerror(rc));
  out_w.Close();
  err_w.Close();
  input.Close();
  const ChildOutcome o =
      Supervise(pid, out_r.get(), err_r.get(), options.timeout_s,
                options.memory_limit_bytes + (1 << 20));
  return Interpret(o, source, format, options);
}

namespace {

void ApplyLimits(std::size_t memory, long long cpu_s) {
#ifndef MOCAPDB_SANITIZED
  // ASan reserves terabytes of shadow address space: a sanitizer build's
  // child runs without the address-space limit (CPU and wall limits stay).
  if (memory > 0) {
    rlimit as{static_cast<rlim_t>(memory), static_cast<rlim_t>(memory)};
    ::setrlimit(RLIMIT_AS, &as);
  }
#else
  (void)memory;
#endif
  if (cpu_s > 0) {
    // SIGXCPU at the soft limit, SIGKILL a second later.
    rlimit cpu{static_cast<rlim_t>(cpu_s), static_cast<rlim_t>(cpu_s + 1)};
    ::setrlimit(RLIMIT_CPU, &cpu);
  }
}

[[noreturn]] void Fault(const std::string& kind, std::size_t memory) {
  if (kind == "crash") ::raise(SIGSEGV);
  if (kind == "hang")
    while (true) ::pause();
  if (kind == "oom") {
    // Past the limit in steps, as a runaway parser would.
    std::vector<std::vector<char>> hold;
    for (std::size_t total = 0; total <= 2 * memory + (1 << 30);
         total += 64 << 20)
      hold.emplace_back(64 << 20, 1);
  }
  if (kind == "garbage") {
    const char junk[] = "MDBREAD1\x01\x00\x00\x00\x01\x07";
    WriteAll(1, junk, sizeof junk);
    std::_Exit(0);
  }
  std::_Exit(3);
}

}  // namespace

int RunReaderChild(int argc, char** argv) {
  std::string format, source = "input", base_dir, fault;
  std::size_t memory = 0;
  long long cpu = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string key = argv[i], value = argv[i + 1];
    if (key == "--format")
      format = value;
    else if (key == "--source")
      source = value;
    else if (key == "--base-dir")
      base_dir = value;
    else if (key == "--memory")
      memory = std::strtoull(value.c_str(), nullptr, 10);
    else if (key == "--cpu")
      cpu = std::strtoll(value.c_str(), nullptr, 10);
    else if (key == "--fault")
      fault = value;
  }
  if (format != "fbx" && format != "gltf") {
    std::fprintf(stderr,
                 "%s: --format fbx|gltf is required (a helper of mocapdb)\n",
                 argc > 0 ? argv[0] : kReaderHelperName);
    return 2;
  }
  ApplyLimits(memory, cpu);
  Result<MotionFile> result = Status(StatusCode::kInternal, "unset");
  try {
    if (!fault.empty()) Fault(fault, memory);
    Result<std::string> bytes = []() -> Result<std::string> {
      std::string all;
      char buf[1 << 16];
      while (true) {
        const ssize_t n = ::read(0, buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0)
          return IoError(std::string("reading input: ") + std::strerror(errno));
        if (n == 0) return all;
        if (all.size() + n > kBvhMaxFileBytes)
          return IoError("input larger than 4 GB");
        all.append(buf, static_cast<std::size_t>(n));
      }
    }();
    if (!bytes.ok()) {
      result = bytes.status();
    } else {
      result = ParseInProcess(
          *bytes, source,
          format == "fbx" ? MotionFormat::kFbx : MotionFormat::kGltf, base_dir);
    }
  } catch (const std::bad_alloc&) {
    result = ParseError(
        source + ": " +
        (format == "fbx" ? "the FBX parser" : "the glTF parser") +
        " ran out of memory (limit " + std::to_string(memory >> 20) + " MiB)");
  }
  const std::string wire = EncodeReadResult(result);
  return WriteAll(1, wire.data(), wire.size()) ? 0 : 1;
}

}  // namespace mocapdb
