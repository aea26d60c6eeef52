// End-to-end ingest throughput into a fresh library, and what the library
// costs on disk per hour of motion.
//
// Per run, on the same files: the single-threaded cost of each per-file
// phase (read, hash, parse, labels, storable BLOB), so the pipeline can be
// judged against its own parts; then a full ingest (open, ingest, close:
// WAL checkpoint included) without a model and, with --model FILE, with
// that model registered and active (encoding at --stride seconds).
//
// Then, without a model, the same motion in three formats: the CMU takes as
// BVH (cmu131/) and as the FBX and GLB files Blender wrote from them
// (interchange/cmu/), each format a folder of its own; FBX and GLB both with
// the readers in a child process (the default) and in-process, which is the
// cost of the isolation.
//
//   build/benchmarks/ingest_bench [--data DIR] [--model FILE.mkf]
//       [--threads N] [--repeats N] [--stride S] [--out FILE.md]
//       [--formats-repeats N] [--no-formats]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/io/isolated_reader.h"
#include "engine/model/keyframe_model.h"
#include "engine/motion/bvh_reader.h"
#include "engine/store/library.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "indexer/train.h"

namespace fs = std::filesystem;
using namespace mocapdb;
using bench::Clock;
using bench::LoadAverage;
using bench::Since;

namespace {

void RemoveLibrary(const std::string& path) {
  for (const char* s : {"", "-wal", "-shm"}) fs::remove(path + s);
}

struct Run {
  double seconds = 0, write_seconds = 0;
  IngestReport report;
  LibraryStats stats;
};

Result<Run> IngestOnce(const std::string& db, const std::string& data,
                       const std::string& model_path, int threads,
                       double stride, bool isolate = true) {
  RemoveLibrary(db);
  if (!model_path.empty()) {
    auto lib = Library::Open(db, LibraryMode::kReadWrite);
    if (!lib.ok()) return lib.status();
    auto id = RegisterModelFile(lib->get(), model_path, "bench", true);
    if (!id.ok()) return id.status();
  }
  Run run;
  const auto t0 = Clock::now();
  {
    auto lib = Library::Open(db, LibraryMode::kReadWrite);
    if (!lib.ok()) return lib.status();
    IngestOptions opt;
    opt.session.name = "bench";
    opt.paths = {data};
    opt.threads = threads;
    opt.stride_s = stride;
    opt.progress = false;
    // "No model" means none: not the shipped one registered on the way.
    opt.use_default_model = false;
    opt.read_options.isolate = isolate;
    auto r = Ingest(lib->get(), opt);
    if (!r.ok()) return r.status();
    run.report = *r;
  }  // closing checkpoints the WAL into the main file
  run.seconds = Since(t0);
  auto lib = Library::Open(db, LibraryMode::kReadOnly);
  if (!lib.ok()) return lib.status();
  auto st = (*lib)->Stats();
  if (!st.ok()) return st.status();
  run.stats = *st;
  return run;
}

// A folder of links to the files of one format: `from` files whose names
// end in `suffix` (and do not contain `except`), each linked `copies` times.
Result<std::string> LinkFolder(const std::string& name, const std::string& from,
                               const std::string& suffix,
                               const std::string& except, int copies) {
  const fs::path dir = fs::temp_directory_path() / ("mocapdb_bench_" + name);
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir, ec);
  if (ec) return IoError(dir.string() + ": " + ec.message());
  int n = 0;
  for (const auto& e : fs::directory_iterator(from, ec)) {
    const std::string f = e.path().filename().string();
    if (f.size() < suffix.size() ||
        f.compare(f.size() - suffix.size(), suffix.size(), suffix) != 0 ||
        (!except.empty() && f.find(except) != std::string::npos))
      continue;
    for (int c = 0; c < copies; ++c) {
      const std::string link = copies == 1 ? f : std::to_string(c) + "_" + f;
      fs::create_symlink(fs::absolute(e.path()), dir / link, ec);
      if (ec) return IoError(link + ": " + ec.message());
    }
    ++n;
  }
  if (n == 0) return NotFound("no *" + suffix + " files in " + from);
  return dir.string();
}

// The 1-minute load average (/proc/loadavg), -1 when unknown: the machine
// is shared, and the figures are only as steady as it was.
struct FormatRow {
  std::string name;
  Run run;
  std::string failed;  // why the format did not read
  Run first;           // the first run (an isolated one starts its children)
  bool isolate = false;
  long long spawned = 0, reused = 0;  // the reader pool over all its runs
  int copies = 1;  // each file read this many times (one take kept)
};

}  // namespace

int main(int argc, char** argv) {
  const double load_start = LoadAverage();
  std::string data = std::string(MOCAPDB_DATA_DIR) + "/bandai1/data";
  std::string model, out;
  int threads = 2, repeats = 3, formats_repeats = 5;
  bool formats = true;
  double stride = kDefaultLibraryStrideS;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&] { return bench::NextArg(argc, argv, &i); };
    if (a == "--data")
      data = next();
    else if (a == "--model")
      model = next();
    else if (a == "--threads")
      threads = static_cast<int>(bench::ToInteger(a, next()));
    else if (a == "--repeats")
      repeats = static_cast<int>(bench::ToInteger(a, next()));
    else if (a == "--stride")
      stride = bench::ToReal(a, next());
    else if (a == "--out")
      out = next();
    else if (a == "--formats-repeats")
      formats_repeats = static_cast<int>(bench::ToInteger(a, next()));
    else if (a == "--no-formats")
      formats = false;
    else {
      std::fprintf(stderr,
                   "usage: ingest_bench [--data DIR] [--model FILE.mkf] "
                   "[--threads N] [--repeats N] [--stride S] [--out FILE.md] "
                   "[--formats-repeats N] [--no-formats]\n");
      return 2;
    }
  }
  auto files = CollectBvhFiles({data});
  if (!files.ok() || files->empty()) {
    std::fprintf(stderr, "no BVH files under %s\n", data.c_str());
    return 1;
  }

  // ---- per-file phases, one thread ---------------------------------------
  double t_read = 0, t_hash = 0, t_parse = 0, t_labels = 0, t_store = 0;
  std::int64_t frames = 0, bytes = 0;
  for (const std::string& f : *files) {
    auto t0 = Clock::now();
    auto text = ReadFileToString(f);
    t_read += Since(t0);
    if (!text.ok()) continue;
    bytes += static_cast<std::int64_t>(text->size());
    t0 = Clock::now();
    const std::string h = ContentHash(*text);
    t_hash += Since(t0);
    t0 = Clock::now();
    auto m = ParseBvh(*text, f);
    t_parse += Since(t0);
    if (!m.ok()) continue;
    frames += m->num_frames;
    std::vector<std::string> warnings;
    t0 = Clock::now();
    auto labels = SidecarLabels(f, &warnings);
    t_labels += Since(t0);
    t0 = Clock::now();
    StorableMotion s = MakeStorable(*m);
    t_store += Since(t0);
  }
  const double t_phases = t_read + t_hash + t_parse + t_labels + t_store;

  const std::string db =
      (fs::temp_directory_path() / "mocapdb_ingest_bench.db").string();
  auto best_of = [&](const std::string& model_path) -> Result<Run> {
    std::optional<Run> best;
    for (int r = 0; r < repeats; ++r) {
      auto run = IngestOnce(db, data, model_path, threads, stride);
      if (!run.ok()) return run.status();
      if (!best || run->seconds < best->seconds) best = *run;
    }
    return *best;
  };
  auto plain = best_of("");
  if (!plain.ok()) {
    std::fprintf(stderr, "%s\n", plain.status().message().c_str());
    return 1;
  }
  std::optional<Run> encoded;
  if (!model.empty()) {
    SetModelThreads(1);
    auto e = best_of(model);
    if (!e.ok()) {
      std::fprintf(stderr, "%s\n", e.status().message().c_str());
      return 1;
    }
    encoded = *e;
  }
  // ---- the same motion as BVH, FBX and GLB, no model ---------------------
  std::vector<FormatRow> format_rows;
  if (formats) {
    const std::string shared = MOCAPDB_DATA_DIR;
    struct Source {
      const char *name, *from, *suffix, *except;
      bool isolate;
      int copies;
    };
    // Pairs after BVH: isolated, then in-process. The x10 rows are a batch
    // of 30 files (each linked ten times), which a pool amortises.
    const Source sources[] = {
        {"BVH (cmu131/*.bvh)", "/cmu131", ".bvh", "", true, 1},
        {"FBX binary (cmu/*.fbx), isolated", "/interchange/cmu", ".fbx",
         "_ascii", true, 1},
        {"FBX binary, in-process", "/interchange/cmu", ".fbx", "_ascii", false,
         1},
        {"GLB (cmu/*.glb), isolated", "/interchange/cmu", ".glb", "", true, 1},
        {"GLB, in-process", "/interchange/cmu", ".glb", "", false, 1},
        {"FBX binary x10 (30 files), isolated", "/interchange/cmu", ".fbx",
         "_ascii", true, 10},
        {"FBX binary x10, in-process", "/interchange/cmu", ".fbx", "_ascii",
         false, 10},
    };
    int k = 0;
    for (const Source& src : sources) {
      auto dir = LinkFolder("fmt" + std::to_string(k++), shared + src.from,
                            src.suffix, src.except, src.copies);
      if (!dir.ok()) {
        std::fprintf(stderr, "%s\n", dir.status().message().c_str());
        return 1;
      }
      std::optional<Run> best, first;
      std::string failed_reason;
      // Every isolated row starts with no child, as `mocapdb ingest` does.
      StopIdleReaders();
      const IsolationStats before = GetIsolationStats();
      for (int r = 0; r < formats_repeats; ++r) {
        auto run = IngestOnce(db, *dir, "", threads, stride, src.isolate);
        if (!run.ok()) {
          std::fprintf(stderr, "%s\n", run.status().message().c_str());
          return 1;
        }
        if (run->report.failed > 0 || run->report.ingested == 0) {
          // A format that does not read is a row saying why, not a figure.
          best.reset();
          failed_reason = run->report.failures.empty()
                              ? "nothing ingested"
                              : run->report.failures[0].message;
          break;
        }
        if (!first) first = *run;
        if (!best || run->seconds < best->seconds) best = *run;
      }
      const IsolationStats after = GetIsolationStats();
      format_rows.push_back({src.name, best.value_or(Run{}), failed_reason,
                             first.value_or(Run{}), src.isolate,
                             after.spawned - before.spawned,
                             after.reused - before.reused, src.copies});
    }
  }
  RemoveLibrary(db);

  const double hours = plain->stats.hours;
  char buf[8192];
  std::string md = "# Ingest throughput\n\n";
  md += "Command: `build/benchmarks/ingest_bench --data " + data +
        (model.empty() ? "" : " --model " + model) + " --threads " +
        std::to_string(threads) + " --repeats " + std::to_string(repeats) +
        (formats ? " --formats-repeats " + std::to_string(formats_repeats)
                 : std::string(" --no-formats")) +
        (out.empty() ? "" : " --out " + out) + "`\n\n";
  std::snprintf(buf, sizeof buf,
                "Machine: %u hardware threads, load average %.1f at the "
                "start and %.1f at the end (the figures are as noisy as "
                "the machine was).\n\n",
                std::thread::hardware_concurrency(), load_start, LoadAverage());
  md += buf;
  std::snprintf(buf, sizeof buf,
                "Data: %zu files, %lld frames (%.3f h of motion), %.1f MB of "
                "BVH. Best of %d runs; a run opens a fresh library, ingests "
                "with %d threads and closes it (WAL checkpoint included).\n\n",
                files->size(), static_cast<long long>(frames), hours,
                bytes / 1e6, repeats, threads);
  md += buf;
  if (!model.empty()) {
    md += "Model: `" + model +
          "` (models/default.mkf is the shipped model, made by "
          "scripts/train-default-model.sh: transformer-VQ, learned "
          "spacing, windows of 0.5 to 4 s at 30 fps), encoding every take "
          "at every window length that fits it, at the given stride.\n\n";
  }
  md += "## Per-file phases, one thread (the pipeline's parts)\n\n";
  md += "| phase | seconds | frames/s | share |\n|---|---|---|---|\n";
  auto phase = [&](const char* name, double t) {
    std::snprintf(buf, sizeof buf, "| %s | %.3f | %.0f | %.0f%% |\n", name, t,
                  frames / std::max(t, 1e-12), 100 * t / t_phases);
    md += buf;
  };
  phase("read file", t_read);
  phase("content hash (XXH3-128)", t_hash);
  phase("parse BVH", t_parse);
  phase("sidecar labels", t_labels);
  phase("motion BLOB + skeleton text", t_store);
  phase("all phases", t_phases);
  md += "\n## End to end\n\n";
  md +=
      "| run | seconds | frames/s | MB/s | of which writer in "
      "transactions | windows | vs. phases on one thread |\n"
      "|---|---|---|---|---|---|---|\n";
  auto row = [&](const char* name, const Run& r) {
    std::snprintf(buf, sizeof buf,
                  "| %s | %.3f | %.0f | %.1f | %.3f s | %lld | %.2fx |\n", name,
                  r.seconds, frames / r.seconds, bytes / 1e6 / r.seconds,
                  r.report.write_seconds,
                  static_cast<long long>(r.report.windows),
                  t_phases / r.seconds);
    md += buf;
  };
  row("ingest, no model", *plain);
  if (encoded) {
    char name[64];
    std::snprintf(name, sizeof name, "ingest + encode (stride %.2f s)", stride);
    row(name, *encoded);
  }
  if (!format_rows.empty()) {
    md += "\n## The same motion as BVH, FBX and GLB (no model)\n\n";
    std::snprintf(
        buf, sizeof buf,
        "The three CMU takes of `cmu131/` and the FBX and GLB files Blender "
        "3.4.1 wrote from them (`interchange/cmu/`), one folder per format. "
        "Best of %d runs of open, ingest with %d threads, close (*seconds*: "
        "all of it, a fresh library's creation and WAL checkpoint included; "
        "*ingest alone*: Ingest's own time). *Isolated*: "
        "FBX and glTF are parsed in a child process under a time and memory "
        "limit (the default), by a pool of persistent reader children (one "
        "a thread) that the runs of a row share; *in-process*: "
        "`MotionReadOptions::isolate = false`. *First run*: the first of the "
        "runs; an isolated row's first run starts its children, as every "
        "`mocapdb ingest` does. *x10*: each FBX file linked ten times, a "
        "batch of 30 files, all read, 3 takes kept (the others are "
        "duplicates); *frames* are the frames read. The ratio is against BVH "
        "in the same run.\n\n",
        formats_repeats, threads);
    md += buf;
    md +=
        "| files | takes | frames | seconds | frames/s | vs. BVH | ingest "
        "alone, s | its frames/s | first run: ingest alone, s | its "
        "frames/s |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n";
    const Run& bvh = format_rows.front().run;
    const double bvh_rate = bvh.report.frames / bvh.seconds;
    for (const FormatRow& f : format_rows) {
      if (!f.failed.empty()) {
        md +=
            "| " + f.name + " | not read: " + f.failed + " | | | | | | | | |\n";
        continue;
      }
      // Frames read: a copy is parsed in full before it is found to be a
      // duplicate of a take already written.
      const double read = static_cast<double>(f.run.report.frames) * f.copies;
      const double rate = read / f.run.seconds;
      std::snprintf(
          buf, sizeof buf,
          "| %s | %d | %.0f | %.3f | %.0f | %.2f | %.3f | %.0f | %.3f | %.0f "
          "|\n",
          f.name.c_str(), f.run.report.ingested, read, f.run.seconds, rate,
          rate / bvh_rate, f.run.report.seconds, read / f.run.report.seconds,
          f.first.report.seconds, read / f.first.report.seconds);
      md += buf;
    }
    // Isolation's cost: the isolated run's extra seconds per file.
    for (std::size_t i = 1; i + 1 < format_rows.size(); i += 2) {
      if (!format_rows[i].failed.empty() || !format_rows[i + 1].failed.empty())
        continue;
      const Run& iso = format_rows[i].run;
      const Run& in = format_rows[i + 1].run;
      std::snprintf(
          buf, sizeof buf,
          "\n%s: isolation costs %.1f ms per file (%.2fx the in-process "
          "time); in the first run %.1f ms per file, against the best "
          "in-process run. %lld children started over %d runs of %d files; "
          "%lld reads by a child that had read before.\n",
          format_rows[i].name.c_str(),
          1e3 * (iso.seconds - in.seconds) / std::max(1, iso.report.files),
          iso.seconds / in.seconds,
          1e3 * (format_rows[i].first.seconds - in.seconds) /
              std::max(1, iso.report.files),
          format_rows[i].spawned, formats_repeats, iso.report.files,
          format_rows[i].reused);
      md += buf;
    }
    md += "\n";
  }
  md += "\n## Bytes per hour of motion\n\n";
  md += "| what | bytes | MB per hour | vs. source BVH |\n|---|---|---|---|\n";
  auto size_row = [&](const char* name, double b) {
    std::snprintf(buf, sizeof buf, "| %s | %.0f | %.1f | %.2f |\n", name, b,
                  b / 1e6 / hours, b / bytes);
    md += buf;
  };
  size_row("source BVH", static_cast<double>(bytes));
  size_row("raw motion BLOBs", static_cast<double>(plain->stats.motion_bytes));
  size_row("library file, no model",
           static_cast<double>(plain->stats.db_bytes));
  if (encoded) {
    const auto& pm = encoded->stats.per_model;
    if (!pm.empty()) {
      size_row("encodings (times, codes, latents)",
               static_cast<double>(pm[0].encoding_bytes));
    }
    size_row("library file with encodings",
             static_cast<double>(encoded->stats.db_bytes));
  }
  std::fputs(md.c_str(), stdout);
  if (!out.empty()) {
    std::ofstream f(out);
    f << md;
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", out.c_str());
      return 1;
    }
  }
  return 0;
}
