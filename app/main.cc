// mocapdb: git-style subcommands over the engine's library calls.
#include <cstdio>
#include <cstring>
#include <string_view>

#include "app/commands.h"

namespace {

struct Command {
  const char* name;
  const char* summary;
  int (*run)(int argc, char** argv);
};

constexpr Command kCommands[] = {
    {"inspect",
     "describe motion files (BVH, FBX, glTF): clips, skeleton, mapping",
     mocapdb::cli::RunInspect},
    {"synth", "write procedurally animated, labelled BVH takes",
     mocapdb::cli::RunSynth},
    {"ingest", "add a capture session's BVH, FBX and glTF files to the library",
     mocapdb::cli::RunIngest},
    {"sessions", "list the library's capture sessions",
     mocapdb::cli::RunSessions},
    {"takes", "list takes, by session or label", mocapdb::cli::RunTakes},
    {"stats", "library counts, hours, bytes; --check verifies everything",
     mocapdb::cli::RunStats},
    {"backup", "a consistent copy of the library, while it is in use",
     mocapdb::cli::RunBackup},
    {"train", "train a key-framing model on motion folders or the library",
     mocapdb::cli::RunTrain},
    {"models", "list the library's models; --activate one",
     mocapdb::cli::RunModels},
    {"reindex", "encode every take not yet encoded by the model",
     mocapdb::cli::RunReindex},
    {"query", "find library motion like an example clip",
     mocapdb::cli::RunQuery},
    {"browse",
     "sessions and takes; a take's key-frames, contact sheet, exports",
     mocapdb::cli::RunBrowse},
    {"retarget", "a take or motion file on another character's skeleton",
     mocapdb::cli::RunRetarget},
    {"eval", "reconstruction metrics of a model next to the references",
     mocapdb::cli::RunEval},
    {"serve", "serve the library: HTTP/JSON API and browser UI",
     mocapdb::cli::RunServe},
    {"copy", "copy a library to another file or PostgreSQL database",
     mocapdb::cli::RunCopy},
    {"front", "one query endpoint over the shards of a library",
     mocapdb::cli::RunFront},
};

void PrintTour() {
  std::printf(
      "mocapdb %s — a motion retrieval database for motion-capture "
      "libraries\n\n"
      "usage: mocapdb <command> [options]\n\ncommands:\n",
      MOCAPDB_VERSION);
  for (const Command& c : kCommands) {
    std::printf("  %-10s %s\n", c.name, c.summary);
  }
  std::printf(
      "\nRun 'mocapdb <command> --help' for a command's options.\n"
      "Exit codes: 0 success, 1 bad or missing input data, 2 bad usage.\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    PrintTour();
    return mocapdb::cli::kExitUsage;
  }
  const std::string_view arg = argv[1];
  if (arg == "--help" || arg == "-h" || arg == "help") {
    PrintTour();
    return mocapdb::cli::kExitOk;
  }
  if (arg == "--version") {
    std::printf("mocapdb %s\n", MOCAPDB_VERSION);
    return mocapdb::cli::kExitOk;
  }
  for (const Command& c : kCommands) {
    if (arg == c.name) return c.run(argc - 1, argv + 1);
  }
  std::fprintf(stderr,
               "mocapdb: unknown command '%s'; run 'mocapdb --help' for the "
               "list\n",
               argv[1]);
  return mocapdb::cli::kExitUsage;
}
