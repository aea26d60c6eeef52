#include <boost/program_options.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/inspect.h"

namespace po = boost::program_options;

namespace mocapdb::cli {

int RunInspect(int argc, char** argv) {
  po::options_description visible(
      "usage: mocapdb inspect FILE.bvh... [--json]\n\n"
      "Describes each BVH file: skeleton tree, channel layouts and Euler\n"
      "orders, fps, frames, duration, bounding box, detected up axis and a\n"
      "units guess. Malformed files are reported as file:line:column: reason\n"
      "and the exit code is 1; the other files are still described.\n\n"
      "options");
  bool json = false;
  visible.add_options()("help,h", "show this help")(
      "json", po::bool_switch(&json),
      "print JSON (one object per file; an array for several files)");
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
  int failures = 0;
  std::vector<std::string> json_objects;
  for (const std::string& path : files) {
    Result<InspectReport> report = InspectBvhFile(path);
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
