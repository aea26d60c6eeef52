// mocapdb retarget: a take or a motion file on another character's skeleton.
#include <boost/program_options.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "app/cli_util.h"
#include "app/commands.h"
#include "engine/io/gltf_writer.h"
#include "engine/io/motion_file.h"
#include "engine/motion/bvh_writer.h"
#include "query/retarget_export.h"

namespace po = boost::program_options;
using nlohmann::json;

namespace mocapdb::cli {

int RunRetarget(int argc, char** argv) {
  std::string db = DefaultDbPath(), source, onto, out;
  double start = 0, end = 0;
  bool json_out = false, no_feet = false;
  po::options_description visible(
      "usage: mocapdb retarget TAKE_OR_FILE --onto CHARACTER --out "
      "OUT.(bvh|glb)\n"
      "                        [--start S] [--end S] [--db LIB] [--json]\n\n"
      "The motion (a motion file, FILE#CLIP, or a library take: id,\n"
      "session/name or name) on CHARACTER's skeleton (a BVH, FBX or glTF\n"
      "file, or a library take): its joint names, hierarchy, rest offsets and\n"
      "channels; rotations transferred part by part through the canonical\n"
      "body, the root scaled by leg length, feet in contact kept where the\n"
      "source's are. Prints the foot slide before and after (docs/retarget.md)."
      "\n\noptions");
  visible.add_options()("help,h", "show this help")(
      "onto", po::value<std::string>(&onto)->required(),
      "the character: a BVH/FBX/glTF file or a library take")(
      "out", po::value<std::string>(&out)->required(),
      "write this file: .bvh, or .glb (glTF 2.0 binary)")(
      "start", po::value<double>(&start), "range start, seconds")(
      "end", po::value<double>(&end), "range end, seconds (exclusive)")(
      "db", po::value<std::string>(&db),
      "library file for take names (default $MOCAPDB_DB or ./mocapdb.db)")(
      "no-feet", po::bool_switch(&no_feet),
      "no foot contact IK and no ground matching")(
      "json", po::bool_switch(&json_out), "print JSON");
  po::options_description all;
  all.add(visible).add_options()("source", po::value<std::string>(&source));
  po::positional_options_description pos;
  pos.add("source", 1);
  po::variables_map vm;
  int exit_code = kExitOk;
  if (!ParseCommandLine("retarget", argc, argv, all, visible, &pos, &vm,
                        &exit_code)) {
    return exit_code;
  }
  if (source.empty()) {
    std::fprintf(stderr, "mocapdb retarget: give a take or a motion file\n");
    return kExitUsage;
  }
  const std::optional<MotionFormat> out_format = FormatFromExtension(out);
  const bool out_glb = out_format == MotionFormat::kGltf && out.size() > 4 &&
                       out.substr(out.size() - 4) == ".glb";
  if (out_format != MotionFormat::kBvh && !out_glb) {
    std::fprintf(stderr,
                 "mocapdb retarget: --out %s: write .bvh or .glb (glTF 2.0 "
                 "binary)\n",
                 out.c_str());
    return kExitUsage;
  }
  // The motion: a file, else a library take (whose stored mapping is used).
  std::unique_ptr<Library> lib;
  Result<MotionRef> motion = LoadMotionRef(nullptr, source);
  std::optional<SkeletonMapping> mapping;
  if (!motion.ok() && motion.status().code() == StatusCode::kNotFound) {
    lib = OpenOrReport("retarget", db, LibraryMode::kReadOnly, &exit_code);
    if (!lib) return exit_code;
    motion = LoadMotionRef(lib.get(), source);
    if (motion.ok()) {
      Result<SkeletonMapping> m =
          lib->TakeMapping(motion->take_id, motion->motion);
      if (!m.ok()) return Fail("retarget", m.status());
      mapping = std::move(*m);
    }
  }
  if (!motion.ok()) return Fail("retarget", motion.status());
  Result<MotionRef> character = LoadCharacter(db, onto);
  if (!character.ok()) return Fail("retarget", character.status());
  Result<RetargetRig> rig = MakeRetargetRig(character->motion, "target");
  if (!rig.ok()) return Fail("retarget", rig.status());
  RetargetRangeOptions o;
  o.start_s = start;
  o.end_s = end;
  o.mapping = mapping ? &*mapping : nullptr;
  o.retarget.plant_feet = o.retarget.match_ground = !no_feet;
  RetargetReport report;
  Result<Motion> result = RetargetRange(motion->motion, *rig, o, &report);
  if (!result.ok()) return Fail("retarget", result.status());
  if (out_glb) {
    // The character's units and up axis.
    GltfWriteOptions g = GltfOptionsForMotion(*result, &rig->mapping);
    g.name = motion->name;
    g.extras = {{"source", motion->name},
                {"skeleton", "character"},
                {"character", character->name}};
    if (Status st = WriteGlbFile(*result, out, g); !st.ok())
      return Fail("retarget", st);
  } else if (Status st = WriteBvhFile(*result, out); !st.ok()) {
    return Fail("retarget", st);
  }
  const auto feet = [](const FootFigures& f) {
    return json{{"slide_leg_per_s", f.slide}, {"sole_height_leg", f.height}};
  };
  if (json_out) {
    json j = {
        {"source", motion->name},
        {"onto", character->name},
        {"out", out},
        {"frames", result->num_frames},
        {"fps", result->fps},
        {"joints", result->num_joints()},
        {"scale", report.scale},
        {"contact_frames", report.contact_frames},
        {"feet",
         {{"source", feet(report.source)}, {"output", feet(report.output)}}},
        {"kept_at_rest", report.kept_at_rest},
        {"target_mapping_confidence", rig->mapping.confidence}};
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf("%s -> %s: %d frames at %g fps, %d joints, scale %.4f\n",
                motion->name.c_str(), character->name.c_str(),
                result->num_frames, result->fps, result->num_joints(),
                report.scale);
    std::printf(
        "feet in contact (%d frames): slide %.4f -> %.4f leg/s, sole height "
        "%.4f -> %.4f leg\n",
        report.contact_frames, report.source.slide, report.output.slide,
        report.source.height, report.output.height);
    std::printf("%zu target joints kept at rest\nwrote %s\n",
                report.kept_at_rest.size(), out.c_str());
  }
  return kExitOk;
}

}  // namespace mocapdb::cli
