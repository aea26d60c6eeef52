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
      "usage: mocapdb inspect FILE... [--clip NAME] [--json] [--skeleton-map "
      "FILE.json]\n\n"
      "Describes each motion file (BVH, FBX, glTF/GLB): its format, its clips\n"
      "(an FBX animation stack or glTF animation each, with frames and the\n"
      "rate they are sampled at, and the clips skipped and why), then one\n"
      "clip (FILE#CLIP or --clip; else the first): skeleton tree, channel\n"
      "layouts and Euler orders, fps, frames, duration, bounding box,\n"
      "detected up axis, a units guess, and the skeleton's mapping onto the\n"
      "canonical body (part -> joint, method, confidence, convention,\n"
      "skipped joints). Malformed files are reported with their reason\n"
      "(file:line:column for BVH) and the exit code is 1; the other files\n"
      "are still described.\n\n"
      "options");
  bool json = false;
  std::string map_file, clip;
  visible.add_options()("help,h", "show this help")(
      "json", po::bool_switch(&json),
      "print JSON (one object per file; an array for several files)")(
      "clip", po::value<std::string>(&clip),
      "the clip of an FBX or glTF file to describe (name or index)")(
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
                 "FILE... [--json]\n");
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
        InspectMotionFile(path, clip, skeleton_map ? &*skeleton_map : nullptr);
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
