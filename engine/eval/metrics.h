// Reconstruction metrics (thesis chapter 4). Header-only value code: no I/O,
// no global state. Positions are in the data's units (cm for Bandai).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <string>
#include <vector>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/rotations.h"
#include "engine/motion/skeleton.h"

namespace mocapdb {

// ADE: mean over frames of the L2 norm of the whole stacked pose error,
// sqrt(sum_j |p_j - q_j|^2). Both inputs must have the same layout.
inline double AverageDisplacementError(const GlobalPositions& truth,
                                       const GlobalPositions& recon,
                                       int num_points) {
  double sum = 0;
  for (int f = 0; f < truth.num_frames; ++f) {
    double sq = 0;
    for (int j = 0; j < num_points; ++j) {
      sq += (truth.at(f, j) - recon.at(f, j)).squaredNorm();
    }
    sum += std::sqrt(sq);
  }
  return truth.num_frames > 0 ? sum / truth.num_frames : 0.0;
}

// MPJPE: mean over joints and frames of the per-joint L2 error.
inline double MeanPerJointPositionError(const GlobalPositions& truth,
                                        const GlobalPositions& recon,
                                        int num_points) {
  double sum = 0;
  for (int f = 0; f < truth.num_frames; ++f) {
    for (int j = 0; j < num_points; ++j) {
      sum += (truth.at(f, j) - recon.at(f, j)).norm();
    }
  }
  const double n = static_cast<double>(truth.num_frames) * num_points;
  return n > 0 ? sum / n : 0.0;
}

// ---- canonical-body metrics (positions [frame * 22 + part]) -------------

// Mean over parts and frames of |p - q| (MPJPE) and mean over frames of the
// stacked pose error (ADE), in the positions' units.
struct PositionErrors {
  double mpjpe = 0, ade = 0;
};
inline PositionErrors BodyPositionErrors(const Eigen::Vector3d* truth,
                                         const Eigen::Vector3d* recon,
                                         int frames, int parts) {
  PositionErrors e;
  for (int f = 0; f < frames; ++f) {
    double sq = 0;
    for (int j = 0; j < parts; ++j) {
      const std::size_t i = static_cast<std::size_t>(f) * parts + j;
      const double d = (truth[i] - recon[i]).norm();
      e.mpjpe += d;
      sq += d * d;
    }
    e.ade += std::sqrt(sq);
  }
  if (frames > 0) {
    e.mpjpe /= static_cast<double>(frames) * parts;
    e.ade /= frames;
  }
  return e;
}

// Finite-difference speeds |p(t+1) - p(t)| * fps of the given parts.
inline std::vector<double> PartSpeeds(const Eigen::Vector3d* p, int frames,
                                      int parts, const std::vector<int>& which,
                                      double fps) {
  std::vector<double> out;
  for (int f = 0; f + 1 < frames; ++f) {
    for (int j : which) {
      out.push_back((p[static_cast<std::size_t>(f + 1) * parts + j] -
                     p[static_cast<std::size_t>(f) * parts + j])
                        .norm() *
                    fps);
    }
  }
  return out;
}

// Elbows, hands, knees and heels, found by name on any skeleton. For each
// kind the first pattern that matches any joint wins, so CMU gives
// LeftElbow/lhand/LeftKnee/LeftAnkle and Bandai LowerArm/Hand/LowerLeg/Foot.
inline std::vector<int> FindExtremityJoints(const Skeleton& skeleton) {
  auto lower = [](std::string s) {
    for (char& c : s)
      c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
  };
  const std::vector<std::vector<const char*>> kinds = {
      {"elbow", "forearm", "lowerarm"},
      {"hand", "wrist"},
      {"knee", "lowerleg", "shin", "calf"},
      {"heel", "ankle", "foot"}};
  std::vector<int> out;
  for (const auto& patterns : kinds) {
    for (const char* pattern : patterns) {
      std::vector<int> found;
      for (int j = 0; j < skeleton.num_joints(); ++j) {
        const std::string n = lower(skeleton.joints[j].name);
        if (n.find(pattern) == std::string::npos) continue;
        if (n.find("finger") != std::string::npos ||
            n.find("thumb") != std::string::npos ||
            n.find("toe") != std::string::npos ||
            n.find("index") != std::string::npos) {
          continue;
        }
        found.push_back(j);
      }
      if (!found.empty()) {
        out.insert(out.end(), found.begin(), found.end());
        break;
      }
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Finite-difference speeds |p(t+1) - p(t)| * fps (units per second) of the
// given joints, over all frames.
inline std::vector<double> JointSpeeds(const GlobalPositions& p,
                                       const std::vector<int>& joints,
                                       double fps) {
  std::vector<double> out;
  for (int f = 0; f + 1 < p.num_frames; ++f) {
    for (int j : joints)
      out.push_back((p.at(f + 1, j) - p.at(f, j)).norm() * fps);
  }
  return out;
}

// Angular speeds (radians per second) from global rotations laid out
// [frame * num_joints + joint].
inline std::vector<double> AngularSpeeds(
    const std::vector<Eigen::Quaterniond>& rotations, int num_joints,
    const std::vector<int>& joints, double fps) {
  std::vector<double> out;
  const int frames =
      static_cast<int>(rotations.size() / std::max(num_joints, 1));
  for (int f = 0; f + 1 < frames; ++f) {
    for (int j : joints) {
      out.push_back(
          QuaternionAngleBetween(rotations[f * num_joints + j],
                                 rotations[(f + 1) * num_joints + j]) *
          fps);
    }
  }
  return out;
}

// Counts on [lo, hi) in `bins` equal bins; values outside are clamped into
// the end bins, so both histograms of a comparison see every sample.
struct Histogram {
  double lo = 0, hi = 1;
  std::vector<double> counts;
};

inline Histogram MakeHistogram(const std::vector<double>& values, double lo,
                               double hi, int bins = 200) {
  Histogram h;
  h.lo = lo;
  h.hi = hi;
  h.counts.assign(bins, 0.0);
  const double width = (hi - lo) / bins;
  for (double v : values) {
    int b = width > 0 ? static_cast<int>(std::floor((v - lo) / width)) : 0;
    b = std::clamp(b, 0, bins - 1);
    h.counts[b] += 1;
  }
  return h;
}

// KL(P || Q) of two histograms on the same bins, each normalised after adding
// eps to every bin (so empty bins of Q do not give infinity).
inline double KlDivergence(const Histogram& p, const Histogram& q,
                           double eps = 1e-6) {
  const std::size_t n = std::min(p.counts.size(), q.counts.size());
  double sp = 0, sq = 0;
  for (std::size_t i = 0; i < n; ++i) {
    sp += p.counts[i] + eps;
    sq += q.counts[i] + eps;
  }
  double kl = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double a = (p.counts[i] + eps) / sp, b = (q.counts[i] + eps) / sq;
    kl += a * std::log(a / b);
  }
  return kl;
}

// Distribution of key-frame gaps, in frames, as in the thesis' box plots.
struct SpacingStats {
  double min = 0, q1 = 0, median = 0, q3 = 0, max = 0;
  std::size_t count = 0;
};

// Quartiles by linear interpolation between order statistics.
inline SpacingStats ComputeSpacingStats(std::vector<double> gaps) {
  SpacingStats s;
  s.count = gaps.size();
  if (gaps.empty()) return s;
  std::sort(gaps.begin(), gaps.end());
  auto quantile = [&](double q) {
    const double pos = q * (gaps.size() - 1);
    const std::size_t i = static_cast<std::size_t>(std::floor(pos));
    const double frac = pos - i;
    return i + 1 < gaps.size() ? gaps[i] * (1 - frac) + gaps[i + 1] * frac
                               : gaps[i];
  };
  s.min = gaps.front();
  s.q1 = quantile(0.25);
  s.median = quantile(0.5);
  s.q3 = quantile(0.75);
  s.max = gaps.back();
  return s;
}

// Gaps in frames between consecutive normalised key-frame times of a window
// of `frames` frames: (t_{i+1} - t_i) * (frames - 1).
inline std::vector<double> KeyframeGapsInFrames(const float* times,
                                                int keyframes, int frames) {
  std::vector<double> gaps;
  for (int i = 0; i + 1 < keyframes; ++i) {
    gaps.push_back((static_cast<double>(times[i + 1]) - times[i]) *
                   (frames - 1));
  }
  return gaps;
}

}  // namespace mocapdb
