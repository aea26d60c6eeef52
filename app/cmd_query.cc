// mocapdb query: find library motion like an example clip.
#include <boost/program_options.hpp>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/api_json.h"
#include "query/retarget_export.h"
#include "query/search_query.h"

namespace po = boost::program_options;
using nlohmann::json;

namespace mocapdb::cli {
namespace {

// The per-query options, shared by the command line and --batch lines.
struct QueryArgs {
  std::string clip, take, start, end, space = "latent", session, label,
                                      export_dir, match = "part", skeleton_map,
                                      format = "bvh", onto;
  std::string clip_name;  // --clip: the clip of a multi-clip FBX/glTF file
  int k = 10, candidates = 0;
  bool exclude_take = false, mirror = false, no_refine = false,
       canonical = false;
};

void AddQueryOptions(po::options_description* d, QueryArgs* a) {
  d->add_options()("take", po::value<std::string>(&a->take),
                   "query with a library take (id, session/name or name)")(
      "clip", po::value<std::string>(&a->clip_name),
      "the clip of an FBX or glTF file holding several (name or index; "
      "FILE#CLIP also works)")("start", po::value<std::string>(&a->start),
                               "clip start: seconds (2.5) or frames (120f)")(
      "end", po::value<std::string>(&a->end), "clip end (exclusive)")(
      ",k", po::value<int>(&a->k)->default_value(10), "hits to return")(
      "space", po::value<std::string>(&a->space)->default_value("latent"),
      "latent, codes or both")("exclude-take",
                               po::bool_switch(&a->exclude_take),
                               "no hits on the clip's own take")(
      "session", po::value<std::string>(&a->session), "only this session")(
      "label", po::value<std::string>(&a->label),
      "only takes with this label (value or key=value)")(
      "mirror", po::bool_switch(&a->mirror),
      "search for the clip's left/right mirror image")(
      "match", po::value<std::string>(&a->match)->default_value("part"),
      "part: the clip against the best-matching stretch of each take; "
      "whole: against the whole take")(
      "candidates", po::value<int>(&a->candidates)->default_value(0),
      "takes aligned with the clip (0: max(64, 6k))")(
      "no-refine", po::bool_switch(&a->no_refine),
      "keep hits where the alignment put them (no placement on the motion)")(
      "skeleton-map", po::value<std::string>(&a->skeleton_map),
      "JSON part -> joint map for the clip's skeleton")(
      "export", po::value<std::string>(&a->export_dir),
      "write each hit as a trimmed file into this folder")(
      "format", po::value<std::string>(&a->format)->default_value("bvh"),
      "--export as bvh, or glb (glTF 2.0 binary: metres, Y up)")(
      "canonical", po::bool_switch(&a->canonical),
      "--export on the canonical body instead of each take's skeleton")(
      "onto", po::value<std::string>(&a->onto),
      "--export retargeted onto this character (a BVH/FBX/glTF file or a "
      "library take)");
}

Result<QueryRequest> ToRequest(const QueryArgs& a, const std::string& db) {
  QueryRequest r;
  r.clip_path = a.clip;
  r.clip_name = a.clip_name;
  r.take = a.take;
  if (!a.start.empty()) {
    Result<ClipTime> t = ParseClipTime(a.start);
    if (!t.ok()) return t.status();
    r.start = *t;
  }
  if (!a.end.empty()) {
    Result<ClipTime> t = ParseClipTime(a.end);
    if (!t.ok()) return t.status();
    r.end = *t;
  }
  r.k = a.k;
  if (a.space == "both") {
    r.spaces = {search::Space::kLatent, search::Space::kCodes};
  } else {
    Result<search::Space> s = search::ParseSpace(a.space);
    if (!s.ok()) return s.status();
    r.spaces = {*s};
  }
  r.exclude_take = a.exclude_take;
  r.session = a.session;
  r.label = a.label;
  r.mirror = a.mirror;
  r.export_dir = a.export_dir;
  if (a.canonical && a.export_dir.empty())
    return InvalidArgument("--canonical applies to --export DIR");
  r.export_canonical = a.canonical;
  Result<ExportFormat> format = ParseExportFormat(a.format);
  if (!format.ok()) return format.status();
  if (*format != ExportFormat::kBvh && a.export_dir.empty())
    return InvalidArgument("--format applies to --export DIR");
  r.export_format = *format;
  if (!a.onto.empty()) {
    if (a.export_dir.empty())
      return InvalidArgument("--onto applies to --export DIR");
    if (a.canonical)
      return InvalidArgument("give --canonical or --onto, not both");
    Result<MotionRef> character = LoadCharacter(db, a.onto);
    if (!character.ok()) return character.status();
    Result<RetargetRig> rig = MakeRetargetRig(character->motion, "target");
    if (!rig.ok()) return rig.status();
    r.export_onto = std::make_shared<const RetargetRig>(std::move(*rig));
  }
  Result<MatchMode> match = ParseMatchMode(a.match);
  if (!match.ok()) return match.status();
  r.match = *match;
  if (a.candidates < 0) return InvalidArgument("--candidates must be >= 0");
  r.candidates = a.candidates;
  r.refine = !a.no_refine;
  if (!a.skeleton_map.empty()) {
    Result<SkeletonMapOverride> o = ReadSkeletonMapFile(a.skeleton_map);
    if (!o.ok()) return o.status();
    r.map_options.override_map = std::move(*o);
  }
  return r;
}

void PrintText(const QueryResult& r, const std::string& what) {
  for (const std::string& n : r.notes)
    std::fprintf(stderr, "note: %s\n", n.c_str());
  std::printf(
      "query: %s (%.2f s, %d window%s of %.2g s, %d candidate take%s, %d "
      "placed)\n",
      what.c_str(), r.clip_seconds, r.query_windows,
      r.query_windows == 1 ? "" : "s", r.window_seconds, r.candidates,
      r.candidates == 1 ? "" : "s", r.placed);
  if (r.far && r.far->far) {
    std::printf(
        "far: nothing in the library is close: the best match %.4g is past "
        "%.4g, the %.0fth percentile of the library's own %d clips (%s) "
        "against the rest of it\n",
        r.hits.front().match, r.far->threshold, r.far->percentile,
        r.far->samples, r.far->calibration.c_str());
  }
  if (r.hits.empty()) {
    std::printf("no hits\n");
  } else {
    std::printf("%4s  %-12s %-36s %15s %13s %9s %-8s %9s %7s %6s  %s\n", "rank",
                "session", "take", "start-end (s)", "frames", "match", "by",
                "distance", "placed", "score", "space");
  }
  for (const QueryHit& h : r.hits) {
    char secs[32], frames[32], placed[32] = "-";
    std::snprintf(secs, sizeof secs, "%.2f-%.2f", h.start_s, h.end_s);
    std::snprintf(frames, sizeof frames, "%d-%d", h.start_frame, h.end_frame);
    if (h.motion_distance >= 0) {
      std::snprintf(placed, sizeof placed, "%.4f", h.motion_distance);
    } else if (h.frame_distance >= 0) {  // --match whole
      std::snprintf(placed, sizeof placed, "%.4f", h.frame_distance);
    }
    std::printf(
        "%4d  %-12s %-36s %15s %13s %9.4f %-8s %9.4f %7s %6.3f  %s\n", h.rank,
        h.session.c_str(), h.take.c_str(), secs, frames, h.match,
        h.match_by == "aligned x frames" ? "aligned*" : h.match_by.c_str(),
        h.distance, placed, h.score, h.space.c_str());
    if (!h.exported.empty()) std::printf("      -> %s\n", h.exported.c_str());
  }
  if (!r.hits.empty()) {
    std::printf(
        "match ranks the hits, lower nearer: placed = pose distance at the "
        "place, aligned = mean distance in the space, aligned* = aligned x "
        "frame distance (docs/query.md)\n");
  }
  std::printf(
      "timings: load %.1f ms, encode %.1f ms, search %.1f ms, vote %.1f ms, "
      "align %.1f ms, refine %.1f ms, total %.1f ms\n",
      r.timings.load_ms, r.timings.encode_ms, r.timings.search_ms,
      r.timings.vote_ms, r.timings.align_ms, r.timings.refine_ms,
      r.timings.total_ms);
}

// Splits a --batch line into arguments: whitespace-separated, with "..." or
// '...' quoting.
std::vector<std::string> SplitArgs(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  bool in_arg = false;
  char quote = 0;
  for (char c : line) {
    if (quote) {
      if (c == quote) {
        quote = 0;
      } else {
        cur += c;
      }
    } else if (c == '"' || c == '\'') {
      quote = c;
      in_arg = true;
    } else if (std::isspace(static_cast<unsigned char>(c))) {
      if (in_arg) out.push_back(cur);
      cur.clear();
      in_arg = false;
    } else {
      cur += c;
      in_arg = true;
    }
  }
  if (in_arg) out.push_back(cur);
  return out;
}

}  // namespace

int RunQuery(int argc, char** argv) {
  std::string db = DefaultDbPath(), batch;
  bool json_out = false;
  std::int64_t model = 0;
  int threads = 2;
  QueryArgs a;
  po::options_description visible(
      "usage: mocapdb query [--db LIB] (FILE[#CLIP] | --take NAME) [--clip "
      "NAME]\n"
      "                     [--start T --end T]\n"
      "                     [-k 10] [--space latent|codes|both] "
      "[--exclude-take]\n"
      "                     [--session S] [--label L] [--mirror] [--json] "
      "[--export DIR]\n"
      "                     [--format bvh|glb] [--canonical]\n"
      "       mocapdb query [--db LIB] --batch FILE [--json]\n\n"
      "Finds the library segments most like the clip (0.5 s or more, on any\n"
      "mappable skeleton; a BVH, or a clip of an FBX or glTF file). The clip "
      "is cut into windows of the longest\n"
      "length the library holds that fits it (4, 2, 1 or 0.5 s), each is\n"
      "encoded from its real frames and looked up in the space's index; the\n"
      "neighbours choose candidate takes, each is ranked by aligning the\n"
      "clip's windows with its stored ones, and the best are placed against\n"
      "the stored motion. A library without a model is encoded with the\n"
      "shipped one by 'mocapdb reindex'.\n"
      "--batch answers one query per line (the same options) in one process.\n"
      "\noptions");
  visible.add_options()("help,h", "show this help")(
      "db", po::value<std::string>(&db),
      "library file (default $MOCAPDB_DB or ./mocapdb.db)")(
      "json", po::bool_switch(&json_out),
      "print JSON (--batch: one object per line)")(
      "model", po::value<std::int64_t>(&model),
      "model id (default: the active model)")(
      "batch", po::value<std::string>(&batch),
      "a file of queries, one per line")(
      "threads", po::value<int>(&threads)->default_value(2), "CPU threads");
  AddQueryOptions(&visible, &a);
  po::options_description all = visible;
  all.add_options()("clip-file", po::value<std::string>(&a.clip));
  po::positional_options_description pos;
  pos.add("clip-file", 1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("query", argc, argv, all, visible, &pos, &vm,
                        &exit_code)) {
    return exit_code;
  }
  std::vector<QueryRequest> requests;
  std::vector<std::string> labels;
  if (!batch.empty()) {
    std::ifstream in(batch);
    if (!in) {
      std::fprintf(stderr, "mocapdb query: %s: cannot read the batch file\n",
                   batch.c_str());
      return kExitDataError;
    }
    std::string line;
    int line_no = 0;
    while (std::getline(in, line)) {
      ++line_no;
      std::vector<std::string> args = SplitArgs(line);
      if (args.empty() || args[0][0] == '#') continue;
      QueryArgs qa;
      po::options_description d;
      AddQueryOptions(&d, &qa);
      d.add_options()("clip-file", po::value<std::string>(&qa.clip));
      po::variables_map bvm;
      try {
        po::store(
            po::command_line_parser(args).options(d).positional(pos).run(),
            bvm);
        po::notify(bvm);
      } catch (const po::error& e) {
        std::fprintf(stderr, "mocapdb query: %s:%d: %s\n", batch.c_str(),
                     line_no, e.what());
        return kExitUsage;
      }
      Result<QueryRequest> r = ToRequest(qa, db);
      if (!r.ok()) {
        std::fprintf(stderr, "mocapdb query: %s:%d: %s\n", batch.c_str(),
                     line_no, r.status().message().c_str());
        return kExitUsage;
      }
      requests.push_back(*r);
      labels.push_back(batch + ":" + std::to_string(line_no) + ": " + line);
    }
  } else {
    Result<QueryRequest> r = ToRequest(a, db);
    if (!r.ok()) {
      std::fprintf(stderr, "mocapdb query: %s\n", r.status().message().c_str());
      return kExitUsage;
    }
    if (r->clip_path.empty() == r->take.empty()) {
      std::fprintf(stderr,
                   "mocapdb query: give a clip (a BVH, FBX or glTF file) or "
                   "--take NAME\n");
      return kExitUsage;
    }
    requests.push_back(*r);
    labels.push_back(a.take.empty() ? a.clip : "take " + a.take);
  }
  QueryEngineOptions eo;
  if (vm.count("model")) eo.model_id = model;
  eo.threads = threads;
  // Load only the spaces some query asks for.
  eo.spaces.clear();
  for (const QueryRequest& r : requests) {
    for (search::Space s : r.spaces) {
      if (std::find(eo.spaces.begin(), eo.spaces.end(), s) == eo.spaces.end())
        eo.spaces.push_back(s);
    }
  }
  Result<std::unique_ptr<QueryEngine>> engine = QueryEngine::Open(db, eo);
  if (!engine.ok()) {
    std::fprintf(stderr, "mocapdb query: %s\n",
                 engine.status().message().c_str());
    return ExitCodeFor(engine.status().code());
  }
  for (const std::string& n : (*engine)->notes()) {
    std::fprintf(stderr, "mocapdb query: %s\n", n.c_str());
  }
  int failures = 0;
  for (std::size_t i = 0; i < requests.size(); ++i) {
    Result<QueryResult> r = (*engine)->Run(requests[i]);
    if (!r.ok()) {
      std::fprintf(stderr, "mocapdb query: %s%s\n",
                   batch.empty() ? "" : (labels[i] + ": ").c_str(),
                   r.status().message().c_str());
      if (batch.empty()) return ExitCodeFor(r.status().code());
      ++failures;
      continue;
    }
    if (json_out) {
      json j = QueryResultJson(*r);
      j["model"] = (*engine)->model_id();
      j["timings_ms"]["engine_open"] = (*engine)->open_ms();
      std::printf("%s\n", batch.empty() ? j.dump(2).c_str() : j.dump().c_str());
    } else {
      PrintText(*r, labels[i]);
      if (i + 1 < requests.size()) std::printf("\n");
    }
  }
  if (!json_out && requests.size() == 1) {
    std::printf("(library and indexes loaded in %.0f ms)\n",
                (*engine)->open_ms());
  }
  return failures > 0 ? kExitDataError : kExitOk;
}

}  // namespace mocapdb::cli
