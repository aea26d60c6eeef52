#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/inspect.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunInspect(int argc, char** argv) {
  po::options_description visible(
      "usage: mocapdb inspect FILE.bvh... [--json] [--skeleton-map "
      "FILE.json]\n\n"
      "Describes each BVH file: skeleton tree, channel layouts and Euler\n"
      "orders, fps, frames, duration, bounding box, detected up axis, a\n"
      "units guess, and the skeleton's mapping onto the canonical body\n"
      "(part -> joint, method, confidence, convention, skipped joints).\n"
      "Malformed files are reported as file:line:column: reason and the exit\n"
      "code is 1; the other files are still described.\n\n"
      "options");
  bool json = false;
  std::string map_file;
  visible.add_options()("help,h", "show this help")(
      "json", po::bool_switch(&json),
      "print JSON (one object per file; an array for several files)")(
      "skeleton-map", po::value<std::string>(&map_file),
      "JSON object of part -> joint name that overrides the mapping, e.g. "
      "{\"hand_l\": \"LeftWrist\"}");
  po::options_description all;
  all.add(visible).add_options()("file", po::value<std::vector<std::string>>());
  po::positional_options_description positional;
  positional.add("file", -1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("inspect", argc, argv, all, visible, &positional, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (!vm.count("file")) {
    std::fprintf(stderr,
                 "mocapdb inspect: no file given; usage: mocapdb inspect "
                 "FILE.bvh... [--json]\n");
    return kExitUsage;
  }
  const auto& files = vm["file"].as<std::vector<std::string>>();
  std::optional<SkeletonMapOverride> skeleton_map;
  if (!map_file.empty()) {
    Result<SkeletonMapOverride> m = ReadSkeletonMapFile(map_file);
    if (!m.ok()) {
      std::fprintf(stderr, "mocapdb inspect: %s\n",
                   m.status().message().c_str());
      return kExitDataError;
    }
    skeleton_map = std::move(m).value();
  }
  int failures = 0;
  std::vector<std::string> json_objects;
  for (const std::string& path : files) {
    Result<InspectReport> report =
        InspectBvhFile(path, skeleton_map ? &*skeleton_map : nullptr);
    if (!report.ok()) {
      std::fprintf(stderr, "%s\n", report.status().message().c_str());
      ++failures;
      continue;
    }
    if (json) {
      json_objects.push_back(FormatInspectJson(*report));
    } else {
      if (&path != &files.front()) std::printf("\n");
      std::fputs(FormatInspectText(*report).c_str(), stdout);
    }
  }
  if (json) {
    if (files.size() == 1) {
      if (!json_objects.empty()) std::fputs(json_objects[0].c_str(), stdout);
    } else {
      std::printf("[\n");
      for (std::size_t i = 0; i < json_objects.size(); ++i) {
        std::string obj = json_objects[i];
        if (!obj.empty() && obj.back() == '\n') obj.pop_back();
        std::printf("%s%s\n", obj.c_str(),
                    i + 1 < json_objects.size() ? "," : "");
      }
      std::printf("]\n");
    }
  }
  return failures > 0 ? kExitDataError : kExitOk;
}

}  // namespace mocapdb::cli
