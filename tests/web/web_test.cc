// The browser UI in a real browser: a library of synthetic takes with a
// (random) model, `mocapdb serve` on a free port, the offline page of
// `mocapdb browse --html`, and tests/web/browser_test.mjs driving Debian's
// headless Chromium through both (and a BVH file dropped on the page).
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

#include "engine/motion/bvh_reader.h"
#include "engine/motion/bvh_writer.h"
#include "engine/motion/motion_ops.h"
#include "tests/indexer/library_fixtures.h"

namespace mocapdb {
namespace {

using testing_support::FreshDir;
using testing_support::RunBinary;
using testing_support::SynthDir;

TEST(BrowserUi, LibraryTakePlayQueryPreviewsCompareAndTheOfflinePage) {
  ASSERT_TRUE(std::filesystem::exists("/usr/bin/chromium"))
      << "the browser test needs Debian's chromium: bash "
         "scripts/install-deps.sh";
  ASSERT_TRUE(std::filesystem::exists(MOCAPDB_NODE))
      << "the browser test needs node";
  const std::string tag = "web_" + std::to_string(getpid());
  const std::string data = SynthDir(tag, 8, 3, 6, 9);
  const std::string dir = FreshDir(tag + "_db");
  const std::string db = dir + "/lib.db";
  testing_support::PrepareLibrary(db, data, /*with_model=*/true);
  auto r =
      RunBinary({"ingest", "--db", db, "--session", "synth", "--quiet", data});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The offline page of the first take.
  const std::string page = dir + "/take.html";
  r = RunBinary({"browse", "--db", db, "--take", "1", "--html", page});
  ASSERT_EQ(r.exit_code, 0) << r.output;

  // A BVH file to drop on the page: the first 2 s of one of the takes (the
  // upload query finds it), read with 2 s windows. The far threshold of
  // that kind of clip is set below any match in the cache file the server
  // reads, so its upload shows the far banner; the range query before it
  // (4 s windows, its threshold measured by the server) shows none.
  std::string take_file;
  for (const auto& e : std::filesystem::directory_iterator(data))
    if (e.path().extension() == ".bvh" && take_file.empty())
      take_file = e.path();
  const std::string drop = dir + "/first_2s.bvh";
  {
    Result<Motion> m = ReadBvhFile(take_file);
    ASSERT_TRUE(m.ok()) << m.status().message();
    Result<Motion> cut =
        TrimFrames(*m, 0, static_cast<int>(std::lround(2 * m->fps)));
    ASSERT_TRUE(cut.ok()) << cut.status().message();
    ASSERT_TRUE(WriteBvhFile(*cut, drop).ok());
  }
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
  const std::size_t at = line.find("http://");
  ASSERT_NE(at, std::string::npos) << line;
  std::string url = line.substr(at);
  url = url.substr(0, url.find('/', 7));
  // Wait for "ready" (the model and index load) before driving the page.
  line.clear();
  while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
  EXPECT_NE(line.find("ready"), std::string::npos) << line;

  const std::string shots = MOCAPDB_ARTIFACTS "/screenshots";
  std::filesystem::create_directories(shots);
  const std::string cmd = std::string(MOCAPDB_NODE) + " '" +
                          MOCAPDB_SOURCE_DIR
                          "/tests/web/browser_test.mjs' --url " +
                          url + " --out '" + shots + "' --offline '" + page +
                          "' --drop '" + drop + "' --drop-far 1 2>&1";
  std::string output;
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) output.append(buf, n);
  const int status = pclose(p);
  kill(pid, SIGTERM);
  int server_status = 0;
  waitpid(pid, &server_status, 0);
  close(out[0]);
  std::printf("%s", output.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << output;
  EXPECT_NE(output.find("[browser] ok"), std::string::npos) << output;
  for (const char* shot : {"01-library", "02-take-playing", "03-query-hits",
                           "04-compare", "05-dropped-bvh", "06-offline-page"}) {
    EXPECT_TRUE(std::filesystem::exists(shots + "/" + shot + ".png")) << shot;
  }
  EXPECT_TRUE(WIFEXITED(server_status) && WEXITSTATUS(server_status) == 0);
  std::filesystem::remove_all(data);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mocapdb
