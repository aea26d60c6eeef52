// `mocapdb serve` under abuse, without a model (so under the sanitizers
// too): malformed request lines, heads of 1 MB, clients sending a byte a
// second, invalid UTF-8, JSON nested 100,000 deep, numbers past a double,
// NaN, reversed ranges, k of 10^9, BVH uploads that declare 2e9 frames or
// hold 100,000 joints, and concurrent uploads at the body limit. Every
// answer is a 4xx or 503 in the API's error shape, within the timeouts; the
// server stays up and its memory bounded.
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "tests/server/server_fixtures.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::ClientFor;
using testing_support::ExpectError;
using testing_support::FreshDir;
using testing_support::JsonOf;
using testing_support::RawExchange;
using testing_support::RunBinary;
using testing_support::StartServer;
using testing_support::SynthDir;
using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The status and JSON body of the first response in raw bytes (status 0
// when there is none).
struct RawReply {
  int status = 0;
  json body;
  std::string text;
};
RawReply ParseReply(const std::string& bytes) {
  RawReply r;
  r.text = bytes.substr(0, 600);
  if (bytes.rfind("HTTP/1.1 ", 0) != 0 || bytes.size() < 12) return r;
  r.status = std::atoi(bytes.c_str() + 9);
  const std::size_t head_end = bytes.find("\r\n\r\n");
  if (head_end == std::string::npos) return r;
  const std::string head = bytes.substr(0, head_end);
  std::size_t length = bytes.size() - head_end - 4;
  const std::size_t cl = head.find("Content-Length: ");
  if (cl != std::string::npos) {
    length = std::min<std::size_t>(length, std::stoul(head.substr(cl + 16)));
  }
  r.body = json::parse(bytes.substr(head_end + 4, length), nullptr, false);
  return r;
}

// A 4xx or 503 whose body is {"error": {"code", "message"}}.
void ExpectRefused(const RawReply& r, const std::string& what) {
  EXPECT_TRUE((r.status >= 400 && r.status < 500) || r.status == 503)
      << what << ": " << r.text;
  ASSERT_TRUE(r.body.is_object()) << what << ": " << r.text;
  ASSERT_TRUE(r.body.contains("error")) << what << ": " << r.text;
  EXPECT_TRUE(r.body["error"]["code"].is_string()) << what;
  EXPECT_FALSE(r.body["error"]["message"].get<std::string>().empty()) << what;
}

// Peak resident memory of this process (server and clients), kB.
long PeakRssKb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::atol(line.c_str() + 6);
  }
  return 0;
}

int OpenDescriptors() {
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator("/proc/self/fd")) {
    (void)e;
    ++n;
  }
  return n;
}

// A BVH of one root and `joints` - 1 children, each under the one before
// (`chain`) or all under the root, with `frames` frames of zeros.
std::string SyntheticBvh(int joints, bool chain, int frames,
                         const std::string& declared_frames = "") {
  std::string s =
      "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 "
      "Xposition Yposition Zposition Zrotation Xrotation "
      "Yrotation\n";
  for (int j = 1; j < joints; ++j) {
    s += "JOINT j" + std::to_string(j) +
         "\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n";
    if (!chain) s += "}\n";
  }
  if (chain) {
    for (int j = 1; j < joints; ++j) s += "}\n";
  }
  s += "}\nMOTION\nFrames: " +
       (declared_frames.empty() ? std::to_string(frames) : declared_frames) +
       "\nFrame Time: 0.033333\n";
  const int channels = 6 + 3 * (joints - 1);
  std::string row;
  for (int c = 0; c < channels; ++c) row += c == 0 ? "0" : " 0";
  row += "\n";
  for (int f = 0; f < frames; ++f) s += row;
  return s;
}

constexpr std::size_t kBodyLimit = std::size_t{8} << 20;
constexpr double kHeadTimeout = 2, kBodyTimeout = 3;

class ServeAbuse : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string tag = "serve_abuse_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, 3, 21, 4, 6));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/false);
    auto r = RunBinary({"ingest", "--db", *db_, "--session", "day1", "--quiet",
                        "--no-encode", *data_});
    ASSERT_EQ(r.exit_code, 0) << r.output;
    server::ServerOptions o;
    o.library_path = *db_;
    o.threads = 8;
    o.read_timeout_s = 2;
    o.keep_alive_timeout_s = 2;
    o.max_body_bytes = kBodyLimit;
    o.guard.head_timeout_s = kHeadTimeout;
    o.guard.body_timeout_s = kBodyTimeout;
    o.guard.max_large_bodies = 2;
    o.guard.large_body_bytes = std::size_t{1} << 20;
    server_ = StartServer(o).release();
    ASSERT_NE(server_, nullptr);
  }
  static void TearDownTestSuite() {
    delete server_;
    std::filesystem::remove_all(*data_);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete db_;
  }
  static int Port() { return server_->port(); }
  static httplib::Result PostJson(const std::string& body) {
    return ClientFor(Port())->Post("/v1/query", body, "application/json");
  }
  static void ExpectHealthy() {
    auto r = ClientFor(Port())->Get("/v1/health");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
  }
  static std::string* data_;
  static std::string* db_;
  static server::Server* server_;
};
std::string* ServeAbuse::data_ = nullptr;
std::string* ServeAbuse::db_ = nullptr;
server::Server* ServeAbuse::server_ = nullptr;

TEST_F(ServeAbuse, MalformedRequestLinesGet4xxInTheErrorShape) {
  const std::vector<std::string> bad = {
      "GET\r\n\r\n",
      "GET /v1/health\r\n\r\n",
      "GET /v1/health HTTP/9.9\r\n\r\n",
      "BREW /v1/health HTTP/1.1\r\n\r\n",
      "GET v1/health HTTP/1.1\r\n\r\n",
      std::string("GET /v1/\0health HTTP/1.1\r\n\r\n",
                  sizeof "GET /v1/\0health HTTP/1.1\r\n\r\n" - 1),
      "\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n",
      "GET /" + std::string(10000, 'a') + " HTTP/1.1\r\n\r\n",
      "GET /v1/takes?limit=%zz HTTP/1.1\r\n\r\n",
      "POST /v1/query HTTP/1.1\r\nContent-Length: -5\r\n\r\n",
      "POST /v1/query HTTP/1.1\r\nContent-Length: 99999999999999999999\r\n\r\n",
      "POST /v1/query HTTP/1.1\r\nTransfer-Encoding: chunked\r\n"
      "Content-Type: application/json\r\n\r\nzz\r\n",
  };
  for (const std::string& request : bad) {
    const auto t0 = Clock::now();
    const RawReply r = ParseReply(RawExchange(Port(), request, 20, true));
    ExpectRefused(r, request.substr(0, 60));
    EXPECT_LT(Since(t0), kHeadTimeout + kBodyTimeout + 2) << request;
  }
  // What cpp-httplib reads leniently, and serves: doubled spaces in the
  // request line, a header line without a colon (skipped).
  for (const char* lenient : {"GET  /v1/health  HTTP/1.1\r\n\r\n",
                              "GET /v1/health HTTP/1.1\r\nno colon\r\n\r\n"}) {
    EXPECT_EQ(ParseReply(RawExchange(Port(), lenient, 20, true)).status, 200)
        << lenient;
  }
  ExpectHealthy();
}

TEST_F(ServeAbuse, HeadsOfAMegabyteAre431AndHeadsUnderTheBoundServe) {
  // One header line of 1 MB, and 1 MB of 20,000 short header lines: both
  // past the 64 KiB bound before cpp-httplib reads them.
  const std::string one_line =
      "GET /v1/health HTTP/1.1\r\nX-Big: " + std::string(1 << 20, 'a') +
      "\r\n\r\n";
  std::string many = "GET /v1/health HTTP/1.1\r\n";
  for (int i = 0; i < 20000; ++i)
    many += "X-H" + std::to_string(i) + ": " + std::string(40, 'b') + "\r\n";
  many += "\r\n";
  for (const std::string* request :
       {&one_line, static_cast<const std::string*>(&many)}) {
    const RawReply r = ParseReply(RawExchange(Port(), *request, 20));
    EXPECT_EQ(r.status, 431) << r.text;
    ExpectRefused(r, "a 1 MB head");
    EXPECT_EQ(r.body["error"]["code"], "headers_too_large");
  }
  // 40 KiB of headers in 8 KiB lines (cpp-httplib's bound on one line) are
  // within both bounds.
  std::string fine = "GET /v1/health HTTP/1.1\r\n";
  for (int i = 0; i < 5; ++i)
    fine += "X-F" + std::to_string(i) + ": " + std::string(8000, 'c') + "\r\n";
  fine += "Connection: close\r\n\r\n";
  EXPECT_EQ(ParseReply(RawExchange(Port(), fine, 20)).status, 200);
  auto m = ClientFor(Port())->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("mocapdb_http_heads_too_large_total "),
            std::string::npos);
  EXPECT_EQ(m->body.find("mocapdb_http_heads_too_large_total 0\n"),
            std::string::npos);
}

// Sends `first`, then `drip` a byte a second until the server closes the
// connection; returns what came back and how long it took.
std::pair<std::string, double> Drip(int port, const std::string& first,
                                    const std::string& drip) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return {"(connect failed)", 0};
  }
  const auto t0 = Clock::now();
  (void)send(fd, first.data(), first.size(), MSG_NOSIGNAL);
  std::string out;
  char buf[4096];
  for (std::size_t i = 0; Since(t0) < 60; ++i) {
    if (i < drip.size() &&
        send(fd, &drip[i], 1, MSG_NOSIGNAL | MSG_DONTWAIT) < 0) {
      break;
    }
    // Wait a second for an answer or the end.
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 1000) > 0) {
      const ssize_t n = recv(fd, buf, sizeof buf, 0);
      if (n <= 0) break;
      out.append(buf, static_cast<std::size_t>(n));
    }
  }
  close(fd);
  return {out, Since(t0)};
}

TEST_F(ServeAbuse, AByteASecondIsCutAtTheHeadOrBodyTimeout) {
  const std::string endless(100, 'x');
  // cpp-httplib alone would wait: each byte comes within its 2 s read
  // timeout. The guard cuts the head at 2 s, the body at 3 s after the head.
  std::vector<std::thread> clients;
  std::vector<std::pair<std::string, double>> got(3);
  clients.emplace_back([&] {
    got[0] = Drip(Port(), "GET /v1/health HTTP/1.1\r\nX-Slow: ", endless);
  });
  clients.emplace_back([&] {
    got[1] = Drip(Port(),
                  "POST /v1/query HTTP/1.1\r\nContent-Type: application/json"
                  "\r\nContent-Length: 100\r\n\r\n",
                  endless);
  });
  // A good request first, then the next one slowly on the same connection.
  clients.emplace_back([&] {
    got[2] = Drip(Port(), "GET /v1/health HTTP/1.1\r\n\r\nGET /v1/health H",
                  endless);
  });
  // Meanwhile the server answers others at once.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto t0 = Clock::now();
  ExpectHealthy();
  EXPECT_LT(Since(t0), 1.0);
  for (std::thread& t : clients) t.join();

  RawReply head = ParseReply(got[0].first);
  EXPECT_EQ(head.status, 408) << head.text;
  ExpectRefused(head, "a slow head");
  EXPECT_LT(got[0].second, kHeadTimeout + 2.5);
  RawReply body = ParseReply(got[1].first);
  EXPECT_EQ(body.status, 408) << body.text;
  ExpectRefused(body, "a slow body");
  EXPECT_LT(got[1].second, kBodyTimeout + 2.5);
  // The first answer is the good request's 200, then a 408 for the second.
  const std::string& kept = got[2].first;
  EXPECT_EQ(kept.rfind("HTTP/1.1 200", 0), 0u) << kept.substr(0, 200);
  const std::size_t second = kept.find("HTTP/1.1 408");
  ASSERT_NE(second, std::string::npos) << kept.substr(0, 400);
  ExpectRefused(ParseReply(kept.substr(second)), "a slow second head");
  EXPECT_LT(got[2].second, kHeadTimeout + 2.5);
  ExpectHealthy();
}

TEST_F(ServeAbuse, InvalidUtf8InPathsQueriesAndJsonIs400) {
  auto c = ClientFor(Port());
  ExpectError(c->Get("/v1/takes/\xff\xfe"), 400, "");
  ExpectError(c->Get("/v1/takes?session=%C3%28"), 400, "invalid_argument");
  ExpectError(c->Get("/v1/takes?q=%ED%A0%80"), 400, "invalid_argument");
  ExpectError(c->Get("/%C0%AF"), 400, "bad_request");  // an overlong '/'
  ExpectError(PostJson("{\"take\": \"\xc3\x28\", \"start_s\": 0}"), 400,
              "bad_json");
  ExpectError(PostJson("{\"take\": 1, \"session\": \"\\udc00\"}"), 400, "");
  ExpectError(
      c->Post("/v1/query?name=%FF%FE", "HIERARCHY\n", "application/x-bvh"), 400,
      "invalid_argument");
  ExpectHealthy();
}

TEST_F(ServeAbuse, JsonNestedDeepOrWideIsRefusedBeforeParsing) {
  for (const std::string& open : {std::string("["), std::string("{\"a\":")}) {
    std::string deep;
    for (int i = 0; i < 100000; ++i) deep += open;
    deep += "1";
    for (int i = 0; i < 100000; ++i) deep += open == "[" ? "]" : "}";
    const auto t0 = Clock::now();
    auto r = PostJson(deep);
    ExpectError(r, 400, "invalid_argument");
    EXPECT_NE(r->body.find("nests deeper than 32"), std::string::npos)
        << r->body.substr(0, 300);
    EXPECT_LT(Since(t0), 5.0);
  }
  std::string wide = "{\"take\": 1, \"x\": [";
  for (int i = 0; i < 500000; ++i) wide += "1,";
  wide += "1]}";
  auto r = PostJson(wide);
  ExpectError(r, 400, "invalid_argument");
  EXPECT_NE(r->body.find("more than 1000 values"), std::string::npos);
  ExpectHealthy();
}

TEST_F(ServeAbuse, NumbersPastADoubleNaNAndReversedRangesAre400) {
  struct Case {
    std::string body, code, says;
  };
  const std::vector<Case> cases = {
      {R"({"take": 1, "start_s": 1e400, "end_s": 2})", "bad_json", "1e400"},
      {R"({"take": 1, "k": 1e400})", "bad_json", "1e400"},
      {R"({"take": 1, "k": -1e400})", "bad_json", ""},
      {R"({"take": 1, "start_s": -1e300})", "invalid_argument", "-1e+300"},
      {R"({"take": 1, "end_s": 1e300})", "invalid_argument", "1e+300"},
      {R"({"take": 1, "start_s": NaN})", "bad_json", ""},
      {R"({"take": 1, "start_s": Infinity})", "bad_json", ""},
      {R"({"take": 1, "start_s": 5, "end_s": 2})", "invalid_argument",
       "\"end_s\" (2) must be after \"start_s\" (5)"},
      {R"({"take": 1, "start_s": 0.25, "end_s": 0.25})", "invalid_argument",
       "(0.25)"},
      {R"({"take": 1, "k": 1000000000})", "invalid_argument",
       "(got 1000000000)"},
      {R"({"take": 1, "k": 18446744073709551615})", "invalid_argument",
       "(got 1.84467e+19)"},
      {R"({"take": 1, "k": 100000000000000000000000})", "invalid_argument",
       "whole number"},
      {R"({"take": 1, "k": 0})", "invalid_argument", "from 1 to 100"},
      {R"({"take": 1, "k": 2.5})", "invalid_argument", "whole number"},
      {R"({"take": -1})", "invalid_argument", ""},
      {R"({"take": 1e400})", "bad_json", ""},
  };
  for (const Case& c : cases) {
    auto r = PostJson(c.body);
    ExpectError(r, 400, c.code);
    if (!r) continue;
    const std::string message = JsonOf(r)["error"]["message"];
    EXPECT_NE(message.find(c.says), std::string::npos)
        << c.body << " -> " << message;
    EXPECT_LT(message.size(), 400u) << message;  // no 300-digit numbers
  }
  // The same as URL parameters with a BVH body, and on the GET routes.
  auto c = ClientFor(Port());
  for (const char* params :
       {"k=1000000000", "k=1e400", "start_s=nan", "start_s=1e400",
        "end_s=-1e300", "start_s=3&end_s=1", "k=0x10"}) {
    auto r = c->Post(std::string("/v1/query?") + params, "HIERARCHY\n",
                     "application/x-bvh");
    ExpectError(r, 400, "invalid_argument");
    if (r) {
      EXPECT_LT(JsonOf(r)["error"]["message"].get<std::string>().size(), 400u);
    }
  }
  const std::string id = std::to_string(
      JsonOf(c->Get("/v1/takes?limit=1"))["takes"][0]["id"].get<int>());
  for (const char* params : {"start=3&end=1", "start=nan", "end=1e400",
                             "fps=1e400", "fps=-1", "start=-1e300"}) {
    auto r = c->Get("/v1/takes/" + id + "/motion?" + params);
    ExpectError(r, 400, "invalid_argument");
    if (r) {
      EXPECT_LT(JsonOf(r)["error"]["message"].get<std::string>().size(), 400u)
          << params;
    }
  }
  ExpectError(c->Get("/v1/takes?limit=1000000000"), 400, "invalid_argument");
  ExpectError(c->Get("/v1/takes?min_s=1e400"), 400, "invalid_argument");
  ExpectError(c->Get("/v1/takes/99999999999999999999"), 400, "");
  ExpectHealthy();
}

TEST_F(ServeAbuse, BvhUploadsThatDeclareTooMuchAre400) {
  auto c = ClientFor(Port());
  // 2,000,000,000 frames declared in a few hundred bytes.
  auto r = c->Post("/v1/query", SyntheticBvh(2, false, 1, "2000000000"),
                   "application/x-bvh");
  ExpectError(r, 400, "bad_bvh");
  // A count of frames the bytes cannot hold.
  r = c->Post("/v1/query", SyntheticBvh(2, false, 1, "90000000"),
              "application/x-bvh");
  ExpectError(r, 400, "bad_bvh");
  // 100,000 joints, all under the root (7 MB) and each under the one
  // before: past the reader's 4,096 joints and 512 levels.
  for (bool chain : {false, true}) {
    const std::string bvh = SyntheticBvh(100000, chain, 0, "1");
    ASSERT_LT(bvh.size(), kBodyLimit);
    const auto t0 = Clock::now();
    r = c->Post("/v1/query", bvh, "application/x-bvh");
    ExpectError(r, 400, "bad_bvh");
    EXPECT_LT(Since(t0), 10.0);
  }
  // The same inside JSON.
  r = c->Post("/v1/query",
              json{{"bvh", SyntheticBvh(2, false, 1, "2000000000")}}.dump(),
              "application/json");
  ExpectError(r, 400, "bad_bvh");
  ExpectHealthy();
}

TEST_F(ServeAbuse, ConcurrentUploadsAtTheBodyLimitStayBounded) {
  // A valid BVH just under the 8 MiB limit: parsed whole (a Motion of
  // ~60,000 frames x 22 joints), then 503 not_ready (no model here).
  std::string bvh = SyntheticBvh(22, false, 1);
  const std::size_t row = bvh.size() - SyntheticBvh(22, false, 0).size();
  const int frames = static_cast<int>((kBodyLimit - 4096) / row);
  bvh = SyntheticBvh(22, false, frames);
  ASSERT_LT(bvh.size(), kBodyLimit);
  const std::string request =
      "POST /v1/query HTTP/1.1\r\nContent-Type: application/x-bvh\r\n"
      "Connection: close\r\nContent-Length: " +
      std::to_string(bvh.size()) + "\r\n\r\n" + bvh;
  const std::string over =
      "POST /v1/query HTTP/1.1\r\nContent-Type: application/x-bvh\r\n"
      "Content-Length: " +
      std::to_string(kBodyLimit + 1) + "\r\n\r\n" + bvh;

  const int fds_before = OpenDescriptors();
  const long rss_before = PeakRssKb();
  constexpr int kClients = 24, kRounds = 3;
  std::atomic<int> not_ready{0}, busy{0}, too_large{0}, wrong{0};
  std::vector<std::thread> clients;
  const auto t0 = Clock::now();
  for (int t = 0; t < kClients; ++t) {
    clients.emplace_back([&, t] {
      for (int i = 0; i < kRounds; ++i) {
        // Every request shares one buffer: the clients add no copies.
        const RawReply r =
            ParseReply(RawExchange(Port(), t % 6 == 5 ? over : request, 30));
        if (r.status == 503 && r.body.is_object() &&
            r.body["error"]["code"] == "not_ready") {
          ++not_ready;
        } else if (r.status == 503 && r.body.is_object() &&
                   r.body["error"]["code"] == "busy") {
          ++busy;
        } else if (r.status == 413) {
          ++too_large;
        } else {
          ++wrong;
          ADD_FAILURE() << r.text;
        }
      }
    });
  }
  for (std::thread& th : clients) th.join();
  const double seconds = Since(t0);
  const long rss_after = PeakRssKb();
  // Measured here (Release, 2 cores, 8 workers, 2 large-body slots): 24
  // clients x 3 rounds of 8 MiB in 13 s; the peak grew by 187 MB (70 MB
  // before): ~90 MB a slot (the body, its copy, the parsed motion of
  // 60,000 frames). Without the slots each of the 8 workers would hold one
  // at once. The bound leaves a 2x margin over the measured growth.
  std::printf("concurrent uploads: %.1f s, peak RSS %ld -> %ld kB (+%ld)\n",
              seconds, rss_before, rss_after, rss_after - rss_before);
  RecordProperty("peak_rss_growth_kb", std::to_string(rss_after - rss_before));
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_GT(not_ready.load(), 0);
  EXPECT_EQ(not_ready + busy + too_large, kClients * kRounds);
  EXPECT_EQ(too_large.load(), 4 * kRounds);
#if !defined(__SANITIZE_ADDRESS__)
  EXPECT_LT(rss_after - rss_before, 400 * 1024);
#endif
  ExpectHealthy();
  // No descriptor is left behind (the guard's watch copies included); the
  // server may still be closing the last connections.
  for (int i = 0; i < 50 && OpenDescriptors() > fds_before + 2; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_LE(OpenDescriptors(), fds_before + 2);
}

TEST(ServeGuardedSocket, BoundsTheHeadInBytesAndTime) {
  server::GuardLimits limits;
  limits.max_head_bytes = 1024;
  limits.head_timeout_s = 0.5;
  server::GuardStats stats;
  int sv[2];
  ASSERT_EQ(socketpair(AF_UNIX, SOCK_STREAM, 0, sv), 0);
  {
    server::GuardedSocket g(sv[0], limits, &stats, 5, 5);
    const std::string head = "GET / HTTP/1.1\r\nHost: x\r\n\r\nbody";
    ASSERT_EQ(send(sv[1], head.data(), head.size(), 0),
              static_cast<ssize_t>(head.size()));
    ASSERT_TRUE(g.WaitForRequest(1));
    g.BeginHead();
    char c[64];
    std::string got;
    for (int i = 0; i < 27; ++i) {  // as cpp-httplib reads a head
      ASSERT_EQ(g.Read(c, 1), 1);
      got += c[0];
    }
    EXPECT_EQ(got, "GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    ASSERT_TRUE(g.BeginBody(4));
    EXPECT_EQ(g.Read(c, sizeof c), 4);
    g.EndBody();
    // The next head stalls half-way: refused with a 408 at the deadline.
    ASSERT_EQ(send(sv[1], "GET / HT", 8, 0), 8);
    ASSERT_TRUE(g.WaitForRequest(1));
    g.BeginHead();
    const auto t0 = Clock::now();
    long n = 0;
    while ((n = g.Read(c, 1)) == 1) {
    }
    EXPECT_EQ(n, -1);
    EXPECT_TRUE(g.refused());
    EXPECT_GE(Since(t0), 0.45);
    EXPECT_LT(Since(t0), 2.5);
    EXPECT_EQ(stats.slow_heads.load(), 1);
    // Writes after the refusal are dropped.
    EXPECT_EQ(g.Write("HTTP/1.1 400", 12), 12);
  }
  char reply[512];
  const ssize_t got = recv(sv[1], reply, sizeof reply, 0);
  ASSERT_GT(got, 0);
  EXPECT_EQ(std::string(reply, 12), "HTTP/1.1 408");
  EXPECT_EQ(std::string(reply, static_cast<std::size_t>(got)).find("400"),
            std::string::npos);
  close(sv[0]);
  close(sv[1]);

  ASSERT_EQ(socketpair(AF_UNIX, SOCK_STREAM, 0, sv), 0);
  {
    server::GuardedSocket g(sv[0], limits, &stats, 5, 5);
    const std::string big = "GET / HTTP/1.1\r\nX: " + std::string(2000, 'a');
    ASSERT_EQ(send(sv[1], big.data(), big.size(), 0),
              static_cast<ssize_t>(big.size()));
    g.BeginHead();
    char c;
    long read = 0;
    while (g.Read(&c, 1) == 1) ++read;
    EXPECT_EQ(read, 1024);
    EXPECT_EQ(stats.heads_too_large.load(), 1);
  }
  close(sv[0]);
  close(sv[1]);
  // Large bodies take a slot each, up to the bound, released at the end.
  limits.max_large_bodies = 1;
  limits.large_body_bytes = 100;
  {
    server::GuardedSocket a(-1, limits, &stats, 1, 1);
    server::GuardedSocket b(-1, limits, &stats, 1, 1);
    EXPECT_TRUE(a.BeginBody(101));
    EXPECT_TRUE(b.BeginBody(100));
    EXPECT_FALSE(b.BeginBody(-1));
    EXPECT_EQ(stats.large_bodies_refused.load(), 1);
  }
  EXPECT_EQ(stats.large_bodies.load(), 0);
}

TEST(ServeHumanNumber, PrintsNumbersAsAPersonWrites) {
  EXPECT_EQ(server::HumanNumber(-1e300), "-1e+300");
  EXPECT_EQ(server::HumanNumber(1e9), "1000000000");
  EXPECT_EQ(server::HumanNumber(0.25), "0.25");
  EXPECT_EQ(server::HumanNumber(1e7), "10000000");
  EXPECT_EQ(server::HumanNumber(1.0 / 3), "0.333333");
  EXPECT_EQ(server::HumanNumber(std::nan("")), "NaN");
  EXPECT_EQ(server::HumanNumber(-HUGE_VAL), "-infinity");
}

TEST(ServeJsonShape, CountsDepthAndValuesOutsideStrings) {
  EXPECT_TRUE(
      server::CheckJsonShape(R"({"a": [1, 2, {"b": "[[[["}]})", 3, 20).ok());
  EXPECT_FALSE(server::CheckJsonShape("[[[[1]]]]", 3, 100).ok());
  EXPECT_TRUE(server::CheckJsonShape("[[[1]]]", 3, 100).ok());
  EXPECT_FALSE(server::CheckJsonShape("[1,2,3,4,5]", 8, 5).ok());
  EXPECT_TRUE(server::CheckJsonShape("[1,2,3,4]", 8, 5).ok());
  EXPECT_TRUE(server::CheckJsonShape(R"(["\"[[[[[[", true, null])", 2, 5).ok());
}

}  // namespace
}  // namespace mocapdb
