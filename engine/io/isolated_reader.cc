#include "engine/io/isolated_reader.h"

#include <fcntl.h>
#include <malloc.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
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

// On the socket: a request is a u32 length and EncodeReadRequest's bytes;
// the answer is a u64 length, its EncodeReadResult bytes at the start of
// the child's answer memfd. The file's bytes are in its input memfd. Both
// memfds live as long as the child, so their pages are reused file after
// file (a page fault costs microseconds on the machines measured).
constexpr std::size_t kMaxRequestBytes = 1 << 20;
constexpr int kInputFd = 3, kAnswerFd = 4;
// A child is retired after this many files, or when it holds more than
// this much memory after one (an idle child keeps its heap).
constexpr int kMaxFilesPerChild = 500;
constexpr long long kMaxIdleRssBytes = 512ll << 20;
// An idle child's answer memfd keeps its largest answer's pages, and our
// buffer its capacity: past these, the child is retired or the buffer
// freed (a long-running server keeps its idle children).
constexpr long long kMaxIdleAnswerBytes = 64ll << 20;
constexpr std::size_t kMaxIdleBufferBytes = 16u << 20;
constexpr std::size_t kMaxIdleChildren = 16;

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
  int Release() {
    const int fd = fd_;
    fd_ = -1;
    return fd;
  }
  void Close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  void Reset(int fd) {
    Close();
    fd_ = fd;
  }

 private:
  int fd_;
};

bool WriteAll(int fd, const char* data, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::send(fd, data, n, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w < 0 && errno == ENOTSOCK) {  // a plain pipe or file
      const ssize_t v = ::write(fd, data, n);
      if (v < 0 && errno == EINTR) continue;
      if (v <= 0) return false;
      data += v;
      n -= static_cast<std::size_t>(v);
      continue;
    }
    if (w <= 0) return false;
    data += w;
    n -= static_cast<std::size_t>(w);
  }
  return true;
}

// Replaces the child's input with the file's bytes (pages reused).
Status WriteInput(int fd, std::string_view bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w = ::pwrite(fd, bytes.data() + done, bytes.size() - done,
                               static_cast<off_t>(done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      return IoError(std::string("writing the reader's input: ") +
                     std::strerror(errno));
    done += static_cast<std::size_t>(w);
  }
  if (::ftruncate(fd, static_cast<off_t>(bytes.size())) != 0)
    return IoError(std::string("sizing the reader's input: ") +
                   std::strerror(errno));
  return Status::Ok();
}

Result<int> MakeMemfd(const char* name) {
  const int fd = ::memfd_create(name, MFD_CLOEXEC);
  if (fd < 0)
    return IoError(std::string("memfd_create: ") + std::strerror(errno));
  return fd;
}

// ---- the parent's side: a pool of persistent children --------------------

struct Child {
  pid_t pid = -1;
  Fd sock;    // our end of the socket that is the child's stdin and stdout
  Fd err;     // the child's stderr, non-blocking
  Fd input;   // the file's bytes (the child has it read-only)
  Fd answer;  // the child writes its answer here; we pread it
  std::string buffer;  // the answer's bytes, capacity kept
  std::size_t memory = 0;
  int files = 0;  // files it has answered
};

// Kills and reaps a child (a healthy idle one exits on EOF as well; SIGKILL
// makes the wait immediate for a stuck one).
void Discard(std::unique_ptr<Child> c) {
  if (!c || c->pid <= 0) return;
  ::kill(c->pid, SIGKILL);
  int status = 0;
  while (::waitpid(c->pid, &status, 0) < 0 && errno == EINTR) {
  }
}

long long ResidentBytes(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/statm");
  long long size = 0, resident = 0;
  if (!(in >> size >> resident)) return 0;
  return resident * ::sysconf(_SC_PAGESIZE);
}

class ReaderPool {
 public:
  // An idle child with this memory limit, or null.
  std::unique_ptr<Child> Take(std::size_t memory) {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = idle_.begin(); it != idle_.end(); ++it) {
      if ((*it)->memory != memory) continue;
      std::unique_ptr<Child> c = std::move(*it);
      idle_.erase(it);
      return c;
    }
    return nullptr;
  }
  // A child that answered its file cleanly goes back, unless it is worn.
  void Give(std::unique_ptr<Child> c) {
    struct stat st {};
    if (c->files >= kMaxFilesPerChild ||
        ResidentBytes(c->pid) > kMaxIdleRssBytes ||
        ::fstat(c->answer.get(), &st) != 0 || st.st_size > kMaxIdleAnswerBytes)
      return Discard(std::move(c));
    if (c->buffer.capacity() > kMaxIdleBufferBytes)
      std::string().swap(c->buffer);
    std::unique_ptr<Child> evicted;
    {
      std::lock_guard<std::mutex> lock(mu_);
      idle_.push_back(std::move(c));
      if (idle_.size() > kMaxIdleChildren) {
        evicted = std::move(idle_.front());
        idle_.erase(idle_.begin());
      }
    }
    Discard(std::move(evicted));
  }
  long long Idle() {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<long long>(idle_.size());
  }
  void Clear() {
    std::vector<std::unique_ptr<Child>> all;
    {
      std::lock_guard<std::mutex> lock(mu_);
      all.swap(idle_);
    }
    for (auto& c : all) Discard(std::move(c));
  }

  std::atomic<long long> spawned{0}, reused{0}, retried{0};

 private:
  std::mutex mu_;
  std::vector<std::unique_ptr<Child>> idle_;
};

// Never destroyed: idle children see EOF and exit when this process does.
ReaderPool& Pool() {
  static ReaderPool* pool = new ReaderPool;
  return *pool;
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

Result<std::unique_ptr<Child>> Spawn(const std::string& helper,
                                     std::size_t memory) {
  int sv[2], ep[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    return IoError(std::string("socketpair: ") + std::strerror(errno));
  Fd mine(sv[0]), theirs(sv[1]);
  if (::pipe2(ep, O_CLOEXEC) != 0)
    return IoError(std::string("pipe: ") + std::strerror(errno));
  Fd err_r(ep[0]), err_w(ep[1]);
  Result<int> in = MakeMemfd("mocapdb-reader-input");
  if (!in.ok()) return in.status();
  Fd input(*in);
  // The child's copy of the input is read-only (its own open file; without
  // /proc, the same one).
  Fd input_ro(::open(("/proc/self/fd/" + std::to_string(input.get())).c_str(),
                     O_RDONLY | O_CLOEXEC));
  if (input_ro.get() < 0)
    input_ro.Reset(::fcntl(input.get(), F_DUPFD_CLOEXEC, 0));
  Result<int> out = MakeMemfd("mocapdb-reader-answer");
  if (!out.ok()) return out.status();
  Fd answer(*out);
  std::vector<std::string> args = {helper, "--serve", "--memory",
                                   std::to_string(memory)};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, theirs.get(), 0);
  posix_spawn_file_actions_adddup2(&actions, theirs.get(), 1);
  posix_spawn_file_actions_adddup2(&actions, err_w.get(), 2);
  posix_spawn_file_actions_adddup2(&actions, input_ro.get(), kInputFd);
  posix_spawn_file_actions_adddup2(&actions, answer.get(), kAnswerFd);
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, helper.c_str(), &actions, nullptr,
                               argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0)
    return IoError("cannot start the reader helper " + helper + ": " +
                   std::strerror(rc));
  ::fcntl(err_r.get(), F_SETFL, ::fcntl(err_r.get(), F_GETFL) | O_NONBLOCK);
  auto c = std::make_unique<Child>();
  c->pid = pid;
  c->memory = memory;
  c->sock.Reset(mine.Release());
  c->err.Reset(err_r.Release());
  c->input.Reset(input.Release());
  c->answer.Reset(answer.Release());
  Pool().spawned++;
  return c;
}

bool SendRequest(int sock, const std::string& request) {
  const std::uint32_t n = static_cast<std::uint32_t>(request.size());
  std::string frame(reinterpret_cast<const char*>(&n), sizeof n);
  frame += request;
  return WriteAll(sock, frame.data(), frame.size());
}

struct Exchange {
  std::string err_tail;    // the answer itself is in Child::buffer
  bool complete = false;   // an answer arrived
  bool timed_out = false;  // the deadline passed first
  bool too_big = false;    // the answer declared more than allowed
  bool gone = false;       // the child closed its socket or died
  int wait_status = 0;     // when gone and reaped
};

void DrainErr(int fd, std::string* tail) {
  char buf[4096];
  while (true) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    tail->append(buf, static_cast<std::size_t>(n));
    if (tail->size() > 4096) tail->erase(0, tail->size() - 4096);
  }
}

// Reads the answer (its length on the socket, its bytes in the answer
// memfd) into c->buffer; a short file leaves a short buffer, which the
// decoder calls malformed.
bool ReadAnswer(Child* c, std::uint64_t n) {
  struct stat st {};
  if (::fstat(c->answer.get(), &st) != 0) n = 0;
  n = std::min<std::uint64_t>(n, static_cast<std::uint64_t>(st.st_size));
  c->buffer.resize(n);
  std::size_t done = 0;
  while (done < n) {
    const ssize_t r = ::pread(c->answer.get(), c->buffer.data() + done,
                              n - done, static_cast<off_t>(done));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    done += static_cast<std::size_t>(r);
  }
  c->buffer.resize(done);
  return true;
}

// Waits for one answer until the deadline, draining stderr; a child that
// goes away is reaped (killed at the deadline if it lingers).
Exchange AwaitAnswer(Child* c, Clock::time_point deadline,
                     std::size_t max_answer) {
  Exchange x;
  char head[sizeof(std::uint64_t)];
  std::size_t have = 0;
  while (!x.complete && !x.gone) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - Clock::now());
    if (left.count() <= 0) {
      x.timed_out = true;
      break;
    }
    pollfd fds[2] = {{c->sock.get(), POLLIN, 0}, {c->err.get(), POLLIN, 0}};
    const int r = ::poll(
        fds, 2, static_cast<int>(std::min<long long>(left.count(), 1000)));
    if (r < 0 && errno != EINTR) break;
    if (r <= 0) continue;
    if (fds[1].revents & POLLIN) DrainErr(c->err.get(), &x.err_tail);
    if (!(fds[0].revents & (POLLIN | POLLHUP | POLLERR))) continue;
    const ssize_t n = ::read(c->sock.get(), head + have, sizeof head - have);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      x.gone = true;
      break;
    }
    have += static_cast<std::size_t>(n);
    if (have < sizeof head) continue;
    std::uint64_t declared = 0;
    std::memcpy(&declared, head, sizeof declared);
    if (declared > max_answer) {
      x.too_big = true;
      return x;
    }
    x.complete = ReadAnswer(c, declared);
  }
  if (x.gone) {
    // Reap it: its exit status says why it went.
    while (true) {
      const pid_t w = ::waitpid(c->pid, &x.wait_status, WNOHANG);
      if (w == c->pid || (w < 0 && errno != EINTR)) break;
      if (Clock::now() >= deadline) {
        x.timed_out = true;
        ::kill(c->pid, SIGKILL);
        ::waitpid(c->pid, &x.wait_status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    DrainErr(c->err.get(), &x.err_tail);
    c->pid = -1;
  }
  return x;
}

std::string LastLine(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
  const std::size_t nl = s.rfind('\n');
  return nl == std::string::npos ? s : s.substr(nl + 1);
}

// A failed exchange as the Status the file gets.
Status Interpret(const Exchange& x, std::string_view source,
                 MotionFormat format, const MotionReadOptions& opt) {
  const std::string src(source);
  const std::string who = ParserName(format);
  if (x.timed_out)
    return ParseError(src + ": " + who + " took longer than " +
                      FormatSeconds(opt.timeout_s) + " s (stopped)");
  if (x.too_big)
    return ParseError(src + ": " + who +
                      "'s answer grew past the memory limit");
  const std::string tail = LastLine(x.err_tail);
  if (WIFSIGNALED(x.wait_status)) {
    const int sig = WTERMSIG(x.wait_status);
    if (sig == SIGXCPU)
      return ParseError(src + ": " + who + " used more than " +
                        FormatSeconds(std::ceil(opt.timeout_s)) +
                        " s of CPU (stopped)");
    return ParseError(src + ": " + who + " crashed (" + SignalName(sig) + ")" +
                      (tail.empty() ? "" : ": " + tail));
  }
  return ParseError(src + ": " + who + " exited with code " +
                    std::to_string(WEXITSTATUS(x.wait_status)) +
                    (tail.empty() ? "" : ": " + tail));
}

struct Attempt {
  Result<MotionFile> result = Status(StatusCode::kInternal, "unset");
  bool reused = false;     // the child had answered files before
  bool timed_out = false;  // not worth a second try
};

// One read in one child (idle from the pool, else started); the child goes
// back to the pool only after a clean answer.
Attempt ReadInChild(const std::string& helper, std::string_view bytes,
                    const std::string& request, std::string_view source,
                    MotionFormat format, const MotionReadOptions& options,
                    bool fresh) {
  Attempt a;
  std::unique_ptr<Child> c;
  if (!fresh) c = Pool().Take(options.memory_limit_bytes);
  if (!c) {
    Result<std::unique_ptr<Child>> s =
        Spawn(helper, options.memory_limit_bytes);
    if (!s.ok()) {
      a.result = Status(s.status().code(),
                        std::string(source) + ": " + s.status().message());
      return a;
    }
    c = std::move(s).value();
  }
  a.reused = c->files > 0;
  if (a.reused) Pool().reused++;
  const auto deadline =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(options.timeout_s));
  std::string stale;
  DrainErr(c->err.get(), &stale);
  if (Status s = WriteInput(c->input.get(), bytes); !s.ok()) {
    a.result = Status(s.code(), std::string(source) + ": " + s.message());
    Discard(std::move(c));
    return a;
  }
  Exchange x;
  if (!SendRequest(c->sock.get(), request)) {
    // It died while idle: reap it for the status.
    ::shutdown(c->sock.get(), SHUT_RDWR);
    x = AwaitAnswer(c.get(), deadline, 0);
  } else {
    x = AwaitAnswer(c.get(), deadline, options.memory_limit_bytes + (1 << 20));
  }
  if (!x.complete) {
    a.timed_out = x.timed_out;
    a.result = Interpret(x, source, format, options);
    Discard(std::move(c));
    return a;
  }
  ++c->files;
  a.result = DecodeReadResult(c->buffer, source);
  if (a.result.ok())
    Pool().Give(std::move(c));
  else
    Discard(std::move(c));  // never reused after a failure
  return a;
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

IsolationStats GetIsolationStats() {
  ReaderPool& p = Pool();
  return IsolationStats{p.spawned.load(), p.reused.load(), p.retried.load(),
                        p.Idle()};
}

void StopIdleReaders() { Pool().Clear(); }

Result<MotionFile> ReadIsolated(std::string_view bytes, std::string_view source,
                                MotionFormat format,
                                const MotionReadOptions& options) {
  Result<std::string> helper = FindHelper();
  if (!helper.ok()) return helper.status();
  ReadRequest q;
  q.format = format;
  q.source = std::string(source);
  q.base_dir = options.base_dir;
  q.cpu_s = static_cast<long long>(std::ceil(options.timeout_s)) + 1;
  q.fault = options.child_fault_for_tests;
  const std::string request = EncodeReadRequest(q);
  Attempt a = ReadInChild(*helper, bytes, request, source, format, options,
                          /*fresh=*/false);
  if (a.result.ok() || !a.reused || a.timed_out) return std::move(a.result);
  // The failure may be a previous file's doing (a corrupted heap, a
  // fragmented address space): the verdict is a fresh child's.
  Pool().retried++;
  return std::move(ReadInChild(*helper, bytes, request, source, format, options,
                               /*fresh=*/true)
                       .result);
}

// ---- the child's side ------------------------------------------------------

namespace {

void ApplyMemoryLimit(std::size_t memory) {
  // The answer memfd may not outgrow the answer the parent accepts (past it:
  // SIGXFSZ, reported as a crash).
  const rlim_t fsize = memory > 0 ? static_cast<rlim_t>(memory) + (1 << 20)
                                  : static_cast<rlim_t>(kBvhMaxFileBytes);
  rlimit fs{fsize, fsize};
  ::setrlimit(RLIMIT_FSIZE, &fs);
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
}

// RLIMIT_CPU counts the process's whole life: this file may use cpu_s more
// than the child has used so far. SIGXCPU (fatal) at the soft limit.
void ApplyCpuLimit(long long cpu_s) {
  if (cpu_s <= 0) return;
  rusage ru{};
  ::getrusage(RUSAGE_SELF, &ru);
  const long long used = ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + 1;
  rlimit cpu{};
  ::getrlimit(RLIMIT_CPU, &cpu);
  rlim_t soft = static_cast<rlim_t>(used + cpu_s);
  if (cpu.rlim_max != RLIM_INFINITY && soft > cpu.rlim_max) soft = cpu.rlim_max;
  cpu.rlim_cur = soft;
  ::setrlimit(RLIMIT_CPU, &cpu);
}

// The answer into the answer memfd (never shrunk: its pages are reused),
// then its length on the socket.
bool WriteFrame(const std::string& wire) {
  std::size_t done = 0;
  while (done < wire.size()) {
    const ssize_t w = ::pwrite(kAnswerFd, wire.data() + done,
                               wire.size() - done, static_cast<off_t>(done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    done += static_cast<std::size_t>(w);
  }
  const std::uint64_t n = wire.size();
  return WriteAll(1, reinterpret_cast<const char*>(&n), sizeof n);
}

[[noreturn]] void Fault(const std::string& kind, std::size_t memory) {
  if (kind == "crash") {
    // The default action, as an uninstrumented parser's crash has (ASan's
    // handler would report it and exit 1).
    ::signal(SIGSEGV, SIG_DFL);
    ::raise(SIGSEGV);
  }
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
    WriteFrame(std::string("MDBREAD1\x01\x00\x00\x00\x01\x07", 10));
    std::_Exit(0);
  }
  std::_Exit(3);
}

// The next request; false at EOF (the parent is done) or on a frame that
// is not ours.
bool ReceiveRequest(std::string* request) {
  auto read_exact = [](char* to, std::size_t n) {
    while (n > 0) {
      const ssize_t r = ::read(0, to, n);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) return false;
      to += r;
      n -= static_cast<std::size_t>(r);
    }
    return true;
  };
  std::uint32_t n = 0;
  if (!read_exact(reinterpret_cast<char*>(&n), sizeof n) ||
      n > kMaxRequestBytes)
    return false;
  request->resize(n);
  return read_exact(request->data(), n);
}

// One request's answer. The input is mapped, not copied.
Result<MotionFile> Serve(const ReadRequest& q, std::size_t memory) {
  struct stat st {};
  if (::fstat(kInputFd, &st) != 0)
    return IoError(q.source + ": the reader got no input");
  const auto size = static_cast<std::size_t>(st.st_size);
  if (size > kBvhMaxFileBytes) return IoError(q.source + ": larger than 4 GB");
  if (!q.fault.empty()) Fault(q.fault, memory);
  if (size == 0) return ParseInProcess("", q.source, q.format, q.base_dir);
  void* p = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, kInputFd, 0);
  if (p == MAP_FAILED)
    return IoError(q.source + ": mapping the input: " + std::strerror(errno));
  Result<MotionFile> r =
      ParseInProcess(std::string_view(static_cast<const char*>(p), size),
                     q.source, q.format, q.base_dir);
  ::munmap(p, size);
  return r;
}

}  // namespace

int RunReaderChild(int argc, char** argv) {
  bool serve = false;
  std::size_t memory = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string key = argv[i];
    if (key == "--serve")
      serve = true;
    else if (key == "--memory" && i + 1 < argc)
      memory = std::strtoull(argv[++i], nullptr, 10);
  }
  if (!serve) {
    std::fprintf(stderr,
                 "%s: a helper of mocapdb (run as: --serve [--memory BYTES] "
                 "on a socket), not a command\n",
                 argc > 0 ? argv[0] : kReaderHelperName);
    return 2;
  }
  ApplyMemoryLimit(memory);
  // Keep freed memory for the next file instead of unmapping it: a page
  // fault costs microseconds here, and a file's buffers are megabytes. An
  // idle child holding too much is retired by the parent.
  ::mallopt(M_MMAP_THRESHOLD, 256 << 20);
  ::mallopt(M_TRIM_THRESHOLD, 512 << 20);
  std::string request;
  while (ReceiveRequest(&request)) {
    Result<ReadRequest> q = DecodeReadRequest(request);
    if (!q.ok()) {
      std::fprintf(stderr, "%s\n", q.status().message().c_str());
      return 2;
    }
    ApplyCpuLimit(q->cpu_s);
    Result<MotionFile> result = Status(StatusCode::kInternal, "unset");
    bool out_of_memory = false;
    try {
      result = Serve(*q, memory);
    } catch (const std::bad_alloc&) {
      out_of_memory = true;
      result = ParseError(q->source + ": " + ParserName(q->format) +
                          " ran out of memory (limit " +
                          std::to_string(memory >> 20) + " MiB)");
    }
    if (!WriteFrame(EncodeReadResult(result))) return 1;
    // The parent discards a child after any failure; it need not wait.
    if (out_of_memory || !result.ok()) return 0;
  }
  return 0;
}

}  // namespace mocapdb
