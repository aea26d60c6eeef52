// Connection limits that cpp-httplib (Debian's 0.11) lacks. It bounds the
// request line (8 KiB, else 414), one header line (8 KiB, else 400) and the
// body (set_payload_max_length, else 413), and each read waits at most the
// read timeout; but it takes any number of header lines, reads a line of
// any length into memory before checking it, and lets a client that sends a
// byte every few seconds hold a worker forever. The server therefore
// serves each connection through a GuardedSocket (its reads and writes),
// which adds:
//  - a request head (request line and headers) of at most max_head_bytes,
//    in within head_timeout_s of the request's start: else 431 or 408;
//  - a body in within body_timeout_s of the head's end: else 408;
//  - at most max_large_bodies bodies above large_body_bytes read at once
//    (past that the server answers 503 before reading the body).
// A refusal is written here, in the API's error shape; the connection then
// reads as ended and what the HTTP library writes after it is dropped.
// Pure sockets; no HTTP library types.
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mocapdb::server {

struct GuardLimits {
  std::size_t max_head_bytes = std::size_t{64} << 10;
  double head_timeout_s = 10;  // a request's start to the end of its head
  double body_timeout_s = 60;  // the end of the head to the end of the body
  // Each holds the body, its copy and the parsed motion: ~11x the body
  // (server_abuse_test measures it).
  int max_large_bodies = 2;
  std::size_t large_body_bytes = std::size_t{1} << 20;
};

struct GuardStats {
  std::atomic<std::int64_t> heads_too_large{0}, slow_heads{0}, slow_bodies{0},
      large_bodies_refused{0};
  std::atomic<int> large_bodies{0};  // being read now
};

// The API's error body: {"error": {"code", "message"}}.
std::string ErrorJson(const std::string& code, const std::string& message);
// Writes a whole HTTP response with that body and Connection: close, stops
// sending, and reads what the client still sends (at most ~1 s and 32 MiB)
// so that it gets the answer rather than a reset. Does not close fd.
void RefuseConnection(int fd, int status, const std::string& code,
                      const std::string& message);

// One connection's reads and writes under the limits; used by one thread.
class GuardedSocket {
 public:
  GuardedSocket(int fd, const GuardLimits& limits, GuardStats* stats,
                double read_timeout_s, double write_timeout_s);
  ~GuardedSocket();  // releases a large-body slot; does not close fd

  // Until the next request's first byte: false when none came within
  // idle_s or the peer closed.
  bool WaitForRequest(double idle_s);
  // A request starts: its head is bounded from here.
  void BeginHead();
  // The head is read; a body of `content_length` bytes follows (0: none,
  // -1: chunked). False: too many large bodies are being read at once.
  bool BeginBody(long long content_length);
  // The body is read; the request is being handled.
  void EndBody();

  // Like recv: bytes, 0 at the end, -1 on a timeout, an error or a
  // refusal (the refusal is answered before it returns).
  long Read(char* out, std::size_t size);
  // Like send, all of it or -1; after a refusal, drops the bytes.
  long Write(const char* data, std::size_t size);
  bool Readable() const;  // bytes buffered, or the socket readable in time
  bool refused() const { return refused_; }
  int fd() const { return fd_; }

 private:
  enum class Phase { kIdle, kHead, kBody, kHandling };
  using Clock = std::chrono::steady_clock;
  void Refuse(int status, const std::string& code, const std::string& why);
  void ReleaseSlot();

  const int fd_;
  const GuardLimits limits_;
  GuardStats* stats_;
  const double read_timeout_s_, write_timeout_s_;
  Phase phase_ = Phase::kIdle;
  Clock::time_point deadline_{};
  std::size_t head_bytes_ = 0;
  bool large_ = false, refused_ = false;
  std::vector<char> buf_;
  std::size_t buf_at_ = 0, buf_end_ = 0;
};

}  // namespace mocapdb::server
