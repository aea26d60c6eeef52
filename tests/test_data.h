// Locating the shared BVH data that tests read in place (never copied).
#pragma once

#include <string>
#include <vector>

namespace mocapdb::testing {

// ../shared/data next to the checkout, or $MOCAPDB_DATA_DIR. Missing data is a
// test failure (not a skip): every CI run has it.
std::string SharedDataDir();

// Every .bvh under bandai1/data and cmu131, sorted. Fails if there are none.
std::vector<std::string> AllSharedBvhFiles();
std::vector<std::string> BandaiFiles();
std::vector<std::string> CmuFiles();

// Writes text to a fresh file in the test's temporary directory.
std::string WriteTempFile(const std::string& name, const std::string& text);

}  // namespace mocapdb::testing
