#include "engine/model/canonical_motion.h"

#include <Eigen/Geometry>
#include <array>
#include <vector>

#include "engine/motion/canonical_body.h"
#include "engine/motion/rotations.h"

namespace mocapdb {
namespace {

constexpr double kCmPerLeg = kCanonicalLegLengthM * 100;

// Canonicalised rest positions, cm (what every track is made to match).
const std::array<Eigen::Vector3d, kNumBodyParts>& RestCm() {
  static const std::array<Eigen::Vector3d, kNumBodyParts> rest = [] {
    std::array<Eigen::Vector3d, kNumBodyParts> r = CanonicalisedRestParts();
    for (Eigen::Vector3d& v : r) v *= 100;
    return r;
  }();
  return rest;
}

// Children of each part in the canonical tree.
const std::array<std::vector<int>, kNumBodyParts>& Children() {
  static const std::array<std::vector<int>, kNumBodyParts> c = [] {
    std::array<std::vector<int>, kNumBodyParts> out;
    for (int p = 1; p < kNumBodyParts; ++p)
      out[PartIndex(*BodyPartParent(PartAt(p)))].push_back(p);
    return out;
  }();
  return c;
}

}  // namespace

Skeleton CanonicalSkeleton() {
  const auto& rest = RestCm();
  Skeleton s;
  for (int p = 0; p < kNumBodyParts; ++p) {
    Joint j;
    j.name = std::string(BodyPartName(PartAt(p)));
    j.rotation_order = EulerOrder::kZXY;
    j.channels = {ChannelType::kZrotation, ChannelType::kXrotation,
                  ChannelType::kYrotation};
    const std::optional<BodyPart> parent = BodyPartParent(PartAt(p));
    if (parent) {
      j.parent = PartIndex(*parent);
      j.offset = rest[p] - rest[j.parent];
    } else {
      j.offset = rest[p];
      j.channels.insert(j.channels.begin(),
                        {ChannelType::kXposition, ChannelType::kYposition,
                         ChannelType::kZposition});
    }
    s.joints.push_back(std::move(j));
  }
  // Head top near 1.75 m; fingertips 8 cm past the wrists; toe tips 5 cm
  // ahead, on the ground (y = -100 cm), which the mapper measures legs to.
  s.end_sites.push_back({PartIndex(BodyPart::kHead), {0, 19, 0}});
  s.end_sites.push_back({PartIndex(BodyPart::kHandL), {8, 0, 0}});
  s.end_sites.push_back({PartIndex(BodyPart::kHandR), {-8, 0, 0}});
  s.end_sites.push_back({PartIndex(BodyPart::kToeL), {0, -2, 5}});
  s.end_sites.push_back({PartIndex(BodyPart::kToeR), {0, -2, 5}});
  return s;
}

Motion CanonicalMotionFromTrack(const BodyTrack& track) {
  Motion out;
  out.skeleton = CanonicalSkeleton();
  out.fps = track.fps;
  out.Resize(track.num_frames);
  const auto& rest = RestCm();
  const auto& children = Children();
  std::array<Eigen::Quaterniond, kNumBodyParts> world;
  std::vector<Eigen::Vector3d> from, to;
  for (int f = 0; f < track.num_frames; ++f) {
    // Parts in canonical order: a parent is solved before its children.
    for (int p = 0; p < kNumBodyParts; ++p) {
      const std::optional<BodyPart> parent = BodyPartParent(PartAt(p));
      const Eigen::Quaterniond base =
          parent ? world[PartIndex(*parent)] : Eigen::Quaterniond::Identity();
      const std::vector<int>& kids = children[p];
      if (kids.size() > 1) {
        from.clear();
        to.clear();
        for (int c : kids) {
          const Eigen::Vector3d v = track.at(f, c) - track.at(f, p);
          const Eigen::Vector3d r = rest[c] - rest[p];
          if (v.norm() < 1e-9 || r.norm() < 1e-9) continue;
          from.push_back(r.normalized());
          to.push_back(v.normalized());
        }
        world[p] = from.size() >= 2
                       ? Eigen::Quaterniond(BestFitRotation(from, to))
                       : base;
      } else if (kids.size() == 1) {
        const int c = kids[0];
        const Eigen::Vector3d v = track.at(f, c) - track.at(f, p);
        const Eigen::Vector3d have = base * (rest[c] - rest[p]);
        world[p] = v.norm() < 1e-9 || have.norm() < 1e-9
                       ? base
                       : Eigen::Quaterniond::FromTwoVectors(have, v) * base;
      } else {
        world[p] = base;
      }
      world[p].normalize();
      out.rotation(f, p) =
          parent ? (base.conjugate() * world[p]).normalized() : world[p];
    }
    out.translation(f, 0) = track.at(f, 0) * kCmPerLeg;
  }
  return out;
}

Result<Motion> CanonicalMotion(const Motion& motion,
                               const SkeletonMapping& mapping) {
  Result<BodyTrack> track = MakeBodyTrack(motion, mapping);
  if (!track.ok()) return track.status();
  return CanonicalMotionFromTrack(*track);
}

}  // namespace mocapdb
