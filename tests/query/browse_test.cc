// `mocapdb browse`: the merged key-frame timeline, key poses placed back in
// the take's world, the exports (parsed back), the contact sheet's pixels,
// the offline page, and the messages for takes without an encoding.
#include "query/browse.h"

#include <cairo.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/model/canonical_motion.h"
#include "engine/model/features.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "indexer/synth.h"
#include "tests/indexer/library_fixtures.h"
#include "tests/io/glb_pose.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using nlohmann::json;
using testing_support::FreshDir;
using testing_support::LibraryAt;
using testing_support::RunBinary;
using testing_support::SynthDir;

double MaxPositionError(const Motion& a, const Motion& b) {
  const GlobalPositions pa = ComputeGlobalPositions(a, true);
  const GlobalPositions pb = ComputeGlobalPositions(b, true);
  EXPECT_EQ(pa.xyz.size(), pb.xyz.size());
  double worst = 0;
  for (std::size_t i = 0; i < std::min(pa.xyz.size(), pb.xyz.size()); ++i)
    worst = std::max(worst, (pa.xyz[i] - pb.xyz[i]).norm());
  return worst;
}

// The merge of uniformly placed window key-frames: every window joins a
// take key-frame, the take's ends are key-frames, each key pose is the
// take's own pose at its frame, and the reconstruction keyed at those frames
// stays close to the take.
void CheckGroundTruthAssembly(const Result<Motion>& m, const std::string& name,
                              TakeSummary* out = nullptr) {
  ASSERT_TRUE(m.ok()) << m.status().message();
  ASSERT_DOUBLE_EQ(m->fps, 30);
  const int t = 120, kf = 16;
  WindowClassEncoding enc;
  enc.frames = t;
  enc.stride_frames = 15;
  enc.keyframes = kf;
  enc.start_frames = WindowStarts(m->num_frames, t, enc.stride_frames);
  ASSERT_GE(enc.num_windows(), 5);
  for (std::size_t w = 0; w < enc.start_frames.size(); ++w) {
    for (int k = 0; k < kf; ++k) {
      const int frame = static_cast<int>(std::lround(k * (t - 1.0) / (kf - 1)));
      enc.times.push_back(static_cast<float>(frame) / (t - 1));
    }
  }
  TakeSummary s;
  s.take.name = name;
  s.take.fps = 30;
  s.take.num_frames = m->num_frames;
  s.truth = *m;
  s.fps = 30;
  s.up = DetectUpAxis(*m).up;
  s.window_frames = t;
  ASSERT_TRUE(AssembleTakeSummary(enc, &s).ok());
  EXPECT_EQ(s.window_keyframes, kf);

  ASSERT_GE(s.keyframes.size(), 2u);
  EXPECT_EQ(s.keyframes.front().frame, 0);
  EXPECT_EQ(s.keyframes.back().frame, m->num_frames - 1);
  std::vector<bool> window_used(enc.num_windows(), false);
  for (std::size_t i = 0; i < s.keyframes.size(); ++i) {
    const TakeKeyframe& k = s.keyframes[i];
    if (i > 0) {
      EXPECT_GT(k.frame, s.keyframes[i - 1].frame);
    }
    EXPECT_FALSE(k.windows.empty());
    for (int w : k.windows) window_used[w] = true;
    EXPECT_DOUBLE_EQ(k.time_s, k.frame / 30.0);
  }
  for (int w = 0; w < enc.num_windows(); ++w)
    EXPECT_TRUE(window_used[w]) << "window " << w << " joined no key-frame";
  // 4 kf/s in every window; merged, between 0.6x and the 1/0.6 cap.
  EXPECT_GT(s.keyframes_per_s, 0.6 * 4);
  EXPECT_LT(s.keyframes_per_s, 4 / 0.6 + 0.1);

  // Every key pose is the take's pose at its frame.
  Result<Motion> at_keys = InterpolateKeyPoses(s.key_poses, s.key_frames(), 30);
  ASSERT_TRUE(at_keys.ok());
  const GlobalPositions truth = ComputeGlobalPositions(*m);
  const GlobalPositions keys = ComputeGlobalPositions(s.key_poses);
  double worst = 0;
  for (std::size_t i = 0; i < s.keyframes.size(); ++i)
    for (int j = 0; j < truth.points_per_frame; ++j)
      worst = std::max(worst, (keys.at(static_cast<int>(i), j) -
                               truth.at(s.keyframes[i].frame, j))
                                  .norm());
  EXPECT_LT(worst, 1e-9);
  // Between keys ~8 frames apart the SLERP of a smooth synthetic take stays
  // within a few centimetres (bandai1's uniform reference is 1.6 cm).
  EXPECT_LT(s.mpjpe, 3.0) << s.take.name;
  EXPECT_GT(s.mpjpe, 0.0);
  std::printf("%s: %zu key-frames, %.2f per s, MPJPE %.3f\n",
              s.take.name.c_str(), s.keyframes.size(), s.keyframes_per_s,
              s.mpjpe);
  if (out != nullptr) *out = std::move(s);
}

TEST(BrowseAssembly, KeyPosesAreTheTakesOwn) {
  // A synthetic turn (the root is the reference joint; heading changes).
  CheckGroundTruthAssembly(SynthesizeTake("turn", "normal", 9, 30, 3), "turn");
}

TEST(BrowseAssembly, KeyPosesOnABandaiTake) {
  // Bandai: a floor marker root above the hips.
  for (const std::string& f : ::mocapdb::testing::BandaiFiles()) {
    if (f.find("walk_normal") == std::string::npos) continue;
    Result<Motion> m = ReadBvhFile(f);
    ASSERT_TRUE(m.ok());
    ASSERT_NE(FindReferenceJoint(m->skeleton), 0);
    CheckGroundTruthAssembly(m, std::filesystem::path(f).stem().string());
    return;
  }
  FAIL() << "no bandai1 walk_normal take";
}

class Browse : public testing_support::SharedLibraryTest<Browse> {
 public:
  static bool MakeShared() {
    const std::string tag = "browse_" + std::to_string(getpid());
    data_ = new std::string(SynthDir(tag, 6, 17, 5, 9));
    raw_ = new std::string(SynthDir(tag + "_raw", 1, 23, 5, 6));
    db_ = new std::string(FreshDir(tag + "_db") + "/lib.db");
    out_ = new std::string(FreshDir(tag + "_out"));
    testing_support::PrepareLibrary(*db_, *data_, /*with_model=*/true);
    auto r = RunBinary(
        {"ingest", "--db", *db_, "--session", "synth", "--quiet", *data_});
    EXPECT_EQ(r.exit_code, 0) << r.output;
    const bool suite_ok = r.exit_code == 0;
    r = RunBinary({"ingest", "--db", *db_, "--session", "raw", "--quiet",
                   "--no-encode", *raw_});
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return suite_ok && r.exit_code == 0;
  }

 protected:
  static void TearDownTestSuite() {
    if (!Made()) return;
    for (const std::string* d : {data_, raw_, out_})
      std::filesystem::remove_all(*d);
    std::filesystem::remove_all(std::filesystem::path(*db_).parent_path());
    delete data_;
    delete raw_;
    delete db_;
    delete out_;
  }
  static std::string TakeOf(const std::string& session) {
    auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
    TakeFilter f;
    f.session = session;
    auto takes = lib->ListTakes(f);
    return takes.ok() && !takes->empty() ? session + "/" + takes->front().name
                                         : "";
  }
  static TakeSummary Summary(const std::string& take) {
    auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
    Result<TakeSummary> s = SummarizeTake(*lib, take, std::nullopt);
    EXPECT_TRUE(s.ok()) << s.status().message();
    return s.ok() ? std::move(s).value() : TakeSummary();
  }
  static std::string* data_;
  static std::string* raw_;
  static std::string* db_;
  static std::string* out_;
};
std::string* Browse::data_ = nullptr;
std::string* Browse::raw_ = nullptr;
std::string* Browse::db_ = nullptr;
std::string* Browse::out_ = nullptr;

TEST_F(Browse, SummaryOfAnEncodedTake) {
  const TakeSummary s = Summary(TakeOf("synth"));
  ASSERT_FALSE(s.keyframes.empty());
  EXPECT_EQ(s.keyframes.front().frame, 0);
  EXPECT_EQ(s.keyframes.back().frame, s.truth.num_frames - 1);
  EXPECT_EQ(s.key_poses.num_frames, static_cast<int>(s.keyframes.size()));
  EXPECT_EQ(s.reconstruction.num_frames, s.truth.num_frames);
  for (const TakeKeyframe& k : s.keyframes) {
    EXPECT_GE(k.code, 0);
    EXPECT_LT(k.code, 1024);
    EXPECT_FALSE(k.windows.empty());
    EXPECT_NEAR(k.time_s, k.frame / s.fps, 1e-12);
  }
  EXPECT_TRUE(std::isfinite(s.mpjpe));
  EXPECT_GT(s.mpjpe, 0);
}

TEST_F(Browse, KeyframeExportParsesBackAndRebuildsTheReconstruction) {
  const TakeSummary s = Summary(TakeOf("synth"));
  const std::string keys = *out_ + "/keys/take.bvh";
  const std::string recon = *out_ + "/recon.bvh";
  ASSERT_TRUE(WriteKeyframeExport(s, keys).ok());
  ASSERT_TRUE(WriteReconstructionBvh(s, recon).ok());
  EXPECT_EQ(KeyframeSidecarPath(keys), *out_ + "/keys/take.keyframes.json");

  Result<KeyframeExport> e = ReadKeyframeExport(keys);
  ASSERT_TRUE(e.ok()) << e.status().message();
  EXPECT_EQ(e->frames, s.key_frames());
  ASSERT_EQ(e->times_s.size(), s.keyframes.size());
  for (std::size_t i = 0; i < s.keyframes.size(); ++i)
    EXPECT_NEAR(e->times_s[i], s.keyframes[i].time_s, 1e-9);
  EXPECT_EQ(e->num_frames, s.truth.num_frames);
  EXPECT_DOUBLE_EQ(e->fps, s.fps);
  // The poses, to the BVH text's precision (1e-6 degrees and units).
  EXPECT_LT(MaxPositionError(e->key_poses, s.key_poses), 1e-3);
  // Rebuilt from the export: the browse reconstruction, and the written one.
  Result<Motion> rebuilt = InterpolateKeyPoses(e->key_poses, e->frames, e->fps);
  ASSERT_TRUE(rebuilt.ok()) << rebuilt.status().message();
  EXPECT_LT(MaxPositionError(*rebuilt, s.reconstruction), 1e-3);
  Result<Motion> written = ReadBvhFile(recon);
  ASSERT_TRUE(written.ok()) << written.status().message();
  EXPECT_LT(MaxPositionError(*written, s.reconstruction), 1e-3);

  // A sidecar that does not match its BVH is refused, naming the file.
  const std::string sidecar = KeyframeSidecarPath(keys);
  json doc = json::parse(std::ifstream(sidecar));
  doc["keyframes"].erase(doc["keyframes"].size() - 1);
  std::ofstream(sidecar) << doc.dump();
  Result<KeyframeExport> bad = ReadKeyframeExport(keys);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find(sidecar), std::string::npos);
  std::ofstream(sidecar) << "{\"format\": \"mocapdb-keyframes\", \"vers";
  EXPECT_FALSE(ReadKeyframeExport(keys).ok());
}

struct Ink {
  double non_white = 0;  // share of pixels
  int blue = 0, orange = 0, green = 0;
};

Ink MeasurePng(const std::string& path, int* width, int* height) {
  cairo_surface_t* png = cairo_image_surface_create_from_png(path.c_str());
  Ink ink;
  *width = *height = 0;
  if (cairo_surface_status(png) != CAIRO_STATUS_SUCCESS) {
    cairo_surface_destroy(png);
    return ink;
  }
  *width = cairo_image_surface_get_width(png);
  *height = cairo_image_surface_get_height(png);
  const int stride = cairo_image_surface_get_stride(png);
  const unsigned char* data = cairo_image_surface_get_data(png);
  long long drawn = 0;
  for (int y = 0; y < *height; ++y) {
    for (int x = 0; x < *width; ++x) {
      std::uint32_t p;
      std::memcpy(&p, data + y * stride + 4 * x, 4);
      const int r = (p >> 16) & 255, g = (p >> 8) & 255, b = p & 255;
      if (r < 245 || g < 245 || b < 245) ++drawn;
      if (b > r + 80 && b > g) ++ink.blue;
      if (r > b + 80 && r > g + 40) ++ink.orange;
      if (g > r + 30 && g > b + 60) ++ink.green;
    }
  }
  ink.non_white = static_cast<double>(drawn) / (*width * *height);
  cairo_surface_destroy(png);
  return ink;
}

TEST_F(Browse, ContactSheetHasTheExpectedSizeAndContent) {
  const TakeSummary s = Summary(TakeOf("synth"));
  const std::string path = *out_ + "/sheet.png";
  ASSERT_TRUE(WriteContactSheet(s, path).ok());
  int w = 0, h = 0;
  const Ink ink = MeasurePng(path, &w, &h);
  EXPECT_EQ(w, kContactSheetWidth);
  // Header, rows of 12 poses, the speed plot.
  const int rows = (static_cast<int>(s.keyframes.size()) + 11) / 12;
  EXPECT_EQ(h, static_cast<int>(78 + rows * 214.0 + 30 + 300 + 90));
  EXPECT_GT(ink.non_white, 0.03) << "too little drawn";
  EXPECT_LT(ink.non_white, 0.6) << "mostly ink: not a readable sheet";
  // Left limbs blue, right limbs orange, key-frame lines green.
  EXPECT_GT(ink.blue, 2000);
  EXPECT_GT(ink.orange, 2000);
  EXPECT_GT(ink.green, 300);
}

// Bandai's floor marker root stays at the origin while the body walks 8 m:
// the figures are drawn at the body's size, seen from the side. Measured on
// dataset-1_walk_normal_001's true poses (the speed plot included): 26,750
// blue and 19,637 orange pixels; 13,271 and 13,162 when the marker root
// counted in the figures' scale and the camera's axis (figures a fifth of
// the size, seen from the front). No model is involved: cairo's drawing of
// the same lines.
TEST(BrowseAssembly, ContactSheetOfABandaiWalkDrawsBodySizedFigures) {
  for (const std::string& f : ::mocapdb::testing::BandaiFiles()) {
    if (f.find("walk_normal_001") == std::string::npos) continue;
    TakeSummary s;
    CheckGroundTruthAssembly(ReadBvhFile(f), "walk", &s);
    ASSERT_FALSE(s.keyframes.empty());
    const std::string path =
        FreshDir("browse_bandai_sheet_" + std::to_string(getpid())) +
        "/sheet.png";
    ASSERT_TRUE(WriteContactSheet(s, path).ok());
    int w = 0, h = 0;
    const Ink ink = MeasurePng(path, &w, &h);
    std::printf("bandai walk sheet: %d blue, %d orange pixels\n", ink.blue,
                ink.orange);
    EXPECT_GT(ink.blue, 20000);
    EXPECT_GT(ink.orange, 16500);
    std::filesystem::remove_all(std::filesystem::path(path).parent_path());
    return;
  }
  FAIL() << "no bandai1 walk_normal_001 take";
}

TEST_F(Browse, HtmlPageIsSelfContained) {
  const TakeSummary s = Summary(TakeOf("synth"));
  const std::string path = *out_ + "/page.html";
  ASSERT_TRUE(WriteHtmlPage(s, path).ok());
  std::ifstream in(path);
  const std::string html((std::istreambuf_iterator<char>(in)), {});
  EXPECT_GT(html.size(), 10000u);
  for (const char* remote : {"http://", "https://", "src=", "<link"})
    EXPECT_EQ(html.find(remote), std::string::npos) << remote;
  // The UI's take page with the take inlined (the browser test plays it).
  EXPECT_NE(html.find("window.MOCAPDB_OFFLINE = {"), std::string::npos);
  EXPECT_NE(html.find("getContext('2d')"), std::string::npos);
  EXPECT_NE(html.find(s.take.name), std::string::npos);
  EXPECT_NE(html.find("\"reconstruction\""), std::string::npos);
}

TEST_F(Browse, ATakeWithoutEncodingSaysHowToEncodeIt) {
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  Result<TakeSummary> s = SummarizeTake(*lib, TakeOf("raw"), std::nullopt);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kNotFound);
  EXPECT_NE(s.status().message().find("mocapdb reindex"), std::string::npos)
      << s.status().message();
  auto r = RunBinary({"browse", "--db", *db_, "--take", TakeOf("raw")});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("mocapdb reindex"), std::string::npos) << r.output;

  // A library without any model says how to get one.
  const std::string bare =
      FreshDir("browse_bare_" + std::to_string(getpid())) + "/lib.db";
  testing_support::PrepareLibrary(bare, *raw_, /*with_model=*/false);
  ASSERT_EQ(RunBinary({"ingest", "--db", bare, "--session", "s", "--quiet",
                       "--no-encode", *raw_})
                .exit_code,
            0);
  auto b = LibraryAt(bare, LibraryMode::kReadOnly);
  auto takes = b->ListTakes();
  ASSERT_TRUE(takes.ok() && !takes->empty());
  Result<TakeSummary> none =
      SummarizeTake(*b, takes->front().name, std::nullopt);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("mocapdb train"), std::string::npos)
      << none.status().message();
}

TEST_F(Browse, CliListingAndSummaryJson) {
  auto r = RunBinary({"browse", "--db", *db_, "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json j = json::parse(r.output.substr(r.output.find('{')));
  ASSERT_EQ(j["sessions"].size(), 2u);
  int encoded = 0, takes = 0;
  for (const json& s : j["sessions"]) {
    for (const json& t : s["takes"]) {
      ++takes;
      for (const char* key : {"name", "duration_s", "fps", "labels"})
        EXPECT_TRUE(t.contains(key)) << key;
      encoded += t["encoded_by"].empty() ? 0 : 1;
    }
  }
  EXPECT_EQ(takes, 7);
  EXPECT_EQ(encoded, 6);  // all but the --no-encode one

  const std::string png = *out_ + "/cli.png";
  r = RunBinary({"browse", "--db", *db_, "--take", TakeOf("synth"), "--json",
                 "--png", png});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json t = json::parse(r.output.substr(r.output.find('{')));
  EXPECT_GE(t["keyframes"].size(), 2u);
  EXPECT_TRUE(t.contains("mpjpe"));
  EXPECT_TRUE(t.contains("keyframes_per_s"));
  EXPECT_EQ(t["written"]["png"], png);
  EXPECT_TRUE(std::filesystem::exists(png));

  EXPECT_EQ(RunBinary({"browse", "--db", *db_, "--png", png}).exit_code, 2);
  EXPECT_EQ(
      RunBinary({"browse", "--db", *db_, "--take", "no-such-take"}).exit_code,
      1);
}

// --canonical: the key poses, truth and reconstruction move onto the
// canonical body (its skeleton, the take's key-frame times), the export
// says so and still rebuilds its reconstruction, and each limb of a key
// pose points where the take's does (single bones: float rounding, below
// 1e-3 deg; measured on the shared files in canonical_motion_test).
TEST_F(Browse, CanonicalExportIsOnTheCanonicalBody) {
  TakeSummary s = Summary(TakeOf("synth"));
  const TakeSummary own = s;
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  Result<SkeletonMapping> map = lib->TakeMapping(s.take.id, s.truth);
  ASSERT_TRUE(map.ok()) << map.status().message();
  ASSERT_TRUE(MoveSummaryToCanonicalBody(*map, &s).ok());
  EXPECT_TRUE(s.on_canonical_body);
  const Skeleton body = CanonicalSkeleton();
  ASSERT_EQ(s.key_poses.num_joints(), kNumBodyParts);
  for (int j = 0; j < kNumBodyParts; ++j)
    EXPECT_EQ(s.key_poses.skeleton.joints[j].name, body.joints[j].name);
  EXPECT_EQ(s.key_frames(), own.key_frames());
  EXPECT_EQ(s.reconstruction.num_frames, own.reconstruction.num_frames);
  EXPECT_TRUE(std::isfinite(s.mpjpe));

  Result<BodyTrack> track = MakeBodyTrack(own.key_poses, *map);
  ASSERT_TRUE(track.ok());
  const GlobalPositions g = ComputeGlobalPositions(s.key_poses);
  for (int f = 0; f < s.key_poses.num_frames; ++f) {
    for (BodyPart p : {BodyPart::kForearmL, BodyPart::kHandR, BodyPart::kShinL,
                       BodyPart::kFootR, BodyPart::kToeL}) {
      const int c = PartIndex(p), q = PartIndex(*BodyPartParent(p));
      const Eigen::Vector3d a = (g.at(f, c) - g.at(f, q)).normalized();
      const Eigen::Vector3d b =
          (track->at(f, c) - track->at(f, q)).normalized();
      EXPECT_GT(a.dot(b), std::cos(1e-3 * M_PI / 180)) << BodyPartName(p);
    }
  }

  const std::string keys = *out_ + "/canonical/take.bvh";
  ASSERT_TRUE(WriteKeyframeExport(s, keys).ok());
  const json doc = json::parse(std::ifstream(KeyframeSidecarPath(keys)));
  EXPECT_EQ(doc["skeleton"], "canonical");
  Result<KeyframeExport> e = ReadKeyframeExport(keys);
  ASSERT_TRUE(e.ok()) << e.status().message();
  Result<Motion> rebuilt = InterpolateKeyPoses(e->key_poses, e->frames, e->fps);
  ASSERT_TRUE(rebuilt.ok());
  EXPECT_LT(MaxPositionError(*rebuilt, s.reconstruction), 1e-3);

  // From the command line; --canonical alone has nothing to apply to.
  const std::string cli = *out_ + "/canonical/cli.bvh";
  auto r = RunBinary({"browse", "--db", *db_, "--take", TakeOf("synth"),
                      "--json", "--keyframes-bvh", cli, "--canonical"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json t = json::parse(r.output.substr(r.output.find('{')));
  EXPECT_EQ(t["skeleton"], "canonical");
  Result<Motion> written = ReadBvhFile(cli);
  ASSERT_TRUE(written.ok());
  EXPECT_EQ(written->skeleton.joints[0].name, "pelvis");
  EXPECT_EQ(written->num_joints(), kNumBodyParts);
  r = RunBinary(
      {"browse", "--db", *db_, "--take", TakeOf("synth"), "--canonical"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--canonical applies to the exports"),
            std::string::npos)
      << r.output;
}

// The .glb twins: the key poses keyed at their real times, so that glTF's
// LINEAR interpolation (lerp, slerp; done here on tinygltf's parse, not by
// mocapdb's reader) between them is the reconstruction at every frame; and
// the reconstruction itself. The synth take is cm and Y-up. From the
// command line too.
TEST_F(Browse, GlbExportsKeyThePosesAtTheirTimes) {
  const TakeSummary s = Summary(TakeOf("synth"));
  auto lib = LibraryAt(*db_, LibraryMode::kReadOnly);
  Result<SkeletonMapping> map = lib->TakeMapping(s.take.id, s.truth);
  ASSERT_TRUE(map.ok()) << map.status().message();
  const std::string keys = *out_ + "/glb/keys.glb";
  const std::string recon = *out_ + "/glb/recon.glb";
  ASSERT_TRUE(WriteKeyframeGlb(s, &*map, keys).ok());
  ASSERT_TRUE(WriteReconstructionGlb(s, &*map, recon).ok());
  Result<std::string> bytes = ReadFileToString(keys);
  ASSERT_TRUE(bytes.ok());
  testing::GlbTake k;
  std::string why;
  ASSERT_TRUE(testing::LoadGlb(*bytes, &k, &why)) << why;
  ASSERT_EQ(k.num_keys(), static_cast<int>(s.keyframes.size()));
  for (int i = 0; i < k.num_keys(); ++i)
    EXPECT_FLOAT_EQ(k.times[i],
                    static_cast<float>(s.keyframes[i].frame / s.fps));
  EXPECT_NEAR(k.duration(), s.truth.duration_s(), 1e-5);
  bytes = ReadFileToString(recon);
  ASSERT_TRUE(bytes.ok());
  testing::GlbTake r;
  ASSERT_TRUE(testing::LoadGlb(*bytes, &r, &why)) << why;
  ASSERT_EQ(r.num_keys(), s.reconstruction.num_frames);
  const GlobalPositions gp = ComputeGlobalPositions(s.reconstruction);
  double worst_keys = 0, worst_recon = 0;
  for (int f = 0; f < s.reconstruction.num_frames; ++f) {
    const auto from_keys = k.PoseAtTime(f / s.fps);
    const auto from_recon = r.PoseAtKey(f);
    for (int j = 0; j < s.reconstruction.num_joints(); ++j) {
      const Eigen::Vector3d want = 0.01 * gp.at(f, j);
      worst_keys = std::max(worst_keys, (from_keys[j] - want).norm());
      worst_recon = std::max(worst_recon, (from_recon[j] - want).norm());
    }
  }
  EXPECT_LE(worst_keys, 1e-3);  // metres
  EXPECT_LE(worst_recon, 1e-3);

  const std::string cli_keys = *out_ + "/glb/cli_keys.glb";
  const std::string cli_recon = *out_ + "/glb/cli_recon.glb";
  auto run = RunBinary({"browse", "--db", *db_, "--take", TakeOf("synth"),
                        "--json", "--keyframes-glb", cli_keys,
                        "--reconstruction-glb", cli_recon, "--canonical"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const json t = json::parse(run.output.substr(run.output.find('{')));
  EXPECT_EQ(t["written"]["keyframes_glb"], cli_keys);
  EXPECT_EQ(t["written"]["reconstruction_glb"], cli_recon);
  bytes = ReadFileToString(cli_keys);
  ASSERT_TRUE(bytes.ok());
  testing::GlbTake c;
  ASSERT_TRUE(testing::LoadGlb(*bytes, &c, &why)) << why;
  EXPECT_EQ(c.num_keys(), k.num_keys());
  ASSERT_EQ(static_cast<int>(c.names.size()), kNumBodyParts);
  EXPECT_EQ(c.names[0], "pelvis");
}

// --onto: the key poses on a character's skeleton (a Bandai-convention BVH
// file), at the take's own key-frames.
TEST_F(Browse, OntoExportIsOnTheCharacter) {
  Result<Motion> bandai = SynthesizeTake("walk", "normal", 1, 30, 2, "bandai");
  ASSERT_TRUE(bandai.ok());
  const std::string character = *out_ + "/onto_bandai.bvh";
  ASSERT_TRUE(WriteBvhFile(*bandai, character).ok());
  const std::string cli = *out_ + "/onto/keys.bvh";
  std::filesystem::create_directories(*out_ + "/onto");
  auto r = RunBinary({"browse", "--db", *db_, "--take", TakeOf("synth"),
                      "--keyframes-bvh", cli, "--onto", character});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  Result<Motion> written = ReadBvhFile(cli);
  ASSERT_TRUE(written.ok()) << written.status().message();
  ASSERT_EQ(written->num_joints(), bandai->num_joints());
  EXPECT_EQ(written->skeleton.joints[0].name, "joint_Root");
  const TakeSummary own = Summary(TakeOf("synth"));
  EXPECT_EQ(written->num_frames, own.key_poses.num_frames);
  r = RunBinary(
      {"browse", "--db", *db_, "--take", TakeOf("synth"), "--onto", character});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--onto applies to the exports"), std::string::npos)
      << r.output;
}

}  // namespace
}  // namespace mocapdb
