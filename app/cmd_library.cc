// Library commands: ingest, synth, stats, backup, sessions, takes, models,
// reindex.
#include <boost/program_options.hpp>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "engine/base/progress.h"
#include "engine/store/library.h"
#include "indexer/default_model.h"
#include "indexer/encode.h"
#include "indexer/ingest.h"
#include "indexer/library_check.h"
#include "indexer/synth.h"

namespace po = boost::program_options;
using nlohmann::json;

namespace mocapdb::cli {
namespace {

std::string HumanBytes(double b) {
  const char* units[] = {"B", "KB", "MB", "GB", "TB"};
  int u = 0;
  while (b >= 1024 && u < 4) b /= 1024, ++u;
  char buf[32];
  std::snprintf(buf, sizeof buf, u == 0 ? "%.0f %s" : "%.1f %s", b, units[u]);
  return buf;
}

}  // namespace

int RunIngest(int argc, char** argv) {
  IngestOptions opt;
  std::string db = DefaultDbPath(), on_change = "replace", skeleton_map;
  bool quiet = false, json_out = false, no_encode = false;
  po::options_description visible(
      "usage: mocapdb ingest [--db LIB] --session NAME [options] PATH...\n\n"
      "Adds motion files to the library: files, folders (recursive: .bvh,\n"
      ".fbx, .glb, .gltf in any case) and glob patterns. A BVH is one take\n"
      "named by its stem; each animation of an FBX or glTF file is a take\n"
      "named FILE#CLIP (clips under 0.5 s or of one key are skipped with a\n"
      "note). Other files in the folders are counted and named, never read.\n"
      "Takes already in the library (same bytes, any path) are reported and\n"
      "skipped, so re-runs are idempotent; a changed file replaces its\n"
      "takes, and its clips that are gone are removed. Each take is one\n"
      "transaction: a crash or kill leaves whole takes only. With an active\n"
      "model the new takes are also encoded.\n\n"
      "Exit codes: 0 all files went in (or were already there), 1 some\n"
      "failed (the good ones are still ingested) or no motion file was\n"
      "found, 2 bad usage.\n\n"
      "options");
  visible.add_options()("help,h", "show this help")(
      "db", po::value<std::string>(&db),
      "library file (default $MOCAPDB_DB or ./mocapdb.db; created if absent)")(
      "session", po::value<std::string>(&opt.session.name),
      "capture session the takes belong to (created if new)")(
      "subject", po::value<std::string>(&opt.session.subject),
      "performer of the session")(
      "date", po::value<std::string>(&opt.session.capture_date),
      "capture date, e.g. 2026-12-12")(
      "notes", po::value<std::string>(&opt.session.notes), "free text")(
      "label-from-name", po::value<std::string>(&opt.label_from_name),
      "labels from file names: [KEY,...=]REGEX; capture groups become "
      "labels, e.g. 'content,style=^dataset-1_([^_]+)_([^_]+)'")(
      "on-change", po::value<std::string>(&on_change),
      "a known path whose bytes changed: replace (default) | skip | "
      "keep-both")("threads", po::value<int>(&opt.threads)->default_value(2),
                   "parser/encoder threads (one writer)")(
      "stride", po::value<double>(&opt.stride_s)->default_value(opt.stride_s),
      "window stride in seconds when encoding")(
      "no-encode", po::bool_switch(&no_encode),
      "store only; encode later with 'mocapdb reindex'")(
      "skeleton-map", po::value<std::string>(&skeleton_map),
      "JSON part -> joint map, for skeletons the automatic mapping gets "
      "wrong or cannot map")("quiet,q", po::bool_switch(&quiet),
                             "no progress bar")(
      "json", po::bool_switch(&json_out), "print the summary as JSON");
  po::options_description all;
  all.add(visible).add_options()(
      "path", po::value<std::vector<std::string>>(&opt.paths));
  po::positional_options_description positional;
  positional.add("path", -1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("ingest", argc, argv, all, visible, &positional, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (opt.session.name.empty() || opt.paths.empty()) {
    std::fprintf(stderr,
                 "mocapdb ingest: give --session NAME and at least one file "
                 "or folder (see --help)\n");
    return kExitUsage;
  }
  Result<OnChange> oc = ParseOnChange(on_change);
  if (!oc.ok()) return Fail("ingest", oc.status());
  opt.on_change = *oc;
  if (opt.threads < 1 || opt.threads > 256) {
    std::fprintf(stderr, "mocapdb ingest: --threads must be 1..256\n");
    return kExitUsage;
  }
  if (!(opt.stride_s > 0)) {
    std::fprintf(stderr, "mocapdb ingest: --stride must be > 0 seconds\n");
    return kExitUsage;
  }
  opt.encode = !no_encode;
  opt.progress = !quiet;
  if (!skeleton_map.empty()) {
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(skeleton_map);
    if (!o.ok()) return Fail("ingest", o.status());
    opt.map_options.override_map = std::move(*o);
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("ingest", db, LibraryMode::kReadWrite, &exit_code);
  if (!lib) return exit_code;
  Result<IngestReport> r = Ingest(lib.get(), opt);
  if (!r.ok()) return Fail("ingest", r.status());
  const IngestReport& rep = *r;
  if (json_out) {
    auto items = [](const std::vector<IngestReport::Item>& v) {
      json a = json::array();
      for (const auto& i : v)
        a.push_back({{"path", i.path}, {"message", i.message}});
      return a;
    };
    json j = {{"db", lib->path()},  // a URL's password redacted
              {"session", opt.session.name},
              {"files", rep.files},
              {"ingested", rep.ingested},
              {"replaced", rep.replaced},
              {"duplicates", rep.duplicates},
              {"changed_kept", rep.changed_kept},
              {"failed", rep.failed},
              {"removed", rep.removed},
              {"skipped_clips", rep.skipped_clips},
              {"other_files", rep.other_files.size()},
              {"other_file_paths", rep.other_files},
              {"frames", rep.frames},
              {"bytes", rep.bytes},
              {"seconds", rep.seconds},
              {"write_seconds", rep.write_seconds},
              {"frames_per_s", rep.frames / std::max(rep.seconds, 1e-9)},
              {"model", rep.model_id ? json(*rep.model_id) : json(nullptr)},
              {"encoded", rep.encoded},
              {"windows", rep.windows},
              {"too_short", rep.too_short},
              {"other_skeleton", rep.other_skeleton},
              {"failures", items(rep.failures)},
              {"duplicates_of", items(rep.duplicates_of)},
              {"notes", items(rep.notes)},
              {"index_notes", rep.index_notes},
              {"index_seconds", rep.index_seconds}};
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    for (const auto& i : rep.failures)
      std::fprintf(stderr, "failed: %s\n", i.message.c_str());
    for (const auto& i : rep.notes)
      std::fprintf(stderr, "note: %s: %s\n", i.path.c_str(), i.message.c_str());
    if (!quiet) {
      for (const std::string& n : rep.index_notes)
        std::fprintf(stderr, "search index: %s\n", n.c_str());
      constexpr std::size_t kShown = 5;
      for (std::size_t k = 0; k < rep.duplicates_of.size() && k < kShown; ++k) {
        std::fprintf(stderr, "already present: %s (%s)\n",
                     rep.duplicates_of[k].path.c_str(),
                     rep.duplicates_of[k].message.c_str());
      }
      if (rep.duplicates_of.size() > kShown) {
        std::fprintf(stderr,
                     "already present: ... and %zu more (--json lists "
                     "them all)\n",
                     rep.duplicates_of.size() - kShown);
      }
    }
    std::printf(
        "%s: session '%s': %d ingested (%d replaced), %d already "
        "present, %d changed and kept, %d failed, of %d motion files; %lld "
        "frames, %s in %.2f s (%.0f frames/s)\n",
        lib->path().c_str(), opt.session.name.c_str(), rep.ingested,
        rep.replaced, rep.duplicates, rep.changed_kept, rep.failed, rep.files,
        static_cast<long long>(rep.frames), HumanBytes(rep.bytes).c_str(),
        rep.seconds, rep.frames / std::max(rep.seconds, 1e-9));
    if (rep.removed > 0 || rep.skipped_clips > 0) {
      std::printf(
          "%d clips removed (gone from their changed files), %d clips "
          "skipped (the notes say why)\n",
          rep.removed, rep.skipped_clips);
    }
    if (!rep.other_files.empty()) {
      // Named, so nothing is dropped silently; --json lists them all.
      constexpr std::size_t kNamed = 5;
      std::string names;
      for (std::size_t k = 0; k < rep.other_files.size() && k < kNamed; ++k)
        names += (k ? ", " : "") + rep.other_files[k];
      if (rep.other_files.size() > kNamed)
        names += ", ... (--json lists them all)";
      std::printf(
          "%zu other files are not motion files (.bvh .fbx .glb "
          ".gltf) and were not read: %s\n",
          rep.other_files.size(), names.c_str());
    }
    if (rep.model_id) {
      std::printf(
          "encoded %d takes with model %lld: %lld windows (%d shorter than "
          "the shortest window, %d not encodable: their skeleton does not "
          "map onto the canonical body)\n",
          rep.encoded, static_cast<long long>(*rep.model_id),
          static_cast<long long>(rep.windows), rep.too_short,
          rep.other_skeleton);
    } else if (rep.ingested > 0 && !no_encode) {
      std::printf(
          "no active model: takes are stored but not encoded; train one with "
          "'mocapdb train --db %s --activate'\n",
          lib->path().c_str());
    }
  }
  if (rep.files == 0 && rep.failed == 0) {
    // Nothing ingestible is not success: a script that points ingest at the
    // wrong folder must notice.
    std::fprintf(
        stderr,
        "mocapdb ingest: no motion files (.bvh .fbx .glb .gltf) in "
        "the given paths%s\n",
        rep.other_files.empty()
            ? ""
            : (" (" + std::to_string(rep.other_files.size()) + " other files)")
                  .c_str());
    return kExitDataError;
  }
  return rep.failed > 0 ? kExitDataError : kExitOk;
}

int RunSynth(int argc, char** argv) {
  SynthOptions opt;
  std::string out;
  bool json_out = false;
  po::options_description visible(
      "usage: mocapdb synth OUT_DIR [--takes N] [--seed S] [--skeleton "
      "NAME]\n\n"
      "Writes procedurally animated BVH takes (walk, run, jump, wave, turn;\n"
      "styles normal, happy, tired, proud) on a 22-joint humanoid (Y-up, cm,\n"
      "30 fps), each with a JSON sidecar of its labels, for demos and "
      "tests.\n"
      "--skeleton writes the same motion on another convention's hierarchy,\n"
      "names, rest pose, axes, channels and units (--skeleton list).\n\n"
      "options");
  visible.add_options()("help,h", "show this help")(
      "takes", po::value<int>(&opt.takes)->default_value(opt.takes),
      "number of takes")("seed",
                         po::value<std::uint64_t>(&opt.seed)->default_value(1),
                         "random seed (same seed, same files)")(
      "min-seconds", po::value<double>(&opt.min_seconds)->default_value(4),
      "shortest take")("max-seconds",
                       po::value<double>(&opt.max_seconds)->default_value(10),
                       "longest take")(
      "skeleton",
      po::value<std::string>(&opt.skeleton)->default_value("default"),
      "skeleton convention, or 'list' to print them")(
      "json", po::bool_switch(&json_out), "print the files written as JSON");
  po::options_description all;
  all.add(visible).add_options()("out", po::value<std::string>(&out));
  po::positional_options_description positional;
  positional.add("out", 1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("synth", argc, argv, all, visible, &positional, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (opt.skeleton == "list") {
    if (json_out) {
      json list = json::array();
      for (const SynthSkeletonInfo& s : SynthSkeletons()) {
        list.push_back({{"name", s.name}, {"description", s.description}});
      }
      std::printf("%s\n", list.dump(2).c_str());
    } else {
      for (const SynthSkeletonInfo& s : SynthSkeletons()) {
        std::printf("%-10s %s\n", s.name.c_str(), s.description.c_str());
      }
    }
    return kExitOk;
  }
  if (out.empty()) {
    std::fprintf(stderr, "mocapdb synth: give OUT_DIR (see --help)\n");
    return kExitUsage;
  }
  Result<SynthReport> r = WriteSynthTakes(out, opt);
  if (!r.ok()) return Fail("synth", r.status());
  if (json_out) {
    std::printf("%s\n", json({{"dir", out},
                              {"takes", r->files.size()},
                              {"frames", r->frames},
                              {"files", r->files}})
                            .dump(2)
                            .c_str());
  } else {
    std::printf("wrote %zu takes (%lld frames at %.0f fps) to %s\n",
                r->files.size(), static_cast<long long>(r->frames), opt.fps,
                out.c_str());
  }
  return kExitOk;
}

namespace {

// Shared option set of the read-only listing commands.
struct ListingArgs {
  std::string db = DefaultDbPath();
  bool json = false;
};

void AddListingOptions(po::options_description* d, ListingArgs* a) {
  d->add_options()("help,h", "show this help")(
      "db", po::value<std::string>(&a->db),
      "library file (default $MOCAPDB_DB or ./mocapdb.db)")(
      "json", po::bool_switch(&a->json), "print JSON");
}

}  // namespace

int RunStats(int argc, char** argv) {
  ListingArgs a;
  bool check = false;
  po::options_description visible(
      "usage: mocapdb stats [--db LIB] [--json] [--check]\n\n"
      "Counts: sessions, takes, frames, hours of motion, skeletons, models,\n"
      "the library's bytes on disk, and windows per model. --check also\n"
      "runs SQLite's integrity check and verifies every take's stored\n"
      "motion against its hash and every model file's checksum, naming\n"
      "what is wrong (exit 1 if anything is).\n\noptions");
  AddListingOptions(&visible, &a);
  visible.add_options()("check", po::bool_switch(&check),
                        "also verify the file and mocapdb's invariants "
                        "(exit 1 if anything is wrong)");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("stats", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("stats", a.db, LibraryMode::kReadOnly, &exit_code);
  if (!lib) return exit_code;
  Result<LibraryStats> st = lib->Stats();
  if (!st.ok()) return Fail("stats", st.status());
  std::vector<std::string> problems;
  if (check) {
    Result<std::vector<std::string>> c = CheckLibrary(*lib);
    if (!c.ok()) return Fail("stats", c.status());
    problems = *c;
  }
  if (a.json) {
    json windows = json::object();
    json models = json::array();
    for (const auto& m : st->per_model) {
      windows[std::to_string(m.model_id)] = m.windows;
      models.push_back({{"id", m.model_id},
                        {"name", m.name},
                        {"windows", m.windows},
                        {"encoded_takes", m.encoded_takes},
                        {"encoding_bytes", m.encoding_bytes}});
    }
    json j = {{"db", lib->path()},  // a URL's password redacted
              {"schema_version", lib->schema_version()},
              {"sessions", st->sessions},
              {"takes", st->takes},
              {"frames", st->frames},
              {"hours", st->hours},
              {"skeletons", st->skeletons},
              {"models", st->models},
              {"active_model",
               st->active_model ? json(*st->active_model) : json(nullptr)},
              {"db_bytes", st->db_bytes},
              {"motion_bytes", st->motion_bytes},
              {"source_bytes", st->source_bytes},
              {"windows", windows},
              {"per_model", models}};
    if (check) j["problems"] = problems;
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf("library     %s (schema %d, %s on disk)\n", lib->path().c_str(),
                lib->schema_version(), HumanBytes(st->db_bytes).c_str());
    std::printf("sessions    %lld\n", static_cast<long long>(st->sessions));
    std::printf(
        "takes       %lld (%lld frames, %.2f h of motion; source BVH "
        "%s, stored motion %s)\n",
        static_cast<long long>(st->takes), static_cast<long long>(st->frames),
        st->hours, HumanBytes(st->source_bytes).c_str(),
        HumanBytes(st->motion_bytes).c_str());
    std::printf("skeletons   %lld\n", static_cast<long long>(st->skeletons));
    std::printf("models      %lld", static_cast<long long>(st->models));
    if (st->active_model) {
      std::printf(" (active: %lld)", static_cast<long long>(*st->active_model));
    }
    std::printf("\n");
    for (const auto& m : st->per_model) {
      std::printf("  model %lld %-20s %lld windows over %lld takes (%s)\n",
                  static_cast<long long>(m.model_id), m.name.c_str(),
                  static_cast<long long>(m.windows),
                  static_cast<long long>(m.encoded_takes),
                  HumanBytes(m.encoding_bytes).c_str());
    }
    if (check) {
      if (problems.empty()) std::printf("check       ok\n");
      for (const std::string& p : problems)
        std::printf("problem     %s\n", p.c_str());
    }
  }
  return problems.empty() ? kExitOk : kExitDataError;
}

int RunBackup(int argc, char** argv) {
  ListingArgs a;
  std::string out;
  po::options_description visible(
      "usage: mocapdb backup [--db LIB] [--json] OUT\n\n"
      "Writes a consistent copy of the library to OUT (a new file) with\n"
      "SQLite's online backup: one snapshot, so it holds whole takes only,\n"
      "while ingest and serve go on. The copy is checked (quick_check) and\n"
      "only then named OUT; verify it fully with 'mocapdb stats --check'.\n\n"
      "options");
  AddListingOptions(&visible, &a);
  po::options_description all;
  all.add(visible).add_options()("out", po::value<std::string>(&out));
  po::positional_options_description pos;
  pos.add("out", 1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("backup", argc, argv, all, visible, &pos, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (out.empty()) {
    std::fprintf(stderr, "mocapdb backup: give the copy's path (see --help)\n");
    return kExitUsage;
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("backup", a.db, LibraryMode::kReadOnly, &exit_code);
  if (!lib) return exit_code;
  Result<Library::BackupReport> r = lib->Backup(out);
  if (!r.ok()) {
    std::fprintf(stderr, "mocapdb backup: %s\n", r.status().message().c_str());
    return kExitDataError;
  }
  if (a.json) {
    std::printf("%s\n", json({{"db", lib->path()},
                              {"out", out},
                              {"takes", r->takes},
                              {"models", r->models},
                              {"bytes", r->bytes},
                              {"seconds", r->seconds}})
                            .dump(2)
                            .c_str());
  } else {
    std::printf("backed up %s to %s: %lld takes, %lld models, %s in %.1f s\n",
                a.db.c_str(), out.c_str(), static_cast<long long>(r->takes),
                static_cast<long long>(r->models),
                HumanBytes(static_cast<double>(r->bytes)).c_str(), r->seconds);
  }
  return kExitOk;
}

int RunSessions(int argc, char** argv) {
  ListingArgs a;
  po::options_description visible(
      "usage: mocapdb sessions [--db LIB] [--json]\n\n"
      "Lists the capture sessions with their take counts and hours.\n\n"
      "options");
  AddListingOptions(&visible, &a);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("sessions", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("sessions", a.db, LibraryMode::kReadOnly, &exit_code);
  if (!lib) return exit_code;
  Result<std::vector<SessionInfo>> s = lib->ListSessions();
  if (!s.ok()) return Fail("sessions", s.status());
  if (a.json) {
    json arr = json::array();
    for (const SessionInfo& i : *s) {
      arr.push_back({{"id", i.id},
                     {"name", i.name},
                     {"subject", i.subject},
                     {"date", i.capture_date},
                     {"notes", i.notes},
                     {"created_at", i.created_at},
                     {"takes", i.takes},
                     {"frames", i.frames},
                     {"hours", i.seconds / 3600}});
    }
    std::printf("%s\n", arr.dump(2).c_str());
    return kExitOk;
  }
  std::printf("%-24s %6s %9s %8s  %-12s %-10s %s\n", "session", "takes",
              "frames", "minutes", "subject", "date", "notes");
  for (const SessionInfo& i : *s) {
    std::printf("%-24s %6lld %9lld %8.2f  %-12s %-10s %s\n", i.name.c_str(),
                static_cast<long long>(i.takes),
                static_cast<long long>(i.frames), i.seconds / 60,
                i.subject.c_str(), i.capture_date.c_str(), i.notes.c_str());
  }
  return kExitOk;
}

int RunTakes(int argc, char** argv) {
  ListingArgs a;
  TakeFilter f;
  po::options_description visible(
      "usage: mocapdb takes [--db LIB] [--session S] [--label L] [--json]\n\n"
      "Lists takes: session, name (FILE#CLIP for a clip of an FBX or glTF\n"
      "file), source format, duration, fps, frames, labels and the models\n"
      "that have encoded them (--json adds the clip, the reader's detail\n"
      "and the rate it was sampled at). --label matches a label value\n"
      "('walk') or key and value ('content=walk').\n\noptions");
  AddListingOptions(&visible, &a);
  visible.add_options()("session", po::value<std::string>(&f.session),
                        "only this session")(
      "label", po::value<std::string>(&f.label), "only takes with this label");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("takes", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("takes", a.db, LibraryMode::kReadOnly, &exit_code);
  if (!lib) return exit_code;
  Result<std::vector<TakeInfo>> t = lib->ListTakes(f);
  if (!t.ok()) return Fail("takes", t.status());
  if (a.json) {
    json arr = json::array();
    for (const TakeInfo& i : *t) {
      arr.push_back({{"id", i.id},
                     {"session", i.session},
                     {"name", i.name},
                     {"source_path", i.source_path},
                     {"content_hash", i.content_hash},
                     {"source_format", i.source_format},
                     {"source_detail", i.source_detail},
                     {"clip", i.clip_name},
                     {"source_hash", i.source_hash},
                     {"sampled_fps", i.sampled_fps},
                     {"source_bytes", i.source_bytes},
                     {"fps", i.fps},
                     {"frames", i.num_frames},
                     {"duration_s", i.duration_s()},
                     {"labels", LabelsJson(i.labels)},
                     {"encoded_by", i.encoded_by},
                     {"convention", i.convention},
                     {"mapping_confidence", i.mapping_confidence},
                     {"encodable", i.encodable},
                     {"mapping_problem", i.mapping_problem},
                     {"ingested_at", i.ingested_at}});
    }
    std::printf("%s\n", arr.dump(2).c_str());
    return kExitOk;
  }
  std::printf("%6s  %-20s %-36s %-4s %8s %5s %7s  %-8s %-16s %s\n", "id",
              "session", "take", "from", "seconds", "fps", "frames", "encoded",
              "skeleton", "labels");
  for (const TakeInfo& i : *t) {
    std::string enc;
    for (std::int64_t m : i.encoded_by) {
      if (!enc.empty()) enc += ',';
      enc += std::to_string(m);
    }
    // The skeleton: its convention and mapping confidence, "unmapped" for
    // takes from before mappings were stored, "NOT ENCODABLE" otherwise.
    char skeleton[64];
    if (!i.mapped) {
      std::snprintf(skeleton, sizeof skeleton, "unmapped");
    } else if (!i.encodable) {
      std::snprintf(skeleton, sizeof skeleton, "NOT ENCODABLE");
    } else {
      std::snprintf(skeleton, sizeof skeleton, "%s %.2f", i.convention.c_str(),
                    i.mapping_confidence);
    }
    // fps is the rate the take was sampled at when read (sampled_fps).
    std::printf("%6lld  %-20s %-36s %-4s %8.2f %5.0f %7d  %-8s %-16s %s\n",
                static_cast<long long>(i.id), i.session.c_str(), i.name.c_str(),
                i.source_format.c_str(), i.duration_s(), i.fps, i.num_frames,
                enc.empty() ? "-" : enc.c_str(), skeleton,
                LabelsText(i.labels).c_str());
  }
  for (const TakeInfo& i : *t) {
    if (i.mapped && !i.encodable) {
      std::printf("not encodable: %s/%s: %s\n", i.session.c_str(),
                  i.name.c_str(), i.mapping_problem.c_str());
    }
  }
  return kExitOk;
}

int RunModels(int argc, char** argv) {
  ListingArgs a;
  std::int64_t activate = 0;
  std::string add, name;
  bool add_shipped = false;
  po::options_description visible(
      "usage: mocapdb models [--db LIB] [--json] [--activate ID]\n"
      "       mocapdb models [--db LIB] --add MODEL.mkf [--name N] "
      "[--activate]\n"
      "       mocapdb models [--db LIB] --add-shipped [--activate]\n\n"
      "Lists the models registered in the library (id, variant, spacing,\n"
      "window, key-frames, windows encoded). --activate ID makes that model\n"
      "the one ingest encodes with and queries search. --add registers a\n"
      "model file made by 'mocapdb train', --add-shipped this build's\n"
      "shipped model (after an upgrade that refuses the library's models);\n"
      "--activate with no ID activates the added one.\n\noptions");
  AddListingOptions(&visible, &a);
  visible.add_options()("activate",
                        po::value<std::int64_t>(&activate)->implicit_value(0),
                        "make model ID (or the added one) the active one")(
      "add", po::value<std::string>(&add), "register this model file")(
      "add-shipped", po::bool_switch(&add_shipped),
      "register the shipped default model")(
      "name", po::value<std::string>(&name),
      "name of the added model (default: its file stem)");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("models", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (add_shipped && !add.empty()) {
    std::fprintf(stderr,
                 "mocapdb models: --add and --add-shipped are exclusive\n");
    return kExitUsage;
  }
  const bool writes = vm.count("activate") || !add.empty() || add_shipped;
  std::unique_ptr<Library> lib = OpenOrReport(
      "models", a.db, writes ? LibraryMode::kReadWrite : LibraryMode::kReadOnly,
      &exit_code);
  if (!lib) return exit_code;
  if (!add.empty()) {
    if (name.empty()) name = std::filesystem::path(add).stem().string();
    Result<std::int64_t> id =
        RegisterModelFile(lib.get(), add, name, /*activate=*/false);
    if (!id.ok()) return Fail("models", id.status());
    if (!a.json) {
      std::printf("registered %s as model %lld '%s'\n", add.c_str(),
                  static_cast<long long>(*id), name.c_str());
    }
    if (vm.count("activate") && activate == 0) activate = *id;
  } else if (add_shipped) {
    bool existed = false;
    Result<std::int64_t> id = RegisterDefaultModel(lib.get(), &existed);
    if (!id.ok()) return Fail("models", id.status());
    if (!a.json) {
      if (existed) {
        std::printf("the shipped model is already model %lld\n",
                    static_cast<long long>(*id));
      } else {
        std::printf("registered the shipped model as model %lld '%s'\n",
                    static_cast<long long>(*id), kDefaultModelName);
      }
    }
    if (vm.count("activate") && activate == 0) activate = *id;
  } else if (vm.count("activate") && activate == 0) {
    std::fprintf(stderr, "mocapdb models: --activate needs a model ID\n");
    return kExitUsage;
  }
  if (vm.count("activate")) {
    if (Status s = lib->SetActiveModel(activate); !s.ok())
      return Fail("models", s);
  }
  Result<std::vector<ModelRecord>> m = lib->ListModels();
  if (!m.ok()) return Fail("models", m.status());
  if (a.json) {
    json arr = json::array();
    for (const ModelRecord& r : *m) {
      arr.push_back({{"id", r.id},
                     {"name", r.name},
                     {"active", r.active},
                     {"variant", r.variant},
                     {"spacing", r.spacing},
                     {"fps", r.fps},
                     {"window_frames", r.window_frames},
                     {"keyframes", r.keyframes},
                     {"channels", r.channels},
                     {"bytes", r.bytes},
                     {"windows", r.windows},
                     {"encoded_takes", r.encoded_takes},
                     {"created_at", r.created_at},
                     {"training_stats",
                      json::parse(r.training_stats_json, nullptr, false)}});
    }
    std::printf("%s\n", arr.dump(2).c_str());
    return kExitOk;
  }
  std::printf("%4s %-1s %-24s %-7s %-8s %5s %7s %4s %9s %7s\n", "id", "",
              "name", "variant", "spacing", "fps", "window", "KF", "windows",
              "takes");
  for (const ModelRecord& r : *m) {
    std::printf("%4lld %-1s %-24s %-7s %-8s %5.0f %6.2fs %4d %9lld %7lld\n",
                static_cast<long long>(r.id), r.active ? "*" : "",
                r.name.c_str(), r.variant.c_str(), r.spacing.c_str(), r.fps,
                r.window_frames / r.fps, r.keyframes,
                static_cast<long long>(r.windows),
                static_cast<long long>(r.encoded_takes));
  }
  if (m->empty()) {
    std::printf(
        "(no models; train one with 'mocapdb train --db %s "
        "--activate')\n",
        a.db.c_str());
  }
  return kExitOk;
}

int RunReindex(int argc, char** argv) {
  ListingArgs a;
  ReindexOptions opt;
  std::int64_t model = 0;
  bool quiet = false;
  po::options_description visible(
      "usage: mocapdb reindex [--db LIB] [--model ID] [--stride S]\n\n"
      "Encodes every take that the model (default: the active one) has not\n"
      "encoded yet. One transaction per take: an interrupted run resumes\n"
      "where it stopped when started again.\n\noptions");
  AddListingOptions(&visible, &a);
  visible.add_options()("model", po::value<std::int64_t>(&model),
                        "model id (see 'mocapdb models')")(
      "stride", po::value<double>(&opt.stride_s)->default_value(opt.stride_s),
      "window stride in seconds")(
      "threads", po::value<int>(&opt.threads)->default_value(2), "CPU threads")(
      "quiet,q", po::bool_switch(&quiet), "no progress bar");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("reindex", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (vm.count("model")) opt.model_id = model;
  if (!(opt.stride_s > 0)) {
    std::fprintf(stderr, "mocapdb reindex: --stride must be > 0 seconds\n");
    return kExitUsage;
  }
  opt.progress = !quiet;
  std::unique_ptr<Library> lib =
      OpenOrReport("reindex", a.db, LibraryMode::kReadWrite, &exit_code);
  if (!lib) return exit_code;
  Result<ReindexReport> r = Reindex(lib.get(), opt);
  if (!r.ok()) return Fail("reindex", r.status());
  if (a.json) {
    std::printf("%s\n", json({{"model", r->model_id},
                              {"encoded", r->encoded},
                              {"already_encoded", r->already_encoded},
                              {"too_short", r->too_short},
                              {"other_skeleton", r->other_skeleton},
                              {"windows", r->windows},
                              {"frames", r->frames},
                              {"seconds", r->seconds},
                              {"problems", r->problems},
                              {"notes", r->notes},
                              {"index_notes", r->index_notes}})
                            .dump(2)
                            .c_str());
  } else {
    for (const std::string& n : r->notes)
      std::fprintf(stderr, "note: %s\n", n.c_str());
    for (const std::string& p : r->problems)
      std::fprintf(stderr, "skipped: %s\n", p.c_str());
    for (const std::string& n : r->index_notes)
      std::fprintf(stderr, "search index: %s\n", n.c_str());
    std::printf(
        "model %lld: encoded %d takes (%lld windows, %d shorter than the "
        "shortest window), %d already encoded, %d not encodable (skeleton "
        "not mappable), in %.1f s\n",
        static_cast<long long>(r->model_id), r->encoded,
        static_cast<long long>(r->windows), r->too_short, r->already_encoded,
        r->other_skeleton, r->seconds);
  }
  return kExitOk;
}

}  // namespace mocapdb::cli
