#include "query/server/server.h"

#include <arpa/inet.h>
#include <malloc.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "engine/io/gltf_writer.h"
#include "engine/io/motion_file.h"
#include "engine/model/canonical_motion.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "query/api_json.h"
#include "query/browse.h"
#include "query/player.h"
#include "query/retarget_export.h"
#include "query/search_query.h"
#include "query/server/bind.h"
#include "query/server/metrics.h"
#include "query/server/shard_rounds.h"
#include "query/server/task_queue.h"
#include "query/server/ui_files.h"
#include "query/web_assets.h"
// Last: <resolv.h>, which it includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace mocapdb::server {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

bool IsLoopbackHost(const std::string& host) {
  if (host == "localhost") return true;
  in_addr v4{};
  if (inet_pton(AF_INET, host.c_str(), &v4) == 1) {
    return (ntohl(v4.s_addr) >> 24) == 127;
  }
  std::string h = host;
  if (h.size() > 2 && h.front() == '[' && h.back() == ']')
    h = h.substr(1, h.size() - 2);
  in6_addr v6{};
  if (inet_pton(AF_INET6, h.c_str(), &v6) == 1) {
    return IN6_IS_ADDR_LOOPBACK(&v6);
  }
  return false;
}

Status CheckExposure(const ServerOptions& o) {
  if (IsLoopbackHost(o.host) || !o.token.empty() || o.insecure)
    return Status::Ok();
  return InvalidArgument(
      "--host " + o.host +
      " is reachable from other machines: give --token TOKEN (clients then "
      "send 'Authorization: Bearer TOKEN'), or --insecure to serve the "
      "library to anyone who can reach it");
}

namespace {

thread_local Clock::time_point t_started{};

std::string Dump(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

void SetJson(httplib::Response& res, int status, const json& j) {
  res.status = status;
  res.set_content(Dump(j), "application/json");
}

void SetError(httplib::Response& res, int status, const std::string& code,
              const std::string& message) {
  SetJson(res, status, {{"error", {{"code", code}, {"message", message}}}});
}

// The HTTP status and error code for a Status from the engine or library.
// Input errors are 4xx; a 500 means a fault on the server's side.
std::pair<int, std::string> HttpError(const Status& s) {
  switch (s.code()) {
    case StatusCode::kInvalidArgument:
      return {400, "invalid_argument"};
    case StatusCode::kParseError:
      return {400, "parse_error"};
    case StatusCode::kUnsupported:
      return {400, "unsupported"};
    case StatusCode::kNotFound:
      return {404, "not_found"};
    default:
      return {500, "internal"};
  }
}

void SetStatusError(httplib::Response& res, const Status& s) {
  const auto [status, code] = HttpError(s);
  SetError(res, status, code, s.message());
}

std::vector<std::string> Split(const std::string& path) {
  std::vector<std::string> out;
  if (path.empty()) return out;
  std::size_t at = 1;  // after the leading '/'
  while (at <= path.size()) {
    const std::size_t next = path.find('/', at);
    out.push_back(path.substr(
        at, next == std::string::npos ? std::string::npos : next - at));
    if (next == std::string::npos) break;
    at = next + 1;
  }
  return out;
}

// The route pattern a path belongs to, for metrics and method checks.
std::string RouteOf(const std::string& path) {
  const std::vector<std::string> s = Split(path);
  if (s.empty() || s[0] != "v1") {
    return UiAsset(path) != nullptr ? "/ (ui)" : "other";
  }
  if (s.size() == 2) {
    for (const char* r :
         {"health", "ready", "metrics", "sessions", "takes", "query"}) {
      if (s[1] == r) return "/v1/" + s[1];
    }
  }
  if (s.size() == 3 && s[1] == "shard" &&
      (s[2] == "neighbours" || s[2] == "align" || s[2] == "place" ||
       s[2] == "far")) {
    return "/v1/shard/" + s[2];
  }
  if (s.size() >= 3 && s[1] == "takes") {
    if (s.size() == 3) return "/v1/takes/{id}";
    if (s.size() == 4 && (s[3] == "motion" || s[3] == "keyframes" ||
                          s[3] == "export.bvh" || s[3] == "export.glb")) {
      return "/v1/takes/{id}/" + s[3];
    }
  }
  return "other";
}

// Constant-time comparison of a presented token with the configured one.
bool SameToken(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const std::size_t n = std::max(a.size(), b.size());
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? a[i] : 0;
    const unsigned char y = i < b.size() ? b[i] : 0;
    diff |= x ^ y;
  }
  return diff == 0;
}

// The engine's request for a parsed query body: the uploaded clip (parsed
// into `upload`, which must outlive it) replaces the take; paths on the
// server never come from a request.
QueryRequest EngineRequest(const QueryBody& body, const Motion& upload) {
  QueryRequest rq = body.request;
  if (!body.bvh.empty()) {
    rq.clip = &upload;
    rq.take.clear();
  }
  rq.clip_path.clear();
  rq.export_dir.clear();
  return rq;
}

// An upload's name for messages: its last path component, printable ASCII,
// at most 80 characters.
std::string SafeName(const std::string& name) {
  std::string base = name.substr(name.find_last_of("/\\") == std::string::npos
                                     ? 0
                                     : name.find_last_of("/\\") + 1);
  std::string out;
  for (char c : base) {
    if (c >= 0x20 && c < 0x7f && out.size() < 80) out += c;
  }
  return out.empty() ? "upload.bvh" : out;
}

std::string FileSafe(std::string s) {
  for (char& c : s) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' &&
        c != '.') {
      c = '_';
    }
  }
  return s;
}

// cpp-httplib's Stream over a GuardedSocket.
class GuardedStream : public httplib::Stream {
 public:
  explicit GuardedStream(GuardedSocket* socket) : s_(socket) {}
  bool is_readable() const override { return s_->Readable(); }
  bool is_writable() const override { return !s_->refused(); }
  ssize_t read(char* ptr, size_t size) override { return s_->Read(ptr, size); }
  ssize_t write(const char* ptr, size_t size) override {
    return s_->Write(ptr, size);
  }
  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    Address(getpeername, ip, port);
  }
  void get_local_ip_and_port(std::string& ip, int& port) const override {
    Address(getsockname, ip, port);
  }
  socket_t socket() const override { return s_->fd(); }

 private:
  template <typename Get>
  void Address(Get get, std::string& ip, int& port) const {
    sockaddr_storage a{};
    socklen_t n = sizeof a;
    port = 0;
    if (get(s_->fd(), reinterpret_cast<sockaddr*>(&a), &n) != 0) return;
    char text[INET6_ADDRSTRLEN] = "";
    if (a.ss_family == AF_INET) {
      const auto* v4 = reinterpret_cast<const sockaddr_in*>(&a);
      inet_ntop(AF_INET, &v4->sin_addr, text, sizeof text);
      port = ntohs(v4->sin_port);
    } else if (a.ss_family == AF_INET6) {
      const auto* v6 = reinterpret_cast<const sockaddr_in6*>(&a);
      inet_ntop(AF_INET6, &v6->sin6_addr, text, sizeof text);
      port = ntohs(v6->sin6_port);
    }
    ip = text;
  }
  GuardedSocket* s_;
};

// The connection being served on this thread (for the handlers' hooks).
thread_local GuardedSocket* t_socket = nullptr;

// cpp-httplib's server with each connection read through a GuardedSocket
// (conn_guard.h): cpp-httplib's keep-alive loop, redone over that socket.
class GuardedHttp : public httplib::Server {
 public:
  GuardLimits limits;
  GuardStats stats;

 private:
  bool process_and_close_socket(socket_t sock) override {
    GuardedSocket socket(
        sock, limits, &stats,
        static_cast<double>(read_timeout_sec_) + read_timeout_usec_ * 1e-6,
        static_cast<double>(write_timeout_sec_) + write_timeout_usec_ * 1e-6);
    GuardedStream stream(&socket);
    t_socket = &socket;
    // The shed lane answers at once: it waits for nobody's request long.
    const double idle = BoundedTaskQueue::InShedLane()
                            ? 1.0
                            : static_cast<double>(keep_alive_timeout_sec_);
    bool ok = false;
    for (std::size_t left = keep_alive_max_count_;
         svr_sock_ != INVALID_SOCKET && left > 0 && socket.WaitForRequest(idle);
         --left) {
      socket.BeginHead();
      bool closed = false;
      ok = process_request(stream, /*close_connection=*/left == 1, closed,
                           nullptr);
      if (!ok || closed || socket.refused()) break;
    }
    t_socket = nullptr;
    shutdown(sock, SHUT_RDWR);
    close(sock);
    return ok;
  }
};

// The declared body of a request: its Content-Length, -1 when chunked, 0
// when none or unreadable (cpp-httplib then answers it).
long long DeclaredBody(const httplib::Request& req) {
  const std::string te = req.get_header_value("Transfer-Encoding");
  if (te.find("chunked") != std::string::npos) return -1;
  const std::string cl = req.get_header_value("Content-Length");
  long long n = 0;
  const auto [end, ec] = std::from_chars(cl.data(), cl.data() + cl.size(), n);
  return ec == std::errc() && end == cl.data() + cl.size() && n > 0 ? n : 0;
}

// Read-only library connections for request threads (a Library is used by
// one thread at a time): borrowed per request, opened as needed.
class LibraryPool {
 public:
  explicit LibraryPool(std::string path) : path_(std::move(path)) {}
  class Lease {
   public:
    Lease(LibraryPool* pool, std::unique_ptr<Library> lib)
        : pool_(pool), lib_(std::move(lib)) {}
    Lease(Lease&&) = default;
    ~Lease() {
      if (lib_) pool_->Return(std::move(lib_));
    }
    Library* operator->() const { return lib_.get(); }
    Library& operator*() const { return *lib_; }

   private:
    LibraryPool* pool_;
    std::unique_ptr<Library> lib_;
  };
  Result<Lease> Acquire() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!free_.empty()) {
        std::unique_ptr<Library> lib = std::move(free_.back());
        free_.pop_back();
        return Lease(this, std::move(lib));
      }
    }
    Result<std::unique_ptr<Library>> lib =
        Library::Open(path_, LibraryMode::kReadOnly);
    if (!lib.ok()) return lib.status();
    return Lease(this, std::move(lib).value());
  }

 private:
  void Return(std::unique_ptr<Library> lib) {
    std::lock_guard<std::mutex> lock(mu_);
    if (free_.size() < 64) free_.push_back(std::move(lib));
  }
  std::string path_;
  std::mutex mu_;
  std::vector<std::unique_ptr<Library>> free_;
};

// cpp-httplib's task queue interface over the bounded pool.
// Where the server finds the current queue (null when there is none).
struct QueueSlot {
  std::mutex mu;
  class HttplibQueue* queue = nullptr;
};

class HttplibQueue : public httplib::TaskQueue {
 public:
  HttplibQueue(int workers, int capacity, std::shared_ptr<QueueStats> stats,
               QueueSlot* slot)
      : queue_(workers, capacity, capacity, std::move(stats)), slot_(slot) {
    std::lock_guard<std::mutex> lock(slot_->mu);
    slot_->queue = this;
  }
  ~HttplibQueue() override {
    std::lock_guard<std::mutex> lock(slot_->mu);
    slot_->queue = nullptr;
  }
  void enqueue(std::function<void()> fn) override {
    queue_.Enqueue(std::move(fn));
  }
  void shutdown() override { queue_.Shutdown(); }
  BoundedTaskQueue& queue() { return queue_; }

 private:
  BoundedTaskQueue queue_;
  QueueSlot* slot_;
};

// The URL parameters of a GET route: each known at most once, none unknown.
Status CheckParams(const httplib::Request& req,
                   std::initializer_list<const char*> known) {
  for (const auto& [key, value] : req.params) {
    bool ok = false;
    for (const char* k : known) ok = ok || key == k;
    if (!ok) {
      std::string list;
      for (const char* k : known)
        list += (list.empty() ? "" : ", ") + std::string(k);
      return InvalidArgument("unknown parameter '" +
                             (IsValidUtf8(key) ? key : "?") + "'" +
                             (list.empty() ? "; this route takes none"
                                           : "; the parameters are " + list));
    }
    if (req.params.count(key) > 1)
      return InvalidArgument("parameter '" + key + "' is given twice");
    if (!IsValidUtf8(value))
      return InvalidArgument("parameter '" + key + "' is not valid UTF-8");
  }
  return Status::Ok();
}

// start= and end= (seconds) of a take's range: [0, duration], start < end.
struct Range {
  double start_s = 0, end_s = 0;
};
Result<Range> ParseRange(const httplib::Request& req, const TakeInfo& take) {
  const double duration = take.num_frames / take.fps;
  Range r{0, duration};
  if (req.has_param("start")) {
    Result<double> v =
        ParseNumber(req.get_param_value("start"), "start", 0, duration);
    if (!v.ok()) return v.status();
    r.start_s = *v;
  }
  if (req.has_param("end")) {
    Result<double> v =
        ParseNumber(req.get_param_value("end"), "end", 0, duration);
    if (!v.ok()) return v.status();
    r.end_s = *v;
  }
  if (r.end_s <= r.start_s) {
    char m[160];
    std::snprintf(m, sizeof m,
                  "end (%g s) must be after start (%g s); the take is %g s",
                  r.end_s, r.start_s, duration);
    return InvalidArgument(m);
  }
  return r;
}

// The take's frames in [start, end), at the take's own rate.
Result<Motion> TrimToRange(const Motion& m, const Range& r) {
  if (m.num_frames < 1) return NotFound("the take has no frames");
  const int begin = std::clamp(static_cast<int>(std::lround(r.start_s * m.fps)),
                               0, m.num_frames - 1);
  const int end = std::clamp(static_cast<int>(std::lround(r.end_s * m.fps)),
                             begin + 1, m.num_frames);
  if (begin == 0 && end == m.num_frames) return m;
  return TrimFrames(m, begin, end);
}

// GET /v1/takes's filters and page.
struct TakesQuery {
  std::string session, label, q;  // q lowercased
  std::optional<std::int64_t> skeleton;
  double min_s = 0, max_s = 1e12;
  std::int64_t limit = 50;
  // The cursor is the last id of the previous page: takes are listed in id
  // order and new takes get larger ids, so pages never repeat or skip a
  // take while others are ingested.
  std::int64_t after = 0;

  bool Matches(const TakeInfo& t) const {
    if (!session.empty() && t.session != session) return false;
    if (skeleton && t.skeleton_id != *skeleton) return false;
    if (t.duration_s() < min_s || t.duration_s() > max_s) return false;
    if (!label.empty()) {
      const std::size_t eq = label.find('=');
      bool any = false;
      for (const Label& l : t.labels) {
        any = any ||
              (eq == std::string::npos ? l.value == label
                                       : l.key == label.substr(0, eq) &&
                                             l.value == label.substr(eq + 1));
      }
      if (!any) return false;
    }
    if (!q.empty()) {
      std::string name = t.session + "/" + t.name;
      for (char& c : name) c = static_cast<char>(std::tolower(c));
      if (name.find(q) == std::string::npos) return false;
    }
    return true;
  }
};

Result<TakesQuery> ParseTakesQuery(const httplib::Request& req,
                                   std::size_t max_text) {
  if (Status s = CheckParams(req, {"session", "label", "q", "skeleton", "min_s",
                                   "max_s", "limit", "cursor"});
      !s.ok()) {
    return s;
  }
  TakesQuery f;
  f.session = req.get_param_value("session");
  f.label = req.get_param_value("label");
  f.q = req.get_param_value("q");
  for (char& c : f.q) c = static_cast<char>(std::tolower(c));
  for (const std::string* text : {&f.session, &f.label, &f.q}) {
    if (text->size() > max_text) {
      return InvalidArgument("a filter is longer than " +
                             std::to_string(max_text) + " bytes");
    }
  }
  const auto number = [&](const char* key, double* out) -> Status {
    if (!req.has_param(key)) return Status::Ok();
    Result<double> v = ParseNumber(req.get_param_value(key), key, 0, 1e9);
    if (!v.ok()) return v.status();
    *out = *v;
    return Status::Ok();
  };
  if (Status s = number("min_s", &f.min_s); !s.ok()) return s;
  if (Status s = number("max_s", &f.max_s); !s.ok()) return s;
  if (req.has_param("skeleton")) {
    Result<std::int64_t> v =
        ParseId(req.get_param_value("skeleton"), "skeleton");
    if (!v.ok()) return v.status();
    f.skeleton = *v;
  }
  if (req.has_param("limit")) {
    Result<std::int64_t> v =
        ParseInteger(req.get_param_value("limit"), "limit", 1, 500);
    if (!v.ok()) return v.status();
    f.limit = *v;
  }
  if (req.has_param("cursor")) {
    Result<std::int64_t> v = ParseId(req.get_param_value("cursor"), "cursor");
    if (!v.ok()) return v.status();
    f.after = *v;
  }
  return f;
}

// Debian's compiled cpp-httplib listens with a backlog of 5
// (CPPHTTPLIB_LISTEN_BACKLOG is fixed in the library), so a burst of new
// connections has SYNs dropped and clients stall a second per retry. A
// second listen() on the bound socket raises it; the socket is found by its
// port, as the library does not expose it.
void RaiseListenBacklog(int port, int backlog) {
  for (int fd = 3; fd < 4096; ++fd) {
    int listening = 0;
    socklen_t len = sizeof listening;
    if (getsockopt(fd, SOL_SOCKET, SO_ACCEPTCONN, &listening, &len) != 0 ||
        !listening) {
      continue;
    }
    sockaddr_storage addr{};
    socklen_t alen = sizeof addr;
    if (getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &alen) != 0)
      continue;
    int p = -1;
    if (addr.ss_family == AF_INET)
      p = ntohs(reinterpret_cast<sockaddr_in*>(&addr)->sin_port);
    if (addr.ss_family == AF_INET6)
      p = ntohs(reinterpret_cast<sockaddr_in6*>(&addr)->sin6_port);
    if (p == port) listen(fd, backlog);
  }
}

}  // namespace

struct Server::Impl {
  ServerOptions options;
  std::unique_ptr<SnapshotKeeper> keeper;
  std::unique_ptr<LibraryPool> pool;
  GuardedHttp http;
  Metrics metrics;
  std::shared_ptr<QueueStats> queue_stats = std::make_shared<QueueStats>();
  QueueSlot queue_slot;
  // Runs fn once on every connection worker (the keeper's warm-up).
  void OnWorkers(std::function<void()> fn);
  int port = 0;
  int threads = 0;
  Clock::time_point started = Clock::now();
  std::thread listener, poller;
  std::atomic<bool> stopping{false}, loaded{false};
  mutable std::mutex wait_mu;
  mutable std::condition_variable wait_cv;

  // ---- plumbing -------------------------------------------------------------
  void Install();
  void Dispatch(const httplib::Request& req, httplib::Response& res);
  void Api(const std::vector<std::string>& seg, const httplib::Request& req,
           httplib::Response& res);
  void PollLoop();

  // ---- routes ---------------------------------------------------------------
  void Health(httplib::Response& res);
  void Ready(httplib::Response& res);
  void MetricsText(httplib::Response& res);
  void Sessions(const httplib::Request& req, httplib::Response& res);
  void Takes(const httplib::Request& req, httplib::Response& res);
  void Take(const std::string& id, const httplib::Request& req,
            httplib::Response& res);
  void MotionRoute(const std::string& id, const httplib::Request& req,
                   httplib::Response& res);
  void Keyframes(const std::string& id, const httplib::Request& req,
                 httplib::Response& res);
  // GET /v1/takes/{id}/export.bvh or export.glb (glb: glTF 2.0 binary).
  void Export(const std::string& id, ExportFormat format,
              const httplib::Request& req, httplib::Response& res);
  void Query(const httplib::Request& req, httplib::Response& res);
  // GET /v1/shard/far[?kind=KEY]: the far calibration's kinds and a
  // kind's samples on this shard's takes, for an exact front.
  void FarSamples(const httplib::Request& req, httplib::Response& res);
  // POST /v1/shard/{neighbours,align,place}: a round of an exact front.
  void ShardRound(const std::string& round, const httplib::Request& req,
                  httplib::Response& res);
  struct ApiError {
    int status;
    std::string code, message;
    std::vector<std::string> clips = {};  // choose_clip: the upload's clips
  };
  // The query's body (and its uploaded clip, parsed), or why not.
  std::optional<ApiError> ReadQuery(const httplib::Request& req,
                                    QueryBody* body, Motion* upload) const;
  // `engine` (may be null) serves a library take from its cache.
  Result<json> ClipJson(const QueryRequest& rq, const std::string& name,
                        const QueryEngine* engine);

  // The take of a path's {id} in the snapshot, or an error response.
  const TakeInfo* TakeOrError(const Snapshot& snap, const std::string& id,
                              httplib::Response& res);
};

void Server::Impl::Install() {
  http.limits = options.guard;
  http.new_task_queue = [this] {
    return new HttplibQueue(threads,
                            options.queue > 0 ? options.queue : 4 * threads,
                            queue_stats, &queue_slot);
  };
  http.set_read_timeout(options.read_timeout_s, 0);
  http.set_write_timeout(options.write_timeout_s, 0);
  http.set_keep_alive_timeout(options.keep_alive_timeout_s);
  http.set_keep_alive_max_count(
      static_cast<std::size_t>(std::max(1, options.keep_alive_max)));
  http.set_payload_max_length(options.max_body_bytes);
  http.set_tcp_nodelay(true);
  http.set_pre_routing_handler(
      [this](const httplib::Request& req, httplib::Response& res) {
        t_started = Clock::now();
        if (BoundedTaskQueue::InShedLane()) {
          res.set_header("Connection", "close");
          res.set_header("Retry-After", "1");
          SetError(res, 503, "busy",
                   "the server has more connections than it serves at once; "
                   "retry shortly");
          return httplib::Server::HandlerResponse::Handled;
        }
        if (!options.token.empty() && req.path.rfind("/v1/", 0) == 0 &&
            req.path != "/v1/health") {
          const std::string auth = req.get_header_value("Authorization");
          if (auth.rfind("Bearer ", 0) != 0 ||
              !SameToken(auth.substr(7), options.token)) {
            res.set_header("WWW-Authenticate", "Bearer");
            SetError(res, 401, "unauthorized",
                     auth.empty() ? "this server needs a token: send "
                                    "'Authorization: Bearer TOKEN'"
                                  : "the token is not this server's");
            return httplib::Server::HandlerResponse::Handled;
          }
        }
        // Last, so that a refused request holds no large-body slot.
        const long long body = DeclaredBody(req);
        if (t_socket != nullptr &&
            !t_socket->BeginBody(
                static_cast<unsigned long long>(body) > options.max_body_bytes
                    ? 0  // cpp-httplib answers 413 without reading it
                    : body)) {
          res.set_header("Connection", "close");
          res.set_header("Retry-After", "1");
          SetError(res, 503, "busy",
                   "the server is reading as many large uploads as it takes "
                   "at once; retry shortly");
          return httplib::Server::HandlerResponse::Handled;
        }
        return httplib::Server::HandlerResponse::Unhandled;
      });
  const auto handler = [this](const httplib::Request& req,
                              httplib::Response& res) { Dispatch(req, res); };
  http.Get(".*", handler);
  http.Post(".*", handler);
  http.Put(".*", handler);
  http.Patch(".*", handler);
  http.Delete(".*", handler);
  // Errors cpp-httplib answers itself (413, a malformed request line, an
  // unknown method) get the API's error shape too.
  http.set_error_handler(httplib::Server::HandlerWithResponse(
      [](const httplib::Request&, httplib::Response& res) {
        if (!res.body.empty())
          return httplib::Server::HandlerResponse::Unhandled;
        switch (res.status) {
          case 413:
            SetError(res, 413, "too_large",
                     "the request body is larger than this server accepts "
                     "(--max-body-mb)");
            break;
          case 404:
            SetError(res, 404, "not_found", "no such route");
            break;
          case 405:
            SetError(res, 405, "method_not_allowed", "no such method here");
            break;
          default:
            SetError(res, res.status, "bad_request",
                     "the request could not be read (HTTP " +
                         std::to_string(res.status) + ")");
        }
        return httplib::Server::HandlerResponse::Handled;
      }));
  http.set_exception_handler(
      [](const httplib::Request&, httplib::Response& res, std::exception_ptr) {
        SetError(res, 500, "internal", "the server failed on this request");
      });
  http.set_logger([this](const httplib::Request& req,
                         const httplib::Response& res) {
    const double s =
        t_started == Clock::time_point{}
            ? 0
            : std::chrono::duration<double>(Clock::now() - t_started).count();
    t_started = {};
    metrics.Record(RouteOf(req.path), req.method.size() <= 8 ? req.method : "?",
                   res.status, s);
  });
}

void Server::Impl::Dispatch(const httplib::Request& req,
                            httplib::Response& res) {
  if (t_socket != nullptr) t_socket->EndBody();
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Referrer-Policy", "no-referrer");
  if (!IsValidUtf8(req.path)) {
    SetError(res, 400, "bad_request", "the path is not valid UTF-8");
    return;
  }
  const std::vector<std::string> seg = Split(req.path);
  if (!seg.empty() && seg[0] == "v1") {
    res.set_header("Cache-Control", "no-store");
    Api(seg, req, res);
    return;
  }
  switch (ServeUiFile(req, res)) {
    case UiFile::kServed:
      return;
    case UiFile::kNotFound:
      return SetError(res, 404, "not_found",
                      "no such page; the UI is at / and the API under /v1");
    case UiFile::kNotGet:
      res.set_header("Allow", "GET");
      return SetError(res, 405, "method_not_allowed",
                      "the UI's files are GET only");
  }
}

void Server::Impl::Api(const std::vector<std::string>& seg,
                       const httplib::Request& req, httplib::Response& res) {
  const std::string route = RouteOf(req.path);
  if (route == "other") {
    SetError(res, 404, "not_found",
             "no route " + req.path.substr(0, 200) +
                 "; see GET /v1/health, /v1/ready, /v1/metrics, "
                 "/v1/sessions, /v1/takes, /v1/takes/{id}[/motion|/keyframes|"
                 "/export.bvh|/export.glb] and POST /v1/query");
    return;
  }
  const bool shard_round =
      route.rfind("/v1/shard/", 0) == 0 && route != "/v1/shard/far";
  const bool post = route == "/v1/query" || shard_round;
  // The export takes a GET, or a POST whose body is the target skeleton.
  const bool export_route = route == "/v1/takes/{id}/export.bvh" ||
                            route == "/v1/takes/{id}/export.glb";
  if (export_route && req.method == "POST") {
    return Export(
        seg[2],
        seg[3] == "export.glb" ? ExportFormat::kGlb : ExportFormat::kBvh, req,
        res);
  }
  if (req.method != (post ? "POST" : "GET") &&
      !(req.method == "HEAD" && !post)) {
    res.set_header("Allow", post ? "POST" : export_route ? "GET, POST" : "GET");
    SetError(
        res, 405, "method_not_allowed",
        route + " takes " + (post ? "POST" : "GET") + ", not " + req.method);
    return;
  }
  if (!post) {
    if (route == "/v1/health") return Health(res);
    if (route == "/v1/ready") return Ready(res);
    if (route == "/v1/metrics") return MetricsText(res);
    if (route == "/v1/shard/far") return FarSamples(req, res);
    if (route == "/v1/sessions") return Sessions(req, res);
    if (route == "/v1/takes") return Takes(req, res);
    if (route == "/v1/takes/{id}") return Take(seg[2], req, res);
    if (route == "/v1/takes/{id}/motion") return MotionRoute(seg[2], req, res);
    if (route == "/v1/takes/{id}/keyframes") return Keyframes(seg[2], req, res);
    if (route == "/v1/takes/{id}/export.bvh")
      return Export(seg[2], ExportFormat::kBvh, req, res);
    if (route == "/v1/takes/{id}/export.glb")
      return Export(seg[2], ExportFormat::kGlb, req, res);
  }
  if (shard_round) return ShardRound(seg[2], req, res);
  return Query(req, res);
}

// ---- routes
// -------------------------------------------------------------------

void Server::Impl::Health(httplib::Response& res) {
  SetJson(res, 200,
          {{"status", "ok"},
           {"uptime_s",
            std::chrono::duration<double>(Clock::now() - started).count()}});
}

void Server::Impl::Ready(httplib::Response& res) {
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  // generation: snapshots this process built; library_generation: the
  // library's own counter (Library::DataVersion) the listings were read at,
  // and engine_generation the one its search windows were (replicas of one
  // PostgreSQL library compare these).
  json j = {{"ready", snap->engine != nullptr},
            {"generation", snap->generation},
            {"library_generation", snap->data_version},
            {"engine_generation", snap->engine_data_version},
            {"sessions", snap->sessions.size()},
            {"takes", snap->takes.size()},
            {"windows", snap->windows}};
  if (!options.engine.shard.whole()) j["shard"] = options.engine.shard.Name();
  if (snap->engine != nullptr) {
    j["model"] = snap->engine->model_id();
    j["engine_open_ms"] = snap->engine_open_ms;
    j["warm_queries"] = snap->warm_queries;
    j["warm_ms"] = snap->warm_ms;
    SetJson(res, 200, j);
    return;
  }
  const bool warming = keeper->stats().warming.load();
  j["warming"] = warming;
  j["error"] = {{"code", "not_ready"},
                {"message", warming ? "the model and indexes are loaded and "
                                      "being warmed by first queries"
                                    : snap->not_ready}};
  SetJson(res, 503, j);
}

void Server::Impl::MetricsText(httplib::Response& res) {
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  const KeeperStats& ks = keeper->stats();
  std::vector<Metrics::Gauge> g = {
      {"mocapdb_ready", "1 when the model and indexes are loaded.",
       snap->engine != nullptr ? 1.0 : 0.0},
      {"mocapdb_uptime_seconds", "Seconds since the server started.",
       std::chrono::duration<double>(Clock::now() - started).count()},
      {"mocapdb_library_sessions", "Sessions in the served snapshot.",
       static_cast<double>(snap->sessions.size())},
      {"mocapdb_library_takes", "Takes in the served snapshot.",
       static_cast<double>(snap->takes.size())},
      {"mocapdb_library_windows", "Windows in the search indexes.",
       static_cast<double>(snap->windows)},
      {"mocapdb_library_generation", "Snapshots built since start.",
       static_cast<double>(snap->generation)},
      {"mocapdb_library_data_version",
       "The library's generation (DataVersion) the served listings were read "
       "at.",
       static_cast<double>(snap->data_version)},
      {"mocapdb_engine_data_version",
       "The library's generation the served search windows were read at.",
       static_cast<double>(snap->engine_data_version)},
      {"mocapdb_library_reloads_total", "Snapshot swaps since start.",
       static_cast<double>(ks.reloads.load())},
      {"mocapdb_library_engine_opens_total",
       "Model and index loads since start.",
       static_cast<double>(ks.engine_opens.load())},
      {"mocapdb_library_reload_failures_total",
       "Reloads that failed (the old snapshot was kept).",
       static_cast<double>(ks.failures.load())},
      {"mocapdb_library_last_reload_ms", "Duration of the last reload.",
       ks.last_reload_ms.load()},
      {"mocapdb_engine_warming",
       "1 while a new engine answers its warm-up queries, unpublished.",
       ks.warming.load() ? 1.0 : 0.0},
      {"mocapdb_engine_warm_queries_total",
       "Warm-up queries run on new engines since start.",
       static_cast<double>(ks.warm_queries.load())},
      {"mocapdb_engine_warm_ms", "What the served engine's warm-up cost.",
       snap->warm_ms},
      {"mocapdb_engine_far_calibrations_on_query",
       "Queries on the served engine that calibrated a far threshold "
       "themselves (0 when the warm-up measured every kind).",
       snap->engine != nullptr
           ? static_cast<double>(snap->engine->far_calibrations_on_query())
           : 0.0},
      {"mocapdb_http_connections_queued", "Connections waiting for a worker.",
       static_cast<double>(queue_stats->queued.load())},
      {"mocapdb_http_connections_active", "Connections being served.",
       static_cast<double>(queue_stats->running.load())},
      {"mocapdb_http_connections_shed_total",
       "Connections answered 503 because the backlog was full.",
       static_cast<double>(queue_stats->shed.load())},
      {"mocapdb_http_workers", "Connection worker threads.",
       static_cast<double>(threads)},
      {"mocapdb_http_heads_too_large_total",
       "Connections answered 431: request line and headers past the bound.",
       static_cast<double>(http.stats.heads_too_large.load())},
      {"mocapdb_http_slow_heads_total",
       "Connections answered 408: headers not in within the head timeout.",
       static_cast<double>(http.stats.slow_heads.load())},
      {"mocapdb_http_slow_bodies_total",
       "Connections answered 408: a body not in within the body timeout.",
       static_cast<double>(http.stats.slow_bodies.load())},
      {"mocapdb_http_large_bodies_refused_total",
       "Requests answered 503: too many large bodies being read at once.",
       static_cast<double>(http.stats.large_bodies_refused.load())},
  };
  res.status = 200;
  res.set_content(metrics.Render(g), "text/plain; version=0.0.4");
}

void Server::Impl::Sessions(const httplib::Request& req,
                            httplib::Response& res) {
  if (Status s = CheckParams(req, {}); !s.ok()) return SetStatusError(res, s);
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  json sessions = json::array();
  for (const SessionInfo& s : snap->sessions) {
    sessions.push_back({{"id", s.id},
                        {"name", s.name},
                        {"subject", s.subject},
                        {"capture_date", s.capture_date},
                        {"notes", s.notes},
                        {"takes", s.takes},
                        {"frames", s.frames},
                        {"seconds", s.seconds}});
  }
  json skeletons = json::array();
  for (const SkeletonFacet& f : snap->skeletons)
    skeletons.push_back(
        {{"id", f.id}, {"joints", f.joints}, {"takes", f.takes}});
  json labels = json::object();
  for (const auto& [key, values] : snap->labels) labels[key] = values;
  SetJson(res, 200,
          {{"sessions", sessions},
           {"skeletons", skeletons},
           {"labels", labels},
           {"takes", snap->takes.size()},
           {"generation", snap->generation}});
}

void Server::Impl::Takes(const httplib::Request& req, httplib::Response& res) {
  Result<TakesQuery> f = ParseTakesQuery(req, options.limits.max_text);
  if (!f.ok()) return SetStatusError(res, f.status());
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  json takes = json::array();
  std::int64_t total = 0, last = 0;
  bool more = false;
  for (const TakeInfo& t : snap->takes) {
    if (!f->Matches(t)) continue;
    ++total;
    if (t.id <= f->after) continue;
    if (static_cast<std::int64_t>(takes.size()) < f->limit) {
      takes.push_back(TakeJson(t));
      last = t.id;
    } else {
      more = true;
    }
  }
  SetJson(res, 200,
          {{"takes", takes},
           {"total", total},
           {"next_cursor", more ? json(std::to_string(last)) : json(nullptr)},
           {"generation", snap->generation},
           {"library_generation", snap->data_version}});
}

const TakeInfo* Server::Impl::TakeOrError(const Snapshot& snap,
                                          const std::string& id,
                                          httplib::Response& res) {
  Result<std::int64_t> v = ParseId(id, "the take id in the path");
  if (!v.ok()) {
    SetStatusError(res, v.status());
    return nullptr;
  }
  const TakeInfo* t = snap.FindTake(*v);
  if (t == nullptr) {
    SetError(res, 404, "not_found",
             "no take with id " + std::to_string(*v) + " in the library");
  }
  return t;
}

void Server::Impl::Take(const std::string& id, const httplib::Request& req,
                        httplib::Response& res) {
  if (Status s = CheckParams(req, {}); !s.ok()) return SetStatusError(res, s);
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  const TakeInfo* t = TakeOrError(*snap, id, res);
  if (t == nullptr) return;
  Result<LibraryPool::Lease> lib = pool->Acquire();
  if (!lib.ok()) return SetStatusError(res, lib.status());
  Result<Skeleton> sk = (*lib)->LoadSkeleton(t->skeleton_id);
  if (!sk.ok()) return SetStatusError(res, sk.status());
  json j = TakeJson(*t);
  j["ingested_at"] = t->ingested_at;
  j["source_bytes"] = t->source_bytes;
  j["skeleton"] = PlayerSkeletonJson(MakePlayerSkeleton(*sk));
  j["skeleton"]["joints"] = sk->num_joints();
  j["keyframes"] = snap->active_model && snap->encoded.count(t->id) > 0;
  j["active_model"] =
      snap->active_model ? json(*snap->active_model) : json(nullptr);
  SetJson(res, 200, j);
}

void Server::Impl::MotionRoute(const std::string& id,
                               const httplib::Request& req,
                               httplib::Response& res) {
  if (Status s = CheckParams(req, {"start", "end", "fps", "format"}); !s.ok())
    return SetStatusError(res, s);
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  const TakeInfo* t = TakeOrError(*snap, id, res);
  if (t == nullptr) return;
  Result<Range> range = ParseRange(req, *t);
  if (!range.ok()) return SetStatusError(res, range.status());
  double fps = t->fps;
  if (req.has_param("fps")) {
    Result<double> v = ParseNumber(req.get_param_value("fps"), "fps", 1,
                                   options.max_motion_fps);
    if (!v.ok()) return SetStatusError(res, v.status());
    fps = *v;
  }
  const std::string format =
      req.has_param("format") ? req.get_param_value("format") : "json";
  if (format != "json" && format != "f32") {
    return SetError(res, 400, "invalid_argument",
                    "format must be json or f32 (little-endian float32 "
                    "[frame][point][xyz])");
  }
  // Checked before any work at 3 values a joint; again once the points
  // (joints and end sites) are known.
  const double frames_out = (range->end_s - range->start_s) * fps + 1;
  if (frames_out * 3 > static_cast<double>(options.max_motion_values)) {
    return SetError(res, 400, "invalid_argument",
                    "that range at that fps is more motion than one reply "
                    "holds: ask for a lower fps or a shorter range");
  }
  Result<LibraryPool::Lease> lib = pool->Acquire();
  if (!lib.ok()) return SetStatusError(res, lib.status());
  Result<Motion> whole = (*lib)->LoadMotion(t->id);
  if (!whole.ok()) return SetStatusError(res, whole.status());
  const UpAxis up = DetectUpAxis(*whole);
  Result<Motion> part = TrimToRange(*whole, *range);
  if (!part.ok()) return SetStatusError(res, part.status());
  if (std::abs(fps - part->fps) > 1e-9) {
    Result<Motion> r = Resample(*part, fps);
    if (!r.ok()) return SetStatusError(res, r.status());
    part = std::move(r);
  }
  const PlayerMotion pm = MakePlayerMotion(*part, up.up);
  if (pm.xyz.size() > options.max_motion_values) {
    return SetError(res, 400, "invalid_argument",
                    "that range at that fps is more motion than one reply "
                    "holds: ask for a lower fps or a shorter range");
  }
  const int start_frame = static_cast<int>(std::lround(range->start_s * fps));
  if (format == "f32") {
    std::string body(pm.xyz.size() * sizeof(float), '\0');
    std::memcpy(body.data(), pm.xyz.data(), body.size());  // x86: little-endian
    res.set_header("X-Mocapdb-Frames", std::to_string(pm.num_frames));
    res.set_header("X-Mocapdb-Points", std::to_string(pm.points));
    res.set_header("X-Mocapdb-Fps", std::to_string(pm.fps));
    res.set_header("X-Mocapdb-Start-Frame", std::to_string(start_frame));
    res.status = 200;
    res.set_content(std::move(body), "application/octet-stream");
    return;
  }
  SetJson(res, 200,
          PlayerMotionJson(t->id, MakePlayerSkeleton(part->skeleton), pm,
                           start_frame));
}

void Server::Impl::Keyframes(const std::string& id, const httplib::Request& req,
                             httplib::Response& res) {
  if (Status s = CheckParams(req, {}); !s.ok()) return SetStatusError(res, s);
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  const TakeInfo* t = TakeOrError(*snap, id, res);
  if (t == nullptr) return;
  if (!snap->active_model) {
    return SetError(res, 404, "not_found",
                    "the library has no active model, so take " +
                        std::to_string(t->id) + " has no key-frames");
  }
  const std::string key = "keyframes/" + std::to_string(t->id) + "/" +
                          std::to_string(*snap->active_model);
  if (std::shared_ptr<const std::string> hit = snap->Cached(key)) {
    res.status = 200;
    res.set_content(*hit, "application/json");
    return;
  }
  Result<LibraryPool::Lease> lib = pool->Acquire();
  if (!lib.ok()) return SetStatusError(res, lib.status());
  Result<TakeSummary> s =
      SummarizeTake(**lib, std::to_string(t->id), snap->active_model);
  if (!s.ok()) return SetStatusError(res, s.status());
  auto body =
      std::make_shared<const std::string>(Dump(KeyframesPlayerJson(*s)));
  snap->Cache(key, body);
  res.status = 200;
  res.set_content(*body, "application/json");
}

void Server::Impl::Export(const std::string& id, ExportFormat format,
                          const httplib::Request& req, httplib::Response& res) {
  if (Status s = CheckParams(req, {"start", "end", "canonical", "onto"});
      !s.ok())
    return SetStatusError(res, s);
  Result<bool> canonical = ParseFlag(
      req.has_param("canonical") ? req.get_param_value("canonical") : "false",
      "canonical");
  if (!canonical.ok()) return SetStatusError(res, canonical.status());
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  const TakeInfo* t = TakeOrError(*snap, id, res);
  if (t == nullptr) return;
  Result<Range> range = ParseRange(req, *t);
  if (!range.ok()) return SetStatusError(res, range.status());
  Result<LibraryPool::Lease> lib = pool->Acquire();
  if (!lib.ok()) return SetStatusError(res, lib.status());
  Result<Motion> whole = (*lib)->LoadMotion(t->id);
  if (!whole.ok()) return SetStatusError(res, whole.status());
  Result<Motion> part = TrimToRange(*whole, *range);
  if (!part.ok()) return SetStatusError(res, part.status());
  // Onto another skeleton: a library take's (?onto=ID) or the body's.
  const bool posted = req.method == "POST";
  const bool onto = posted || req.has_param("onto");
  if (onto && *canonical) {
    return SetError(res, 400, "invalid_argument",
                    "give canonical=true or a target skeleton, not both");
  }
  if (posted && req.has_param("onto")) {
    return SetError(res, 400, "invalid_argument",
                    "give the target skeleton as ?onto=TAKE_ID or as the "
                    "POST body, not both");
  }
  std::string onto_name;
  std::optional<RetargetRig> onto_rig;  // a .glb takes its units and up axis
  if (onto) {
    Result<Motion> character = [&]() -> Result<Motion> {
      if (posted) return CharacterFromBytes(req.body, "the posted skeleton");
      Result<std::int64_t> v =
          ParseId(req.get_param_value("onto"), "onto (a take id)");
      if (!v.ok()) return v.status();
      const TakeInfo* target = snap->FindTake(*v);
      if (target == nullptr) {
        return NotFound("onto: no take with id " + std::to_string(*v) +
                        " in the library");
      }
      onto_name = "_onto_" + FileSafe(target->name);
      return (*lib)->LoadMotion(target->id);
    }();
    if (!character.ok()) {
      if (character.status().code() == StatusCode::kNotFound)
        return SetError(res, 404, "not_found", character.status().message());
      return SetStatusError(res, character.status());
    }
    if (posted) onto_name = "_retargeted";
    Result<RetargetRig> rig = MakeRetargetRig(*character, "target");
    if (!rig.ok()) {
      return SetError(res, 422, "unmappable_skeleton", rig.status().message());
    }
    Result<SkeletonMapping> take_map = (*lib)->TakeMapping(t->id, *whole);
    if (!take_map.ok()) return SetStatusError(res, take_map.status());
    Result<RetargetRig> from = MakeRetargetRig(whole->skeleton, *take_map);
    if (!from.ok()) return SetStatusError(res, from.status());
    part = Retarget(*part, *from, *rig);
    if (!part.ok()) return SetStatusError(res, part.status());
    onto_rig = std::move(rig).value();
  }
  const bool glb = format == ExportFormat::kGlb;
  std::optional<Result<SkeletonMapping>> map;
  if (*canonical || glb) map = (*lib)->TakeMapping(t->id, *whole);
  if (*canonical) {
    if (!map->ok()) return SetStatusError(res, map->status());
    part = CanonicalMotion(*part, **map);
    if (!part.ok()) return SetStatusError(res, part.status());
  }
  std::string body;
  if (glb) {
    // Units and up from the take's mapping (guessed when it has none).
    GltfWriteOptions o =
        *canonical ? GltfOptionsForCanonicalBody()
        : onto_rig ? GltfOptionsForMotion(*part, &onto_rig->mapping)
                   : GltfOptionsForMotion(*whole, map->ok() ? &**map : nullptr);
    o.name = t->name;
    o.extras = {{"take", t->name},
                {"session", t->session},
                {"skeleton", *canonical ? "canonical"
                             : onto_rig ? "character"
                                        : "take"}};
    Result<std::string> bytes = WriteGlb(*part, o);
    if (!bytes.ok()) return SetStatusError(res, bytes.status());
    body = std::move(bytes).value();
  } else {
    body = WriteBvh(*part);
  }
  char span[64];
  std::snprintf(span, sizeof span, "_%.2f-%.2f", range->start_s, range->end_s);
  res.set_header("Content-Disposition",
                 "attachment; filename=\"" + FileSafe(t->session) + "_" +
                     FileSafe(t->name) + span +
                     (*canonical ? "_canonical" : "") + onto_name +
                     ExportExtension(format) + "\"");
  res.status = 200;
  res.set_content(body, glb ? "model/gltf-binary" : "application/octet-stream");
}

// POST /v1/query in stages: read the body (content type, fields, an
// uploaded clip), check readiness, run, shape the answer (and the clip).
// The request is checked before readiness, so a bad one is a 400 even
// while the model loads.
void Server::Impl::Query(const httplib::Request& req, httplib::Response& res) {
  const auto t0 = Clock::now();
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  QueryBody body;
  Motion upload;
  if (std::optional<ApiError> e = ReadQuery(req, &body, &upload)) {
    metrics.CountQuery(false);
    if (!e->clips.empty()) {
      return SetJson(res, e->status,
                     {{"error",
                       {{"code", e->code},
                        {"message", e->message},
                        {"clips", e->clips}}}});
    }
    return SetError(res, e->status, e->code, e->message);
  }
  if (snap->engine == nullptr) {
    metrics.CountQuery(false);
    res.set_header("Retry-After", "1");
    return SetError(res, 503, "not_ready", snap->not_ready);
  }
  const QueryRequest rq = EngineRequest(body, upload);
  Result<QueryResult> r = snap->engine->Run(rq);
  metrics.CountQuery(r.ok());
  if (!r.ok()) {
    const Status& s = r.status();
    if (s.code() == StatusCode::kNotFound) {
      return SetError(res, 400, "unknown_take", s.message());
    }
    return SetStatusError(res, s);
  }
  json j = QueryResultJson(*r);
  j["model"] = snap->engine->model_id();
  j["timings_ms"]["engine_open"] = snap->engine_open_ms;
  j["library"] = {{"generation", snap->generation},
                  {"library_generation", snap->data_version},
                  {"engine_generation", snap->engine_data_version},
                  {"takes", snap->takes.size()},
                  {"windows", snap->windows}};
  if (!options.engine.shard.whole())
    j["library"]["shard"] = options.engine.shard.Name();
  if (body.return_clip) {
    Result<json> clip = ClipJson(rq, SafeName(body.name), snap->engine.get());
    if (!clip.ok()) return SetStatusError(res, clip.status());
    j["clip"] = std::move(*clip);
  }
  j["timings_ms"]["server"] =
      std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  SetJson(res, 200, j);
}

// {"model", "fps", "kinds": [KEY, ...], "library": {..., "engine_generation"}}
// and with ?kind=KEY "samples": [{"take": id, "query": the body of POST
// /v1/query that samples it}], in take order (QueryEngine::FarEligible).
void Server::Impl::FarSamples(const httplib::Request& req,
                              httplib::Response& res) {
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  if (snap->engine == nullptr) {
    res.set_header("Retry-After", "1");
    return SetError(res, 503, "not_ready", snap->not_ready);
  }
  const QueryEngine& engine = *snap->engine;
  json kinds = json::array();
  for (const FarKind& k : engine.FarKinds()) kinds.push_back(FarKindKey(k));
  json out = {{"model", engine.model_id()},
              {"fps", engine.model_fps()},
              {"kinds", kinds},
              {"library",
               {{"takes", snap->takes.size()},
                {"windows", snap->windows},
                {"engine_generation", snap->engine_data_version}}}};
  for (const auto& [key, value] : req.params) {
    if (key != "kind") {
      return SetError(
          res, 400, "invalid_argument",
          "unknown parameter \"" + key.substr(0, 64) + "\"; known: kind");
    }
  }
  if (req.has_param("kind")) {
    Result<FarKind> kind = ParseFarKindKey(req.get_param_value("kind"));
    if (!kind.ok())
      return SetError(res, 400, "invalid_argument", kind.status().message());
    json samples = json::array();
    for (const FarSample& f : engine.FarEligible(*kind)) {
      const QueryRequest& rq = f.request;
      json q = {{"take", rq.take},
                {"exclude_take", rq.exclude_take},
                {"space", search::SpaceName(rq.spaces.front())},
                {"match", rq.match == MatchMode::kWhole ? "whole" : "part"},
                {"refine", rq.refine},
                {"k", rq.k}};
      if (rq.start) q["start_s"] = rq.start->value;
      if (rq.end) q["end_s"] = rq.end->value;
      samples.push_back({{"take", f.take}, {"query", std::move(q)}});
    }
    out["samples"] = std::move(samples);
  }
  SetJson(res, 200, out);
}

// A round of an exact front (query/server/front.cc): {"query": the body
// of POST /v1/query, read as that route reads it, "candidates": [...],
// "plan": {...}}. Any serve answers (a whole library is a shard of one);
// each round prepares and encodes the clip again.
void Server::Impl::ShardRound(const std::string& round,
                              const httplib::Request& req,
                              httplib::Response& res) {
  const auto t0 = Clock::now();
  if (MediaType(req.get_header_value("Content-Type")) != "application/json") {
    return SetError(
        res, 415, "unsupported_media_type",
        "POST /v1/shard/" + round + " takes Content-Type application/json");
  }
  if (Status s = CheckJsonShape(req.body, options.limits.max_json_depth,
                                options.limits.max_json_values * 64);
      !s.ok()) {
    return SetError(res, 400, "bad_json", s.message());
  }
  json j = json::parse(req.body, nullptr, false);
  if (j.is_discarded()) {
    return SetError(res, 400, "bad_json", "the body is not valid JSON");
  }
  if (!j.is_object() || !j.contains("query") || !j["query"].is_object()) {
    return SetError(res, 400, "invalid_argument",
                    "give {\"query\": {the body of POST /v1/query}, ...}");
  }
  for (const auto& [key, value] : j.items()) {
    if (key != "query" && key != "candidates" && key != "plan") {
      return SetError(res, 400, "invalid_argument",
                      "unknown field \"" + key.substr(0, 64) +
                          "\"; known: query, candidates, plan");
    }
  }
  httplib::Request inner;
  inner.body = j["query"].dump();
  inner.set_header("Content-Type", "application/json");
  QueryBody body;
  Motion upload;
  if (std::optional<ApiError> e = ReadQuery(inner, &body, &upload))
    return SetError(res, e->status, e->code, e->message);
  std::vector<QueryCandidate> candidates;
  if (round != "neighbours") {
    Result<std::vector<QueryCandidate>> c =
        CandidatesFromJson(j.contains("candidates") ? j["candidates"] : json());
    if (!c.ok())
      return SetError(res, 400, "invalid_argument", c.status().message());
    candidates = std::move(*c);
  }
  RefinePlan plan;
  if (round == "place") {
    Result<RefinePlan> p =
        PlanFromJson(j.contains("plan") ? j["plan"] : json());
    if (!p.ok())
      return SetError(res, 400, "invalid_argument", p.status().message());
    plan = *p;
  }
  const std::shared_ptr<const Snapshot> snap = keeper->Current();
  if (snap->engine == nullptr) {
    res.set_header("Retry-After", "1");
    return SetError(res, 503, "not_ready", snap->not_ready);
  }
  const QueryRequest rq = EngineRequest(body, upload);
  const QueryEngine& engine = *snap->engine;
  json out;
  const auto fail = [&](const Status& s) {
    if (s.code() == StatusCode::kNotFound)
      return SetError(res, 400, "unknown_take", s.message());
    return SetStatusError(res, s);
  };
  if (round == "neighbours") {
    Result<ShardNeighbours> n = engine.Neighbours(rq);
    if (!n.ok()) return fail(n.status());
    out = NeighboursJson(*n);
    // The player's copy of the clip, for the front's answer (the first
    // round only: every shard reads the clip alike).
    if (body.return_clip) {
      Result<json> clip = ClipJson(rq, SafeName(body.name), &engine);
      if (!clip.ok()) return fail(clip.status());
      out["clip"] = std::move(*clip);
    }
  } else {
    Result<std::vector<QueryCandidate>> done =
        round == "align"
            ? engine.AlignCandidates(rq, std::move(candidates))
            : engine.PlaceCandidates(rq, plan, std::move(candidates));
    if (!done.ok()) return fail(done.status());
    out["candidates"] = CandidatesJson(*done);
    if (round == "align") {
      // The listing Suppress reads of each candidate's take.
      json takes = json::object();
      for (const QueryCandidate& c : *done) {
        if (const TakeInfo* t = engine.ListedTake(c.take))
          takes[std::to_string(c.take)] = TakeListingJson(*t);
      }
      out["takes"] = std::move(takes);
    }
  }
  out["model"] = engine.model_id();
  out["library"] = {{"takes", snap->takes.size()},
                    {"windows", snap->windows},
                    {"engine_generation", snap->engine_data_version}};
  if (!options.engine.shard.whole())
    out["library"]["shard"] = options.engine.shard.Name();
  out["server_ms"] =
      std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  SetJson(res, 200, out);
}

std::optional<Server::Impl::ApiError> Server::Impl::ReadQuery(
    const httplib::Request& req, QueryBody* body, Motion* upload) const {
  const std::string type = MediaType(req.get_header_value("Content-Type"));
  Result<QueryBody> b = InvalidArgument("no body");
  std::optional<MotionFormat> upload_format = MotionFormat::kBvh;
  if (type == "application/json") {
    if (!req.params.empty()) {
      return ApiError{400, "invalid_argument",
                      "with a JSON body, give every field in the body, not "
                      "as URL parameters"};
    }
    b = ParseQueryJsonText(req.body, options.limits);
    if (!b.ok() && b.status().code() == StatusCode::kParseError)
      return ApiError{400, "bad_json", b.status().message()};
    // "file_base64": the bytes say, as they do for an octet-stream.
    if (b.ok() && b->format_from_bytes)
      upload_format = SniffFormat(std::string_view(b->bvh).substr(0, 4096));
  } else if (std::optional<MotionFormat> named; IsUploadType(type, &named)) {
    if (req.body.empty()) {
      return ApiError{400, "invalid_argument", "the uploaded body is empty"};
    }
    b = ParseQueryParams(req.params, req.body, options.limits);
    // The type's format, else the bytes say (an upload has no trusted name).
    upload_format =
        named ? named : SniffFormat(std::string_view(req.body).substr(0, 4096));
  } else {
    return ApiError{
        415, "unsupported_media_type",
        "POST /v1/query takes Content-Type application/json ({\"take\": ID, "
        "\"start_s\": S, \"end_s\": E, ...}), or a motion file as the body: "
        "application/x-bvh, model/gltf-binary, model/gltf+json, or "
        "application/octet-stream (BVH, FBX or glTF, told by its first "
        "bytes); got '" +
            (IsValidUtf8(type) ? type.substr(0, 80) : "?") + "'"};
  }
  if (!b.ok()) return ApiError{400, "invalid_argument", b.status().message()};
  *body = std::move(*b);
  if (!body->bvh.empty()) {
    std::string name = SafeName(body->name);
    // An unnamed upload is named by what its bytes are, for messages.
    if (body->name == "upload.bvh" && upload_format &&
        *upload_format != MotionFormat::kBvh)
      name =
          *upload_format == MotionFormat::kGltf ? "upload.glb" : "upload.fbx";
    if (!upload_format || *upload_format == MotionFormat::kBvh) {
      // A JSON "bvh" field, a BVH body, or bytes that match no format: read
      // as BVH, whose parser says where it stops.
      Result<Motion> m = ParseBvh(body->bvh, name);
      if (!m.ok()) return ApiError{400, "bad_bvh", m.status().message()};
      if (!body->clip.empty()) {
        return ApiError{400, "invalid_argument",
                        name +
                            ": a BVH holds one clip; \"clip\" is for FBX "
                            "and glTF uploads"};
      }
      *upload = std::move(*m);
      return std::nullopt;
    }
    Result<MotionFile> file = ParseMotionBytes(body->bvh, name, upload_format);
    if (!file.ok()) {
      return ApiError{400, "bad_motion_file", file.status().message()};
    }
    if (body->clip.empty() && file->clips.size() > 1) {
      ApiError e{400, "choose_clip", ""};
      for (const MotionClip& c : file->clips) {
        e.message += (e.clips.empty() ? "" : ", ") + ("'" + c.name + "'");
        e.clips.push_back(c.name);
      }
      e.message =
          name + " holds " + std::to_string(e.clips.size()) +
          " clips; choose one with the \"clip\" parameter: " + e.message;
      return e;
    }
    Result<const MotionClip*> clip = SelectClip(*file, body->clip, name);
    if (!clip.ok()) {
      return ApiError{400, "invalid_argument", clip.status().message()};
    }
    *upload = (*clip)->motion;
    if (!(*clip)->name.empty()) body->name = name + "#" + (*clip)->name;
  }
  return std::nullopt;
}

// The queried clip as the player draws it: the range, at most 30 fps.
Result<json> Server::Impl::ClipJson(const QueryRequest& rq,
                                    const std::string& upload_name,
                                    const QueryEngine* engine) {
  Motion shown;
  if (rq.clip != nullptr) {
    shown = *rq.clip;
  } else if (engine != nullptr) {
    // The engine's cached copy: no round trip to the library per query.
    Result<std::shared_ptr<const Motion>> m = engine->TakeMotion(rq.take);
    if (!m.ok()) return m.status();
    shown = **m;
  } else {
    Result<LibraryPool::Lease> lib = pool->Acquire();
    if (!lib.ok()) return lib.status();
    Result<TakeInfo> t = (*lib)->FindTake(rq.take);
    if (!t.ok()) return t.status();
    Result<Motion> m = (*lib)->LoadMotion(t->id);
    if (!m.ok()) return m.status();
    shown = std::move(*m);
  }
  const UpAxis up = DetectUpAxis(shown);
  const Range range{
      rq.start ? rq.start->Seconds(shown.fps) : 0,
      rq.end ? rq.end->Seconds(shown.fps) : shown.num_frames / shown.fps};
  Result<Motion> part = TrimToRange(shown, range);
  if (part.ok() && part->fps > 30) part = Resample(*part, 30);
  if (!part.ok()) return part.status();
  json j = PlayerMotionJson(0, MakePlayerSkeleton(part->skeleton),
                            MakePlayerMotion(*part, up.up), 0);
  j["start_s"] = range.start_s;
  j["name"] = rq.clip != nullptr ? upload_name : rq.take;
  return j;
}

void Server::Impl::OnWorkers(std::function<void()> fn) {
  // The listener creates the queue as it starts; the poller may be first.
  for (int i = 0; i < 500 && !stopping; ++i) {
    {
      std::lock_guard<std::mutex> lock(queue_slot.mu);
      if (queue_slot.queue != nullptr) {
        queue_slot.queue->queue().RunOnEveryWorker(std::move(fn), 30);
        return;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

// ---- lifetime
// -------------------------------------------------------------------

void Server::Impl::PollLoop() {
  bool trim_after_poll = false;
  // Listings first (the library pages work at once), then the model.
  keeper->Refresh(true, false);
  keeper->Refresh(true, true);
  loaded = true;
  wait_cv.notify_all();
  while (!stopping) {
    {
      std::unique_lock<std::mutex> lock(wait_mu);
      wait_cv.wait_for(lock, std::chrono::duration<double>(options.poll_s),
                       [&] { return stopping.load(); });
    }
    if (stopping) break;
    const std::int64_t opens = keeper->stats().engine_opens.load();
    if (trim_after_poll) {
      // The engine replaced a poll ago is freed by now (its last query
      // ended): give its pages back, which glibc's per-thread arenas keep.
      malloc_trim(0);
      trim_after_poll = false;
    }
    keeper->Refresh();
    trim_after_poll = keeper->stats().engine_opens.load() != opens;
  }
}

Server::Server(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Server::~Server() { Stop(); }

namespace {

// glibc gives each thread that allocates under contention an arena of its
// own, up to 8 per core, and keeps what is freed in each: a server's 32+
// workers, LibTorch's threads and each reload's calibration thread spread
// an engine's memory over many arenas that rarely return it. One arena a
// core bounds that (MALLOC_ARENA_MAX in the environment wins).
void BoundMallocArenas() {
  if (std::getenv("MALLOC_ARENA_MAX") != nullptr) return;
  const int cores = static_cast<int>(std::thread::hardware_concurrency());
  mallopt(M_ARENA_MAX, std::max(2, cores));
}

}  // namespace

Result<std::unique_ptr<Server>> Server::Create(const ServerOptions& options) {
  if (Status s = CheckExposure(options); !s.ok()) return s;
  BoundMallocArenas();
  if (options.port < 0 || options.port > 65535)
    return InvalidArgument("--port must be from 0 to 65535");
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->threads =
      options.threads > 0
          ? options.threads
          : std::max(32,
                     8 * static_cast<int>(std::thread::hardware_concurrency()));
  Result<std::unique_ptr<SnapshotKeeper>> keeper = SnapshotKeeper::Open(
      options.library_path, options.engine, options.before_warm,
      [m = impl.get()](std::function<void()> fn) { m->OnWorkers(fn); });
  if (!keeper.ok()) return keeper.status();
  impl->keeper = std::move(keeper).value();
  impl->pool = std::make_unique<LibraryPool>(options.library_path);
  impl->Install();
  return std::unique_ptr<Server>(new Server(std::move(impl)));
}

Status Server::Start() {
  Impl& m = *impl_;
  Result<int> port = BindListener(m.http, m.options.host, m.options.port);
  if (!port.ok()) return port.status();
  m.port = *port;
  RaiseListenBacklog(m.port, 1024);
  m.listener = std::thread([&m] { m.http.listen_after_bind(); });
  m.poller = std::thread([&m] { m.PollLoop(); });
  return Status::Ok();
}

int Server::port() const { return impl_->port; }

bool Server::WaitLoaded(double timeout_s) const {
  std::unique_lock<std::mutex> lock(impl_->wait_mu);
  return impl_->wait_cv.wait_for(
             lock, std::chrono::duration<double>(timeout_s),
             [&] { return impl_->loaded.load() || impl_->stopping.load(); }) &&
         impl_->loaded;
}

Status Server::Refresh() { return impl_->keeper->Refresh(); }

std::shared_ptr<const Snapshot> Server::snapshot() const {
  return impl_->keeper->Current();
}

void Server::Stop() {
  Impl& m = *impl_;
  if (m.stopping.exchange(true)) return;
  m.wait_cv.notify_all();
  m.http.stop();
  if (m.listener.joinable()) m.listener.join();
  if (m.poller.joinable()) m.poller.join();
}

}  // namespace mocapdb::server
