// `mocapdb synth`: procedurally animated, labelled BVH takes on a standard
// 22-joint humanoid (Y-up, cm, 30 fps, ZXY Euler, faces +Z at rest), for the
// quickstart and for tests that must not depend on ../shared.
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

Skeleton SynthSkeleton();

// One take: `seconds` long at `fps`; `seed` varies speed, amplitude, phase,
// heading and start position, and adds a little smooth per-joint noise.
Result<Motion> SynthesizeTake(const std::string& content,
                              const std::string& style, double seconds,
                              double fps, std::uint64_t seed);

struct SynthOptions {
  int takes = 40;
  std::uint64_t seed = 1;
  double min_seconds = 4, max_seconds = 10;
  double fps = 30;
};

struct SynthReport {
  std::vector<std::string> files;  // the BVH files written
  std::int64_t frames = 0;
};

// Writes synth_<content>_<style>_<NNN>.bvh and a .json sidecar
// {"content": ..., "style": ...} per take into out_dir (created).
Result<SynthReport> WriteSynthTakes(const std::string& out_dir,
                                    const SynthOptions& options);

}  // namespace mocapdb
