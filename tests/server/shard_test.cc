// The shard simulation: `serve --shard i/N` searches one hash range of the
// library's takes, and `mocapdb front` answers a query over the shards:
// by default in three rounds (the shards' nearest windows, then their
// alignment and placing of the candidates the front chose as one node
// would), or by merging the shards' hits (--merge hits). Over a small
// synthetic library (a random model: no trained figure is asserted), exact
// shards give one node's hits field by field; a killed, stuck, missing or
// failing shard is reported, with a 200 of the others' hits, or a 503 when
// none answers.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "query/server/front.h"
#include "query/shard_windows.h"
#include "tests/server/server_fixtures.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::ClientFor;
using testing_support::FreshDir;
using testing_support::JsonOf;
using testing_support::RunBinary;
using testing_support::StartServer;
using testing_support::SynthDir;

constexpr int kShards = 3;

std::string UrlOf(int port) {
  return "http://127.0.0.1:" + std::to_string(port);
}

// A port nothing listens on (bound once, then released).
int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  close(fd);
  return ntohs(a.sin_port);
}

std::unique_ptr<server::Front> StartFront(std::vector<std::string> shards,
                                          double deadline_s = 60,
                                          bool merge_hits = false) {
  server::FrontOptions o;
  o.merge_hits = merge_hits;
  o.shards = std::move(shards);
  o.port = 0;
  o.deadline_s = deadline_s;
  o.threads = 4;
  auto f = server::Front::Create(o);
  EXPECT_TRUE(f.ok()) << f.status().message();
  if (!f.ok()) return nullptr;
  Status st = (*f)->Start();
  EXPECT_TRUE(st.ok()) << st.message();
  return std::move(f).value();
}

// The front's hits against one node's: the same takes in the same order
// with the same match figure (`exact`), else no worse at any rank. A shard
// refines and places its own best candidates, so the union over shards
// places more than one node does: a hit one node left where the alignment
// put it may come placed (or placed from other seeds), and a short
// codes-space clip (its two codes tie many takes) may find better hits than
// one node's 64 placed candidates (docs/scaling.md). Returns the hits of
// the same take and range.
int CompareHits(const json& front, const json& one, const std::string& q,
                bool exact) {
  EXPECT_EQ(front["hits"].size(), one["hits"].size()) << q;
  const std::size_t n = std::min(front["hits"].size(), one["hits"].size());
  int same_range = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const json& f = front["hits"][i];
    const json& o = one["hits"][i];
    EXPECT_EQ(f["rank"], static_cast<int>(i) + 1);
    same_range += f["take_id"] == o["take_id"] &&
                  f["start_frame"] == o["start_frame"] &&
                  f["end_frame"] == o["end_frame"];
    if (!exact) {
      EXPECT_LE(f["match"].get<double>(), o["match"].get<double>() + 1e-9)
          << q << " hit " << i;
      continue;
    }
    EXPECT_EQ(f["take_id"], o["take_id"]) << q << " hit " << i;
    // The same computation on one take's windows: equal to rounding.
    EXPECT_NEAR(f["match"].get<double>(), o["match"].get<double>(), 1e-9)
        << q << " hit " << i;
  }
  return same_range;
}

// The shard suites' library: 24 synthetic takes (5-9 s) ingested with the
// shipped model; *data is their folder, *db the library.
void MakeShardLibrary(const std::string& tag, std::string* data,
                      std::string* db) {
  *data = SynthDir(tag, 24, 11, 5, 9);
  *db = FreshDir(tag + "_db") + "/lib.db";
  testing_support::PrepareLibrary(*db, *data, /*with_model=*/true);
  auto r = RunBinary(
      {"ingest", "--db", *db, "--session", "synth", "--quiet", *data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

class Shards : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string tag = "shards_" + std::to_string(getpid());
    data_ = new std::string;
    db_ = new std::string;
    ASSERT_NO_FATAL_FAILURE(MakeShardLibrary(tag, data_, db_));
    server::ServerOptions o;
    o.library_path = *db_;
    whole_ = StartServer(o).release();
    ASSERT_NE(whole_, nullptr);
    ASSERT_NE(whole_->snapshot()->engine, nullptr)
        << whole_->snapshot()->not_ready;
    shards_ = new std::vector<std::unique_ptr<server::Server>>;
    for (int i = 0; i < kShards; ++i) {
      o.engine.shard = ShardSpec{i, kShards};
      shards_->push_back(StartServer(o));
      ASSERT_NE(shards_->back(), nullptr);
      ASSERT_NE(shards_->back()->snapshot()->engine, nullptr)
          << "shard " << i << ": " << shards_->back()->snapshot()->not_ready;
    }
    front_ = StartFront(Urls()).release();
    ASSERT_NE(front_, nullptr);
  }
  static void TearDownTestSuite() {
    delete front_;
    delete shards_;
    delete whole_;
    std::filesystem::remove_all(*data_);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete db_;
  }
  static std::vector<std::string> Urls() {
    std::vector<std::string> urls;
    for (const auto& s : *shards_) urls.push_back(UrlOf(s->port()));
    return urls;
  }
  static json Ask(int port, const json& body, int status = 200) {
    auto r =
        ClientFor(port)->Post("/v1/query", body.dump(), "application/json");
    EXPECT_TRUE(r) << "no answer from port " << port;
    if (!r) return json();
    EXPECT_EQ(r->status, status) << r->body;
    return JsonOf(r);
  }
  // Query ranges over several takes: (take id, start, end), whole takes.
  static std::vector<json> Queries() {
    std::vector<json> out;
    const auto snap = whole_->snapshot();
    for (std::size_t i = 0; i < snap->takes.size(); i += 5) {
      const TakeInfo& t = snap->takes[i];
      out.push_back({{"take", std::to_string(t.id)},
                     {"start_s", 1.0},
                     {"end_s", 4.0},
                     {"k", 10}});
      out.push_back({{"take", std::to_string(t.id)},
                     {"start_s", 0.5},
                     {"end_s", 1.5},
                     {"k", 5},
                     {"space", "codes"}});
    }
    return out;
  }
  static std::string* data_;
  static std::string* db_;
  static server::Server* whole_;
  static std::vector<std::unique_ptr<server::Server>>* shards_;
  static server::Front* front_;
};
std::string* Shards::data_ = nullptr;
std::string* Shards::db_ = nullptr;
server::Server* Shards::whole_ = nullptr;
std::vector<std::unique_ptr<server::Server>>* Shards::shards_ = nullptr;
server::Front* Shards::front_ = nullptr;

TEST(ShardSpec, ParsesAndRejects) {
  auto s = ParseShardSpec("2/4");
  ASSERT_TRUE(s.ok()) << s.status().message();
  EXPECT_EQ(s->index, 2);
  EXPECT_EQ(s->count, 4);
  EXPECT_EQ(s->Name(), "2/4");
  for (const char* bad :
       {"4/4", "-1/4", "1/0", "1", "a/4", "1/4x", "/4", "1/2000"}) {
    auto r = ParseShardSpec(bad);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("i/N"), std::string::npos)
        << r.status().message();
  }
}

TEST(ShardSpec, EveryTakeIsOnExactlyOneShardAndTheHashIsStable) {
  // FNV-1a of the text: a fixed value, so shards agree across processes,
  // builds and backends.
  EXPECT_EQ(ShardOfHash("", 1000), 1469598103934665603ull % 1000);
  std::vector<int> per(4, 0);
  for (int i = 0; i < 400; ++i) {
    TakeInfo t;
    t.content_hash = "hash-" + std::to_string(i);
    int on = 0;
    for (int s = 0; s < 4; ++s) on += InShard(t, ShardSpec{s, 4}) ? 1 : 0;
    EXPECT_EQ(on, 1) << t.content_hash;
    ++per[ShardOfHash(t.content_hash, 4)];
  }
  // Balanced within a binomial spread (100 +- 3 sd of 8.7).
  for (int n : per) EXPECT_NEAR(n, 100, 27);
}

// A shard keeps its takes' windows; vectors read only past some window
// (a reload's) stay with their windows.
TEST(ShardWindows, KeepsTheWindowsOfItsTakesWithTheirVectors) {
  for (std::size_t from : {0u, 2u, 5u, 6u}) {
    ModelWindows w;
    w.keyframes = 1;
    w.channels = 2;
    w.window_ids = {1, 2, 3, 4, 5, 6};
    w.take_ids = {10, 11, 10, 11, 10, 11};
    w.start_frames = {0, 0, 8, 8, 16, 16};
    w.vectors_from = from;
    for (std::size_t i = from; i < 6; ++i) {
      w.latents.push_back(i);
      w.latents.push_back(-static_cast<float>(i));
      w.codes.push_back(static_cast<std::uint16_t>(100 + i));
    }
    KeepWindows(&w, [](std::int64_t take) { return take == 10; });
    EXPECT_EQ(w.window_ids, (std::vector<std::int64_t>{1, 3, 5}));
    EXPECT_EQ(w.start_frames, (std::vector<int>{0, 8, 16}));
    const std::size_t kept_without = (from + 1) / 2;  // of windows 0, 2, 4
    EXPECT_EQ(w.vectors_from, kept_without) << from;
    std::vector<float> latents;
    std::vector<std::uint16_t> codes;
    for (std::size_t i : {0u, 2u, 4u}) {
      if (i < from) continue;
      latents.push_back(i);
      latents.push_back(-static_cast<float>(i));
      codes.push_back(static_cast<std::uint16_t>(100 + i));
    }
    EXPECT_EQ(w.latents, latents) << from;
    EXPECT_EQ(w.codes, codes) << from;
  }
}

server::ShardReply Reply(std::string url, int status, std::string error,
                         double ms, std::string body) {
  server::ShardReply r;
  r.url = std::move(url);
  r.status = status;
  r.error = std::move(error);
  r.ms = ms;
  r.body = std::move(body);
  return r;
}

TEST(FrontMerge, OrdersByMatchKeepsKAndSaysWhoAnswered) {
  std::vector<server::ShardReply> replies(3);
  replies[0] =
      Reply("http://a:1", 200, "", 5,
            json({{"hits",
                   {{{"take_id", 1}, {"start_frame", 0}, {"match", 0.5}},
                    {{"take_id", 1}, {"start_frame", 90}, {"match", 2.0}}}},
                  {"candidates", 64},
                  {"library", {{"windows", 100}, {"takes", 9}}}})
                .dump());
  replies[1] =
      Reply("http://b:2", 200, "", 6,
            json({{"hits",
                   {{{"take_id", 7}, {"start_frame", 30}, {"match", 0.1}},
                    {{"take_id", 8}, {"start_frame", 0}, {"match", 0.5}}}},
                  {"candidates", 64},
                  {"library", {{"windows", 50}, {"takes", 9}}}})
                .dump());
  replies[2] = Reply("http://c:3", 0, "no answer: Connection", 1, "");
  server::Merged m = server::MergeQueryReplies(replies, 3, 2.0);
  EXPECT_EQ(m.status, 200);
  ASSERT_EQ(m.body["hits"].size(), 3u) << m.body.dump();
  // 0.1, then the tie at 0.5 by take id, then 2.0 is cut by k.
  EXPECT_EQ(m.body["hits"][0]["take_id"], 7);
  EXPECT_EQ(m.body["hits"][1]["take_id"], 1);
  EXPECT_EQ(m.body["hits"][2]["take_id"], 8);
  EXPECT_EQ(m.body["hits"][2]["rank"], 3);
  EXPECT_EQ(m.body["hits"][0]["shard"], 1);
  EXPECT_EQ(m.body["candidates"], 128);
  EXPECT_EQ(m.body["library"]["windows"], 150);
  EXPECT_EQ(m.body["shards_answered"], 2);
  EXPECT_EQ(m.body["shards_total"], 3);
  EXPECT_EQ(m.body["partial"], true);
  EXPECT_EQ(m.body["shards"][2]["answered"], false);
  EXPECT_NE(m.body["shards"][2]["error"].get<std::string>().find("no answer"),
            std::string::npos);
  EXPECT_TRUE(m.body["far"].is_null());

  // A request every shard rejects is the shards' 400, not a 503.
  const std::string bad =
      json({{"error", {{"code", "invalid_argument"}, {"message", "k"}}}})
          .dump();
  std::vector<server::ShardReply> rejected = {
      Reply("http://a:1", 400, "", 1, bad),
      Reply("http://c:3", 0, "down", 1, "")};
  m = server::MergeQueryReplies(rejected, 3, 2.0);
  EXPECT_EQ(m.status, 400);
  EXPECT_EQ(m.body["error"]["code"], "invalid_argument");
  // None answered at all.
  m = server::MergeQueryReplies({Reply("http://c:3", 0, "down", 1, "")}, 3,
                                2.0);
  EXPECT_EQ(m.status, 503);
  EXPECT_EQ(m.body["error"]["code"], "no_shard_answered");
  EXPECT_NE(m.body["error"]["message"].get<std::string>().find("http://c:3"),
            std::string::npos);
}

TEST(FrontUrls, ParsesAndRejects) {
  auto u = server::ParseShardUrls("http://127.0.0.1:81,http://h:82/");
  ASSERT_TRUE(u.ok()) << u.status().message();
  EXPECT_EQ(*u,
            (std::vector<std::string>{"http://127.0.0.1:81", "http://h:82"}));
  for (const char* bad : {"", "127.0.0.1:81", "http://h", "http://h:81/v1",
                          "http://h:81,,http://h:82", "https://h:81"}) {
    EXPECT_FALSE(server::ParseShardUrls(bad).ok()) << bad;
  }
}

TEST_F(Shards, TheShardsPartitionTheLibrarysWindows) {
  std::size_t sum = 0;
  std::set<std::int64_t> seen;
  for (const auto& s : *shards_) {
    const auto snap = s->snapshot();
    ASSERT_NE(snap->engine, nullptr);
    EXPECT_GT(snap->windows, 0);  // 24 takes over 3 ranges: none is empty
    sum += snap->engine->num_windows();
    // Each shard lists the whole library (listings are not sharded).
    EXPECT_EQ(snap->takes.size(), whole_->snapshot()->takes.size());
  }
  EXPECT_EQ(sum, whole_->snapshot()->engine->num_windows());
  auto r = ClientFor(front_->port())->Get("/v1/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200) << r->body;
  const json ready = JsonOf(r);
  EXPECT_EQ(ready["windows"], whole_->snapshot()->windows);
  ASSERT_EQ(ready["shards"].size(), static_cast<std::size_t>(kShards));
  EXPECT_EQ(ready["shards"][1]["range"], "1/3");
}

TEST_F(Shards, TheFrontsTopKIsOneNodesTopK) {
  int compared = 0, same_range = 0;
  for (const json& q : Queries()) {
    const json one = Ask(whole_->port(), q);
    const json front = Ask(front_->port(), q);
    ASSERT_TRUE(one.contains("hits") && front.contains("hits"))
        << q.dump() << "\n"
        << front.dump();
    EXPECT_EQ(front["partial"], false) << front.dump();
    EXPECT_EQ(front["shards_answered"], kShards);
    EXPECT_EQ(front["window_s"], one["window_s"]);
    const bool exact = !q.contains("space");  // the 3 s latent queries
    const int same = CompareHits(front, one, q.dump(), exact);
    if (exact) {
      same_range += same;
      compared += static_cast<int>(one["hits"].size());
    }
  }
  std::printf("3 s latent queries: %d of %d hits in the same range\n",
              same_range, compared);
  EXPECT_GE(compared, 40);
  // Measured: 46 of 50 on this library (random model, seed 11).
  EXPECT_GE(same_range, compared * 8 / 10);
  // Listings go through to a shard, which lists the whole library.
  auto r = ClientFor(front_->port())->Get("/v1/takes?limit=500");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(JsonOf(r)["takes"].size(), whole_->snapshot()->takes.size());
  // Bad input is the shards' 400.
  const json bad = Ask(front_->port(), {{"take", "no such take"}}, 400);
  EXPECT_EQ(bad["error"]["code"], "unknown_take") << bad.dump();
}

// Approximate indexes on the shards (no --exact): the exact front still
// takes one node's global choices, so it gives one node's hits wherever
// the shards' indexes find one node's neighbours; the one-round merge
// (--merge hits) aligns and places N times the candidates, so it can be
// nearer than both at a rank (docs/scaling.md): counted, not asserted.
// A studio points the browser and Blender at the front: it serves the UI,
// and what the UI and the add-on fetch (listings, motion as f32, exports,
// an export onto a posted skeleton) comes through as one node's, headers
// and bytes.
TEST_F(Shards, TheFrontServesTheUiAndPassesFilesThroughAsTheyAre) {
  auto front = ClientFor(front_->port());
  auto one = ClientFor(whole_->port());
  for (const char* page : {"/", "/app.js", "/app.css"}) {
    auto f = front->Get(page);
    auto o = one->Get(page);
    ASSERT_TRUE(f && o) << page;
    EXPECT_EQ(f->status, 200) << page;
    EXPECT_EQ(f->body, o->body) << page;
    for (const char* h : {"Content-Type", "Content-Security-Policy",
                          "X-Content-Type-Options", "Cache-Control"})
      EXPECT_EQ(f->get_header_value(h), o->get_header_value(h))
          << page << " " << h;
  }
  testing_support::ExpectError(front->Get("/nope.js"), 404, "not_found");
  // A request httplib cannot read is an error in the one shape, too.
  const std::string raw = testing_support::RawExchange(
      front_->port(), "POST /v1/query HTTP/1.1\r\nHost: x\r\n\r\n", 5);
  EXPECT_EQ(raw.rfind("HTTP/1.1 400", 0), 0u) << raw;
  EXPECT_NE(raw.find("\"bad_request\""), std::string::npos) << raw;

  const auto snap = whole_->snapshot();
  const std::string base = "/v1/takes/" + std::to_string(snap->takes[0].id);
  // Another take's file as the target skeleton.
  const std::string skeleton = [&] {
    for (const auto& e : std::filesystem::directory_iterator(*data_)) {
      if (e.path().extension() != ".bvh") continue;
      std::ifstream in(e.path());
      return std::string((std::istreambuf_iterator<char>(in)), {});
    }
    return std::string();
  }();
  ASSERT_FALSE(skeleton.empty());
  struct Ask {
    std::string path, body;  // a body makes it a POST
  };
  for (const Ask& a :
       std::vector<Ask>{{base + "/motion?start=1&end=3&fps=10&format=f32", ""},
                        {base + "/export.bvh?start=1&end=2.5", ""},
                        {base + "/export.glb?start=1&end=2.5", ""},
                        {base + "/keyframes", ""},
                        {base + "/export.bvh?start=1&end=2.5", skeleton},
                        {base + "/export.glb?start=0&end=2", skeleton}}) {
    const auto send = [&](httplib::Client& c) {
      return a.body.empty()
                 ? c.Get(a.path)
                 : c.Post(a.path, a.body, "application/octet-stream");
    };
    auto f = send(*front);
    auto o = send(*one);
    const std::string what = (a.body.empty() ? "GET " : "POST ") + a.path;
    ASSERT_TRUE(f && o) << what;
    ASSERT_EQ(o->status, 200) << what << " " << o->body;
    EXPECT_EQ(f->status, 200) << what << " " << f->body.substr(0, 300);
    EXPECT_EQ(f->body, o->body) << what;
    for (const char* h :
         {"Content-Type", "Content-Disposition", "X-Mocapdb-Frames",
          "X-Mocapdb-Points", "X-Mocapdb-Fps", "X-Mocapdb-Start-Frame"})
      EXPECT_EQ(f->get_header_value(h), o->get_header_value(h))
          << what << " " << h;
  }
  // The UI's status line: the library's takes and the model.
  auto f = front->Get("/v1/ready");
  auto o = one->Get("/v1/ready");
  ASSERT_TRUE(f && o);
  EXPECT_EQ(f->status, 200) << f->body;
  const json fr = JsonOf(f), orr = JsonOf(o);
  EXPECT_EQ(fr["ready"], true);
  EXPECT_EQ(fr["takes"], orr["takes"]);
  EXPECT_EQ(fr["sessions"], orr["sessions"]);
  EXPECT_EQ(fr["model"], orr["model"]);
  EXPECT_EQ(fr["windows"], orr["windows"]);
  ASSERT_EQ(fr["shards"].size(), static_cast<std::size_t>(kShards));
  EXPECT_EQ(fr["shards"][0]["model"], orr["model"]);
}

TEST_F(Shards, TheExactFrontAgainstTheOneRoundMerge) {
  auto merge = StartFront(Urls(), 60, /*merge_hits=*/true);
  ASSERT_NE(merge, nullptr);
  int nearer = 0, farther = 0, same = 0, codes_hits = 0;
  for (const json& q : Queries()) {
    const json one = Ask(whole_->port(), q);
    const json front = Ask(front_->port(), q);
    const json merged = Ask(merge->port(), q);
    EXPECT_EQ(front["merge"], "exact");
    EXPECT_FALSE(merged.contains("merge"));
    const std::size_t n = std::min(front["hits"].size(), merged["hits"].size());
    for (std::size_t i = 0; i < n; ++i) {
      const double f = front["hits"][i]["match"].get<double>();
      const double m = merged["hits"][i]["match"].get<double>();
      nearer += f < m - 1e-9;
      farther += f > m + 1e-9;
      same += std::abs(f - m) <= 1e-9;
    }
    // The codes space is an exact scan below 800,000 codes (this library):
    // the exact front is one node there, hit for hit.
    if (q.contains("space")) {
      ASSERT_EQ(front["hits"].size(), one["hits"].size()) << q.dump();
      for (std::size_t i = 0; i < one["hits"].size(); ++i) {
        EXPECT_EQ(front["hits"][i]["take_id"], one["hits"][i]["take_id"]);
        EXPECT_EQ(front["hits"][i]["start_frame"],
                  one["hits"][i]["start_frame"]);
        EXPECT_EQ(front["hits"][i]["match"], one["hits"][i]["match"]);
        ++codes_hits;
      }
    }
  }
  std::printf(
      "exact front against the one-round merge, by rank: the same match %d, "
      "nearer %d, farther %d; %d codes hits as one node's\n",
      same, nearer, farther, codes_hits);
  EXPECT_GT(codes_hits, 0);
}

TEST_F(Shards, AKilledShardIsReportedAndTheOthersAnswer) {
  // The last shard as a process of its own (the CLI's --shard), then kill -9.
  const int port = FreePort();
  const pid_t pid = testing_support::Spawn(
      {"serve", "--db", *db_, "--port", std::to_string(port), "--shard",
       std::to_string(kShards - 1) + "/" + std::to_string(kShards)});
  ASSERT_GT(pid, 0);
  bool ready = false;
  for (int i = 0; i < 1200 && !ready; ++i) {  // up to 120 s
    auto r = ClientFor(port)->Get("/v1/ready");
    ready = r && r->status == 200;
    if (!ready) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_TRUE(ready);
  std::vector<std::string> urls = Urls();
  urls.back() = UrlOf(port);
  auto front = StartFront(urls);
  ASSERT_NE(front, nullptr);
  const json q = Queries().front();
  const json one = Ask(whole_->port(), q);
  CompareHits(Ask(front->port(), q), one, q.dump(), true);

  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  const json partial = Ask(front->port(), q);
  EXPECT_EQ(partial["partial"], true) << partial.dump();
  EXPECT_EQ(partial["shards_answered"], kShards - 1);
  const json& dead = partial["shards"][kShards - 1];
  EXPECT_EQ(dead["answered"], false);
  EXPECT_EQ(dead["url"], UrlOf(port));
  EXPECT_FALSE(dead["error"].get<std::string>().empty());
  // The hits are the others' share of one node's, in its order.
  std::vector<std::int64_t> expected, got;
  const auto snap = whole_->snapshot();
  for (const json& h : one["hits"]) {
    const TakeInfo* t = snap->FindTake(h["take_id"].get<std::int64_t>());
    ASSERT_NE(t, nullptr);
    if (!InShard(*t, ShardSpec{kShards - 1, kShards}))
      expected.push_back(t->id);
  }
  for (const json& h : partial["hits"]) {
    const TakeInfo* t = snap->FindTake(h["take_id"].get<std::int64_t>());
    ASSERT_NE(t, nullptr);
    EXPECT_FALSE(InShard(*t, ShardSpec{kShards - 1, kShards}));
    got.push_back(t->id);
  }
  ASSERT_GE(got.size(), expected.size());
  EXPECT_TRUE(std::equal(expected.begin(), expected.end(), got.begin()))
      << partial.dump();
  bool noted = false;
  for (const json& n : partial["notes"])
    noted |= n.get<std::string>().find("did not answer") != std::string::npos;
  EXPECT_TRUE(noted) << partial["notes"].dump();
  auto r = ClientFor(front->port())->Get("/v1/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 503) << r->body;

  // No shard at all: 503, each one named.
  auto none = StartFront({UrlOf(port), UrlOf(FreePort())});
  const json down = Ask(none->port(), q, 503);
  EXPECT_EQ(down["error"]["code"], "no_shard_answered") << down.dump();
  EXPECT_EQ(down["shards_answered"], 0);
  EXPECT_NE(down["error"]["message"].get<std::string>().find(UrlOf(port)),
            std::string::npos);
}

TEST_F(Shards, AStuckShardIsCutOffAtTheDeadline) {
  // Listens but never accepts: the connection waits in the backlog.
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(listen(fd, 16), 0);
  socklen_t len = sizeof a;
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  std::vector<std::string> urls = Urls();
  urls.push_back(UrlOf(ntohs(a.sin_port)));
  // 3 s: far above a warm query of this library on the shards (tens of
  // ms), so only the stuck one misses it.
  auto front = StartFront(urls, 3);
  const json q = Queries().front();
  (void)Ask(front_->port(), q);  // the shards' first query of the kind
  const auto t0 = std::chrono::steady_clock::now();
  const json reply = Ask(front->port(), q);
  const double s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  close(fd);
  EXPECT_EQ(reply["partial"], true) << reply.dump();
  EXPECT_EQ(reply["shards_answered"], kShards);
  EXPECT_EQ(reply["shards"][kShards]["answered"], false);
  CompareHits(reply, Ask(whole_->port(), q), q.dump(), true);
  // Cut off at the deadline, not waited for (measured 3.0 s).
  EXPECT_GE(s, 2.9);
  EXPECT_LT(s, 6);
}

// ---- the exact front over exact shards: one node's hits, field by field --

class ExactShards : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string tag = "exact_shards_" + std::to_string(getpid());
    data_ = new std::string;
    db_ = new std::string;
    ASSERT_NO_FATAL_FAILURE(MakeShardLibrary(tag, data_, db_));
    server::ServerOptions o;
    o.library_path = *db_;
    o.engine.exact = true;
    servers_ = new std::vector<std::unique_ptr<server::Server>>;
    servers_->push_back(StartServer(o));  // one node
    for (int n : {2, 3}) {
      for (int i = 0; i < n; ++i) {
        o.engine.shard = ShardSpec{i, n};
        servers_->push_back(StartServer(o));
      }
    }
    for (const auto& s : *servers_) {
      ASSERT_NE(s, nullptr);
      ASSERT_NE(s->snapshot()->engine, nullptr) << s->snapshot()->not_ready;
    }
    fronts_ = new std::vector<std::unique_ptr<server::Front>>;
    fronts_->push_back(StartFront({Url(1), Url(2)}));
    fronts_->push_back(StartFront({Url(3), Url(4), Url(5)}));
  }
  static void TearDownTestSuite() {
    delete fronts_;
    delete servers_;
    std::filesystem::remove_all(*data_);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete db_;
  }
  static std::string Url(int server) {
    return UrlOf((*servers_)[server]->port());
  }
  static int OnePort() { return servers_->front()->port(); }
  // Part matching (3 s and 1 s clips) and whole takes, in both spaces.
  static std::vector<json> Queries() {
    std::vector<json> out;
    const auto snap = servers_->front()->snapshot();
    for (std::size_t i = 0; i < snap->takes.size(); i += 6) {
      const std::string take = std::to_string(snap->takes[i].id);
      for (const char* space : {"latent", "codes"}) {
        out.push_back({{"take", take},
                       {"start_s", 1.0},
                       {"end_s", 4.0},
                       {"k", 10},
                       {"space", space}});
        out.push_back({{"take", take},
                       {"start_s", 0.5},
                       {"end_s", 1.5},
                       {"k", 5},
                       {"space", space}});
        out.push_back({{"take", take},
                       {"k", 5},
                       {"space", space},
                       {"match", "whole"},
                       {"return_clip", true}});
      }
    }
    return out;
  }
  static std::string* data_;
  static std::string* db_;
  static std::vector<std::unique_ptr<server::Server>>* servers_;
  static std::vector<std::unique_ptr<server::Front>>* fronts_;
};
std::string* ExactShards::data_ = nullptr;
std::string* ExactShards::db_ = nullptr;
std::vector<std::unique_ptr<server::Server>>* ExactShards::servers_ = nullptr;
std::vector<std::unique_ptr<server::Front>>* ExactShards::fronts_ = nullptr;

json AskQuery(int port, const json& body, int status = 200) {
  auto r = ClientFor(port)->Post("/v1/query", body.dump(), "application/json");
  EXPECT_TRUE(r) << "no answer from port " << port;
  if (!r) return json();
  EXPECT_EQ(r->status, status) << r->body;
  return JsonOf(r);
}

// An exact front's answer against one node's: the three rounds, whole, and
// every hit identical field by field.
void ExpectOneNodesAnswer(const json& front, const json& one,
                          const std::string& what) {
  ASSERT_TRUE(front.contains("hits")) << what << "\n" << front.dump();
  EXPECT_EQ(front["merge"], "exact") << what;
  EXPECT_EQ(front["partial"], false) << what;
  EXPECT_EQ(front["window_s"], one["window_s"]) << what;
  EXPECT_EQ(front["query_windows"], one["query_windows"]) << what;
  EXPECT_EQ(front["candidates"], one["candidates"]) << what;
  EXPECT_EQ(front["placed"], one["placed"]) << what;
  // The figure the UI shows as the query's time.
  EXPECT_GT(front["timings_ms"].value("total", 0.0), 0) << what;
  // Far: judged against the threshold one node measures, over the shards.
  EXPECT_EQ(front["far"], one["far"]) << what;
  EXPECT_EQ(front["far_threshold"], one["far_threshold"]) << what;
  // "return_clip": the player's copy of the clip, as one node gives it.
  EXPECT_EQ(front.value("clip", json()), one.value("clip", json())) << what;
  ASSERT_EQ(front["hits"].size(), one["hits"].size())
      << what << "\nfront " << front["hits"].dump() << "\none "
      << one["hits"].dump();
  for (std::size_t i = 0; i < one["hits"].size(); ++i) {
    json h = front["hits"][i];
    EXPECT_TRUE(h.contains("shard"));
    h.erase("shard");
    const json& o = one["hits"][i];
    // Every field: take, session, range (frames and seconds), match and
    // its figure, distance, score, placed and frame distances, space.
    for (const auto& [key, value] : o.items())
      EXPECT_EQ(h.value(key, json()), value)
          << what << " hit " << i << " field " << key;
    EXPECT_EQ(h.size(), o.size()) << what << " hit " << i;
  }
}

TEST_F(ExactShards, TheFrontGivesOneNodesHitsFieldByField) {
  int queries = 0, hits = 0, judged = 0, far = 0;
  for (const json& q : Queries()) {
    const json one = AskQuery(OnePort(), q);
    ASSERT_TRUE(one.contains("hits")) << one.dump();
    judged += !one["far"].is_null();
    far += one["far"] == true;
    for (std::size_t f = 0; f < fronts_->size(); ++f) {
      const json front = AskQuery((*fronts_)[f]->port(), q);
      ExpectOneNodesAnswer(
          front, one, q.dump() + " over " + std::to_string(f + 2) + " shards");
      hits += static_cast<int>(one["hits"].size());
    }
    ++queries;
  }
  std::printf(
      "%d queries, %d hits compared, identical; far judged for %d "
      "(%d far)\n",
      queries, hits, judged, far);
  EXPECT_GE(queries, 24);
  // Most kinds have the 8 samples a threshold needs in 24 takes.
  EXPECT_GE(judged, queries / 2);
}

// A file uploaded as the body (as the Blender add-on and the browser send
// it) takes the three rounds too: a BVH resent as "bvh", a GLB as
// "file_base64". Parameters the front cannot convert get one node's 400.
TEST_F(ExactShards, AnUploadedFileGetsOneNodesHits) {
  std::vector<std::string> bvhs;
  for (const auto& e : std::filesystem::directory_iterator(*data_))
    if (e.path().extension() == ".bvh") bvhs.push_back(e.path());
  std::sort(bvhs.begin(), bvhs.end());
  ASSERT_GE(bvhs.size(), 3u);
  const auto read = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), {});
  };
  struct Upload {
    std::string path, bytes, type;
  };
  std::vector<Upload> uploads;
  for (std::size_t i = 0; i < 3; ++i) {
    uploads.push_back(
        {"/v1/query?k=5&start_s=1&end_s=4&name=a.bvh" +
             std::string(i == 1 ? "&space=codes" : "&return_clip=true"),
         read(bvhs[i * 7]),
         i == 2 ? "application/octet-stream" : "application/x-bvh"});
  }
  const std::string glb = read(mocapdb::testing::SharedDataDir() +
                               "/interchange/open/mannequiny.glb");
  ASSERT_FALSE(glb.empty());
  // Its clips are named in the 400 that asks for one.
  auto choose =
      ClientFor(OnePort())->Post("/v1/query", glb, "model/gltf-binary");
  ASSERT_TRUE(choose);
  const json clips = JsonOf(choose)["error"].value("clips", json::array());
  std::string clip;
  for (const json& name : clips)
    if (name.get<std::string>().rfind("run", 0) == 0) clip = name;
  if (!clip.empty())  // the whole clip (under 1 s)
    uploads.push_back({"/v1/query?k=5&return_clip=true&clip=" + clip, glb,
                       "model/gltf-binary"});
  for (const Upload& u : uploads) {
    auto r = ClientFor(OnePort())->Post(u.path, u.bytes, u.type);
    ASSERT_TRUE(r);
    if (r->body.find("not built yet") != std::string::npos) continue;
    ASSERT_EQ(r->status, 200) << u.path << " " << r->body;
    const json one = JsonOf(r);
    ASSERT_FALSE(one["hits"].empty()) << u.path;
    EXPECT_EQ(one.contains("clip"),
              u.path.find("return_clip") != std::string::npos);
    for (std::size_t f = 0; f < fronts_->size(); ++f) {
      auto fr = ClientFor((*fronts_)[f]->port())->Post(u.path, u.bytes, u.type);
      ASSERT_TRUE(fr);
      ASSERT_EQ(fr->status, 200) << fr->body;
      ExpectOneNodesAnswer(JsonOf(fr), one,
                           u.path + " (" + u.type + ") over " +
                               std::to_string(f + 2) + " shards");
    }
  }
  // A parameter the front cannot read: the shards' own 400, word for word.
  const std::string bad = "/v1/query?k=many";
  auto one = ClientFor(OnePort())->Post(bad, uploads[0].bytes, uploads[0].type);
  auto front = ClientFor(fronts_->front()->port())
                   ->Post(bad, uploads[0].bytes, uploads[0].type);
  ASSERT_TRUE(one && front);
  testing_support::ExpectError(front, 400, "invalid_argument");
  EXPECT_EQ(JsonOf(front)["error"]["message"], JsonOf(one)["error"]["message"]);

  // An upload too large to resend as JSON within the shards' body limit
  // (the front's, less the rounds' headroom) is merged in one round, noted.
  server::FrontOptions o;
  o.shards = {Url(1), Url(2)};
  o.port = 0;
  o.deadline_s = 60;
  o.max_body_bytes = uploads[0].bytes.size() + (std::size_t{1} << 19);
  auto small = server::Front::Create(o);
  ASSERT_TRUE(small.ok()) << small.status().message();
  ASSERT_TRUE((*small)->Start().ok());
  auto big = ClientFor((*small)->port())
                 ->Post(uploads[0].path, uploads[0].bytes, uploads[0].type);
  ASSERT_TRUE(big);
  ASSERT_EQ(big->status, 200) << big->body;
  const json merged = JsonOf(big);
  EXPECT_FALSE(merged.contains("merge")) << merged.dump();
  EXPECT_FALSE(merged["hits"].empty());
  bool noted = false;
  for (const json& n : merged["notes"])
    noted |=
        n.get<std::string>().find("merged in one round") != std::string::npos;
  EXPECT_TRUE(noted) << merged["notes"].dump();
}

// A shard that answers round 1 and then fails (a proxy to a real shard that
// refuses the align round): the others' hits, partial, with a note.
TEST_F(ExactShards, AShardFailingBetweenRoundsMakesTheAnswerPartial) {
  httplib::Server proxy;
  const int target = (*servers_)[5]->port();
  proxy.Post("/v1/shard/neighbours", [target](const httplib::Request& req,
                                              httplib::Response& res) {
    auto r = ClientFor(target)->Post(req.path, req.body, "application/json");
    res.status = r ? r->status : 502;
    res.set_content(r ? r->body : "", "application/json");
  });
  proxy.Post("/v1/shard/.*", [](const httplib::Request&,
                                httplib::Response& res) {
    res.status = 503;
    res.set_content(R"({"error": {"code": "gone", "message": "shard died"}})",
                    "application/json");
  });
  const int port = proxy.bind_to_any_port("127.0.0.1");
  std::thread t([&] { proxy.listen_after_bind(); });
  auto front = StartFront({Url(3), Url(4), UrlOf(port)});
  const json q = Queries().front();
  const json reply = AskQuery(front->port(), q);
  proxy.stop();
  t.join();
  EXPECT_EQ(reply["partial"], true) << reply.dump();
  EXPECT_EQ(reply["shards_answered"], 2);
  EXPECT_EQ(reply["shards"][2]["answered"], false);
  const std::string error = reply["shards"][2].value("error", "");
  EXPECT_NE(error.find("align"), std::string::npos) << error;
  EXPECT_NE(error.find("shard died"), std::string::npos) << error;
  bool noted = false;
  for (const json& n : reply["notes"])
    noted |= n.get<std::string>().find("did not answer") != std::string::npos;
  EXPECT_TRUE(noted) << reply["notes"].dump();
  ASSERT_FALSE(reply["hits"].empty());
  const auto snap = servers_->front()->snapshot();
  for (const json& h : reply["hits"]) {
    EXPECT_NE(h["shard"], 2);
    const TakeInfo* take = snap->FindTake(h["take_id"].get<std::int64_t>());
    ASSERT_NE(take, nullptr);
    EXPECT_FALSE(InShard(*take, ShardSpec{2, 3}));
  }
}

TEST_F(ExactShards, TheShardRoutesCheckTheirInput) {
  const int port = (*servers_)[1]->port();
  const auto post = [&](const std::string& path, const std::string& body) {
    return ClientFor(port)->Post(path, body, "application/json");
  };
  testing_support::ExpectError(post("/v1/shard/neighbours", "{not json"), 400,
                               "bad_json");
  testing_support::ExpectError(post("/v1/shard/align", R"({"k": 3})"), 400,
                               "invalid_argument");
  testing_support::ExpectError(
      post("/v1/shard/align",
           R"({"query": {"take": "1"}, "candidates": [{"take": "x"}]})"),
      400, "invalid_argument");
  testing_support::ExpectError(
      post("/v1/shard/place", R"({"query": {"take": "1"}, "candidates": []})"),
      400, "invalid_argument");  // no plan
  // A candidate of a take on another shard.
  std::int64_t elsewhere = 0;
  for (const TakeInfo& t : servers_->front()->snapshot()->takes)
    if (!InShard(t, ShardSpec{0, 2})) elsewhere = t.id;
  ASSERT_NE(elsewhere, 0);
  const json body = {
      {"query",
       {{"take", std::to_string(elsewhere)}, {"start_s", 1}, {"end_s", 4}}},
      {"candidates", {{{"take", elsewhere}, {"space", "latent"}}}}};
  testing_support::ExpectError(post("/v1/shard/align", body.dump()), 400,
                               "invalid_argument");
  auto r = ClientFor(port)->Get("/v1/shard/align");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 405);
  // The front reads a query's JSON itself before its rounds.
  const int front = fronts_->front()->port();
  testing_support::ExpectError(
      ClientFor(front)->Post("/v1/query", "{not json", "application/json"), 400,
      "bad_json");
  testing_support::ExpectError(
      ClientFor(front)->Post("/v1/query", R"({"take": "1", "k": "x"})",
                             "application/json"),
      400, "invalid_argument");
}

}  // namespace
}  // namespace mocapdb
