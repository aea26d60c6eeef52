// `mocapdb serve` without a model (so under the sanitizers too): every route
// that needs none, every error code, pagination, validation of request
// values, limits, tokens, slow and malformed clients, 10,000 bad requests
// in parallel, takes ingested by another process appearing, and the
// command's start and clean stop on SIGTERM.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <thread>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "indexer/synth.h"
#include "query/server/request_parse.h"
#include "query/web_assets.h"
#include "tests/io/glb_pose.h"
#include "tests/server/server_fixtures.h"
#include "tests/test_backends.h"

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

constexpr int kTakes = 7;

class ServeHttp : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string tag = "serve_http_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, kTakes, 21, 4, 8));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/false);
    auto r = RunBinary(
        {"ingest", "--db", *db_, "--session", "day1", "--quiet", "--no-encode",
         *data_});  // no model: the shipped one is not registered
    ASSERT_EQ(r.exit_code, 0) << r.output;
    server::ServerOptions o;
    o.library_path = *db_;
    o.read_timeout_s = 1;  // so the slow-client cases end quickly
    o.keep_alive_timeout_s = 1;
    o.max_body_bytes = 1 << 20;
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
  static std::unique_ptr<httplib::Client> Client() {
    return ClientFor(server_->port());
  }
  static json Get(const std::string& path, int want = 200) {
    auto r = Client()->Get(path);
    EXPECT_TRUE(r) << path;
    if (!r) return json();
    EXPECT_EQ(r->status, want) << path << ": " << r->body;
    return JsonOf(r);
  }
  static json FirstTake() { return Get("/v1/takes?limit=1")["takes"][0]; }
  static std::string* data_;
  static std::string* db_;
  static server::Server* server_;
};
std::string* ServeHttp::data_ = nullptr;
std::string* ServeHttp::db_ = nullptr;
server::Server* ServeHttp::server_ = nullptr;

TEST_F(ServeHttp, HealthIsUpAndReadySaysWhyNot) {
  const json h = Get("/v1/health");
  EXPECT_EQ(h["status"], "ok");
  auto r = Client()->Get("/v1/ready");
  ExpectError(r, 503, "not_ready");
  const json j = JsonOf(r);
  EXPECT_EQ(j["ready"], false);
  EXPECT_EQ(j["takes"], kTakes);
  EXPECT_NE(j["error"]["message"].get<std::string>().find("no active model"),
            std::string::npos);
}

TEST_F(ServeHttp, SessionsListTheLibraryWithFacets) {
  const json j = Get("/v1/sessions");
  ASSERT_EQ(j["sessions"].size(), 1u);
  EXPECT_EQ(j["sessions"][0]["name"], "day1");
  EXPECT_EQ(j["sessions"][0]["takes"], kTakes);
  EXPECT_EQ(j["takes"], kTakes);
  ASSERT_EQ(j["skeletons"].size(), 1u);
  EXPECT_EQ(j["skeletons"][0]["joints"], SynthSkeleton().num_joints());
  EXPECT_TRUE(j["labels"].contains("content"));
}

TEST_F(ServeHttp, TakesPageWithACursorWithoutRepeatsOrGaps) {
  std::set<std::int64_t> seen;
  std::string cursor;
  int pages = 0;
  for (;;) {
    const json j =
        Get("/v1/takes?limit=2" + (cursor.empty() ? "" : "&cursor=" + cursor));
    EXPECT_EQ(j["total"], kTakes);
    EXPECT_LE(j["takes"].size(), 2u);
    for (const json& t : j["takes"]) {
      EXPECT_TRUE(seen.insert(t["id"].get<std::int64_t>()).second);
      for (const char* key : {"id", "session", "name", "duration_s", "fps",
                              "frames", "skeleton_id", "labels", "encoded_by"})
        EXPECT_TRUE(t.contains(key)) << key;
    }
    ++pages;
    if (j["next_cursor"].is_null()) break;
    cursor = j["next_cursor"].get<std::string>();
    ASSERT_LT(pages, 10);
  }
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(kTakes));
  EXPECT_EQ(pages, (kTakes + 1) / 2);
}

TEST_F(ServeHttp, TakesFilterBySessionLabelNameSkeletonAndDuration) {
  const json all = Get("/v1/takes?limit=500")["takes"];
  const json first = all[0];
  const std::string content = first["labels"]["content"][0];
  std::size_t with_content = 0;
  for (const json& t : all)
    for (const json& v : t["labels"]["content"]) with_content += v == content;
  EXPECT_EQ(Get("/v1/takes?label=content=" + content)["total"], with_content);
  EXPECT_EQ(Get("/v1/takes?label=" + content)["total"], with_content);
  EXPECT_EQ(Get("/v1/takes?session=day1")["total"], kTakes);
  EXPECT_EQ(Get("/v1/takes?session=nope")["total"], 0);
  // Name search is a case-insensitive substring of session/name.
  std::string upper = first["name"];
  for (char& c : upper) c = static_cast<char>(std::toupper(c));
  const json by_name = Get("/v1/takes?q=" + upper);
  ASSERT_GE(by_name["total"].get<int>(), 1);
  EXPECT_EQ(by_name["takes"][0]["name"], first["name"]);
  EXPECT_EQ(Get("/v1/takes?skeleton=" +
                std::to_string(first["skeleton_id"].get<int>()))["total"],
            kTakes);
  const double d = first["duration_s"];
  const json near = Get("/v1/takes?min_s=" + std::to_string(d - 1e-3) +
                        "&max_s=" + std::to_string(d + 1e-3));
  ASSERT_GE(near["total"].get<int>(), 1);
  for (const json& t : near["takes"]) {
    EXPECT_NEAR(t["duration_s"].get<double>(), d, 1e-3);
  }
}

TEST_F(ServeHttp, BadListingValuesAre400) {
  auto c = Client();
  for (const char* path :
       {"/v1/takes?limit=0", "/v1/takes?limit=501", "/v1/takes?limit=abc",
        "/v1/takes?cursor=-1", "/v1/takes?cursor=1x", "/v1/takes?min_s=-1",
        "/v1/takes?max_s=nan", "/v1/takes?skeleton=a", "/v1/takes?bogus=1",
        "/v1/takes?limit=1&limit=2", "/v1/sessions?x=1",
        "/v1/takes?q=%FF%FE"}) {
    ExpectError(c->Get(path), 400, "invalid_argument");
  }
}

TEST_F(ServeHttp, ATakeByIdWithItsSkeleton) {
  const json t = FirstTake();
  const json j = Get("/v1/takes/" + std::to_string(t["id"].get<int>()));
  EXPECT_EQ(j["name"], t["name"]);
  EXPECT_EQ(j["skeleton"]["joints"], SynthSkeleton().num_joints());
  EXPECT_EQ(j["skeleton"]["names"].size(),
            SynthSkeleton().joints.size() + SynthSkeleton().end_sites.size());
  // One bone per joint but the root and per end site: a line to draw each.
  ASSERT_TRUE(j["skeleton"].contains("bones")) << j.dump();
  EXPECT_EQ(j["skeleton"]["bones"].size(), j["skeleton"]["names"].size() - 1);
  EXPECT_EQ(j["keyframes"], false);  // no model
  auto c = Client();
  ExpectError(c->Get("/v1/takes/999999"), 404, "not_found");
  for (const char* bad : {"/v1/takes/abc", "/v1/takes/-1", "/v1/takes/1e3",
                          "/v1/takes/1234567890123456789", "/v1/takes/%20"})
    ExpectError(c->Get(bad), 400, "invalid_argument");
}

TEST_F(ServeHttp, MotionIsForwardKinematicsAsJsonOrFloat32) {
  const json t = FirstTake();
  const std::string base = "/v1/takes/" + std::to_string(t["id"].get<int>());
  const json m = Get(base + "/motion");
  const int points = m["points"];
  EXPECT_EQ(points, SynthSkeleton().num_joints() +
                        static_cast<int>(SynthSkeleton().end_sites.size()));
  EXPECT_EQ(m["frames"], t["frames"]);
  ASSERT_EQ(m["positions"].size(),
            static_cast<std::size_t>(m["frames"].get<int>() * points * 3));
  // Y-up: the head (the highest point) is above the hips.
  const int ref = m["skeleton"]["reference"];
  double top = -1e9;
  for (int p = 0; p < points; ++p)
    top = std::max(top, m["positions"][p * 3 + 1].get<double>());
  EXPECT_GT(top, m["positions"][ref * 3 + 1].get<double>());

  // A range at another rate: 1-3 s at 10 fps is 20 frames (end exclusive
  // at the take's 30 fps, resampled).
  const json part = Get(base + "/motion?start=1&end=3&fps=10");
  EXPECT_NEAR(part["frames"].get<int>(), 20, 1);
  EXPECT_EQ(part["start_frame"], 10);
  EXPECT_DOUBLE_EQ(part["fps"].get<double>(), 10.0);
  // Its first frame is the take's frame at 1 s.
  for (int i = 0; i < points * 3; ++i) {
    EXPECT_NEAR(part["positions"][i].get<double>(),
                m["positions"][30 * points * 3 + i].get<double>(), 0.02);
  }
  // The binary form holds the same numbers.
  auto r = Client()->Get(base + "/motion?start=1&end=3&fps=10&format=f32");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "application/octet-stream");
  EXPECT_EQ(r->get_header_value("X-Mocapdb-Points"), std::to_string(points));
  const int frames = std::stoi(r->get_header_value("X-Mocapdb-Frames"));
  ASSERT_EQ(r->body.size(),
            static_cast<std::size_t>(frames) * points * 3 * sizeof(float));
  std::vector<float> f(r->body.size() / sizeof(float));
  std::memcpy(f.data(), r->body.data(), r->body.size());
  for (std::size_t i = 0; i < f.size(); i += 97)
    EXPECT_NEAR(f[i], part["positions"][i].get<double>(), 0.006);
}

TEST_F(ServeHttp, BadMotionRequestsAre400) {
  const json t = FirstTake();
  const std::string base = "/v1/takes/" + std::to_string(t["id"].get<int>());
  auto c = Client();
  for (const std::string q :
       {"?start=-1", "?start=3&end=2", "?start=2&end=2", "?end=1000", "?fps=0",
        "?fps=1000", "?fps=abc", "?start=nan", "?start=inf", "?format=xml",
        "?start=1e400"}) {
    ExpectError(c->Get(base + "/motion" + q), 400, "invalid_argument");
  }
  ExpectError(c->Get("/v1/takes/999999/motion"), 404, "not_found");
}

TEST_F(ServeHttp, ExportIsTheRangeAsBvh) {
  const json t = FirstTake();
  const std::string base = "/v1/takes/" + std::to_string(t["id"].get<int>());
  auto r = Client()->Get(base + "/export.bvh?start=1&end=2.5");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_NE(r->get_header_value("Content-Disposition").find(".bvh"),
            std::string::npos);
  auto m = ParseBvh(r->body, "export.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 45);                     // frames 30 to 75 at 30 fps
  EXPECT_NE(m->skeleton.joints[0].name, "pelvis");  // the take's own
  ExpectError(Client()->Get(base + "/export.bvh?start=5&end=1"), 400,
              "invalid_argument");
  // canonical=1: the same range on the canonical body.
  r = Client()->Get(base + "/export.bvh?start=1&end=2.5&canonical=1");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_NE(r->get_header_value("Content-Disposition").find("_canonical.bvh"),
            std::string::npos);
  m = ParseBvh(r->body, "export.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 45);
  ASSERT_EQ(m->num_joints(), 22);
  EXPECT_EQ(m->skeleton.joints[0].name, "pelvis");
  ExpectError(Client()->Get(base + "/export.bvh?canonical=maybe"), 400,
              "invalid_argument");
}

// export.glb: the same range as glTF 2.0 binary, posed (by tinygltf and
// glTF's rules, not mocapdb's reader) where the BVH export's FK puts every
// joint, in metres and Y up: the synth takes are cm and Y-up.
TEST_F(ServeHttp, ExportGlbIsTheRangeInMetres) {
  const json t = FirstTake();
  const std::string base = "/v1/takes/" + std::to_string(t["id"].get<int>());
  for (const std::string canonical : {"", "&canonical=1"}) {
    auto r = Client()->Get(base + "/export.glb?start=1&end=2.5" + canonical);
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(r->get_header_value("Content-Type"), "model/gltf-binary");
    const std::string disposition = r->get_header_value("Content-Disposition");
    EXPECT_NE(disposition.find(canonical.empty() ? "-2.50.glb\""
                                                 : "_canonical.glb\""),
              std::string::npos)
        << disposition;
    testing::GlbTake g;
    std::string why;
    ASSERT_TRUE(testing::LoadGlb(r->body, &g, &why)) << why;
    auto bvh = Client()->Get(base + "/export.bvh?start=1&end=2.5" + canonical);
    ASSERT_TRUE(bvh && bvh->status == 200);
    auto m = ParseBvh(bvh->body, "export.bvh");
    ASSERT_TRUE(m.ok()) << m.status().message();
    ASSERT_EQ(g.num_keys(), 45);  // frames 30 to 75 at 30 fps
    EXPECT_NEAR(g.duration(), 44 / 30.0, 1e-5);
    ASSERT_EQ(static_cast<int>(g.names.size()), m->num_joints());
    for (int j = 0; j < m->num_joints(); ++j)
      EXPECT_EQ(g.names[j], m->skeleton.joints[j].name);
    EXPECT_EQ(g.names[0] == "pelvis", !canonical.empty());
    const tinygltf::Value& extras = g.model.asset.extras;
    EXPECT_DOUBLE_EQ(extras.Get("source_meters_per_unit").GetNumberAsDouble(),
                     0.01);
    EXPECT_EQ(extras.Get("source_up_axis").Get<std::string>(), "+Y");
    const GlobalPositions gp = ComputeGlobalPositions(*m);
    double worst = 0;
    for (int f = 0; f < g.num_keys(); ++f) {
      const std::vector<Eigen::Vector3d> p = g.PoseAtKey(f);
      for (int j = 0; j < m->num_joints(); ++j)
        worst = std::max(worst, (p[j] - 0.01 * gp.at(f, j)).norm());
    }
    EXPECT_LE(worst, 1e-3) << canonical;  // metres; BVH text rounds at 1e-6
  }
  ExpectError(Client()->Get(base + "/export.glb?start=5&end=1"), 400,
              "invalid_argument");
  ExpectError(Client()->Get("/v1/takes/999999/export.glb"), 404, "not_found");
}

// Onto another skeleton: a library take's (GET ?onto=ID) or a posted one
// (a BVH hierarchy alone, or a whole file); bad targets are JSON errors.
TEST_F(ServeHttp, ExportOntoAnotherSkeleton) {
  const json takes = Get("/v1/takes?limit=2")["takes"];
  ASSERT_EQ(takes.size(), 2u);
  const std::string base =
      "/v1/takes/" + std::to_string(takes[0]["id"].get<int>());
  const std::string other = std::to_string(takes[1]["id"].get<int>());
  auto r = Client()->Get(base + "/export.bvh?start=1&end=2.5&onto=" + other);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_NE(r->get_header_value("Content-Disposition").find("_onto_"),
            std::string::npos);
  auto m = ParseBvh(r->body, "export.bvh");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->num_frames, 45);

  // The UE mannequin's hierarchy as the body: the range comes out on it.
  Result<Motion> ue = SynthesizeTake("walk", "normal", 1, 30, 3, "unreal");
  ASSERT_TRUE(ue.ok());
  const std::string whole = WriteBvh(*ue);
  const std::string header = whole.substr(0, whole.find("MOTION"));
  for (const std::string& body : {header, whole}) {
    r = Client()->Post(base + "/export.bvh?start=1&end=2.5", body,
                       "application/octet-stream");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    m = ParseBvh(r->body, "export.bvh");
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->num_frames, 45);
    ASSERT_EQ(m->num_joints(), ue->num_joints());
    EXPECT_EQ(m->skeleton.joints[1].name, "pelvis");
    EXPECT_EQ(m->skeleton.joints[0].channels, ue->skeleton.joints[0].channels);
  }

  ExpectError(Client()->Get(base + "/export.bvh?onto=999999"), 404,
              "not_found");
  ExpectError(Client()->Get(base + "/export.bvh?onto=abc"), 400,
              "invalid_argument");
  ExpectError(
      Client()->Get(base + "/export.bvh?onto=" + other + "&canonical=1"), 400,
      "invalid_argument");
  ExpectError(Client()->Post(base + "/export.bvh?onto=" + other, header,
                             "application/octet-stream"),
              400, "invalid_argument");
  ExpectError(Client()->Post(base + "/export.bvh", "", "text/plain"), 400,
              "invalid_argument");
  ExpectError(
      Client()->Post(base + "/export.bvh", "HIERARCHY\nROOT", "text/plain"),
      400, "parse_error");
  // A skeleton without legs: 422, naming what is missing.
  r = Client()->Post(
      base + "/export.bvh",
      "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition "
      "Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Spine\n {\n"
      "  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End "
      "Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\n",
      "text/plain");
  ExpectError(r, 422, "unmappable_skeleton");
  EXPECT_NE(JsonOf(r)["error"]["message"].get<std::string>().find("thigh_l"),
            std::string::npos)
      << r->body;
}

TEST_F(ServeHttp, KeyframesAndQueriesNeedAModel) {
  const json t = FirstTake();
  ExpectError(Client()->Get("/v1/takes/" + std::to_string(t["id"].get<int>()) +
                            "/keyframes"),
              404, "not_found");
  auto r = Client()->Post(
      "/v1/query",
      json({{"take", t["id"]}, {"start_s", 0}, {"end_s", 2}}).dump(),
      "application/json");
  ExpectError(r, 503, "not_ready");
  EXPECT_EQ(r->get_header_value("Retry-After"), "1");
}

TEST_F(ServeHttp, UnknownRoutesMethodsAndPathsAreJsonErrors) {
  auto c = Client();
  ExpectError(c->Get("/v1/nope"), 404, "not_found");
  ExpectError(c->Get("/v1/takes/1/nope"), 404, "not_found");
  ExpectError(c->Get("/v1/query"), 405, "method_not_allowed");
  ExpectError(c->Post("/v1/takes", "", "application/json"), 405,
              "method_not_allowed");
  ExpectError(c->Delete("/v1/takes/1"), 405, "method_not_allowed");
  // Nothing outside the compiled-in files is served.
  for (const char* p :
       {"/etc/passwd", "/../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd",
        "/app.js/../index.html", "/index.html%00", "/web/app.js"}) {
    auto r = c->Get(p);
    ASSERT_TRUE(r) << p;
    EXPECT_TRUE(r->status == 404 || r->status == 400) << p << " " << r->status;
    EXPECT_EQ(r->body.find("root:"), std::string::npos);
  }
}

TEST_F(ServeHttp, TheUiIsServedFromTheBinary) {
  auto c = Client();
  auto r = c->Get("/");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "text/html; charset=utf-8");
  EXPECT_NE(r->body.find("<script src=\"app.js\"></script>"),
            std::string::npos);
  EXPECT_NE(
      r->get_header_value("Content-Security-Policy").find("default-src 'self'"),
      std::string::npos);
  for (const char* f : {"/app.js", "/app.css", "/index.html"}) {
    auto a = c->Get(f);
    ASSERT_TRUE(a) << f;
    EXPECT_EQ(a->status, 200) << f;
    EXPECT_EQ(a->body, std::string(FindWebAsset(f + 1)->body)) << f;
  }
}

TEST_F(ServeHttp, QueryBodiesAreValidated) {
  auto c = Client();
  const json t = FirstTake();
  const auto post = [&](const std::string& body, const std::string& type) {
    return c->Post("/v1/query", body, type);
  };
  ExpectError(post("{\"take\": 1, \"start_s\": ", "application/json"), 400,
              "bad_json");
  ExpectError(post("", "application/json"), 400, "bad_json");
  ExpectError(post("[1, 2]", "application/json"), 400, "invalid_argument");
  ExpectError(post("{\"take\": \"\xff\xfe\"}", "application/json"), 400,
              "bad_json");  // invalid UTF-8
  for (const json& bad :
       {json{{"take", t["id"]}, {"k", 100000}},
        json{{"take", t["id"]}, {"k", 0}},
        json{{"take", t["id"]}, {"k", -5}},
        json{{"take", t["id"]}, {"k", 1.5}},
        json{{"take", t["id"]}, {"k", "ten"}},
        json{{"take", t["id"]}, {"k", 18446744073709551615ull}},
        json{{"take", t["id"]}, {"start_s", -1}, {"end_s", 2}},
        json{{"take", t["id"]}, {"start_s", 3}, {"end_s", 2}},
        json{{"take", t["id"]}, {"start_s", 0}, {"end_s", 1e6}},
        json{{"take", t["id"]}, {"start_s", "1"}},
        json{{"take", t["id"]}, {"space", "nope"}},
        json{{"take", t["id"]}, {"mirror", "yes"}},
        json{{"take", t["id"]}, {"session", std::string(5000, 'a')}},
        json{{"take", t["id"]}, {"bogus", 1}},
        json{{"take", t["id"]}, {"bvh", "HIERARCHY"}},
        json{{"take", -3}},
        json{{"take", true}},
        json{{"take", ""}},
        json::object(),
        json{{"start_s", 1}}}) {
    ExpectError(post(bad.dump(), "application/json"), 400, "invalid_argument");
  }
  // Content types: JSON, or a BVH body.
  ExpectError(post("{}", "application/xml"), 415, "unsupported_media_type");
  ExpectError(post("{}", "text/html"), 415, "unsupported_media_type");
  // No Content-Type at all.
  const std::string none =
      RawExchange(server_->port(),
                  "POST /v1/query HTTP/1.1\r\nHost: x\r\nConnection: close\r\n"
                  "Content-Length: 2\r\n\r\n{}");
  EXPECT_NE(none.find("HTTP/1.1 415"), std::string::npos) << none;
  // A multipart body that does not parse is refused before any route.
  auto multipart = post("{}", "multipart/form-data; boundary=x");
  ASSERT_TRUE(multipart);
  EXPECT_EQ(multipart->status, 400);
  // A bad BVH names the upload, line and column.
  auto r = c->Post("/v1/query?name=clip.bvh", "HIERARCHY\nROOT Hips\n{\n",
                   "application/x-bvh");
  ExpectError(r, 400, "bad_bvh");
  EXPECT_NE(JsonOf(r)["error"]["message"].get<std::string>().find("clip.bvh:"),
            std::string::npos)
      << r->body;
  ExpectError(c->Post("/v1/query?k=0", "HIERARCHY", "application/x-bvh"), 400,
              "invalid_argument");
  ExpectError(c->Post("/v1/query?take=1", "HIERARCHY", "application/x-bvh"),
              400, "invalid_argument");
  ExpectError(c->Post("/v1/query", "", "application/x-bvh"), 400,
              "invalid_argument");
  // A path in the name is reduced to its last part, never opened.
  r = c->Post("/v1/query?name=/etc/passwd", "HIERARCHY\n", "application/x-bvh");
  ExpectError(r, 400, "bad_bvh");
  EXPECT_EQ(JsonOf(r)["error"]["message"].get<std::string>().find("/etc/"),
            std::string::npos);
}

TEST_F(ServeHttp, ABodyPastTheLimitIs413) {
  auto r = Client()->Post("/v1/query", std::string((1 << 20) + 10, 'x'),
                          "application/x-bvh");
  ExpectError(r, 413, "too_large");
  EXPECT_EQ(Get("/v1/health")["status"], "ok");
}

TEST_F(ServeHttp, TruncatedAndMalformedRequestsDoNotHurtTheServer) {
  const int port = server_->port();
  // A body shorter than its Content-Length, then the client stops sending.
  std::string reply = RawExchange(
      port,
      "POST /v1/query HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
      "Content-Length: 100\r\n\r\n{\"take\": 1,",
      20, /*half_close=*/true);
  EXPECT_EQ(reply.find("HTTP/1.1 2"), std::string::npos) << reply;
  // The same, the client silent: the read timeout ends it.
  reply = RawExchange(
      port,
      "POST /v1/query HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
      "Content-Length: 100\r\n\r\n{\"take\"");
  EXPECT_EQ(reply.find("HTTP/1.1 2"), std::string::npos) << reply;
  // Garbage, a bad request line, a huge header.
  reply = RawExchange(port, "\x16\x03\x01\x02\x00garbage\r\n\r\n");
  EXPECT_EQ(reply.find("HTTP/1.1 2"), std::string::npos) << reply;
  reply = RawExchange(port, "GET\r\n\r\n");
  EXPECT_EQ(reply.find("HTTP/1.1 2"), std::string::npos) << reply;
  reply = RawExchange(port, "GET /v1/health HTTP/1.1\r\nX: " +
                                std::string(100000, 'a') + "\r\n\r\n");
  EXPECT_EQ(reply.find("HTTP/1.1 2"), std::string::npos);
  EXPECT_EQ(Get("/v1/health")["status"], "ok");
}

TEST_F(ServeHttp, IdleAndSlowConnectionsAreClosed) {
  // Connects and says nothing, or starts a request and stalls: the server
  // closes both (its read timeout is 1 s here; the wait allows 20).
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(RawExchange(server_->port(), "", 20), "");
  EXPECT_EQ(RawExchange(server_->port(), "GET /v1/health HTTP/1.1\r\nHo", 20)
                .find("HTTP/1.1 200"),
            std::string::npos);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(35));
}

TEST_F(ServeHttp, TenThousandBadRequestsInParallelThenAGoodOne) {
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"GET", "/v1/takes/abc"},
      {"GET", "/v1/takes?limit=-1"},
      {"GET", "/v1/nope"},
      {"POST", "{not json"},
      {"POST", "{\"take\": 1, \"k\": 99999999}"},
      {"POST", "{\"take\": \"\xc3\x28\"}"},
      {"TYPE", "{}"},
      {"GET", "/v1/takes/1/motion?fps=-3"},
  };
  constexpr int kThreads = 40, kEach = 250;  // 10,000
  std::atomic<int> answered{0}, wrong{0}, failed{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      auto c = Client();
      c->set_keep_alive(true);
      for (int i = 0; i < kEach; ++i) {
        const auto& [kind, what] = bad[(t + i) % bad.size()];
        httplib::Result r = kind == "GET" ? c->Get(what)
                            : kind == "POST"
                                ? c->Post("/v1/query", what, "application/json")
                                : c->Post("/v1/query", what, "text/xml");
        if (!r) {
          ++failed;
          continue;
        }
        ++answered;
        // 4xx for the request, or 503 when the backlog was full; never 2xx
        // or 500.
        if (!(r->status >= 400 && r->status < 500) && r->status != 503) ++wrong;
      }
    });
  }
  for (std::thread& th : threads) th.join();
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(failed.load(), 0);
  EXPECT_EQ(answered.load(), kThreads * kEach);
  EXPECT_EQ(Get("/v1/health")["status"], "ok");
  EXPECT_EQ(Get("/v1/takes?limit=1")["total"], kTakes);
  // The metrics counted them by route, without a series per bad path.
  auto m = Client()->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  EXPECT_NE(m->body.find("mocapdb_http_requests_total{route=\"/v1/query\","
                         "method=\"POST\",status=\"400\"}"),
            std::string::npos);
  EXPECT_EQ(m->body.find("/v1/takes/abc"), std::string::npos);
  EXPECT_NE(m->body.find("mocapdb_library_takes " + std::to_string(kTakes)),
            std::string::npos);
}

TEST_F(ServeHttp, TakesIngestedByAnotherProcessAppear) {
  const std::string more =
      SynthDir("serve_http_more_" + std::to_string(getpid()), 3, 77, 4, 5);
  const std::uint64_t generation = server_->snapshot()->generation;
  auto r = RunBinary({"ingest", "--db", *db_, "--session", "day2", "--quiet",
                      "--no-encode", more});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The poller looks every 0.1 s; 60 s is a bound, not an expectation.
  json j;
  for (int i = 0; i < 600; ++i) {
    j = Get("/v1/takes?session=day2");
    if (j["total"] == 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(j["total"], 3);
  EXPECT_GT(server_->snapshot()->generation, generation);
  EXPECT_EQ(Get("/v1/sessions")["sessions"].size(), 2u);
  std::filesystem::remove_all(more);
}

TEST(ServeSecurity, ANonLoopbackHostNeedsATokenOrInsecure) {
  EXPECT_TRUE(server::IsLoopbackHost("127.0.0.1"));
  EXPECT_TRUE(server::IsLoopbackHost("127.5.0.1"));
  EXPECT_TRUE(server::IsLoopbackHost("localhost"));
  EXPECT_TRUE(server::IsLoopbackHost("::1"));
  EXPECT_TRUE(server::IsLoopbackHost("[::1]"));
  for (const char* h : {"0.0.0.0", "::", "10.1.2.3", "192.168.0.1",
                        "example.com", "128.0.0.1", ""})
    EXPECT_FALSE(server::IsLoopbackHost(h)) << h;
  server::ServerOptions o;
  o.host = "0.0.0.0";
  const Status s = server::CheckExposure(o);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("--token"), std::string::npos);
  EXPECT_NE(s.message().find("--insecure"), std::string::npos);
  o.token = "t";
  EXPECT_TRUE(server::CheckExposure(o).ok());
  o.token.clear();
  o.insecure = true;
  EXPECT_TRUE(server::CheckExposure(o).ok());
  // The command refuses before binding.
  auto r = RunBinary({"serve", "--db", "/nonexistent.db", "--host", "0.0.0.0"});
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--token"), std::string::npos) << r.output;
}

TEST(ServeSecurity, ATokenIsRequiredOnTheApiButNotForHealthOrTheUi) {
  const std::string tag = "serve_token_" + std::to_string(getpid());
  const std::string db = FreshDir(tag) + "/lib.db";
  testing_support::PrepareLibrary(db, "", false);
  server::ServerOptions o;
  o.library_path = db;
  o.token = "s3cret-token";
  auto s = StartServer(o);
  ASSERT_TRUE(s);
  auto c = ClientFor(s->port());
  auto r = c->Get("/v1/takes");
  ExpectError(r, 401, "unauthorized");
  EXPECT_EQ(r->get_header_value("WWW-Authenticate"), "Bearer");
  ExpectError(c->Get("/v1/takes", {{"Authorization", "Bearer wrong"}}), 401,
              "unauthorized");
  ExpectError(c->Get("/v1/takes", {{"Authorization", "s3cret-token"}}), 401,
              "unauthorized");
  ExpectError(c->Post("/v1/query", "{}", "application/json"), 401,
              "unauthorized");
  r = c->Get("/v1/takes", {{"Authorization", "Bearer s3cret-token"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(c->Get("/v1/health")->status, 200);
  EXPECT_EQ(c->Get("/")->status, 200);
}

TEST(ServeRequestParse, ValuesAreCheckedStrictly) {
  using namespace server;
  EXPECT_TRUE(IsValidUtf8("plain"));
  EXPECT_TRUE(IsValidUtf8("caf\xc3\xa9 \xe2\x82\xac \xf0\x9f\x98\x80"));
  for (const char* bad : {"\xff", "\xc3", "\xc0\xaf", "\xe0\x80\xaf",
                          "\xed\xa0\x80", "\xf4\x90\x80\x80", "a\x80"})
    EXPECT_FALSE(IsValidUtf8(bad)) << bad;
  EXPECT_EQ(*ParseId("42", "id"), 42);
  for (const char* bad :
       {"", "-1", "+1", " 1", "1 ", "0x1", "1.0", "1234567890123456789"})
    EXPECT_FALSE(ParseId(bad, "id").ok()) << bad;
  EXPECT_EQ(*ParseInteger("5", "k", 1, 10), 5);
  EXPECT_FALSE(ParseInteger("11", "k", 1, 10).ok());
  EXPECT_FALSE(ParseInteger("99999999999999999999", "k", 1, 10).ok());
  EXPECT_DOUBLE_EQ(*ParseNumber("2.5", "s", 0, 10), 2.5);
  for (const char* bad : {"nan", "inf", "-0.1", "1e400", "2,5", "", "1s"})
    EXPECT_FALSE(ParseNumber(bad, "s", 0, 10).ok()) << bad;
  EXPECT_TRUE(*ParseFlag("", "mirror"));
  EXPECT_FALSE(*ParseFlag("false", "mirror"));
  EXPECT_FALSE(ParseFlag("maybe", "mirror").ok());
  // The body: every field, and the messages name what is wrong.
  QueryLimits limits;
  auto b = ParseQueryJson(json{{"take", "day1/walk"},
                               {"start_s", 1},
                               {"end_s", 5},
                               {"k", 3},
                               {"space", "both"},
                               {"mirror", true},
                               {"exclude_take", true},
                               {"session", "day1"},
                               {"label", "walk"}},
                          limits);
  ASSERT_TRUE(b.ok()) << b.status().message();
  EXPECT_EQ(b->request.take, "day1/walk");
  EXPECT_DOUBLE_EQ(b->request.start->value, 1);
  EXPECT_DOUBLE_EQ(b->request.end->value, 5);
  EXPECT_EQ(b->request.k, 3);
  EXPECT_EQ(b->request.spaces.size(), 2u);
  EXPECT_TRUE(b->request.mirror && b->request.exclude_take);
  EXPECT_EQ(b->request.session, "day1");
  EXPECT_EQ(b->request.label, "walk");
  EXPECT_TRUE(b->request.clip_path.empty());
  EXPECT_TRUE(b->request.export_dir.empty());
  auto k = ParseQueryJson(json{{"take", 1}, {"k", 1000}}, limits);
  ASSERT_FALSE(k.ok());
  EXPECT_NE(k.status().message().find("\"k\" must be from 1 to 100"),
            std::string::npos)
      << k.status().message();
  auto unknown = ParseQueryJson(json{{"take", 1}, {"export", "/tmp"}}, limits);
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("unknown field 'export'"),
            std::string::npos);
  auto p = ParseQueryParams(
      {{"k", "4"}, {"mirror", ""}, {"start_s", "0.5"}, {"refine", "false"}},
      "HIERARCHY", limits);
  ASSERT_TRUE(p.ok()) << p.status().message();
  EXPECT_EQ(p->request.k, 4);
  EXPECT_TRUE(p->request.mirror);
  EXPECT_FALSE(p->request.refine);
  EXPECT_TRUE(ParseQueryJson(json{{"take", 1}}, limits)->request.refine);
  EXPECT_FALSE(ParseQueryParams({{"take", "1"}}, "HIERARCHY", limits).ok());
  EXPECT_FALSE(ParseQueryParams({{"k", "1"}, {"k", "2"}}, "X", limits).ok());
}

// Base64 both ways (RFC 4648's test vectors and every byte value), strict
// on what it decodes; "file_base64" carries any motion file in a JSON body.
TEST(ServeRequestParse, Base64AndFileUploadsInJson) {
  using namespace server;
  const std::vector<std::pair<std::string, std::string>> vectors = {
      {"", ""},
      {"f", "Zg=="},
      {"fo", "Zm8="},
      {"foo", "Zm9v"},
      {"foob", "Zm9vYg=="},
      {"fooba", "Zm9vYmE="},
      {"foobar", "Zm9vYmFy"}};
  for (const auto& [plain, coded] : vectors) {
    EXPECT_EQ(Base64Encode(plain), coded);
    EXPECT_EQ(*Base64Decode(coded, "x"), plain);
  }
  std::string every;
  for (int i = 0; i < 256; ++i) every += static_cast<char>(i);
  for (std::size_t n = 250; n <= 256; ++n)
    EXPECT_EQ(*Base64Decode(Base64Encode(every.substr(0, n)), "x"),
              every.substr(0, n));
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"Zm9", "not a multiple of 4"},
      {"Zm9v\n", "not a multiple of 4"},
      {"Zm 9", "at offset 2"},
      {"Z===", "at offset 1"},
      {"Zg==Zm9v", "at offset 2"},
      {"Zm=v", "at offset 2"},
      {std::string("Zm9\0", 4), "at offset 3"}};
  for (const auto& [text, why] : bad) {
    Result<std::string> d = Base64Decode(text, "\"file_base64\"");
    ASSERT_FALSE(d.ok()) << text;
    EXPECT_NE(d.status().message().find(why), std::string::npos)
        << d.status().message();
    EXPECT_EQ(d.status().message().rfind("\"file_base64\" is not base64", 0),
              0u)
        << d.status().message();
  }
  QueryLimits limits;
  auto f = ParseQueryJson(
      json{{"file_base64", Base64Encode("glTF\x02")}, {"clip", "run"}}, limits);
  ASSERT_TRUE(f.ok()) << f.status().message();
  EXPECT_EQ(f->bvh, "glTF\x02");
  EXPECT_TRUE(f->format_from_bytes);
  EXPECT_EQ(f->clip, "run");
  auto both = ParseQueryJson(
      json{{"bvh", "HIERARCHY"}, {"file_base64", Base64Encode("x")}}, limits);
  ASSERT_FALSE(both.ok());
  EXPECT_NE(both.status().message().find("not both"), std::string::npos);
  EXPECT_FALSE(ParseQueryJson(json{{"file_base64", ""}}, limits).ok());
  EXPECT_FALSE(
      ParseQueryJson(json{{"file_base64", "Zg=="}, {"take", 1}}, limits).ok());

  // An upload's parameters and bytes as the JSON body asking the same.
  const std::multimap<std::string, std::string> params = {
      {"k", "4"},       {"mirror", ""},     {"start_s", "0.5"},
      {"end_s", "2.5"}, {"space", "codes"}, {"name", "a.bvh"}};
  auto j = UploadAsQueryJson(params, "HIERARCHY\n", true, limits);
  ASSERT_TRUE(j.ok()) << j.status().message();
  EXPECT_EQ(*j, json({{"k", 4},
                      {"mirror", true},
                      {"start_s", 0.5},
                      {"end_s", 2.5},
                      {"space", "codes"},
                      {"name", "a.bvh"},
                      {"bvh", "HIERARCHY\n"}}));
  auto again = ParseQueryJson(*j, limits);
  ASSERT_TRUE(again.ok()) << again.status().message();
  EXPECT_EQ(again->request.k, 4);
  EXPECT_TRUE(again->request.mirror);
  EXPECT_FALSE(again->format_from_bytes);
  // Binary bytes, or a type that does not say BVH: base64, format sniffed.
  const std::string glb("glTF\x02\x00\xff", 7);
  for (bool bvh_type : {true, false}) {
    auto g = UploadAsQueryJson({{"clip", "run"}}, glb, bvh_type, limits);
    ASSERT_TRUE(g.ok());
    EXPECT_EQ((*g)["file_base64"], Base64Encode(glb));
    EXPECT_FALSE(g->contains("bvh"));
  }
  EXPECT_TRUE(UploadAsQueryJson({}, "HIERARCHY", false, limits)
                  ->contains("file_base64"));
  // The upload's own errors.
  auto k = UploadAsQueryJson({{"k", "x"}}, "HIERARCHY", true, limits);
  ASSERT_FALSE(k.ok());
  EXPECT_NE(k.status().message().find("\"k\" must be a whole number"),
            std::string::npos)
      << k.status().message();
  EXPECT_FALSE(
      UploadAsQueryJson({{"take", "1"}}, "HIERARCHY", true, limits).ok());
}

// The command itself: prints where it listens, answers, and stops cleanly
// on SIGTERM (exit code 0).
TEST(ServeCommand, StartsOnAFreePortAndStopsOnSigterm) {
  const std::string tag = "serve_cmd_" + std::to_string(getpid());
  const std::string db = FreshDir(tag) + "/lib.db";
  testing_support::PrepareLibrary(db, "", false);
  int out[2];
  ASSERT_EQ(pipe(out), 0);
  std::fflush(stdout);
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(out[1], 1);
    close(out[0]);
    execl(MOCAPDB_BINARY, MOCAPDB_BINARY, "serve", "--db", db.c_str(), "--port",
          "0", static_cast<char*>(nullptr));
    _exit(127);
  }
  close(out[1]);
  std::string line;
  char c = 0;
  while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
  const std::size_t at = line.find("http://127.0.0.1:");
  ASSERT_NE(at, std::string::npos) << line;
  const int port = std::stoi(line.substr(at + 17));
  auto client = ClientFor(port);
  auto r = client->Get("/v1/health");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  close(out[0]);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

// The server on a PostgreSQL library: the same listings, and takes another
// process ingests appear (the poller follows the library's generation).
TEST(ServePostgres, ListsTheLibraryAndFollowsIngestsByAnotherProcess) {
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "serve_pg");
  ASSERT_FALSE(url.empty());
  const std::string data = SynthDir("serve_pg", 4, 51, 3, 5);
  auto r = RunBinary({"ingest", "--db", url, "--session", "day1", "--quiet",
                      "--no-encode", data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  server::ServerOptions o;
  o.library_path = url;
  auto srv = StartServer(o);
  ASSERT_NE(srv, nullptr);
  auto client = ClientFor(srv->port());
  auto takes = JsonOf(client->Get("/v1/takes"));
  EXPECT_EQ(takes["total"], 4) << takes.dump();
  auto first = takes["takes"][0];
  auto one = JsonOf(client->Get("/v1/takes/" + first["id"].dump()));
  EXPECT_EQ(one["name"], first["name"]) << one.dump();
  auto motion = client->Get("/v1/takes/" + first["id"].dump() + "/motion");
  ASSERT_TRUE(motion);
  EXPECT_EQ(motion->status, 200) << motion->body;
  const std::uint64_t generation = srv->snapshot()->generation;
  const std::string more = SynthDir("serve_pg_more", 3, 52, 3, 4);
  r = RunBinary({"ingest", "--db", url, "--session", "day2", "--quiet",
                 "--no-encode", more});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  nlohmann::json j;
  for (int i = 0; i < 600; ++i) {  // polled every 0.1 s; 60 s is a bound
    j = JsonOf(client->Get("/v1/takes?session=day2"));
    if (j["total"] == 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(j["total"], 3) << j.dump();
  EXPECT_GT(srv->snapshot()->generation, generation);
  EXPECT_EQ(JsonOf(client->Get("/v1/sessions"))["sessions"].size(), 2u);
}

// A `mocapdb serve` process on a free port, stopped by SIGTERM at the end.
class ServeProcess {
 public:
  explicit ServeProcess(std::vector<std::string> args) {
    args.insert(args.begin(), {MOCAPDB_BINARY, "serve", "--port", "0"});
    int out[2];
    if (pipe(out) != 0) return;
    std::fflush(stdout);
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], 1);
      close(out[0]);
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(MOCAPDB_BINARY, argv.data());
      _exit(127);
    }
    close(out[1]);
    fd_ = out[0];
    std::string line;
    char c = 0;
    while (read(fd_, &c, 1) == 1 && c != '\n') line += c;
    const std::size_t at = line.find("http://127.0.0.1:");
    if (at != std::string::npos) port_ = std::stoi(line.substr(at + 17));
  }
  ~ServeProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      waitpid(pid_, &status, 0);
    }
    if (fd_ >= 0) close(fd_);
  }
  int port() const { return port_; }

 private:
  pid_t pid_ = -1;
  int fd_ = -1;
  int port_ = 0;
};

// Issue 32's replicas: two serve processes on one PostgreSQL library both
// reach the library's new generation within --poll + 1 s of an ingest in a
// third process, and every answer meanwhile is one whole generation: the
// same generation always lists the same takes, a later one a superset, and
// each listed take is whole (its frames as the library finally holds them).
TEST(ServePostgres, TwoReplicasFollowAnIngestInAThirdProcess) {
  const std::string url =
      testing::FreshLibrary(testing::Backend::kPostgres, "serve_replicas");
  ASSERT_FALSE(url.empty());
  auto r = RunBinary({"ingest", "--db", url, "--session", "day1", "--quiet",
                      "--no-encode", SynthDir("replicas_a", 3, 61, 3, 4)});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  constexpr double kPoll = 0.5;
  ServeProcess a({"--db", url, "--poll", "0.5"});
  ServeProcess b({"--db", url, "--poll", "0.5"});
  ASSERT_GT(a.port(), 0);
  ASSERT_GT(b.port(), 0);
  const int ports[2] = {a.port(), b.port()};
  for (int port : ports) {
    auto c = ClientFor(port);
    json j;
    const auto total = [&j] {
      return j.is_object() ? j.value("total", 0) : -1;
    };
    for (int i = 0; i < 300 && total() != 3; ++i) {
      j = JsonOf(c->Get("/v1/takes"));
      if (total() != 3)
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ASSERT_EQ(j["total"], 3) << j.dump();
  }
  // Each replica's answers while the third process ingests: generation ->
  // "session/name:frames" of every take listed.
  using Listing = std::set<std::string>;
  std::vector<std::vector<std::pair<std::int64_t, Listing>>> seen(2);
  std::atomic<bool> stop{false};
  std::vector<std::thread> watchers;
  for (int i = 0; i < 2; ++i) {
    watchers.emplace_back([&, i] {
      auto c = ClientFor(ports[i]);
      while (!stop) {
        const json j = JsonOf(c->Get("/v1/takes?limit=100"));
        if (!j.contains("library_generation")) continue;
        Listing l;
        for (const json& t : j["takes"]) {
          l.insert(t["session"].get<std::string>() + "/" +
                   t["name"].get<std::string>() + ":" +
                   std::to_string(t["frames"].get<int>()));
        }
        seen[i].emplace_back(j["library_generation"].get<std::int64_t>(),
                             std::move(l));
      }
    });
  }
  r = RunBinary({"ingest", "--db", url, "--session", "day2", "--quiet",
                 "--no-encode", SynthDir("replicas_b", 4, 62, 3, 4)});
  const auto ingested = std::chrono::steady_clock::now();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto lib = Library::Open(url, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib.ok()) << lib.status().message();
  const std::int64_t final_generation = *(*lib)->DataVersion();
  double reached_s[2] = {-1, -1};
  for (int i = 0; i < 2; ++i) {
    auto c = ClientFor(ports[i]);
    for (int k = 0; k < 1000; ++k) {
      const json j = JsonOf(c->Get("/v1/ready"));
      if (j.is_object() &&
          j.value("library_generation", std::int64_t{0}) >= final_generation) {
        reached_s[i] = std::chrono::duration<double>(
                           std::chrono::steady_clock::now() - ingested)
                           .count();
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  stop = true;
  for (std::thread& t : watchers) t.join();
  for (int i = 0; i < 2; ++i) {
    EXPECT_GE(reached_s[i], 0)
        << "replica " << i << " never reached " << final_generation;
    EXPECT_LE(reached_s[i], kPoll + 1.0) << "replica " << i;
  }
  Listing final_listing;
  const auto listed = (*lib)->ListTakes();
  ASSERT_TRUE(listed.ok());
  for (const TakeInfo& t : *listed) {
    final_listing.insert(t.session + "/" + t.name + ":" +
                         std::to_string(t.num_frames));
  }
  ASSERT_EQ(final_listing.size(), 7u);
  for (int i = 0; i < 2; ++i) {
    ASSERT_FALSE(seen[i].empty());
    std::map<std::int64_t, Listing> by_generation;
    for (const auto& [g, l] : seen[i]) {
      auto [it, fresh] = by_generation.emplace(g, l);
      EXPECT_EQ(it->second, l) << "replica " << i << ": generation " << g
                               << " answered with two listings";
      for (const std::string& take : l)
        EXPECT_TRUE(final_listing.count(take)) << take << " is not whole";
    }
    const Listing* before = nullptr;
    for (const auto& [g, l] : by_generation) {
      if (before != nullptr) {
        EXPECT_TRUE(
            std::includes(l.begin(), l.end(), before->begin(), before->end()))
            << "replica " << i << ": generation " << g << " lost takes";
      }
      before = &l;
    }
    std::printf(
        "replica %d: generation %lld after %.2f s; %zu answers "
        "from %zu generations\n",
        i, static_cast<long long>(final_generation), reached_s[i],
        seen[i].size(), by_generation.size());
    EXPECT_EQ(by_generation.rbegin()->second, final_listing);
    EXPECT_GE(by_generation.rbegin()->first, final_generation);
  }
  // /v1/metrics names the generation too.
  auto m = ClientFor(a.port())->Get("/v1/metrics");
  ASSERT_TRUE(m);
  EXPECT_NE(m->body.find("mocapdb_library_data_version " +
                         std::to_string(final_generation)),
            std::string::npos)
      << m->body;
}

}  // namespace
}  // namespace mocapdb
