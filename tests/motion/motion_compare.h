// Comparing two motions in tests: the largest rotation difference (degrees)
// and translation difference (dataset units) over all frames and joints.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>

#include "engine/motion/motion.h"

namespace mocapdb::testing {

struct MotionDiff {
  double max_angle_deg = 0;
  double max_translation = 0;
};

inline MotionDiff CompareMotions(const Motion& a, const Motion& b) {
  MotionDiff d;
  for (int f = 0; f < std::min(a.num_frames, b.num_frames); ++f) {
    for (int j = 0; j < std::min(a.num_joints(), b.num_joints()); ++j) {
      d.max_angle_deg = std::max(
          d.max_angle_deg,
          RadToDeg(QuaternionAngleBetween(a.rotation(f, j), b.rotation(f, j))));
      d.max_translation =
          std::max(d.max_translation,
                   (a.translation(f, j) - b.translation(f, j)).norm());
    }
  }
  return d;
}

inline void ExpectSameSkeleton(const Skeleton& a, const Skeleton& b,
                               double offset_tolerance) {
  ASSERT_EQ(a.num_joints(), b.num_joints());
  for (int j = 0; j < a.num_joints(); ++j) {
    EXPECT_EQ(a.joints[j].name, b.joints[j].name);
    EXPECT_EQ(a.joints[j].parent, b.joints[j].parent);
    EXPECT_LE((a.joints[j].offset - b.joints[j].offset).norm(),
              offset_tolerance);
  }
  ASSERT_EQ(a.end_sites.size(), b.end_sites.size());
  for (std::size_t e = 0; e < a.end_sites.size(); ++e) {
    EXPECT_EQ(a.end_sites[e].parent, b.end_sites[e].parent);
    EXPECT_LE((a.end_sites[e].offset - b.end_sites[e].offset).norm(),
              offset_tolerance);
  }
}

}  // namespace mocapdb::testing
