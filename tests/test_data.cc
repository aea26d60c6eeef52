#include "tests/test_data.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>

namespace fs = std::filesystem;

namespace mocapdb::testing {
namespace {

std::vector<std::string> BvhIn(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (entry.path().extension() == ".bvh")
      out.push_back(entry.path().string());
  }
  std::sort(out.begin(), out.end());
  if (out.empty()) {
    ADD_FAILURE() << "no .bvh files in " << dir
                  << " — the shared data is missing (set MOCAPDB_DATA_DIR)";
  }
  return out;
}

}  // namespace

std::string SharedDataDir() {
  const char* env = std::getenv("MOCAPDB_DATA_DIR");
  const std::string dir = env != nullptr ? env : MOCAPDB_DATA_DIR;
  if (!fs::is_directory(dir)) {
    ADD_FAILURE() << "shared data directory " << dir
                  << " does not exist (set MOCAPDB_DATA_DIR)";
  }
  return dir;
}

std::vector<std::string> BandaiFiles() {
  return BvhIn(SharedDataDir() + "/bandai1/data");
}
std::vector<std::string> CmuFiles() {
  return BvhIn(SharedDataDir() + "/cmu131");
}

std::vector<std::string> AllSharedBvhFiles() {
  std::vector<std::string> all = BandaiFiles();
  for (auto& f : CmuFiles()) all.push_back(f);
  return all;
}

std::string WriteTempFile(const std::string& name, const std::string& text) {
  const fs::path dir = fs::path(::testing::TempDir()) / "mocapdb_tests";
  fs::create_directories(dir);
  const fs::path path = dir / name;
  std::ofstream(path, std::ios::binary) << text;
  return path.string();
}

}  // namespace mocapdb::testing
