// mocapdb browse: sessions and takes, or one take's key-frame summary and
// its exports.
#include <boost/program_options.hpp>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "app/cli_util.h"
#include "app/commands.h"
#include "query/api_json.h"
#include "query/browse.h"
#include "query/retarget_export.h"

namespace po = boost::program_options;
using nlohmann::json;

namespace mocapdb::cli {
namespace {

std::string ModelNames(const std::vector<std::int64_t>& ids,
                       const std::map<std::int64_t, std::string>& names) {
  std::string s;
  for (std::int64_t id : ids) {
    if (!s.empty()) s += ", ";
    auto it = names.find(id);
    s += std::to_string(id) + (it != names.end() ? " " + it->second : "");
  }
  return s.empty() ? "-" : s;
}

int PrintListing(const LibraryListing& l, bool json_out) {
  std::map<std::int64_t, std::string> names;
  for (const ModelRecord& m : l.models) names[m.id] = m.name;
  if (json_out) {
    json sessions = json::array();
    for (const SessionListing& s : l.sessions) {
      json takes = json::array();
      for (const TakeInfo& t : s.takes) {
        json models = json::array();
        for (std::int64_t id : t.encoded_by)
          models.push_back({{"id", id}, {"name", names[id]}});
        takes.push_back({{"id", t.id},
                         {"name", t.name},
                         {"duration_s", t.duration_s()},
                         {"fps", t.fps},
                         {"frames", t.num_frames},
                         {"labels", LabelsJson(t.labels)},
                         {"encoded_by", models}});
      }
      sessions.push_back({{"id", s.session.id},
                          {"name", s.session.name},
                          {"subject", s.session.subject},
                          {"capture_date", s.session.capture_date},
                          {"notes", s.session.notes},
                          {"takes", takes},
                          {"seconds", s.session.seconds}});
    }
    std::printf("%s\n", json({{"sessions", sessions}}).dump(2).c_str());
    return kExitOk;
  }
  if (l.sessions.empty()) {
    std::printf("the library has no sessions yet (mocapdb ingest adds them)\n");
    return kExitOk;
  }
  for (const SessionListing& s : l.sessions) {
    std::printf("session %s: %zu takes, %.1f min%s%s%s%s\n",
                s.session.name.c_str(), s.takes.size(), s.session.seconds / 60,
                s.session.subject.empty() ? "" : ", subject ",
                s.session.subject.c_str(),
                s.session.capture_date.empty() ? "" : ", captured ",
                s.session.capture_date.c_str());
    for (const TakeInfo& t : s.takes) {
      std::printf("  %-36s %8.2f s %5.0f fps  encoded by %-14s %s\n",
                  t.name.c_str(), t.duration_s(), t.fps,
                  ModelNames(t.encoded_by, names).c_str(),
                  LabelsText(t.labels).c_str());
    }
  }
  return kExitOk;
}

void PrintSummary(const TakeSummary& s) {
  std::printf("take %s / %s: %.2f s at %g fps (%d frames)\n",
              s.take.session.c_str(), s.take.name.c_str(), s.take.duration_s(),
              s.take.fps, s.take.num_frames);
  std::printf(
      "model %lld %s (%s, %s spacing): %zu windows of %d frames at %g fps, "
      "%d key-frames each, every %d frames\n",
      static_cast<long long>(s.model.id), s.model.name.c_str(),
      s.model.variant.c_str(), s.model.spacing.c_str(), s.window_starts.size(),
      s.window_frames, s.fps, s.window_keyframes, s.stride_frames);
  std::printf(
      "%zu key-frames on the take's timeline: %.2f per s (the model places "
      "%g per s in a window)\n",
      s.keyframes.size(), s.keyframes_per_s, s.model_keyframes_per_s);
  std::printf("reconstruction from them: MPJPE %.2f (%s)\n\n", s.mpjpe,
              s.on_canonical_body ? "cm, canonical body" : "data units");
  std::printf("%4s %9s %7s %8s %6s  %s\n", "#", "time (s)", "frame", "source",
              "code", "windows");
  for (std::size_t i = 0; i < s.keyframes.size(); ++i) {
    const TakeKeyframe& k = s.keyframes[i];
    std::string w;
    for (int x : k.windows) {
      if (!w.empty()) w += ',';
      w += std::to_string(x);
    }
    std::printf("%4zu %9.3f %7d %8d %6s  %s\n", i + 1, k.time_s, k.frame,
                k.source_frame,
                k.code >= 0 ? std::to_string(k.code).c_str() : "-", w.c_str());
  }
}

}  // namespace

int RunBrowse(int argc, char** argv) {
  std::string db = DefaultDbPath(), session, take, keyframes_bvh,
              reconstruction_bvh, keyframes_glb, reconstruction_glb, png, html,
              onto;
  std::int64_t model = 0;
  bool json_out = false, canonical = false;
  po::options_description visible(
      "usage: mocapdb browse [--db LIB] [--session S] [--json]\n"
      "       mocapdb browse [--db LIB] --take NAME [--model ID] [--json]\n"
      "                      [--keyframes-bvh OUT.bvh] "
      "[--reconstruction-bvh OUT.bvh]\n"
      "                      [--keyframes-glb OUT.glb] "
      "[--reconstruction-glb OUT.glb]\n"
      "                      [--png OUT.png] [--html OUT.html]\n\n"
      "Without --take: sessions and their takes, with duration, fps, labels\n"
      "and the models that encoded them. With --take: the take's key-frames,\n"
      "merged from its overlapping windows into one timeline (time, frame,\n"
      "code, the windows that chose each), the key-frames per second, and\n"
      "the MPJPE of the take rebuilt from its key poses.\n"
      "Exports: --keyframes-bvh writes the key poses as BVH frames and their\n"
      "times in OUT.keyframes.json next to it; --reconstruction-bvh the\n"
      "full-rate SLERP reconstruction; the -glb twins write glTF 2.0 binary\n"
      "(metres, Y up; the key poses keyed at their real times, so an\n"
      "importer's interpolation is the reconstruction, no sidecar); --png a\n"
      "contact sheet; --html a page\n"
      "that plays the reconstruction offline. Exports are on the take's own\n"
      "skeleton; --canonical writes them on the canonical body instead (22\n"
      "parts, Y-up, cm; see mocapdb inspect); --onto CHARACTER retargets\n"
      "them onto a character's skeleton (docs/retarget.md).\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "db", po::value<std::string>(&db),
      "library file (default $MOCAPDB_DB or ./mocapdb.db)")(
      "json", po::bool_switch(&json_out), "print JSON")(
      "session", po::value<std::string>(&session), "only this session")(
      "take", po::value<std::string>(&take),
      "a take (id, session/name or name)")(
      "model", po::value<std::int64_t>(&model),
      "model id (default: the active model)")(
      "keyframes-bvh", po::value<std::string>(&keyframes_bvh),
      "write the key poses (BVH + .keyframes.json)")(
      "reconstruction-bvh", po::value<std::string>(&reconstruction_bvh),
      "write the reconstruction (BVH)")(
      "keyframes-glb", po::value<std::string>(&keyframes_glb),
      "write the key poses at their times (glTF binary)")(
      "reconstruction-glb", po::value<std::string>(&reconstruction_glb),
      "write the reconstruction (glTF binary)")(
      "png", po::value<std::string>(&png), "write the contact sheet (PNG)")(
      "html", po::value<std::string>(&html), "write the offline page (HTML)")(
      "canonical", po::bool_switch(&canonical),
      "exports on the canonical body, not the take's skeleton")(
      "onto", po::value<std::string>(&onto),
      "exports retargeted onto this character (a BVH/FBX/glTF file or a "
      "library take)");
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("browse", argc, argv, visible, visible, nullptr, &vm,
                        &exit_code)) {
    return exit_code;
  }
  const bool glb = !keyframes_glb.empty() || !reconstruction_glb.empty();
  const bool exports = !keyframes_bvh.empty() || !reconstruction_bvh.empty() ||
                       glb || !png.empty() || !html.empty();
  if (take.empty() && (exports || vm.count("model"))) {
    std::fprintf(stderr,
                 "mocapdb browse: --model and the exports need --take NAME\n");
    return kExitUsage;
  }
  if (!onto.empty() && (canonical || !exports)) {
    std::fprintf(stderr,
                 "mocapdb browse: --onto applies to the exports, without "
                 "--canonical\n");
    return kExitUsage;
  }
  if (canonical && !exports) {
    std::fprintf(stderr,
                 "mocapdb browse: --canonical applies to the exports "
                 "(--keyframes-bvh, --reconstruction-bvh, --keyframes-glb,\n"
                 "--reconstruction-glb, --png, --html)\n");
    return kExitUsage;
  }
  std::unique_ptr<Library> lib =
      OpenOrReport("browse", db, LibraryMode::kReadOnly, &exit_code);
  if (!lib) return exit_code;
  if (take.empty()) {
    Result<LibraryListing> l = BrowseLibrary(*lib, session);
    if (!l.ok()) return Fail("browse", l.status());
    return PrintListing(*l, json_out);
  }
  std::optional<std::int64_t> model_id;
  if (vm.count("model")) model_id = model;
  Result<TakeSummary> s = SummarizeTake(*lib, take, model_id);
  if (!s.ok()) return Fail("browse", s.status());
  // The take's mapping: what --canonical moves onto, and where a .glb
  // export takes its units and up axis (guessed when the take has none).
  std::optional<Result<SkeletonMapping>> map;
  if (canonical || glb) map = lib->TakeMapping(s->take.id, s->truth);
  if (canonical) {
    if (!map->ok()) return Fail("browse", map->status());
    if (Status st = MoveSummaryToCanonicalBody(**map, &*s); !st.ok())
      return Fail("browse", st);
  }
  // Onto a character, a .glb takes the character's units and up axis.
  std::optional<RetargetRig> onto_rig;
  if (!onto.empty()) {
    Result<MotionRef> character = LoadCharacter(db, onto);
    if (!character.ok()) return Fail("browse", character.status());
    Result<RetargetRig> rig = MakeRetargetRig(character->motion, "target");
    if (!rig.ok()) return Fail("browse", rig.status());
    Result<SkeletonMapping> take_map = lib->TakeMapping(s->take.id, s->truth);
    if (!take_map.ok()) return Fail("browse", take_map.status());
    if (Status st = MoveSummaryOnto(*take_map, *rig, &*s); !st.ok())
      return Fail("browse", st);
    onto_rig = std::move(rig).value();
  }
  const SkeletonMapping* glb_map = onto_rig           ? &onto_rig->mapping
                                   : map && map->ok() ? &**map
                                                      : nullptr;
  json written = json::object();
  auto run = [&](const std::string& path, const char* what, auto&& write) {
    if (path.empty()) return true;
    if (Status st = write(path); !st.ok()) {
      Fail("browse", st);
      return false;
    }
    written[what] = path;
    return true;
  };
  const bool ok =
      run(keyframes_bvh, "keyframes_bvh",
          [&](const std::string& p) {
            Status st = WriteKeyframeExport(*s, p);
            if (st.ok()) written["keyframes_json"] = KeyframeSidecarPath(p);
            return st;
          }) &&
      run(reconstruction_bvh, "reconstruction_bvh",
          [&](const std::string& p) {
            return WriteReconstructionBvh(*s, p);
          }) &&
      run(keyframes_glb, "keyframes_glb",
          [&](const std::string& p) {
            return WriteKeyframeGlb(*s, glb_map, p);
          }) &&
      run(reconstruction_glb, "reconstruction_glb",
          [&](const std::string& p) {
            return WriteReconstructionGlb(*s, glb_map, p);
          }) &&
      run(png, "png",
          [&](const std::string& p) { return WriteContactSheet(*s, p); }) &&
      run(html, "html",
          [&](const std::string& p) { return WriteHtmlPage(*s, p); });
  if (json_out) {
    json j = TakeSummaryJson(*s);
    j["written"] = written;
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    PrintSummary(*s);
    if (!written.empty()) std::printf("\n");
    for (auto& [what, path] : written.items())
      std::printf("wrote %s: %s\n", what.c_str(),
                  path.get<std::string>().c_str());
  }
  return ok ? kExitOk : kExitDataError;
}

}  // namespace mocapdb::cli
