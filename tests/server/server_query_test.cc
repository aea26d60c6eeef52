// `mocapdb serve` with a model (a random one: it encodes, which is all these
// need; no trained figure is asserted): POST /v1/query gives what
// `mocapdb query --json` gives, by take range or uploaded BVH; key-frames;
// and queries racing an ingest in another process see either state.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <atomic>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "query/server/request_parse.h"
#include "tests/server/server_fixtures.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::ClientFor;
using testing_support::ExpectError;
using testing_support::FreshDir;
using testing_support::JsonOf;
using testing_support::RunBinary;
using testing_support::StartServer;
using testing_support::SynthDir;

class ServeQuery : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string tag = "serve_query_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, 10, 5, 5, 9));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/true);
    auto r = RunBinary(
        {"ingest", "--db", *db_, "--session", "synth", "--quiet", *data_});
    ASSERT_EQ(r.exit_code, 0) << r.output;
    server::ServerOptions o;
    o.library_path = *db_;
    server_ = StartServer(o).release();
    ASSERT_NE(server_, nullptr);
    ASSERT_NE(server_->snapshot()->engine, nullptr)
        << server_->snapshot()->not_ready;
  }
  static void TearDownTestSuite() {
    delete server_;
    std::filesystem::remove_all(*data_);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete db_;
  }
  static httplib::Result Query(const json& body) {
    return ClientFor(server_->port())
        ->Post("/v1/query", body.dump(), "application/json");
  }
  static json Ok(const httplib::Result& r) {
    EXPECT_TRUE(r);
    if (!r) return json();
    EXPECT_EQ(r->status, 200) << r->body;
    return JsonOf(r);
  }
  // The longest take: every range below fits in it.
  static json LongestTake() {
    auto r = ClientFor(server_->port())->Get("/v1/takes?limit=500");
    EXPECT_TRUE(r && r->status == 200) << (r ? r->body : "no answer");
    json best;
    const json page = JsonOf(r);
    for (const json& t : page["takes"])
      if (best.is_null() || t["duration_s"] > best["duration_s"]) best = t;
    return best;
  }
  static std::string* data_;
  static std::string* db_;
  static server::Server* server_;
};
std::string* ServeQuery::data_ = nullptr;
std::string* ServeQuery::db_ = nullptr;
server::Server* ServeQuery::server_ = nullptr;

TEST_F(ServeQuery, ReadyNamesTheModelAndItsWindows) {
  auto r = ClientFor(server_->port())->Get("/v1/ready");
  const json j = Ok(r);
  EXPECT_EQ(j["ready"], true);
  EXPECT_EQ(j["model"], 1);
  EXPECT_GT(j["windows"].get<int>(), 0);
  // Ready only once the warm-up queries answered: a 4 s range and a whole
  // take (every synthetic take is under 120 s).
  EXPECT_EQ(j["warm_queries"], 2);
  EXPECT_GT(j["warm_ms"].get<double>(), 0);
}

TEST_F(ServeQuery, ReadyWaitsUntilTheNewEngineIsWarm) {
  // A second server whose warm-up is held at its start: the model and
  // indexes are loaded, but /v1/ready must still say not ready.
  std::mutex mu;
  std::condition_variable cv;
  bool release = false;
  std::atomic<int> warmups{0};
  server::ServerOptions o;
  o.library_path = *db_;
  o.port = 0;
  o.threads = 4;
  o.before_warm = [&] {
    ++warmups;
    std::unique_lock<std::mutex> lock(mu);
    cv.wait_for(lock, std::chrono::seconds(60), [&] { return release; });
  };
  auto s = server::Server::Create(o);
  ASSERT_TRUE(s.ok()) << s.status().message();
  const auto let_go = [&] {
    {
      std::lock_guard<std::mutex> lock(mu);
      release = true;
    }
    cv.notify_all();
  };
  ASSERT_TRUE((*s)->Start().ok());
  for (int i = 0; i < 3000 && warmups == 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_EQ(warmups.load(), 1);
  auto client = ClientFor((*s)->port());
  auto r = client->Get("/v1/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 503) << r->body;
  const json waiting = JsonOf(r);
  EXPECT_EQ(waiting["warming"], true) << r->body;
  EXPECT_NE(waiting["error"]["message"].get<std::string>().find("warmed"),
            std::string::npos);
  auto m = client->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("mocapdb_engine_warming 1\n"), std::string::npos);
  EXPECT_NE(m->body.find("mocapdb_ready 0\n"), std::string::npos);
  // A query now waits for nothing: it is refused as not ready.
  ExpectError(client->Post("/v1/query", R"({"take": 1, "end_s": 1})",
                           "application/json"),
              503, "not_ready");
  let_go();
  ASSERT_TRUE((*s)->WaitLoaded(120));
  r = client->Get("/v1/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(JsonOf(r)["warm_queries"], 2);
  m = client->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("mocapdb_engine_warming 0\n"), std::string::npos);
  EXPECT_NE(m->body.find("mocapdb_engine_warm_queries_total 2\n"),
            std::string::npos);
  (*s)->Stop();
}

TEST_F(ServeQuery, NoQueryAfterReadyCalibratesAFarThreshold) {
  // The warm-up measured the far threshold of every kind of clip the API
  // asks (each window length, placed and aligned hits, both spaces): no
  // query pays a calibration (64 library queries) itself.
  const json t = LongestTake();
  const double duration = t["duration_s"].get<double>();
  std::set<std::string> kinds;
  for (double len : {0.6, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0}) {
    if (len > duration) continue;
    for (const char* space : {"latent", "codes"}) {
      for (bool exclude : {false, true}) {
        const json j = Ok(Query({{"take", t["id"]},
                                 {"start_s", 0},
                                 {"end_s", len},
                                 {"space", space},
                                 {"exclude_take", exclude}}));
        EXPECT_EQ(j["far_calibrated"], false)
            << len << " s, " << space << ", exclude " << exclude;
        ASSERT_TRUE(j["timings_ms"].contains("far"));
        if (j["far_threshold"].is_object())
          kinds.insert(j["far_threshold"]["calibration"].get<std::string>());
      }
    }
  }
  // Several kinds were asked (window lengths x figures x spaces).
  EXPECT_GE(kinds.size(), 6u);
  auto m = ClientFor(server_->port())->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("mocapdb_engine_far_calibrations_on_query 0\n"),
            std::string::npos);
}

TEST_F(ServeQuery, ATakeRangeAnswersAsTheCliDoes) {
  const json t = LongestTake();
  const json j = Ok(Query({{"take", t["id"]},
                           {"start_s", 1},
                           {"end_s", 5},
                           {"k", 5},
                           {"space", "both"}}));
  ASSERT_FALSE(j["hits"].empty());
  EXPECT_LE(j["hits"].size(), 5u);
  for (const char* key : {"load", "encode", "search", "vote", "total"})
    EXPECT_TRUE(j["timings_ms"].contains(key)) << key;
  EXPECT_EQ(j["model"], 1);
  EXPECT_TRUE(j["library"].contains("generation"));
  // The take itself comes first, at the range asked for (a query window
  // lies within a library stride of it; 0.25 s as query_cli_test allows).
  EXPECT_EQ(j["hits"][0]["take_id"], t["id"]);
  EXPECT_NEAR(j["hits"][0]["start_s"].get<double>(), 1.0, 0.25);
  // The same hits, in the same order and numbers, as `mocapdb query --json`.
  auto cli = RunBinary({"query", "--db", *db_, "--json", "--take",
                        std::to_string(t["id"].get<int>()), "--start", "1",
                        "--end", "5", "-k", "5", "--space", "both"});
  ASSERT_EQ(cli.exit_code, 0) << cli.output;
  const json c = json::parse(cli.output.substr(cli.output.find('{')));
  ASSERT_EQ(c["hits"].size(), j["hits"].size());
  for (std::size_t i = 0; i < c["hits"].size(); ++i) {
    for (const char* key : {"rank", "take_id", "take", "session", "space",
                            "start_frame", "end_frame", "match_by"})
      EXPECT_EQ(c["hits"][i][key], j["hits"][i][key]) << i << " " << key;
    for (const char* key : {"start_s", "end_s", "match", "distance", "score"})
      EXPECT_NEAR(c["hits"][i][key].get<double>(),
                  j["hits"][i][key].get<double>(), 1e-4)
          << i << " " << key;
  }
  EXPECT_EQ(c["clip_seconds"], j["clip_seconds"]);
  EXPECT_EQ(c["query_windows"], j["query_windows"]);
  // What ranked them, never rising; and whether nothing is close, judged
  // by the same threshold (both measure it on the same library).
  for (std::size_t i = 1; i < j["hits"].size(); ++i)
    EXPECT_GE(j["hits"][i]["match"].get<double>(),
              j["hits"][i - 1]["match"].get<double>())
        << i;
  ASSERT_TRUE(j["far"].is_boolean()) << j.dump();
  EXPECT_EQ(c["far"], j["far"]);
  EXPECT_NEAR(c["far_threshold"]["value"].get<double>(),
              j["far_threshold"]["value"].get<double>(), 1e-6);
  for (const char* key : {"percentile", "samples", "calibration"})
    EXPECT_EQ(c["far_threshold"][key], j["far_threshold"][key]) << key;
}

TEST_F(ServeQuery, ByNameWithFiltersAndExclusion) {
  const json t = LongestTake();
  const std::string ref =
      t["session"].get<std::string>() + "/" + t["name"].get<std::string>();
  json j = Ok(Query({{"take", ref},
                     {"start_s", 1},
                     {"end_s", 5},
                     {"exclude_take", true},
                     {"k", 3}}));
  for (const json& h : j["hits"]) EXPECT_NE(h["take_id"], t["id"]);
  const std::string content = t["labels"]["content"][0];
  j = Ok(Query({{"take", t["id"]},
                {"start_s", 1},
                {"end_s", 5},
                {"label", "content=" + content}}));
  ASSERT_FALSE(j["hits"].empty());
  j = Ok(Query(
      {{"take", t["id"]}, {"start_s", 1}, {"end_s", 5}, {"session", "nope"}}));
  EXPECT_TRUE(j["hits"].empty());
  ExpectError(Query({{"take", "no/such-take"}, {"start_s", 0}, {"end_s", 2}}),
              400, "unknown_take");
  ExpectError(Query({{"take", 999999}, {"start_s", 0}, {"end_s", 2}}), 400,
              "unknown_take");
  ExpectError(Query({{"take", t["id"]}, {"start_s", 0}, {"end_s", 0.4}}), 400,
              "invalid_argument");  // under the shortest window (0.5 s)
  ExpectError(Query({{"take", t["id"]}, {"start_s", 100}, {"end_s", 104}}), 400,
              "invalid_argument");  // past the take's end
}

TEST_F(ServeQuery, AnUploadedBvhFindsItsTake) {
  const json t = LongestTake();
  // The take's own file, as a client would upload it.
  std::string path;
  for (const auto& e : std::filesystem::directory_iterator(*data_))
    if (e.path().stem() == t["name"].get<std::string>() &&
        e.path().extension() == ".bvh")
      path = e.path();
  ASSERT_FALSE(path.empty());
  std::ifstream in(path);
  const std::string bvh((std::istreambuf_iterator<char>(in)), {});
  auto c = ClientFor(server_->port());
  json j = Ok(c->Post("/v1/query?start_s=1&end_s=5&k=3&return_clip=true&name=" +
                          t["name"].get<std::string>() + ".bvh",
                      bvh, "application/x-bvh"));
  ASSERT_FALSE(j["hits"].empty());
  EXPECT_EQ(j["hits"][0]["take_id"], t["id"]);
  ASSERT_TRUE(j.contains("clip"));
  EXPECT_NEAR(j["clip"]["frames"].get<int>(), 120, 1);  // 4 s at 30 fps
  // The same as a JSON field.
  const json k =
      Ok(Query({{"bvh", bvh}, {"start_s", 1}, {"end_s", 5}, {"k", 3}}));
  ASSERT_EQ(k["hits"].size(), j["hits"].size());
  EXPECT_EQ(k["hits"][0]["take_id"], t["id"]);
  // A file of another convention is read on the canonical body.
  std::ifstream cmu(mocapdb::testing::CmuFiles().front());
  const std::string other((std::istreambuf_iterator<char>(cmu)), {});
  const json o = Ok(c->Post("/v1/query?end_s=4", other, "application/x-bvh"));
  EXPECT_NE(o["notes"].dump().find("read as cmu"), std::string::npos)
      << o["notes"].dump();
  // One that cannot be mapped (a single chain) is a clear 400.
  const std::string chain =
      "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition "
      "Zposition Zrotation Xrotation Yrotation\n JOINT b\n {\n  OFFSET 0 10 "
      "0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   "
      "OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 30\nFrame Time: "
      "0.0333333\n" +
      [] {
        std::string rows;
        for (int f = 0; f < 30; ++f) rows += "0 0 0 0 0 0 0 0 0\n";
        return rows;
      }();
  auto r = c->Post("/v1/query", chain, "application/x-bvh");
  ExpectError(r, 400, "unsupported");
  EXPECT_NE(r->body.find("cannot be mapped onto the canonical body"),
            std::string::npos)
      << r->body;
}

TEST_F(ServeQuery, KeyframesAreTheBrowseTimelineWithPoses) {
  const json t = LongestTake();
  auto r = ClientFor(server_->port())
               ->Get("/v1/takes/" + std::to_string(t["id"].get<int>()) +
                     "/keyframes");
  const json j = Ok(r);
  ASSERT_FALSE(j["keyframes"].empty());
  EXPECT_EQ(j["take"]["id"], t["id"]);
  const int points = j["player"]["points"];
  EXPECT_EQ(j["player"]["key_poses"].size(),
            j["keyframes"].size() * points * 3);
  EXPECT_GT(j["player"]["reconstruction"]["frames"].get<int>(), 0);
  // Cached per snapshot: the second answer is the same bytes.
  auto again = ClientFor(server_->port())
                   ->Get("/v1/takes/" + std::to_string(t["id"].get<int>()) +
                         "/keyframes");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->body, r->body);
}

// Queries run while another process ingests (and encodes) a session: every
// answer is a 200 from one snapshot, the snapshots only grow, every hit is
// a take the library has, and the new takes become searchable.
TEST_F(ServeQuery, QueriesRacingAnIngestSeeOneStateOrTheNext) {
  const json t = LongestTake();
  const std::string more =
      SynthDir("serve_race_" + std::to_string(getpid()), 8, 99, 5, 9);
  std::atomic<bool> done{false};
  std::atomic<int> answers{0}, bad{0};
  std::mutex mu;
  std::vector<std::pair<std::int64_t, std::int64_t>> states;  // takes, windows
  std::set<std::int64_t> hit_takes;
  std::vector<std::thread> clients;
  for (int i = 0; i < 3; ++i) {
    clients.emplace_back([&] {
      auto c = ClientFor(server_->port());
      std::int64_t last_windows = 0;
      while (!done) {
        auto r = c->Post(
            "/v1/query",
            json({{"take", t["id"]}, {"start_s", 1}, {"end_s", 5}, {"k", 10}})
                .dump(),
            "application/json");
        if (!r || r->status != 200) {
          ++bad;
          continue;
        }
        const json j = JsonOf(r);
        ++answers;
        const std::int64_t w = j["library"]["windows"];
        if (w < last_windows) ++bad;  // a snapshot older than one seen
        last_windows = w;
        std::lock_guard<std::mutex> lock(mu);
        states.push_back({j["library"]["takes"], w});
        for (const json& h : j["hits"])
          hit_takes.insert(h["take_id"].get<std::int64_t>());
      }
    });
  }
  auto r = RunBinary({"ingest", "--db", *db_, "--session", "race", "--quiet",
                      "--threads", "1", more});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // Until the server shows the new session (bounded, not timed).
  for (int i = 0; i < 600; ++i) {
    if (server_->snapshot()->takes.size() == 18 &&
        server_->snapshot()->engine != nullptr &&
        server_->snapshot()->encoded.size() == 18)
      break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  done = true;
  for (std::thread& c : clients) c.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_GT(answers.load(), 0);
  const auto snap = server_->snapshot();
  ASSERT_EQ(snap->takes.size(), 18u);
  for (std::int64_t id : hit_takes) EXPECT_NE(snap->FindTake(id), nullptr);
  // Each answer came from a whole state: windows of 10 takes, of 18, or of
  // a state between (ingest commits take by take), never fewer than at
  // the start.
  for (const auto& [takes, windows] : states) {
    EXPECT_GE(takes, 10);
    EXPECT_LE(takes, 18);
  }
  // The new takes are searchable.
  const json j = Ok(Query({{"take", t["id"]},
                           {"start_s", 1},
                           {"end_s", 5},
                           {"session", "race"},
                           {"k", 3}}));
  ASSERT_FALSE(j["hits"].empty());
  for (const json& h : j["hits"]) EXPECT_EQ(h["session"], "race");
  std::filesystem::remove_all(more);
}

// FBX and glTF uploads: by their media type, or sniffed from an
// octet-stream; a file of several clips needs "clip", and without it the
// 400 lists them.
TEST_F(ServeQuery, AnUploadedFbxOrGlbIsReadAndItsClipChosen) {
  const std::string dir = mocapdb::testing::SharedDataDir() + "/interchange";
  auto read = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), {});
  };
  const std::string glb = read(dir + "/open/mannequiny.glb");
  const std::string fbx = read(dir + "/cmu/cmu_131_01.fbx");
  ASSERT_FALSE(glb.empty() || fbx.empty());
  auto c = ClientFor(server_->port());
  auto r = c->Post("/v1/query?k=3", glb, "model/gltf-binary");
  ASSERT_TRUE(r);
  if (r->body.find("not built yet") != std::string::npos)
    GTEST_SKIP() << "FBX/glTF readers not built";
  ExpectError(r, 400, "choose_clip");
  const json e = JsonOf(r);
  ASSERT_TRUE(e["error"]["clips"].is_array()) << r->body;
  // Every clip the reader gives (6 with the readers as merged).
  ASSERT_GE(e["error"]["clips"].size(), 2u);
  std::string clip = e["error"]["clips"][0];
  for (const json& name : e["error"]["clips"])
    if (name.get<std::string>().rfind("run", 0) == 0) clip = name;
  EXPECT_NE(r->body.find("'" + clip + "'"), std::string::npos) << r->body;
  EXPECT_NE(r->body.find("upload.glb holds"), std::string::npos) << r->body;
  json j = Ok(c->Post("/v1/query?k=3&return_clip=true&name=m.glb&clip=" + clip,
                      glb, "model/gltf-binary"));
  EXPECT_EQ(j["clip"]["name"], "m.glb#" + clip);
  // The same bytes as an octet-stream are told by their "glTF" magic, and
  // so are they as "file_base64" in a JSON body: the same hits.
  const json raw = Ok(
      c->Post("/v1/query?k=3&clip=" + clip, glb, "application/octet-stream"));
  const json in_json = Ok(Query(
      {{"file_base64", server::Base64Encode(glb)}, {"clip", clip}, {"k", 3}}));
  EXPECT_EQ(in_json["hits"], raw["hits"]);
  ExpectError(Query({{"file_base64", "not base64!"}}), 400, "invalid_argument");
  // An FBX of one clip needs no choice; 4 s of it.
  j = Ok(c->Post("/v1/query?k=3&end_s=4", fbx, "application/octet-stream"));
  EXPECT_FALSE(j["hits"].empty());
  r = c->Post("/v1/query?k=3&clip=nope", glb, "model/gltf-binary");
  ExpectError(r, 400, "invalid_argument");
  EXPECT_NE(r->body.find("'" + clip + "'"), std::string::npos) << r->body;
  // Truncated: a clear 400 naming the upload, never a 500.
  r = c->Post("/v1/query?name=cut.fbx", fbx.substr(0, fbx.size() / 4),
              "application/octet-stream");
  ExpectError(r, 400, "bad_motion_file");
  EXPECT_NE(r->body.find("cut.fbx"), std::string::npos) << r->body;
}

}  // namespace
}  // namespace mocapdb
