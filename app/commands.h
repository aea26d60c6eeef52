// Subcommands of the mocapdb CLI. Each parses its own flags and returns a
// process exit code (see ExitCode).
#pragma once

namespace mocapdb::cli {

// Documented in README.md and docs/cli.md ("Exit codes").
enum ExitCode : int {
  kExitOk = 0,
  kExitDataError = 1,  // bad or missing input data; the message says which
  kExitUsage = 2,      // bad command line
};

int RunInspect(int argc, char** argv);
int RunTrain(int argc, char** argv);
int RunIngest(int argc, char** argv);
int RunSynth(int argc, char** argv);
int RunStats(int argc, char** argv);
int RunBackup(int argc, char** argv);
int RunSessions(int argc, char** argv);
int RunTakes(int argc, char** argv);
int RunModels(int argc, char** argv);
int RunReindex(int argc, char** argv);
int RunQuery(int argc, char** argv);
int RunEval(int argc, char** argv);
int RunBrowse(int argc, char** argv);
int RunServe(int argc, char** argv);
int RunCopy(int argc, char** argv);
int RunFront(int argc, char** argv);
int RunRetarget(int argc, char** argv);

}  // namespace mocapdb::cli
