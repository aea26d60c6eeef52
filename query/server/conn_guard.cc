#include "query/server/conn_guard.h"

#include <poll.h>
#include <sys/socket.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <nlohmann/json.hpp>

namespace mocapdb::server {

namespace {

using GuardClock = std::chrono::steady_clock;

double SecondsSince(GuardClock::time_point t) {
  return std::chrono::duration<double>(GuardClock::now() - t).count();
}

const char* Reason(int status) {
  switch (status) {
    case 408:
      return "Request Timeout";
    case 431:
      return "Request Header Fields Too Large";
    case 503:
      return "Service Unavailable";
    default:
      return "Bad Request";
  }
}

// Waits until fd is ready for `events`, at most `seconds`.
bool WaitFor(int fd, short events, double seconds) {
  const auto t0 = GuardClock::now();
  for (;;) {
    const double left = seconds - SecondsSince(t0);
    if (left <= 0) return false;
    pollfd p{fd, events, 0};
    const int n = poll(&p, 1, static_cast<int>(left * 1000) + 1);
    if (n > 0) return true;
    if (n < 0 && errno != EINTR) return false;
  }
}

void SendAll(int fd, const std::string& bytes) {
  std::size_t at = 0;
  while (at < bytes.size()) {
    const ssize_t n =
        send(fd, bytes.data() + at, bytes.size() - at, MSG_NOSIGNAL);
    if (n <= 0) return;
    at += static_cast<std::size_t>(n);
  }
}

}  // namespace

std::string ErrorJson(const std::string& code, const std::string& message) {
  return nlohmann::json{{"error", {{"code", code}, {"message", message}}}}.dump(
      -1, ' ', false, nlohmann::json::error_handler_t::replace);
}

void RefuseConnection(int fd, int status, const std::string& code,
                      const std::string& message) {
  const std::string body = ErrorJson(code, message);
  std::string head = "HTTP/1.1 " + std::to_string(status) + " " +
                     Reason(status) +
                     "\r\nContent-Type: application/json\r\nContent-Length: " +
                     std::to_string(body.size()) + "\r\nConnection: close\r\n";
  if (status == 503) head += "Retry-After: 1\r\n";
  SendAll(fd, head + "\r\n" + body);
  shutdown(fd, SHUT_WR);
  // Closing with unread bytes would reset the connection, and the client
  // could lose the answer: read what it still sends, boundedly.
  const auto t0 = GuardClock::now();
  std::size_t drained = 0;
  char sink[16384];
  while (SecondsSince(t0) < 1.0 && drained < (std::size_t{32} << 20)) {
    if (!WaitFor(fd, POLLIN, 0.1)) continue;
    const ssize_t n = recv(fd, sink, sizeof sink, MSG_DONTWAIT);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) continue;
      break;
    }
    drained += static_cast<std::size_t>(n);
  }
}

GuardedSocket::GuardedSocket(int fd, const GuardLimits& limits,
                             GuardStats* stats, double read_timeout_s,
                             double write_timeout_s)
    : fd_(fd),
      limits_(limits),
      stats_(stats),
      read_timeout_s_(read_timeout_s),
      write_timeout_s_(write_timeout_s),
      buf_(4096) {}

GuardedSocket::~GuardedSocket() { ReleaseSlot(); }

void GuardedSocket::ReleaseSlot() {
  if (large_) --stats_->large_bodies;
  large_ = false;
}

bool GuardedSocket::WaitForRequest(double idle_s) {
  if (refused_) return false;
  if (buf_at_ < buf_end_) return true;
  if (!WaitFor(fd_, POLLIN, idle_s)) return false;
  char c;
  return recv(fd_, &c, 1, MSG_PEEK | MSG_DONTWAIT) == 1;
}

void GuardedSocket::BeginHead() {
  ReleaseSlot();
  phase_ = Phase::kHead;
  head_bytes_ = 0;
  deadline_ =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(limits_.head_timeout_s));
}

bool GuardedSocket::BeginBody(long long content_length) {
  phase_ = Phase::kBody;
  deadline_ =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(limits_.body_timeout_s));
  if (content_length == 0 ||
      (content_length > 0 && static_cast<unsigned long long>(content_length) <=
                                 limits_.large_body_bytes)) {
    return true;
  }
  if (!large_) {
    if (stats_->large_bodies.fetch_add(1) >= limits_.max_large_bodies) {
      --stats_->large_bodies;
      ++stats_->large_bodies_refused;
      return false;
    }
    large_ = true;
  }
  return true;
}

void GuardedSocket::EndBody() { phase_ = Phase::kHandling; }

void GuardedSocket::Refuse(int status, const std::string& code,
                           const std::string& why) {
  refused_ = true;
  RefuseConnection(fd_, status, code, why);
}

bool GuardedSocket::Readable() const {
  if (refused_) return false;
  return buf_at_ < buf_end_ || WaitFor(fd_, POLLIN, read_timeout_s_);
}

long GuardedSocket::Read(char* out, std::size_t size) {
  if (refused_) return -1;
  if (buf_at_ == buf_end_) {
    // The read timeout bounds each wait; the phase's deadline the sum.
    const bool timed = phase_ == Phase::kHead || phase_ == Phase::kBody;
    double wait = read_timeout_s_;
    if (timed) {
      wait = std::min(
          wait,
          std::chrono::duration<double>(deadline_ - Clock::now()).count());
    }
    if (!WaitFor(fd_, POLLIN, wait)) {
      if (timed && Clock::now() >= deadline_) {
        const bool head = phase_ == Phase::kHead;
        ++(head ? stats_->slow_heads : stats_->slow_bodies);
        const double limit =
            head ? limits_.head_timeout_s : limits_.body_timeout_s;
        Refuse(408, "timeout",
               std::string("the request's ") + (head ? "headers" : "body") +
                   " did not arrive within " +
                   std::to_string(static_cast<int>(limit)) + " s");
      }
      return -1;
    }
    const ssize_t n = recv(fd_, buf_.data(), buf_.size(), 0);
    if (n <= 0) return n;
    buf_at_ = 0;
    buf_end_ = static_cast<std::size_t>(n);
  }
  std::size_t n = std::min(size, buf_end_ - buf_at_);
  if (phase_ == Phase::kHead) {
    // Bytes handed over in the head phase are the head: the library reads
    // it up to the blank line before it asks for the body.
    if (head_bytes_ + n > limits_.max_head_bytes) {
      ++stats_->heads_too_large;
      Refuse(431, "headers_too_large",
             "the request line and headers are larger than " +
                 std::to_string(limits_.max_head_bytes >> 10) + " KiB");
      return -1;
    }
    head_bytes_ += n;
  }
  std::memcpy(out, buf_.data() + buf_at_, n);
  buf_at_ += n;
  return static_cast<long>(n);
}

long GuardedSocket::Write(const char* data, std::size_t size) {
  if (refused_) return static_cast<long>(size);
  std::size_t at = 0;
  while (at < size) {
    if (!WaitFor(fd_, POLLOUT, write_timeout_s_)) return -1;
    const ssize_t n = send(fd_, data + at, size - at, MSG_NOSIGNAL);
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) continue;
    if (n <= 0) return -1;
    at += static_cast<std::size_t>(n);
  }
  return static_cast<long>(size);
}

}  // namespace mocapdb::server
