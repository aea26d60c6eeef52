// Facts about a take that its file does not state: which joint carries the
// body (the "reference" joint), which way is up, what the units likely are.
#pragma once

#include <Eigen/Core>
#include <string>

#include "engine/motion/motion.h"

namespace mocapdb {

// The joint whose position and heading stand for the body: the first centre
// joint (no left/right partner) named like hips/pelvis, else the root. Files
// with a dummy root above the hips (Bandai's joint_Root) get the hips.
int FindReferenceJoint(const Skeleton& skeleton);

// The first centre joint named like "head", or -1.
int FindHeadJoint(const Skeleton& skeleton);

struct UpAxis {
  int axis = 1;  // 0 = X, 1 = Y, 2 = Z
  int sign = 1;  // +1 or -1
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();
  // Share of the mean reference->head vector along the chosen axis (0..1);
  // 0 when the default was used.
  double confidence = 0;
  std::string method;  // how it was decided, for reports
};

// Up is the dominant axis of the mean vector from the reference joint to the
// head over up to 64 sampled frames; Y-up (the BVH norm) when there is no
// head joint or no frames.
UpAxis DetectUpAxis(const Motion& motion);

struct UnitsGuess {
  double stature = 0;  // median per-frame extent along up, file units
  std::string unit;    // "m", "cm", "mm", "in", "cmu" (1/0.45 in), "unknown"
  double meters_per_unit = 0;  // 0 when unknown
};

// Guesses the length unit from the body's height along the up axis.
UnitsGuess GuessUnits(const Motion& motion, const UpAxis& up);

struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
};

// Over every joint and end site of every frame (zero box for no frames).
BoundingBox ComputeBoundingBox(const Motion& motion);

}  // namespace mocapdb
