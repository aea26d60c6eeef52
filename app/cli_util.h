// Shared command-line handling for the subcommands.
#pragma once

#include <boost/program_options.hpp>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "app/commands.h"
#include "engine/base/status.h"
#include "engine/store/library.h"
#include "query/api_json.h"

namespace mocapdb::cli {

// Parses argv against `options` (and positionals, if any). Returns true to
// go on; false with *exit_code set after printing --help (0) or a usage
// error naming the command (2).
inline bool ParseCommandLine(
    const char* command, int argc, char** argv,
    const boost::program_options::options_description& options,
    const boost::program_options::options_description& visible,
    const boost::program_options::positional_options_description* positional,
    boost::program_options::variables_map* vm, int* exit_code) {
  namespace po = boost::program_options;
  try {
    po::command_line_parser parser(argc, argv);
    parser.options(options);
    if (positional != nullptr) parser.positional(*positional);
    po::store(parser.run(), *vm);
    if (vm->count("help")) {
      std::cout << visible << "\n";
      *exit_code = kExitOk;
      return false;
    }
    po::notify(*vm);
  } catch (const po::error& e) {
    std::fprintf(stderr, "mocapdb %s: %s\n", command, e.what());
    *exit_code = kExitUsage;
    return false;
  }
  return true;
}

// The library file when --db is not given: $MOCAPDB_DB, else ./mocapdb.db.
inline std::string DefaultDbPath() {
  const char* env = std::getenv("MOCAPDB_DB");
  return env != nullptr && *env != '\0' ? env : "mocapdb.db";
}

// Exit code for an error Status: usage for bad arguments, data otherwise.
inline int ExitCodeFor(StatusCode code) {
  return code == StatusCode::kInvalidArgument ? kExitUsage : kExitDataError;
}

// Opens the library or prints why not (and sets *exit_code).
inline std::unique_ptr<Library> OpenOrReport(const char* command,
                                             const std::string& path,
                                             LibraryMode mode, int* exit_code) {
  Result<std::unique_ptr<Library>> lib = Library::Open(path, mode);
  if (!lib.ok()) {
    std::fprintf(stderr, "mocapdb %s: %s\n", command,
                 lib.status().message().c_str());
    *exit_code = ExitCodeFor(lib.status().code());
    return nullptr;
  }
  return std::move(lib).value();
}

// Prints "mocapdb COMMAND: message"; returns the exit code for it.
inline int Fail(const char* command, const Status& s) {
  std::fprintf(stderr, "mocapdb %s: %s\n", command, s.message().c_str());
  return ExitCodeFor(s.code());
}

// Labels as "key=value key=value" (as JSON: LabelsJson, query/api_json.h,
// one shape for the CLI and the API).

inline std::string LabelsText(const std::vector<Label>& labels) {
  std::string s;
  for (const Label& l : labels) {
    if (!s.empty()) s += ' ';
    s += l.key + "=" + l.value;
  }
  return s;
}

}  // namespace mocapdb::cli
