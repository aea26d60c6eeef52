// The browser UI in a real browser: a library of synthetic takes with a
// (random) model, `mocapdb serve` on a free port (and `mocapdb front` over
// two shards of it), the offline page of `mocapdb browse --html`, and
// tests/web/browser_test.mjs driving Debian's headless Chromium through
// them (and a BVH file dropped on the page).
// Screenshots land in BUILD/test-artifacts/screenshots (the CI keeps them).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "tests/indexer/library_fixtures.h"

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::RunBinary;
using testing_support::SynthDir;

// A mocapdb child process (serve or front on port 0) and the URL its first
// line of output names.
struct Child {
  pid_t pid = -1;
  int out = -1;  // its stdout
  std::string url;
};

std::string ReadLine(int fd) {
  std::string line;
  char c = 0;
  while (read(fd, &c, 1) == 1 && c != '\n') line += c;
  return line;
}

Child Spawn(const std::vector<std::string>& args) {
  Child child;
  int out[2];
  if (pipe(out) != 0) return child;
  std::fflush(stdout);
  child.pid = fork();
  if (child.pid == 0) {
    dup2(out[1], 1);
    close(out[0]);
    std::vector<char*> argv = {const_cast<char*>(MOCAPDB_BINARY)};
    for (const std::string& a : args)
      argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(MOCAPDB_BINARY, argv.data());
    _exit(127);
  }
  close(out[1]);
  child.out = out[0];
  const std::string line = ReadLine(child.out);
  const std::size_t at = line.find("http://");
  EXPECT_NE(at, std::string::npos) << line;
  if (at != std::string::npos) {
    child.url = line.substr(at);
    child.url = child.url.substr(0, child.url.find('/', 7));
  }
  return child;
}

// SIGTERM, then its exit status (0: a clean stop).
int Stop(Child& child) {
  kill(child.pid, SIGTERM);
  int status = 0;
  waitpid(child.pid, &status, 0);
  close(child.out);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// A library of 8 synthetic takes (6-9 s) with a random model, in `dir`.
void MakeLibrary(const std::string& tag, std::string* data, std::string* dir,
                 std::string* db) {
  *data = SynthDir(tag, 8, 3, 6, 9);
  *dir = FreshDir(tag + "_db");
  *db = *dir + "/lib.db";
  testing_support::PrepareLibrary(*db, *data, /*with_model=*/true);
  auto r = RunBinary(
      {"ingest", "--db", *db, "--session", "synth", "--quiet", *data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

// The first 2 s of one of the takes as a BVH file to drop on the page (the
// upload query finds it), read with 2 s windows.
void WriteDropFile(const std::string& data, const std::string& drop) {
  std::string take_file;
  for (const auto& e : std::filesystem::directory_iterator(data))
    if (e.path().extension() == ".bvh" && take_file.empty())
      take_file = e.path();
  Result<Motion> m = ReadBvhFile(take_file);
  ASSERT_TRUE(m.ok()) << m.status().message();
  Result<Motion> cut =
      TrimFrames(*m, 0, static_cast<int>(std::lround(2 * m->fps)));
  ASSERT_TRUE(cut.ok()) << cut.status().message();
  ASSERT_TRUE(WriteBvhFile(*cut, drop).ok());
}

// browser_test.mjs against `url` with `args`; its screenshots into `shots`.
void RunBrowser(const std::string& url, const std::string& shots,
                const std::string& args,
                const std::vector<std::string>& expected_shots) {
  std::filesystem::create_directories(shots);
  const std::string cmd = std::string(MOCAPDB_NODE) + " '" +
                          MOCAPDB_SOURCE_DIR
                          "/tests/web/browser_test.mjs' --url " +
                          url + " --out '" + shots + "' " + args + " 2>&1";
  std::string output;
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) output.append(buf, n);
  const int status = pclose(p);
  std::printf("%s", output.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << output;
  EXPECT_NE(output.find("[browser] ok"), std::string::npos) << output;
  for (const std::string& shot : expected_shots)
    EXPECT_TRUE(std::filesystem::exists(shots + "/" + shot + ".png")) << shot;
}

void NeedBrowser() {
  ASSERT_TRUE(std::filesystem::exists("/usr/bin/chromium"))
      << "the browser test needs Debian's chromium: bash "
         "scripts/install-deps.sh";
  ASSERT_TRUE(std::filesystem::exists(MOCAPDB_NODE))
      << "the browser test needs node";
}

TEST(BrowserUi, LibraryTakePlayQueryPreviewsCompareAndTheOfflinePage) {
  ASSERT_NO_FATAL_FAILURE(NeedBrowser());
  const std::string tag = "web_" + std::to_string(getpid());
  std::string data, dir, db;
  ASSERT_NO_FATAL_FAILURE(MakeLibrary(tag, &data, &dir, &db));
  // The offline page of the first take.
  const std::string page = dir + "/take.html";
  auto r = RunBinary({"browse", "--db", db, "--take", "1", "--html", page});
  ASSERT_EQ(r.exit_code, 0) << r.output;

  // The far threshold of the dropped clip's kind is set below any match in
  // the cache file the server reads, so its upload shows the far banner;
  // the range query before it (4 s windows, its threshold measured by the
  // server) shows none.
  const std::string drop = dir + "/first_2s.bvh";
  ASSERT_NO_FATAL_FAILURE(WriteDropFile(data, drop));
  r = RunBinary({"query", "--db", db, "--json", drop});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string far_file = db + ".index/model-1-far.json";
  nlohmann::json far =
      nlohmann::json::parse(std::ifstream(far_file), nullptr, false);
  ASSERT_TRUE(far.is_object() &&
              far["thresholds"].contains("part/placed/latent/60f"))
      << far_file << ": " << far.dump();
  far["thresholds"]["part/placed/latent/60f"]["value"] = -1;
  std::ofstream(far_file) << far.dump();

  Child serve = Spawn({"serve", "--db", db, "--port", "0"});
  ASSERT_FALSE(serve.url.empty());
  // Wait for "ready" (the model and index load) before driving the page.
  EXPECT_NE(ReadLine(serve.out).find("ready"), std::string::npos);
  RunBrowser(serve.url, MOCAPDB_ARTIFACTS "/screenshots",
             "--offline '" + page + "' --drop '" + drop + "' --drop-far 1",
             {"01-library", "02-take-playing", "03-query-hits", "04-compare",
              "05-dropped-bvh", "06-offline-page"});
  EXPECT_EQ(Stop(serve), 0);
  std::filesystem::remove_all(data);
  std::filesystem::remove_all(dir);
}

// A studio opens the UI on the front over the library's shards: the same
// steps (listing, playback, exports onto other skeletons, range and dropped
// file queries, previews, compare) through it. The front measures its own
// far thresholds (the serve test above forces one through the cache file),
// so the dropped clip's banner is checked against serve only.
TEST(BrowserUi, TheSameStepsThroughAFrontOverTwoShards) {
  ASSERT_NO_FATAL_FAILURE(NeedBrowser());
  const std::string tag = "web_front_" + std::to_string(getpid());
  std::string data, dir, db;
  ASSERT_NO_FATAL_FAILURE(MakeLibrary(tag, &data, &dir, &db));
  const std::string drop = dir + "/first_2s.bvh";
  ASSERT_NO_FATAL_FAILURE(WriteDropFile(data, drop));
  std::vector<Child> shards;
  for (const char* range : {"0/2", "1/2"}) {
    shards.push_back(
        Spawn({"serve", "--db", db, "--port", "0", "--shard", range}));
    ASSERT_FALSE(shards.back().url.empty());
    EXPECT_NE(ReadLine(shards.back().out).find("ready"), std::string::npos);
  }
  Child front = Spawn({"front", "--port", "0", "--shards",
                       shards[0].url + "," + shards[1].url});
  ASSERT_FALSE(front.url.empty());
  RunBrowser(front.url, MOCAPDB_ARTIFACTS "/screenshots/front",
             "--drop '" + drop + "'",
             {"01-library", "02-take-playing", "03-query-hits", "04-compare",
              "05-dropped-bvh"});
  EXPECT_EQ(Stop(front), 0);
  for (Child& s : shards) EXPECT_EQ(Stop(s), 0);
  std::filesystem::remove_all(data);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mocapdb
