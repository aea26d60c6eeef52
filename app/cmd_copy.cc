// mocapdb copy --from A --to B: a library moved between backends.
#include <boost/program_options.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "app/cli_util.h"
#include "app/commands.h"
#include "engine/base/progress.h"
#include "indexer/copy.h"

namespace mocapdb::cli {

namespace po = boost::program_options;

int RunCopy(int argc, char** argv) {
  std::string from, to;
  bool quiet = false, json_out = false;
  po::options_description visible(
      "usage: mocapdb copy --from LIB --to LIB [--quiet] [--json]\n\n"
      "Copies a library to another location, on either backend (an SQLite\n"
      "file or a postgresql://user@host:port/dbname URL): sessions, takes\n"
      "with their raw motion, models and windows, ids included, byte for\n"
      "byte. One transaction per take: after an interruption, run it again\n"
      "and it copies what is missing. The target must be empty or an\n"
      "earlier copy of the source.\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "from", po::value<std::string>(&from)->required(), "the source library")(
      "to", po::value<std::string>(&to)->required(),
      "the target library (created when missing)")(
      "quiet,q", po::bool_switch(&quiet), "no progress bar")(
      "json", po::bool_switch(&json_out), "print the report as JSON");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("copy", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (from == to) {
    return Fail("copy",
                InvalidArgument("--from and --to are the same: " + from));
  }
  std::unique_ptr<Library> source =
      OpenOrReport("copy", from, LibraryMode::kReadOnly, &exit_code);
  if (!source) return exit_code;
  std::unique_ptr<Library> target =
      OpenOrReport("copy", to, LibraryMode::kReadWrite, &exit_code);
  if (!target) return exit_code;
  CopyOptions opt;
  opt.progress = !quiet && !json_out && StderrIsTerminal();
  Result<CopyReport> r = CopyLibrary(*source, target.get(), opt);
  if (!r.ok()) return Fail("copy", r.status());
  if (json_out) {
    nlohmann::json j = {{"from", source->path()},
                        {"to", target->path()},
                        {"sessions", r->sessions},
                        {"models", r->models},
                        {"takes_copied", r->takes_copied},
                        {"takes_present", r->takes_present},
                        {"encodings_copied", r->encodings_copied},
                        {"windows_copied", r->windows_copied},
                        {"bytes", r->bytes},
                        {"seconds", r->seconds}};
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf(
        "copied %lld takes (%lld already there), %lld encodings with %lld "
        "windows, %lld models, %.1f MB in %.1f s: %s -> %s\n",
        static_cast<long long>(r->takes_copied),
        static_cast<long long>(r->takes_present),
        static_cast<long long>(r->encodings_copied),
        static_cast<long long>(r->windows_copied),
        static_cast<long long>(r->models), r->bytes / 1e6, r->seconds,
        source->path().c_str(), target->path().c_str());
  }
  return kExitOk;
}

}  // namespace mocapdb::cli
