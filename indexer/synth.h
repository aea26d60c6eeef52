// `mocapdb synth`: procedurally animated, labelled BVH takes on a standard
// 22-joint humanoid (Y-up, cm, 30 fps, ZXY Euler, faces +Z at rest), for the
// quickstart and for tests that must not depend on ../shared. The same
// motion can be written on other skeleton conventions (Bandai, CMU, LAFAN1,
// Mixamo, SMPL, Unreal, ...): their hierarchy, names, rest pose, local axes,
// channel layout and units, for testing the skeleton mapper.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/base/status.h"
#include "engine/motion/motion.h"

namespace mocapdb {

// Contents and styles the generator knows; take i gets content i mod 5 and
// a seeded style, so any --takes N >= 5 covers every content.
const std::vector<std::string>& SynthContents();  // walk run jump wave turn
const std::vector<std::string>& SynthStyles();    // normal happy tired proud

// The default skeleton: its 22 joints are the 22 canonical body parts, in
// canonical order.
Skeleton SynthSkeleton();

struct SynthSkeletonInfo {
  std::string name;         // for --skeleton
  std::string description;  // what is reproduced, one line
};
// "default" first, then every other convention.
const std::vector<SynthSkeletonInfo>& SynthSkeletons();
// The rest skeleton of a convention ("default" included).
Result<Skeleton> SynthSkeleton(const std::string& name);

// One take: `seconds` long at `fps`; `seed` varies speed, amplitude, phase,
// heading and start position, and adds a little smooth per-joint noise. On
// another `skeleton` the body parts make the same world motion, scaled by
// that skeleton's leg length, in its units and axes.
Result<Motion> SynthesizeTake(const std::string& content,
                              const std::string& style, double seconds,
                              double fps, std::uint64_t seed,
                              const std::string& skeleton = "default");

struct SynthOptions {
  int takes = 40;
  std::uint64_t seed = 1;
  double min_seconds = 4, max_seconds = 10;
  double fps = 30;
  std::string skeleton = "default";  // see SynthSkeletons()
};

struct SynthReport {
  std::vector<std::string> files;  // the BVH files written
  std::int64_t frames = 0;
};

// Writes synth_<content>_<style>_<NNN>.bvh and a .json sidecar
// {"content": ..., "style": ...} per take into out_dir (created); on another
// skeleton than the default the sidecar also says {"skeleton": NAME}.
Result<SynthReport> WriteSynthTakes(const std::string& out_dir,
                                    const SynthOptions& options);

}  // namespace mocapdb
