// mocapdb query on the real Bandai library: cuts come back at their place
// (plain, moved and turned, mirrored), FLANN agrees with exact search, and
// label retrieval beats chance by a margin.
//
// The library is built once: bandai1 ingested with the shipped default model
// (or $MOCAPDB_TEST_MODEL).
#include "query/search_query.h"

#include <cairo.h>
#include <dlfcn.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "engine/eval/retrieval_metrics.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/motion_ops.h"
#include "engine/search/exact_search.h"
#include "indexer/default_model.h"
#include "indexer/encode.h"
#include "indexer/eval_plots.h"
#include "indexer/evaluate.h"
#include "indexer/ingest.h"
#include "indexer/synth.h"
#include "indexer/train.h"
#include "query/far_thresholds.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

using search::Space;

struct Shared {
  std::string dir, db, model_path;
  std::unique_ptr<QueryEngine> engine;
  std::vector<TakeInfo> encoded;  // takes with windows: all of 0.5 s or more
};

Shared* shared = nullptr;

// Ingests the motion files of `dir` into the library at `db` as `session`.
Result<IngestReport> IngestFolder(const std::string& db,
                                  const std::string& session,
                                  const std::string& dir) {
  auto lib = Library::Open(db, LibraryMode::kReadWrite);
  if (!lib.ok()) return lib.status();
  IngestOptions o;
  o.session.name = session;
  o.paths = {dir};
  o.progress = false;
  return Ingest(lib->get(), o);
}

class BandaiLibrary : public ::testing::Environment {
 public:
  void SetUp() override {
    shared = new Shared;
    const std::string dir = (std::filesystem::path(::testing::TempDir()) /
                             ("mocapdb_query_test_" + std::to_string(getpid())))
                                .string();
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    shared->dir = dir;
    const std::string bandai = testing::SharedDataDir() + "/bandai1";
    // The shipped default model: no training here, so what the tests see
    // depends on the encoder's float order only, not on a training run's.
    std::string model_path = dir + "/model.mkf";
    if (const char* env = std::getenv("MOCAPDB_TEST_MODEL"); env && *env) {
      model_path = env;
    } else {
      const std::string_view bytes = DefaultModelBytes();
      ASSERT_FALSE(bytes.empty()) << "the build ships no models/default.mkf";
      std::ofstream(model_path, std::ios::binary)
          .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    }
    shared->model_path = model_path;
    shared->db = dir + "/bandai.db";
    {
      auto lib = Library::Open(shared->db, LibraryMode::kReadWrite);
      ASSERT_TRUE(lib.ok()) << lib.status().message();
      auto id = RegisterModelFile(lib->get(), model_path, "test", true);
      ASSERT_TRUE(id.ok()) << id.status().message();
      IngestOptions o;
      o.session.name = "bandai1";
      o.paths = {bandai};
      o.progress = false;
      auto report = Ingest(lib->get(), o);
      ASSERT_TRUE(report.ok()) << report.status().message();
      ASSERT_EQ(report->failed, 0);
      auto takes = (*lib)->ListTakes();
      ASSERT_TRUE(takes.ok());
      for (const TakeInfo& t : *takes) {
        if (!t.encoded_by.empty()) shared->encoded.push_back(t);
      }
    }
    auto engine = QueryEngine::Open(shared->db, {});
    ASSERT_TRUE(engine.ok()) << engine.status().message();
    shared->engine = std::move(*engine);
  }
  void TearDown() override {
    shared->engine.reset();
    std::filesystem::remove_all(shared->dir);
    delete shared;
  }
};

const auto* const kEnv = ::testing::AddGlobalTestEnvironment(new BandaiLibrary);

// Floors, set from measurements with the shipped model (feature version 3;
// OpenBLAS kernels Haswell, Sandybridge, Prescott, and the machine's own,
// the same under all four): cuts at rank 1 measure 99.5-100% in every test
// below (97.0% with the version 2 model; 97.5% for the 2 s cuts alone, latent,
// with the code-usage model); the floor sits below the worst.
constexpr double kCutFloor = 0.93;
constexpr int kWalkFloor = 4;

struct Cut {
  TakeInfo take;
  double start_s = 0, length_s = 0;
  Motion motion;
};

// Random takes and offsets of the encoded library, in equal numbers of each
// length (seconds); a cut is taken from any take at least that long, so
// the short takes are among them.
std::vector<Cut> MakeCuts(int n, std::uint64_t seed,
                          std::vector<double> lengths_s = {0.5, 1, 2, 4, 8}) {
  std::mt19937_64 rng(seed);
  std::vector<Cut> cuts;
  const Library& lib = shared->engine->library();
  while (static_cast<int>(cuts.size()) < n) {
    Cut c;
    c.length_s = lengths_s[cuts.size() % lengths_s.size()];
    std::vector<const TakeInfo*> long_enough;
    for (const TakeInfo& t : shared->encoded) {
      if (t.duration_s() >= c.length_s) long_enough.push_back(&t);
    }
    c.take = *long_enough[rng() % long_enough.size()];
    Result<Motion> m = lib.LoadMotion(c.take.id);
    EXPECT_TRUE(m.ok());
    const int len = std::min(
        m->num_frames, static_cast<int>(std::lround(c.length_s * m->fps)));
    const int begin = static_cast<int>(
        rng() % static_cast<std::uint64_t>(m->num_frames - len + 1));
    c.start_s = begin / m->fps;
    c.motion = *TrimFrames(*m, begin, begin + len);
    cuts.push_back(std::move(c));
  }
  return cuts;
}

// Share of cuts whose rank-1 hit is their own take within tolerance_s.
double FoundAtPlace(const std::vector<Cut>& cuts, Space space, bool mirror,
                    const std::vector<Motion>* clips = nullptr,
                    double tolerance_s = 0.1) {
  int found = 0;
  for (std::size_t i = 0; i < cuts.size(); ++i) {
    QueryRequest rq;
    rq.clip = clips ? &(*clips)[i] : &cuts[i].motion;
    rq.spaces = {space};
    rq.mirror = mirror;
    rq.k = 5;
    Result<QueryResult> r = shared->engine->Run(rq);
    EXPECT_TRUE(r.ok()) << r.status().message();
    if (!r.ok() || r->hits.empty()) continue;
    const QueryHit& h = r->hits[0];
    if (h.take_id == cuts[i].take.id &&
        std::abs(h.start_s - cuts[i].start_s) <= tolerance_s + 1e-9) {
      ++found;
    } else if (std::getenv("MOCAPDB_TEST_VERBOSE")) {
      std::printf("miss: %.2f s cut of %s at %.2f s -> %s at %.2f s\n",
                  cuts[i].length_s, cuts[i].take.name.c_str(), cuts[i].start_s,
                  h.take.c_str(), h.start_s);
      for (const QueryHit& x : r->hits)
        std::printf("   %s %.2f d %.3f md %.3f\n", x.take.c_str(), x.start_s,
                    x.distance, x.motion_distance);
    }
  }
  return static_cast<double>(found) / cuts.size();
}

// Cuts of 0.5, 1, 2, 4 and 8 s (40 of each) come back at their place.
TEST(SearchQuery, CutsComeBackAtTheirPlaceInBothSpaces) {
  const std::vector<Cut> cuts = MakeCuts(200, 1);
  for (Space space : {Space::kLatent, Space::kCodes}) {
    std::map<double, std::vector<Cut>> by_length;
    for (const Cut& c : cuts) by_length[c.length_s].push_back(c);
    std::string per_length;
    for (const auto& [len, some] : by_length) {
      char b[64];
      std::snprintf(b, sizeof b, " %.1f s: %.1f%%", len,
                    100 * FoundAtPlace(some, space, false));
      per_length += b;
    }
    const double rate = FoundAtPlace(cuts, space, false);
    std::printf("%s: %.1f%% of 200 cuts at rank 1 within 0.1 s (%s)\n",
                search::SpaceName(space), 100 * rate, per_length.c_str());
    EXPECT_GE(rate, kCutFloor) << search::SpaceName(space);
  }
}

// A 2 s clip is read as one window and ranked by where it is placed: in the
// codes space, whose alignment of one window ties many takes, it is placed
// in kPlacedCodesCandidates of them, in the latent space in 16 * 4 s / 2 s.
// The five cuts have 74-97 candidates (shipped model), so more than 32 is
// an assertion with room; each cut is its take's own motion, so rank 1.
TEST(SearchQuery, AOneWindowClipIsPlacedInMoreTakesInTheCodesSpace) {
  for (const Cut& c : MakeCuts(5, 7, {2})) {
    QueryRequest rq;
    rq.clip = &c.motion;
    rq.k = 10;
    rq.spaces = {Space::kCodes};
    const Result<QueryResult> codes = shared->engine->Run(rq);
    rq.spaces = {Space::kLatent};
    const Result<QueryResult> latent = shared->engine->Run(rq);
    ASSERT_TRUE(codes.ok()) << codes.status().message();
    ASSERT_TRUE(latent.ok()) << latent.status().message();
    std::printf("%s at %.2f s: %d candidates, %d placed (latent %d, %d)\n",
                c.take.name.c_str(), c.start_s, codes->candidates,
                codes->placed, latent->candidates, latent->placed);
    ASSERT_EQ(codes->query_windows, 1);
    ASSERT_GT(codes->candidates, 32) << c.take.name;
    EXPECT_EQ(codes->placed,
              std::min(codes->candidates, kPlacedCodesCandidates));
    EXPECT_EQ(latent->placed, std::min(latent->candidates, 32));
    ASSERT_FALSE(codes->hits.empty());
    EXPECT_EQ(codes->hits[0].take_id, c.take.id) << c.take.name;
    EXPECT_NEAR(codes->hits[0].start_s, c.start_s, 0.1) << c.take.name;
  }
}

// The engine loaded the model backend (libmocapdb_torch.so) with its
// dependencies in the global scope, so the backend's pin of OpenBLAS's own
// pool to one thread reached OpenBLAS (the pool fought the model's batch
// slices; torch_model.cc). Opened RTLD_LOCAL, the symbol is not found.
// A reload's engine (opened after another of the library and model) shares
// the indexes of the windows the one before had and indexes only the new
// ones; it answers as an engine opened afresh: the same hits in the codes
// space (its full scan is exact), the same best hit in the latent space
// (FLANN there), and the same indexed windows.
TEST(SearchQuery, AReloadSharesTheIndexesOfTheWindowsItHad) {
  const QueryEngine& a = *shared->engine;
  {
    auto same = QueryEngine::Open(shared->db, {}, &a);
    ASSERT_TRUE(same.ok()) << same.status().message();
    for (int frames : a.window_lengths()) {
      for (Space space : {Space::kLatent, Space::kCodes})
        EXPECT_EQ((*same)->index(space, frames), a.index(space, frames));
    }
  }
  // The library grown by a session of 3 takes, in a copy.
  const std::string db = shared->dir + "/grown.db";
  std::filesystem::copy_file(shared->db, db);
  const std::string takes_dir = shared->dir + "/grown-takes";
  SynthOptions so;
  so.takes = 3;
  so.seed = 7;
  ASSERT_TRUE(WriteSynthTakes(takes_dir, so).ok());
  {
    auto report = IngestFolder(db, "grown", takes_dir);
    ASSERT_TRUE(report.ok()) << report.status().message();
    ASSERT_EQ(report->failed, 0);
  }
  auto reloaded = QueryEngine::Open(db, {}, &a);
  auto fresh = QueryEngine::Open(db, {});
  ASSERT_TRUE(reloaded.ok() && fresh.ok());
  ASSERT_GT((*fresh)->num_windows(), a.num_windows());
  EXPECT_EQ((*reloaded)->num_windows(), (*fresh)->num_windows());
  for (int frames : a.window_lengths()) {
    for (Space space : {Space::kLatent, Space::kCodes}) {
      ASSERT_NE((*reloaded)->index(space, frames), nullptr);
      EXPECT_EQ((*reloaded)->index(space, frames)->size(),
                (*fresh)->index(space, frames)->size());
      EXPECT_NE((*reloaded)
                    ->index(space, frames)
                    ->describe()
                    .find("windows added since"),
                std::string::npos);
    }
  }
  std::vector<QueryRequest> requests;
  for (const Cut& c : MakeCuts(10, 5, {1, 2, 4})) {
    QueryRequest rq;
    rq.take = std::to_string(c.take.id);
    rq.start = ClipTime{c.start_s, false};
    rq.end = ClipTime{c.start_s + c.length_s, false};
    requests.push_back(rq);
  }
  auto lib = Library::Open(db, LibraryMode::kReadOnly);
  ASSERT_TRUE(lib.ok());
  auto new_takes = (*lib)->ListTakes();
  ASSERT_TRUE(new_takes.ok());
  for (const TakeInfo& t : *new_takes) {
    if (t.session != "grown") continue;
    QueryRequest rq;
    rq.take = std::to_string(t.id);
    requests.push_back(rq);
  }
  for (QueryRequest rq : requests) {
    rq.k = 5;
    rq.check_far = false;
    for (Space space : {Space::kLatent, Space::kCodes}) {
      rq.spaces = {space};
      auto x = (*reloaded)->Run(rq);
      auto y = (*fresh)->Run(rq);
      ASSERT_TRUE(x.ok() && y.ok());
      ASSERT_FALSE(x->hits.empty());
      ASSERT_EQ(x->hits.size(), y->hits.size());
      const std::size_t compared = space == Space::kCodes ? x->hits.size() : 1;
      for (std::size_t i = 0; i < compared; ++i) {
        EXPECT_EQ(x->hits[i].take_id, y->hits[i].take_id)
            << rq.take << " " << search::SpaceName(space) << " rank " << i;
        EXPECT_EQ(x->hits[i].start_frame, y->hits[i].start_frame);
        EXPECT_NEAR(x->hits[i].match, y->hits[i].match, 1e-4);
      }
    }
  }
}

// A reload reads the vectors only of the windows it did not have; when a
// take inside what it had is replaced (its windows gone), nothing is shared
// and every vector is read again: it answers as an engine opened afresh.
TEST(SearchQuery, AReloadAfterAReplacedTakeReadsEveryWindowAgain) {
  const std::string db = shared->dir + "/replaced.db";
  std::filesystem::copy_file(shared->db, db);
  const std::string takes_dir = shared->dir + "/replaced-takes";
  SynthOptions so;
  so.takes = 2;
  so.seed = 11;
  ASSERT_TRUE(WriteSynthTakes(takes_dir, so).ok());
  const auto ingest = [&] {
    auto report = IngestFolder(db, "replaced", takes_dir);
    EXPECT_TRUE(report.ok()) << report.status().message();
    return report.ok() ? *report : IngestReport{};
  };
  ASSERT_EQ(ingest().ingested, 2);
  auto before = QueryEngine::Open(db, {});
  ASSERT_TRUE(before.ok()) << before.status().message();
  // One file's motion changes (the first frame's root height): its take is
  // replaced, and its windows, the last the engine before had, are gone.
  std::string first;
  for (const auto& e : std::filesystem::directory_iterator(takes_dir))
    if (e.path().extension() == ".bvh" &&
        (first.empty() || e.path().string() < first))
      first = e.path().string();
  std::string text;
  {
    std::ifstream in(first);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::size_t frame_time = text.find("Frame Time:");
  ASSERT_NE(frame_time, std::string::npos);
  const std::size_t row = text.find('\n', frame_time) + 1;
  const std::size_t height = text.find(' ', row) + 1;
  const std::size_t height_end = text.find(' ', height);
  const double cm = std::stod(text.substr(height, height_end - height));
  text.replace(height, height_end - height, std::to_string(cm + 10));
  std::ofstream(first, std::ios::binary | std::ios::trunc) << text;
  ASSERT_EQ(ingest().replaced, 1);

  auto reloaded = QueryEngine::Open(db, {}, before->get());
  auto fresh = QueryEngine::Open(db, {});
  ASSERT_TRUE(reloaded.ok() && fresh.ok()) << reloaded.status().message();
  EXPECT_EQ((*reloaded)->num_windows(), (*fresh)->num_windows());
  for (int frames : (*fresh)->window_lengths()) {
    for (Space space : {Space::kLatent, Space::kCodes}) {
      const search::SpaceIndex* x = (*reloaded)->index(space, frames);
      ASSERT_NE(x, nullptr);
      EXPECT_NE(x, (*before)->index(space, frames));
      EXPECT_EQ(x->size(), (*fresh)->index(space, frames)->size());
      EXPECT_EQ(x->describe().find("windows added since"), std::string::npos);
    }
  }
  for (const Cut& c : MakeCuts(6, 9, {1, 2})) {
    QueryRequest rq;
    rq.take = std::to_string(c.take.id);
    rq.start = ClipTime{c.start_s, false};
    rq.end = ClipTime{c.start_s + c.length_s, false};
    rq.k = 5;
    rq.check_far = false;
    rq.spaces = {Space::kCodes};  // its full scan is exact: same hits
    auto x = (*reloaded)->Run(rq);
    auto y = (*fresh)->Run(rq);
    ASSERT_TRUE(x.ok() && y.ok());
    ASSERT_EQ(x->hits.size(), y->hits.size());
    for (std::size_t i = 0; i < x->hits.size(); ++i) {
      EXPECT_EQ(x->hits[i].take_id, y->hits[i].take_id) << rq.take;
      EXPECT_EQ(x->hits[i].start_frame, y->hits[i].start_frame);
      EXPECT_NEAR(x->hits[i].match, y->hits[i].match, 1e-4);
    }
  }
}

TEST(SearchQuery, TheModelBackendPinsOpenBlasToOneThread) {
  using GetThreads = int (*)();
  const auto get = reinterpret_cast<GetThreads>(
      dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  ASSERT_NE(get, nullptr) << "OpenBLAS is not in the global scope";
  EXPECT_EQ(get(), 1);
}

// A take shorter than the longest window (2-4 s) is indexed, and its own
// 1 s cuts find it at their place.
TEST(SearchQuery, AShortTakeIsFoundByItsOwnOneSecondCut) {
  std::vector<const TakeInfo*> short_takes;
  for (const TakeInfo& t : shared->encoded)
    if (t.duration_s() >= 2 && t.duration_s() < 4) short_takes.push_back(&t);
  ASSERT_GE(short_takes.size(), 10u);  // bandai1 has 49 under 4 s
  std::vector<Cut> cuts;
  for (const TakeInfo* t : short_takes) {
    Result<Motion> m = shared->engine->library().LoadMotion(t->id);
    ASSERT_TRUE(m.ok());
    const int len = static_cast<int>(std::lround(m->fps));
    const int begin = (m->num_frames - len) / 2;
    cuts.push_back(
        {*t, begin / m->fps, 1.0, *TrimFrames(*m, begin, begin + len)});
  }
  for (Space space : {Space::kLatent, Space::kCodes}) {
    const double rate = FoundAtPlace(cuts, space, false);
    std::printf("%s: %.1f%% of %zu short takes found by their middle 1 s\n",
                search::SpaceName(space), 100 * rate, cuts.size());
    EXPECT_GE(rate, kCutFloor) << search::SpaceName(space);
  }
}

// A walk captured on another skeleton (PFNN/CMU-style, 25 joints, 30 fps)
// queries the Bandai library: the hits are walking takes. Measured with the
// shipped model under four OpenBLAS kernels: rank 1 a walk in both spaces,
// 5-6 (latent) and 7 (codes) of the top 10 (chance: 4.3; 75 of bandai1's
// 174 takes are walks). Rank 1 is the assertion; the count is a floor.
TEST(SearchQuery, AWalkOnAnotherSkeletonFindsWalks) {
  QueryRequest rq;
  rq.clip_path =
      testing::SharedDataDir() + "/skeletons/pfnn_LocomotionFlat01_000_3.bvh";
  rq.k = 10;
  for (Space space : {Space::kLatent, Space::kCodes}) {
    rq.spaces = {space};
    Result<QueryResult> r = shared->engine->Run(rq);
    ASSERT_TRUE(r.ok()) << r.status().message();
    ASSERT_EQ(r->hits.size(), 10u);
    int walks = 0;
    std::string seen;
    for (std::size_t i = 0; i < r->hits.size(); ++i) {
      const std::string& name = r->hits[i].take;
      walks += name.find("_walk") != std::string::npos;
      seen += " " + name;
    }
    std::printf("%s: %d of the top 10 are walks:%s\n", search::SpaceName(space),
                walks, seen.c_str());
    EXPECT_NE(r->hits[0].take.find("_walk"), std::string::npos) << seen;
    EXPECT_GE(walks, kWalkFloor) << seen;
  }
}

// A label few windows carry (content "call": 2 takes, 7 windows) is far
// from a walk, so none of the walk's nearest windows may pass it; the
// windows the filter allows are then searched themselves.
TEST(SearchQuery, ASelectiveFilterIsSearchedInsideIt) {
  const std::string label = "content=call";
  const auto has = [&](const TakeInfo& t) {
    for (const Label& l : t.labels)
      if (l.key == "content" && l.value == "call") return true;
    return false;
  };
  std::map<std::int64_t, bool> labelled;
  const std::vector<TakeInfo> takes = *shared->engine->library().ListTakes();
  for (const TakeInfo& t : takes) labelled[t.id] = has(t);
  // The walk's first 4 s are read with 4 s windows: count those.
  std::size_t allowed = 0;
  {
    auto w = shared->engine->library().LoadModelWindows(
        shared->engine->model_id(), 120);
    ASSERT_TRUE(w.ok());
    for (std::int64_t take : w->take_ids) allowed += labelled[take];
  }
  ASSERT_GT(allowed, 0u);
  ASSERT_LT(allowed, 16u);  // fewer than half a window's neighbours
  const TakeInfo* walk = nullptr;
  for (const TakeInfo& t : shared->encoded) {
    if (t.name.find("walk_normal") != std::string::npos && t.duration_s() >= 4)
      walk = &t;
  }
  ASSERT_NE(walk, nullptr);
  for (Space space : {Space::kLatent, Space::kCodes}) {
    QueryRequest rq;
    rq.take = std::to_string(walk->id);
    rq.end = ClipTime{4.0, false};
    rq.label = label;
    rq.spaces = {space};
    rq.k = 3;
    Result<QueryResult> r = shared->engine->Run(rq);
    ASSERT_TRUE(r.ok()) << r.status().message();
    ASSERT_FALSE(r->hits.empty()) << search::SpaceName(space);
    for (const QueryHit& h : r->hits) {
      EXPECT_TRUE(labelled[h.take_id]) << h.take << " is not " << label;
    }
    std::string notes;
    for (const std::string& n : r->notes) notes += n + "\n";
    EXPECT_NE(notes.find("searched the " + std::to_string(allowed) +
                         " windows it allows exactly"),
              std::string::npos)
        << notes;
  }
}

TEST(SearchQuery, TurnedAndMovedCutsComeBackToo) {
  const std::vector<Cut> cuts = MakeCuts(200, 2);
  std::mt19937_64 rng(3);
  const Eigen::Vector3d up = Eigen::Vector3d::UnitY();  // Bandai is Y-up
  std::vector<Motion> moved;
  for (const Cut& c : cuts) {
    const double angle =
        std::uniform_real_distribution<double>(-M_PI, M_PI)(rng);
    Eigen::Vector3d shift = Eigen::Vector3d::Random() * 500;
    shift -= shift.dot(up) * up;  // on the ground plane
    moved.push_back(TransformWorld(
        c.motion, Eigen::Quaterniond(Eigen::AngleAxisd(angle, up)), shift));
  }
  for (Space space : {Space::kLatent, Space::kCodes}) {
    const double rate = FoundAtPlace(cuts, space, false, &moved);
    std::printf("%s: %.1f%% of 200 turned and moved cuts at rank 1\n",
                search::SpaceName(space), 100 * rate);
    EXPECT_GE(rate, kCutFloor) << search::SpaceName(space);
  }
}

TEST(SearchQuery, MirrorFindsAMirroredCut) {
  const std::vector<Cut> cuts = MakeCuts(60, 4);
  const int up_axis = 1;  // Bandai is Y-up
  std::vector<Motion> mirrored;
  for (const Cut& c : cuts) {
    mirrored.push_back(Mirror(c.motion, BuildMirrorMap(c.motion, up_axis)));
  }
  const double with = FoundAtPlace(cuts, Space::kLatent, true, &mirrored);
  const double without = FoundAtPlace(cuts, Space::kLatent, false, &mirrored);
  std::printf("mirrored cuts at rank 1: %.1f%% with --mirror, %.1f%% without\n",
              100 * with, 100 * without);
  EXPECT_GE(with, kCutFloor);
  EXPECT_GT(with, without);
}

TEST(SearchQuery, FlannRecallAgainstExactOnRealQueries) {
  const std::vector<Cut> cuts = MakeCuts(200, 5);
  const KeyframeModel& model = shared->engine->model();
  for (Space space : {Space::kLatent, Space::kCodes}) {
    const search::SpaceIndex* index = shared->engine->index(space, 120);
    ASSERT_NE(index, nullptr);
    double sum = 0;
    int n = 0;
    for (const Cut& c : cuts) {
      if (c.length_s < 4) continue;
      auto mapping = MapSkeleton(c.motion);
      ASSERT_TRUE(mapping.ok());
      auto e = EncodeTake(model, c.motion, *mapping, 4.0);
      ASSERT_TRUE(e.ok());
      const WindowClassEncoding* cls = e->Class(120);
      ASSERT_NE(cls, nullptr);
      for (int w = 0; w < cls->num_windows(); ++w) {
        const float* q = cls->latents.data() + static_cast<std::size_t>(w) *
                                                   cls->keyframes * e->channels;
        std::vector<search::Neighbor> exact, approx;
        for (const auto& h : index->SearchExact(q, 10))
          exact.push_back({h.point, h.distance * h.distance});
        for (const auto& h : index->Search(q, 10))
          approx.push_back({h.point, h.distance * h.distance});
        sum += search::RecallAtK(exact, approx);
        ++n;
      }
    }
    std::printf("%s (%s): recall@10 %.3f over %d query windows\n",
                search::SpaceName(space), index->method().c_str(), sum / n, n);
    EXPECT_GE(sum / n, 0.95);
  }
}

std::string Content(const TakeInfo& t) {
  for (const Label& l : t.labels) {
    if (l.key == "content") return l.value;
  }
  return "";
}

// Floors: chance (a random other take shares the content label) is 0.093 on
// bandai1 (171 queries, short takes included). The shipped model measures
// P@1 0.702-0.708, P@5 0.667-0.688, P@10 0.567-0.610, mAP@10 0.489-0.534
// (refined, both spaces, the same under four OpenBLAS kernels); the floors
// sit 0.1-0.2 below. Unrefined is held to 3x chance at rank 1.
TEST(SearchQuery, LabelRetrievalLeaveOneTakeOut) {
  std::map<std::string, int> per_content;
  for (const TakeInfo& t : shared->encoded) ++per_content[Content(t)];
  for (bool refine : {true, false})
    for (Space space : {Space::kLatent, Space::kCodes}) {
      double p1 = 0, p5 = 0, p10 = 0, map = 0, chance = 0;
      int queries = 0;
      for (const TakeInfo& t : shared->encoded) {
        const int relevant_total = per_content[Content(t)] - 1;
        if (relevant_total == 0) continue;
        QueryRequest rq;
        rq.take = std::to_string(t.id);
        rq.exclude_take = true;
        rq.spaces = {space};
        rq.k = 10;
        rq.refine = refine;
        Result<QueryResult> r = shared->engine->Run(rq);
        ASSERT_TRUE(r.ok()) << r.status().message();
        // One hit per take: relevance is about takes, not segments.
        std::vector<bool> rel;
        std::set<std::int64_t> seen;
        for (const QueryHit& h : r->hits) {
          if (!seen.insert(h.take_id).second) continue;
          const auto it = std::find_if(
              shared->encoded.begin(), shared->encoded.end(),
              [&](const TakeInfo& x) { return x.id == h.take_id; });
          rel.push_back(it != shared->encoded.end() &&
                        Content(*it) == Content(t));
        }
        const RankingScores scores = ScoreRanking(rel, relevant_total);
        p1 += scores.p1;
        p5 += scores.p5;
        p10 += scores.p10;
        map += scores.ap;
        chance +=
            static_cast<double>(relevant_total) / (shared->encoded.size() - 1);
        ++queries;
      }
      p1 /= queries;
      p5 /= queries;
      p10 /= queries;
      map /= queries;
      chance /= queries;
      std::printf(
          "%s, %s: %d queries, P@1 %.3f, P@5 %.3f, P@10 %.3f, mAP@10 %.3f "
          "(chance %.3f)\n",
          search::SpaceName(space), refine ? "refined" : "unrefined", queries,
          p1, p5, p10, map, chance);
      if (refine) {
        EXPECT_GE(p1, 0.60);
        EXPECT_GE(p5, 0.45);
        EXPECT_GE(p10, 0.35);
        EXPECT_GE(map, 0.35);
      } else {
        EXPECT_GE(p1, 3 * chance);
      }
    }
}

// Matching whole takes: the best-aligned takes are re-ranked by a DTW of
// their frames times the alignment's cost, so the first hits carry frame
// distances, in order of that product, a take's own frames measure 0, and
// same-content takes rank first at least as often as by the alignment alone.
TEST(SearchQuery, WholeTakesAreReRankedByTheirFrames) {
  std::map<std::string, int> per_content;
  for (const TakeInfo& t : shared->encoded) ++per_content[Content(t)];
  double p1[2] = {0, 0};  // unrefined, refined
  int queries = 0;
  for (const TakeInfo& t : shared->encoded) {
    if (per_content[Content(t)] < 2 || t.duration_s() < 2) continue;
    for (int refine = 0; refine < 2; ++refine) {
      QueryRequest rq;
      rq.take = std::to_string(t.id);
      rq.match = MatchMode::kWhole;
      rq.k = 10;
      rq.refine = refine;
      Result<QueryResult> r = shared->engine->Run(rq);
      ASSERT_TRUE(r.ok()) << r.status().message();
      ASSERT_GE(r->hits.size(), 2u);
      // The take itself: its own frames, distance 0, first.
      EXPECT_EQ(r->hits[0].take_id, t.id) << t.name;
      double last = -1;
      for (const QueryHit& h : r->hits) {
        if (!refine) {
          EXPECT_LT(h.frame_distance, 0) << t.name;
          continue;
        }
        ASSERT_GE(h.frame_distance, 0) << t.name << " rank " << h.rank;
        const double product = h.distance * h.frame_distance;
        EXPECT_GE(product, last) << t.name << " rank " << h.rank;
        last = product;
      }
      if (refine) {
        EXPECT_LT(r->hits[0].frame_distance, 1e-6) << t.name;
      }
      const QueryHit& other = r->hits[r->hits[0].take_id == t.id ? 1 : 0];
      const auto it = std::find_if(
          shared->encoded.begin(), shared->encoded.end(),
          [&](const TakeInfo& x) { return x.id == other.take_id; });
      p1[refine] += it != shared->encoded.end() && Content(*it) == Content(t);
    }
    ++queries;
  }
  ASSERT_GT(queries, 50);
  p1[0] /= queries;
  p1[1] /= queries;
  std::printf("whole takes, %d queries: P@1 %.3f unrefined, %.3f refined\n",
              queries, p1[0], p1[1]);
  // Measured with the shipped model: 0.745 -> 0.782 (the one before it, no
  // code-usage term: 0.727 -> 0.794; the 24-epoch model 0.776 -> 0.806;
  // ranking by the frames alone 0.685). Floors:
  // no worse than the alignment by more than 2 of 165 queries, and 0.74.
  EXPECT_GE(p1[1], p1[0] - 0.0125);
  EXPECT_GE(p1[1], 0.74);
}

// ---- what ranks the hits, and when nothing is close -------------------------

// Each hit's match is the figure the order follows, the one its match_by
// names.
void ExpectMatchOrder(const QueryResult& r, bool refine, MatchMode mode,
                      const std::string& what, int* compared) {
  double last = -1;
  for (const QueryHit& h : r.hits) {
    ASSERT_TRUE(std::isfinite(h.match)) << what << " rank " << h.rank;
    EXPECT_GE(h.match, last) << what << " rank " << h.rank;
    if (h.rank > 1) ++*compared;
    last = h.match;
    if (h.match_by == "placed") {
      EXPECT_TRUE(refine && mode == MatchMode::kPart) << what;
      EXPECT_DOUBLE_EQ(h.match, h.motion_distance) << what;
    } else if (h.match_by == "aligned") {
      EXPECT_TRUE(!refine || mode == MatchMode::kPart) << what;
      EXPECT_DOUBLE_EQ(h.match,
                       refine ? std::max(h.distance, 0.13) : h.distance)
          << what << " rank " << h.rank;
    } else if (h.match_by == "aligned x frames") {
      EXPECT_TRUE(refine && mode == MatchMode::kWhole) << what;
      if (h.frame_distance >= 0) {
        EXPECT_NEAR(h.match, h.distance * h.frame_distance,
                    1e-12 * std::max(1.0, h.match))
            << what;
      }
    } else {
      ADD_FAILURE() << what << ": match_by '" << h.match_by << "'";
    }
  }
}

// Cuts of every length and whole takes, in either space and both, refined
// or not: the shown match never rises down the list.
TEST(SearchQuery, TheMatchFigureNeverRisesDownTheList) {
  const std::vector<std::vector<Space>> spaces = {
      {Space::kLatent}, {Space::kCodes}, {Space::kLatent, Space::kCodes}};
  int queries = 0, compared = 0;
  for (const Cut& c : MakeCuts(40, 11)) {
    for (const auto& sp : spaces) {
      for (bool refine : {true, false}) {
        QueryRequest rq;
        rq.clip = &c.motion;
        rq.spaces = sp;
        rq.refine = refine;
        rq.k = 10;
        rq.check_far = false;
        Result<QueryResult> r = shared->engine->Run(rq);
        ASSERT_TRUE(r.ok()) << r.status().message();
        ASSERT_FALSE(r->hits.empty());
        ExpectMatchOrder(*r, refine, MatchMode::kPart,
                         c.take.name + " cut " + std::to_string(c.length_s),
                         &compared);
        ++queries;
      }
    }
  }
  for (std::size_t i = 0; i < shared->encoded.size(); i += 6) {
    const TakeInfo& t = shared->encoded[i];
    for (const auto& sp : spaces) {
      for (bool refine : {true, false}) {
        QueryRequest rq;
        rq.take = std::to_string(t.id);
        rq.match = MatchMode::kWhole;
        rq.spaces = sp;
        rq.refine = refine;
        rq.k = 15;  // past the kWholeRefineTakes re-ranked takes
        rq.check_far = false;
        Result<QueryResult> r = shared->engine->Run(rq);
        ASSERT_TRUE(r.ok()) << r.status().message();
        ASSERT_FALSE(r->hits.empty());
        ExpectMatchOrder(*r, refine, MatchMode::kWhole, t.name + " whole",
                         &compared);
        ++queries;
      }
    }
  }
  std::printf("match order: %d queries, %d neighbouring hits compared\n",
              queries, compared);
  EXPECT_GT(compared, 2000);
}

const TakeInfo* EncodedTake(const std::string& content) {
  for (const TakeInfo& t : shared->encoded)
    if (Content(t) == content) return &t;
  return nullptr;
}

Result<QueryResult> FarQuery(const QueryRequest& base, Space space) {
  QueryRequest rq = base;
  rq.spaces = {space};
  return shared->engine->Run(rq);
}

std::string FarText(const std::string& what, const QueryResult& r) {
  char b[256];
  std::snprintf(b, sizeof b, "%s: best %.4f (%s), threshold %.4f of %d, far %d",
                what.c_str(), r.hits.empty() ? -1.0 : r.hits[0].match,
                r.hits.empty() ? "" : r.hits[0].match_by.c_str(),
                r.far ? r.far->threshold : -1.0, r.far ? r.far->samples : -1,
                r.far ? static_cast<int>(r.far->far) : -1);
  return b;
}

// Measured with the shipped model on bandai1 (latent / codes alike within
// 3%): the thresholds (95th percentile of 64 library clips each, own take
// left out) are placed 1.36 (1 s cuts), 1.55 (2 s), 1.50 (4 s), aligned
// 41.7 / 43.0 (8 s), whole aligned x frames 29.5 / 28.9.
//  - near: cuts of library takes measure 0.0000 (their own motion): far
//    by the whole threshold;
//  - far: the library's one dance (dance-short, 63 s), its own take left
//    out: whole 61.9 (2.1x the threshold); its cuts at 20 s and 40 s of
//    1-8 s: 1.69-5.10 placed, 50.4-52.8 aligned (1.17x-3.3x); a synthetic
//    jump (bandai1 has none) of 2 and 4 s: 2.08 and 2.04 (1.34x, 1.36x).
//    (Not far, and not asserted: the dance's first 5 s, 0.96-1.11 placed,
//    a step in place; the jump of 8 s, aligned 23.2.)
TEST(SearchQuery, AFarQueryIsSaidToBeFarANearOneIsNot) {
  const TakeInfo* dance = EncodedTake("dance-short");
  ASSERT_NE(dance, nullptr);
  for (Space space : {Space::kLatent, Space::kCodes}) {
    const std::string sn = search::SpaceName(space);
    for (const Cut& c : MakeCuts(12, 5, {1, 2, 4, 8})) {
      QueryRequest rq;
      rq.clip = &c.motion;
      Result<QueryResult> r = FarQuery(rq, space);
      ASSERT_TRUE(r.ok()) << r.status().message();
      const std::string what = FarText(sn + " cut of " + c.take.name, *r);
      ASSERT_TRUE(r->far.has_value()) << what;
      EXPECT_FALSE(r->far->far) << what;
      EXPECT_EQ(r->far->samples, kFarSamples) << what;
      EXPECT_EQ(r->far->percentile, kFarPercentile) << what;
      EXPECT_LT(r->hits[0].match, 0.13) << what;
      EXPECT_GT(r->far->threshold, 1.0) << what;
    }
    std::vector<QueryRequest> far;
    {
      QueryRequest rq;
      rq.take = std::to_string(dance->id);
      rq.exclude_take = true;
      rq.match = MatchMode::kWhole;
      far.push_back(rq);
      rq.match = MatchMode::kPart;
      for (double at : {20.0, 40.0}) {
        for (double len : {1.0, 2.0, 4.0, 8.0}) {
          rq.start = ClipTime{at, false};
          rq.end = ClipTime{at + len, false};
          far.push_back(rq);
        }
      }
    }
    std::vector<Motion> jumps;
    for (double len : {2.0, 4.0}) {
      Result<Motion> m = SynthesizeTake("jump", "normal", len, 30, 3);
      ASSERT_TRUE(m.ok()) << m.status().message();
      jumps.push_back(*m);
    }
    for (const Motion& m : jumps) {
      QueryRequest rq;
      rq.clip = &m;
      far.push_back(rq);
    }
    for (const QueryRequest& rq : far) {
      Result<QueryResult> r = FarQuery(rq, space);
      ASSERT_TRUE(r.ok()) << r.status().message();
      const std::string what =
          FarText(sn + (rq.clip ? " synthetic jump " : " dance ") +
                      (rq.start ? std::to_string(rq.start->value) : "whole") +
                      " " + std::to_string(r->clip_seconds) + " s",
                  *r);
      std::printf("%s\n", what.c_str());
      ASSERT_TRUE(r->far.has_value()) << what;
      EXPECT_TRUE(r->far->far) << what;
      EXPECT_GT(r->hits[0].match, r->far->threshold) << what;
    }
  }
  // Measured once, kept beside the index files for the next engine.
  const std::string file = FarThresholdFile(search::IndexDir(shared->db),
                                            shared->engine->model_id());
  const auto j = nlohmann::json::parse(std::ifstream(file), nullptr, false);
  ASSERT_TRUE(j.is_object()) << file;
  EXPECT_EQ(j.value("magic", ""), kFarFileMagic);
  EXPECT_EQ(j.value("version", 0), kFarFileVersion);
  ASSERT_TRUE(j["thresholds"].contains("whole/aligned x frames/latent/120f"))
      << j.dump();
  // A next engine reads it (a value put in the file comes back) rather
  // than measuring again.
  auto edited = j;
  edited["thresholds"]["whole/aligned x frames/latent/120f"]["value"] = 1e6;
  std::ofstream(file) << edited.dump();
  auto again = QueryEngine::Open(shared->db, {});
  ASSERT_TRUE(again.ok()) << again.status().message();
  QueryRequest rq;
  rq.take = std::to_string(dance->id);
  rq.exclude_take = true;
  rq.match = MatchMode::kWhole;
  const Result<QueryResult> r = (*again)->Run(rq);
  again->reset();
  std::ofstream(file) << j.dump();
  ASSERT_TRUE(r.ok()) << r.status().message();
  ASSERT_TRUE(r->far.has_value());
  EXPECT_EQ(r->far->threshold, 1e6);
  EXPECT_FALSE(r->far->far);
}

// The cache file is read back only for the windows, model and percentile
// it was measured on, and of its own magic and version.
TEST(FarThresholds, AStaleOrForeignFileIsIgnored) {
  const std::string file = ::testing::TempDir() + "/far_" +
                           std::to_string(getpid()) + "/model-3-far.json";
  const FarThresholds t = {{"whole/aligned/latent/120f", {12.5, 64}},
                           {"part/placed/codes/30f", {1.25, 9}}};
  ASSERT_TRUE(SaveFarThresholds(file, 3, 77, 95, t).ok());
  const FarThresholds back = LoadFarThresholds(file, 3, 77, 95);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back.at("whole/aligned/latent/120f").value, 12.5);
  EXPECT_EQ(back.at("part/placed/codes/30f").samples, 9);
  EXPECT_TRUE(LoadFarThresholds(file, 4, 77, 95).empty());  // model
  EXPECT_TRUE(LoadFarThresholds(file, 3, 78, 95).empty());  // windows
  EXPECT_TRUE(LoadFarThresholds(file, 3, 77, 99).empty());  // percentile
  std::ofstream(file) << "{\"magic\": \"mocapdb-far-thresholds\", "
                         "\"version\": 2}";
  EXPECT_TRUE(LoadFarThresholds(file, 3, 77, 95).empty());
  std::ofstream(file) << "not json";
  EXPECT_TRUE(LoadFarThresholds(file, 3, 77, 95).empty());
  std::filesystem::remove_all(std::filesystem::path(file).parent_path());
}

TEST(FarThresholds, PercentileByNearestRank) {
  std::vector<double> v;
  for (int i = 64; i >= 1; --i) v.push_back(i);  // 1..64, unsorted
  EXPECT_EQ(NearestRankPercentile(v, 95), 61);   // ceil(0.95 * 64) = 61
  EXPECT_EQ(NearestRankPercentile(v, 100), 64);
  EXPECT_EQ(NearestRankPercentile({3}, 95), 3);
  EXPECT_EQ(NearestRankPercentile({5, 1, 3}, 50), 3);
}

// The pieces a front calibrates with: kinds by key, the samples chosen.
TEST(FarThresholds, KindsBySampleAndKey) {
  for (const char* key : {"part/placed/latent/60f", "part/aligned/codes/120f",
                          "whole/aligned x frames/latent/30f"}) {
    Result<FarKind> k = ParseFarKindKey(key);
    ASSERT_TRUE(k.ok()) << key << ": " << k.status().message();
    EXPECT_EQ(FarKindKey(*k), key);
  }
  EXPECT_EQ(ParseFarKindKey("whole/placed/codes/15f")->mode, MatchMode::kWhole);
  EXPECT_EQ(ParseFarKindKey("part/placed/codes/15f")->frames, 15);
  for (const char* bad :
       {"", "part", "part/placed/latent", "half/placed/latent/60f",
        "part/placed/pixels/60f", "part/placed/latent/60",
        "part/placed/latent/f", "part/placed/latent/-6f",
        "part/placed/latent/0f", "part/placed/latent/060f",
        "part/placed/latent/60f/x"}) {
    Result<FarKind> k = ParseFarKindKey(bad);
    ASSERT_FALSE(k.ok()) << bad;
    EXPECT_NE(k.status().message().find("not a far calibration kind"),
              std::string::npos);
  }
  // At most kFarSamples, spread from the first to the last, in order.
  EXPECT_TRUE(FarSampleIndices(0).empty());
  EXPECT_EQ(FarSampleIndices(1), std::vector<std::size_t>{0});
  EXPECT_EQ(FarSampleIndices(3), (std::vector<std::size_t>{0, 1, 2}));
  const std::vector<std::size_t> many = FarSampleIndices(1000);
  ASSERT_EQ(many.size(), static_cast<std::size_t>(kFarSamples));
  EXPECT_EQ(many.front(), 0u);
  EXPECT_EQ(many.back(), 999u);
  EXPECT_TRUE(std::is_sorted(many.begin(), many.end()));
  EXPECT_EQ(std::set<std::size_t>(many.begin(), many.end()).size(),
            many.size());
  // Fewer than kFarMinSamples counted: no threshold.
  EXPECT_EQ(FarThresholdOf(std::vector<double>(kFarMinSamples - 1, 1.0)).value,
            0);
  std::vector<double> best;
  for (int i = 1; i <= 20; ++i) best.push_back(i);
  const FarThreshold t = FarThresholdOf(best);
  EXPECT_EQ(t.samples, 20);
  EXPECT_EQ(t.value, 19);  // ceil(0.95 * 20) = 19
}

// ---- mocapdb eval on the same model ---------------------------------------

EvalReport Evaluate(int max_windows) {
  auto model = KeyframeModel::Load(shared->model_path);
  EXPECT_TRUE(model.ok());
  EvalOptions o;
  o.data_paths = {testing::SharedDataDir() + "/bandai1/data"};
  o.max_windows = max_windows;
  o.progress = false;
  const auto stats =
      nlohmann::json::parse((*model)->training_stats(), nullptr, false);
  o.seed = stats.is_object() ? stats.value("seed", std::uint64_t{1}) : 1;
  auto r = EvaluateModel(**model, o);
  EXPECT_TRUE(r.ok()) << r.status().message();
  return r.ok() ? *r : EvalReport{};
}

const MethodMetrics& Method(const EvalReport& r, const std::string& name) {
  for (const MethodMetrics& m : r.methods)
    if (m.name == name) return m;
  static const MethodMetrics none;
  ADD_FAILURE() << "no method " << name;
  return none;
}

TEST(Eval, TrainedModelBeatsTheMeanPoseOnTheTestSplit) {
  const EvalReport r = Evaluate(0);
  ASSERT_GT(r.windows, 20);
  EXPECT_EQ(r.split, "test");
  std::printf("%s", EvalReportText(r).c_str());
  const MethodMetrics& model = Method(r, "model");
  const MethodMetrics& mean = Method(r, "mean pose");
  const MethodMetrics& uniform = Method(r, "uniform");
  const MethodMetrics& best = Method(r, "best placement (DP)");
  // The shipped model on bandai1's held-out takes (the same under four
  // OpenBLAS kernels): world MPJPE 18.8 cm against the mean pose's 112.3
  // (0.17), pose 7.0 cm against 10.3 (0.68), ADE 95.7 against 530.5.
  EXPECT_LT(model.mpjpe, 0.35 * mean.mpjpe);
  EXPECT_LT(model.ade, 0.35 * mean.ade);
  EXPECT_LT(model.pose_mpjpe, 0.85 * mean.pose_mpjpe);
  // On the same windows, the best placement is never worse than uniform
  // subsampling (the DP minimises exactly this error).
  EXPECT_LE(best.mpjpe, uniform.mpjpe + 1e-9);
  EXPECT_TRUE(model.has_spacing);
  EXPECT_GE(model.spacing.min, 0.0);
  EXPECT_NEAR(uniform.spacing.median, (r.frames - 1.0) / (r.keyframes - 1),
              1.0);
  // The model's codes on the same windows: a histogram's perplexity lies
  // between 1 and the number of codes it uses.
  EXPECT_EQ(r.codebook.size, 1024);
  EXPECT_GT(r.codebook.used, 0);
  EXPECT_LE(r.codebook.used,
            std::min(r.codebook.size, r.windows * r.keyframes));
  EXPECT_GE(r.codebook.perplexity, 1.0);
  EXPECT_LE(r.codebook.perplexity, r.codebook.used + 1e-6);
  EXPECT_NE(EvalReportText(r).find("codebook on these windows: " +
                                   std::to_string(r.codebook.used) +
                                   " of 1024 codes used"),
            std::string::npos);
}

TEST(Eval, OutputIsStableForAFixedSeed) {
  EvalReport a = Evaluate(40), b = Evaluate(40);
  a.seconds = b.seconds = 0;
  EXPECT_EQ(EvalReportJson(a), EvalReportJson(b));
}

// Share of pixels that are not white, and the image size.
struct PngStats {
  int width = 0, height = 0;
  double inked = 0;
};
PngStats ReadPng(const std::string& path) {
  PngStats p;
  cairo_surface_t* s = cairo_image_surface_create_from_png(path.c_str());
  if (cairo_surface_status(s) == CAIRO_STATUS_SUCCESS) {
    p.width = cairo_image_surface_get_width(s);
    p.height = cairo_image_surface_get_height(s);
    const int stride = cairo_image_surface_get_stride(s);
    const unsigned char* data = cairo_image_surface_get_data(s);
    long inked = 0;
    for (int y = 0; y < p.height; ++y)
      for (int x = 0; x < p.width; ++x) {
        const unsigned char* px = data + y * stride + 4 * x;
        inked += px[0] < 200 || px[1] < 200 || px[2] < 200;
      }
    p.inked = static_cast<double>(inked) / (p.width * p.height);
  }
  cairo_surface_destroy(s);
  return p;
}

TEST(Eval, PlotsArePngsWithContent) {
  const EvalReport r = Evaluate(20);
  const std::string dir = shared->dir + "/plots";
  auto written = WriteEvalPlots(r, "test model", dir);
  ASSERT_TRUE(written.ok()) << written.status().message();
  ASSERT_EQ(written->size(), 2u);
  const PngStats h = ReadPng(dir + "/speed_histograms.png");
  EXPECT_EQ(h.width, 1000);
  EXPECT_EQ(h.height, 600);
  const PngStats k = ReadPng(dir + "/keyframe_speeds.png");
  EXPECT_EQ(k.width, 1000);
  EXPECT_EQ(k.height, 700);
  // Curves, grid and text, but mostly background: 2-40% of the pixels.
  for (double inked : {h.inked, k.inked}) {
    EXPECT_GT(inked, 0.02);
    EXPECT_LT(inked, 0.40);
  }
  EXPECT_EQ(r.plots.hand_truth.size(), static_cast<std::size_t>(r.frames - 1));
  EXPECT_EQ(r.plots.model_times.size(), static_cast<std::size_t>(r.keyframes));
}

}  // namespace
}  // namespace mocapdb
