#include "engine/motion/retarget.h"

#include <cmath>
#include <optional>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/retarget_math.h"

namespace mocapdb {
namespace {

using Vec = Eigen::Vector3d;
using Quat = Eigen::Quaterniond;
using P = BodyPart;

constexpr int kPelvis = PartIndex(P::kPelvis);
constexpr int kChest = PartIndex(P::kSpineUpper);
constexpr int kThigh[2] = {PartIndex(P::kThighL), PartIndex(P::kThighR)};
constexpr int kShin[2] = {PartIndex(P::kShinL), PartIndex(P::kShinR)};
constexpr int kFoot[2] = {PartIndex(P::kFootL), PartIndex(P::kFootR)};
constexpr int kToe[2] = {PartIndex(P::kToeL), PartIndex(P::kToeR)};

// The part's own point (a joint or an end site), -1 when it is a blend.
int OwnPoint(const SkeletonMapping& m, int part) {
  const PartSource& s = m.parts[part];
  return s.blend_joint < 0 ? s.joint : -1;
}

// The first part after `part` along its chain with a point of its own
// that is not where `part`'s point is (interpolated parts and zero-length
// bones are passed over); -1 when the chain ends.
int NextPointPart(const SkeletonMapping& m, const std::vector<Vec>& pts,
                  int part, int from_point) {
  std::optional<BodyPart> c = BodyPartChainChild(PartAt(part));
  while (c) {
    const int pt = OwnPoint(m, PartIndex(*c));
    if (pt >= 0 && (pts[pt] - pts[from_point]).norm() > 1e-9) {
      return PartIndex(*c);
    }
    c = BodyPartChainChild(*c);
  }
  return -1;
}

// From a joint to the first point below it (breadth first, joints then end
// sites) that lies off it: a toe's tip. Zero when there is none.
Vec TipOffset(const Skeleton& s, const std::vector<Vec>& pts, int joint) {
  const int nj = s.num_joints();
  std::vector<int> queue = {joint};
  for (std::size_t q = 0; q < queue.size(); ++q) {
    const int j = queue[q];
    if (j != joint && (pts[j] - pts[joint]).norm() > 1e-9)
      return pts[j] - pts[joint];
    if (j >= nj) continue;
    for (int c = j + 1; c < nj; ++c) {
      if (s.joints[c].parent == j) queue.push_back(c);
    }
    for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
      if (s.end_sites[e].parent == j) queue.push_back(nj + static_cast<int>(e));
    }
  }
  return Vec::Zero();
}

// Points (joints, then end sites) of the skeleton at rest: every local
// rotation the identity, every translation its offset.
std::vector<Vec> RestPoints(const Skeleton& s) {
  const int nj = s.num_joints();
  std::vector<Quat> rot(nj, Quat::Identity()), world(nj);
  std::vector<Vec> trans(nj);
  for (int j = 0; j < nj; ++j) trans[j] = s.joints[j].offset;
  std::vector<Vec> pts(nj + s.end_sites.size());
  ForwardKinematicsFrameWithEndSites(s, rot.data(), trans.data(), pts.data(),
                                     world.data());
  return pts;
}

// Positions of joints and end sites given world rotations `g` (canonical
// axes), the root at `root`.
std::vector<Vec> PosedPoints(const Skeleton& s, const std::vector<Quat>& g,
                             const Vec& root) {
  const int nj = s.num_joints();
  std::vector<Vec> pts(nj + s.end_sites.size());
  for (int j = 0; j < nj; ++j) {
    const int p = s.joints[j].parent;
    pts[j] = p < 0 ? root : Vec(pts[p] + g[p] * s.joints[j].offset);
  }
  for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
    const EndSite& site = s.end_sites[e];
    pts[nj + e] = pts[site.parent] + g[site.parent] * site.offset;
  }
  return pts;
}

// The chest's landmark above it: the clavicles' middle where the
// clavicles have joints off the chest's point (bound to the chest, as the
// hips to the pelvis), else the upper arms' middle (CMU's collars sit on the
// chest's point). Where the shoulders sit above the spine is then the
// source's, and so is the features' spine (hips to shoulders).
Vec ShoulderCentre(const SkeletonMapping& m, const std::vector<Vec>& pts) {
  const int chest = OwnPoint(m, kChest);
  const int cl = OwnPoint(m, PartIndex(P::kClavicleL));
  const int cr = OwnPoint(m, PartIndex(P::kClavicleR));
  if (cl >= 0 && cr >= 0 && chest >= 0) {
    const Vec mid = 0.5 * (pts[cl] + pts[cr]);
    if ((mid - pts[chest]).norm() > 1e-6 * (pts[cl] - pts[cr]).norm())
      return mid;
  }
  return 0.5 * (pts[OwnPoint(m, PartIndex(P::kUpperArmL))] +
                pts[OwnPoint(m, PartIndex(P::kUpperArmR))]);
}

// The canonical T-pose of a rig: each joint's world rotation (stage of
// MakeRetargetRig; carrier, aim and aim_offset already set).
std::vector<Quat> CalibrateTPose(const RetargetRig& rig,
                                 const std::vector<Vec>& pts,
                                 const std::array<Vec, 2>& ankle_side) {
  const Skeleton& s = rig.skeleton;
  const SkeletonMapping& m = rig.mapping;
  std::vector<Quat> r(s.num_joints());
  const auto pt = [&](int part) { return pts[OwnPoint(m, part)]; };
  for (int j = 0; j < s.num_joints(); ++j) {
    const int parent = s.joints[j].parent;
    const Quat base = parent < 0 ? rig.to_canonical : r[parent];
    r[j] = base;
    const int p = rig.part_of_joint[j];
    if (p < 0) continue;
    if (p == kPelvis) {
      // Up: from the hips' centre to the spine; left: right hip to left.
      const Vec hips = 0.5 * (pt(kThigh[0]) + pt(kThigh[1]));
      const int spine = NextPointPart(m, pts, kPelvis, OwnPoint(m, kPelvis));
      const Vec up = (spine >= 0 ? pt(spine) : pts[j]) - hips;
      r[j] = FrameToCanonical(up, pt(kThigh[0]) - pt(kThigh[1]));
    } else if (p == kChest) {
      r[j] = FrameToCanonical(
          ShoulderCentre(m, pts) - pts[j],
          pt(PartIndex(P::kUpperArmL)) - pt(PartIndex(P::kUpperArmR)));
    } else if (rig.aim[p] >= 0) {
      const Vec want = CanonicalRestPosition(PartAt(rig.aim[p])) -
                       CanonicalRestPosition(PartAt(p));
      const int side = p == kFoot[0] ? 0 : p == kFoot[1] ? 1 : -1;
      if (side >= 0 && ankle_side[side].norm() > 0) {
        // The foot's twist from its ankle's plane, not from the leg above:
        // a tipless toe turns in the foot's frame (see AnkleSides).
        const Vec knee = CanonicalRestPosition(PartAt(kShin[side])) -
                         CanonicalRestPosition(PartAt(p));
        r[j] = AlignTwoDirections(rig.aim_offset[p], ankle_side[side], want,
                                  want.cross(knee));
        continue;
      }
      r[j] = (SwingBetween(base * rig.aim_offset[p], want) * base).normalized();
    } else if (p == kToe[0] || p == kToe[1]) {
      // The toe's tip points forward, level (the sole is under it).
      r[j] = (SwingBetween(base * rig.aim_offset[p], Vec::UnitZ()) * base)
                 .normalized();
    }
  }
  return r;
}

// Per foot: the foot's point, then every point that can be its sole (the
// toe's point, every joint below the foot joint and their end sites).
std::array<std::vector<int>, 2> SolePoints(const RetargetRig& rig) {
  const Skeleton& s = rig.skeleton;
  const int nj = s.num_joints();
  std::array<std::vector<int>, 2> out;
  for (int side = 0; side < 2; ++side) {
    const int foot = OwnPoint(rig.mapping, kFoot[side]);
    out[side] = {foot, OwnPoint(rig.mapping, kToe[side])};
    if (foot >= nj) continue;
    std::vector<bool> below(nj, false);
    below[foot] = true;
    for (int j = foot + 1; j < nj; ++j) {
      const int p = s.joints[j].parent;
      below[j] = p >= 0 && below[p];
      if (below[j]) out[side].push_back(j);
    }
    for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
      if (below[s.end_sites[e].parent])
        out[side].push_back(nj + static_cast<int>(e));
    }
  }
  return out;
}

// The height (along `turn`'s +Y) of a foot's point above its sole, and of
// the sole, in the points' units.
struct FootHeights {
  double ankle_above_sole = 0, sole = 0;
};
FootHeights MeasureFoot(const std::vector<Vec>& pts,
                        const std::vector<int>& sole, const Quat& turn) {
  const auto up = [&](int i) { return (turn * pts[i]).y(); };
  double low = up(sole[0]);
  for (int i : sole) low = std::min(low, up(i));
  return {up(sole[0]) - low, low};
}

// Where a joint at `joint` on the way from a carrier at `anchor` to a part
// should point its rest vector (of length `reach`): so that the part lands
// on the line from the anchor along `dir` (the source's direction from the
// anchor's part to that part), at the reach the joint allows; along `dir`
// itself when the line is out of reach.
Vec PathAim(const Vec& anchor, const Vec& joint, double reach, const Vec& dir) {
  if (dir.norm() < 1e-12) return dir;
  const Vec d = dir.normalized();
  const Vec e = joint - anchor;
  const double b = d.dot(e);
  const double disc = b * b - e.squaredNorm() + reach * reach;
  if (disc < 0) return d;
  return anchor + (b + std::sqrt(disc)) * d - joint;
}

// See RetargetRig::to_canonical.
Quat ToCanonical(const SkeletonMapping& m, const std::vector<Vec>& pts) {
  const Vec up = m.up();
  const Quat turn_up = Quat::FromTwoVectors(up, Vec::UnitY()).normalized();
  const auto pt = [&](BodyPart p) { return pts[OwnPoint(m, PartIndex(p))]; };
  const Vec body = pt(P::kHead) - pt(P::kPelvis);
  if (body.norm() < 1e-9 || body.dot(up) < 0.8 * body.norm()) return turn_up;
  Vec left =
      pt(P::kThighL) - pt(P::kThighR) + pt(P::kUpperArmL) - pt(P::kUpperArmR);
  left -= left.dot(up) * up;
  if (left.norm() < 1e-9) return turn_up;
  // The world axis nearest the rest pose's left.
  int axis = 0;
  for (int a = 1; a < 3; ++a) {
    if (std::abs(left[a]) > std::abs(left[axis])) axis = a;
  }
  const Vec snapped = Vec::Unit(axis) * (left[axis] < 0 ? -1.0 : 1.0);
  return FrameToCanonical(up, snapped);
}

// Fills path_aim, path_anchor and path_offset (see RetargetRig).
void FindPaths(RetargetRig* rig, const std::vector<Vec>& pts) {
  const Skeleton& s = rig->skeleton;
  const int nj = s.num_joints();
  std::vector<int> point_part(pts.size(), -1);
  for (int p = 0; p < kNumBodyParts; ++p) {
    const int pt = OwnPoint(rig->mapping, p);
    if (pt >= 0 && point_part[pt] < 0) point_part[pt] = p;
  }
  std::vector<std::vector<int>> kids(nj);  // points below each joint
  for (int j = 1; j < nj; ++j) kids[s.joints[j].parent].push_back(j);
  for (std::size_t e = 0; e < s.end_sites.size(); ++e)
    kids[s.end_sites[e].parent].push_back(nj + static_cast<int>(e));
  rig->path_aim.assign(nj, -1);
  rig->path_anchor.assign(nj, -1);
  rig->path_offset.assign(nj, Vec::Zero());
  for (int j = 1; j < nj; ++j) {
    if (rig->part_of_joint[j] >= 0) continue;
    int anchor = -1;
    for (int a = s.joints[j].parent; a >= 0 && anchor < 0;
         a = s.joints[a].parent)
      anchor = rig->part_of_joint[a];
    if (anchor < 0) continue;
    std::vector<int> queue = {j};  // breadth first
    int found = -1;
    for (std::size_t q = 0; q < queue.size() && found < 0; ++q) {
      if (queue[q] != j && point_part[queue[q]] >= 0) {
        found = queue[q];
        break;
      }
      if (queue[q] < nj) {
        for (int c : kids[queue[q]]) queue.push_back(c);
      }
    }
    if (found < 0 || (pts[found] - pts[j]).norm() < 1e-9) continue;
    rig->path_aim[j] = point_part[found];
    rig->path_anchor[j] = anchor;
    rig->path_offset[j] = pts[found] - pts[j];
  }
}

Status MissingParts(const SkeletonMapping& m) {
  std::string missing;
  for (int p = 0; p < kNumBodyParts; ++p) {
    if (m.parts[p].joint < 0)
      missing +=
          (missing.empty() ? "" : ", ") + std::string(BodyPartName(PartAt(p)));
  }
  return InvalidArgument(
      "the skeleton does not map onto the canonical body: "
      "missing parts " +
      missing);
}

// The world rotation of every source part at one frame, relative to the
// source's T-pose (canonical axes); parts without a joint follow their
// parent part.
std::array<Quat, kNumBodyParts> PartTurns(const RetargetRig& from,
                                          const std::vector<Quat>& world) {
  std::array<Quat, kNumBodyParts> q;
  for (int p = 0; p < kNumBodyParts; ++p) {
    const int j = from.carrier[p];
    if (j >= 0) {
      q[p] = (from.to_canonical * world[j] * from.tpose_world[j].conjugate())
                 .normalized();
    } else {
      const std::optional<BodyPart> parent = BodyPartParent(PartAt(p));
      q[p] = parent ? q[PartIndex(*parent)] : Quat::Identity();
    }
  }
  return q;
}

// One frame of the source: world rotations and points, file axes.
void SourceFrame(const Motion& m, int f, std::vector<Quat>* world,
                 std::vector<Vec>* pts) {
  ForwardKinematicsFrameWithEndSites(m.skeleton, &m.rotations[m.index(f, 0)],
                                     &m.translations[m.index(f, 0)],
                                     pts->data(), world->data());
}

// Per foot, in the foot joint's own axes: the normal of the plane of its
// toe and its knee seen from the ankle, (toe - ankle) x (knee - ankle); zero
// where unknown. From the rest pose where its ankle is bent, else summed
// over the frames of `motion` (may be null). Bone-local rigs (Bandai) rest
// with the shin and the foot in one line, and the smallest swing from the
// leg above (a 180 degree turn at Bandai's hip, about any axis) twisted the
// synth Bandai's feet 90 degrees: its tipless toes, turning in that frame,
// swung a target's toe tips sideways (bandai -> mixamo 3.19 % of the leg).
std::array<Vec, 2> AnkleSides(const RetargetRig& rig,
                              const std::vector<Vec>& rest,
                              const Motion* motion) {
  const Skeleton& s = rig.skeleton;
  const SkeletonMapping& m = rig.mapping;
  const int nj = s.num_joints();
  std::array<Vec, 2> out = {Vec::Zero(), Vec::Zero()};
  std::array<std::array<int, 3>, 2> at{};  // ankle joint, toe, knee points
  std::array<bool, 2> open = {false, false};
  const auto plane = [](const std::vector<Vec>& x,
                        const std::array<int, 3>& i) {
    return Vec((x[i[1]] - x[i[0]]).cross(x[i[2]] - x[i[0]]));
  };
  for (int side = 0; side < 2; ++side) {
    const int foot = rig.carrier[kFoot[side]], aim = rig.aim[kFoot[side]];
    if (foot < 0 || aim < 0) continue;
    at[side] = {foot, OwnPoint(m, aim), OwnPoint(m, kShin[side])};
    if (at[side][2] < 0) continue;
    const Vec n = plane(rest, at[side]);
    const double size = (rest[at[side][1]] - rest[foot]).norm() *
                        (rest[at[side][2]] - rest[foot]).norm();
    if (n.norm() >= 0.1 * size && size > 0) {
      out[side] = n.normalized();
    } else {
      open[side] = true;
    }
  }
  if (motion == nullptr || motion->num_frames == 0 ||
      motion->num_joints() != nj || !(open[0] || open[1])) {
    return out;
  }
  std::array<Vec, 2> sum = {Vec::Zero(), Vec::Zero()};
  std::vector<Quat> world(nj);
  std::vector<Vec> pts(nj + s.end_sites.size());
  for (int f = 0; f < motion->num_frames; ++f) {
    SourceFrame(*motion, f, &world, &pts);
    for (int side = 0; side < 2; ++side) {
      if (open[side])
        sum[side] += world[at[side][0]].conjugate() * plane(pts, at[side]);
    }
  }
  for (int side = 0; side < 2; ++side) {
    if (open[side] && sum[side].norm() > 1e-12)
      out[side] = sum[side].normalized();
  }
  return out;
}

// Per foot, frame by frame: the ankle (canonical axes) and the sole's
// height (its lowest point), leg lengths of the rig.
struct FootTracks {
  std::array<std::vector<Vec>, 2> ankle;
  std::array<std::vector<double>, 2> sole;
};
FootTracks MakeFootTracks(const Motion& motion, const RetargetRig& rig) {
  FootTracks out;
  const int nj = motion.num_joints();
  std::vector<Quat> world(nj);
  std::vector<Vec> pts(nj + motion.skeleton.end_sites.size());
  const double scale = rig.leg_units > 0 ? 1.0 / rig.leg_units : 1.0;
  for (int f = 0; f < motion.num_frames; ++f) {
    SourceFrame(motion, f, &world, &pts);
    for (int side = 0; side < 2; ++side) {
      out.ankle[side].push_back(scale *
                                (rig.to_canonical * pts[rig.sole[side][0]]));
      out.sole[side].push_back(
          scale * MeasureFoot(pts, rig.sole[side], rig.to_canonical).sole);
    }
  }
  return out;
}

// One frame on the target before placement (canonical axes, the root at
// its rest offset): world rotations `g` and the points of joints and end
// sites `pts`, from the source's part turns `q` and part points `sp` (target
// units).
void TransferFrame(const RetargetRig& from, const RetargetRig& onto,
                   const std::array<Quat, kNumBodyParts>& q,
                   const std::array<Vec, kNumBodyParts>& sp,
                   std::vector<Quat>* g, std::vector<Vec>* pts) {
  const Skeleton& ts = onto.skeleton;
  const int nj = ts.num_joints();
  std::vector<Quat>& gw = *g;
  std::vector<Vec>& pw = *pts;
  // Rotations, parents first: carriers from their part, joints on the way
  // to a part aimed at it, the rest at rest.
  for (int j = 0; j < nj; ++j) {
    const int parent = ts.joints[j].parent;
    pw[j] = parent < 0 ? Vec(onto.to_canonical * ts.joints[0].offset)
                       : Vec(pw[parent] + gw[parent] * ts.joints[j].offset);
    const int p = onto.part_of_joint[j];
    if (p < 0) {
      gw[j] = parent < 0 ? onto.to_canonical : gw[parent];
      const int c = onto.path_aim[j];
      if (c >= 0) {
        const int a = onto.path_anchor[j];
        // The segment from the carrier's part turns as the source's turns
        // beyond its carrier (rigid there: rigid here). Measured against
        // the source's direction taken as it is: real CMU (131_01) onto
        // Bandai and back 6.1 % -> see docs/retarget.md.
        const Vec src_rest = q[a] * (from.tpose_parts[c] - from.tpose_parts[a]);
        const Quat extra = SwingBetween(src_rest, sp[c] - sp[a]);
        const Vec dir =
            extra * (q[a] * (onto.tpose_parts[c] - onto.tpose_parts[a]));
        const Vec want = PathAim(pw[onto.carrier[a]], pw[j],
                                 onto.path_offset[j].norm(), dir);
        gw[j] = (SwingBetween(gw[j] * onto.path_offset[j], want) * gw[j])
                    .normalized();
      }
      continue;
    }
    gw[j] = q[p] * onto.tpose_world[j];
    const int a = onto.aim[p];
    if (a >= 0 && !(from.carrier[p] >= 0 && from.aim[p] == a)) {
      gw[j] = SwingBetween(gw[j] * onto.aim_offset[p], sp[a] - sp[p]) * gw[j];
    }
    gw[j].normalize();
  }
  for (std::size_t e = 0; e < ts.end_sites.size(); ++e) {
    const EndSite& site = ts.end_sites[e];
    pw[nj + e] = pw[site.parent] + gw[site.parent] * site.offset;
  }
}

// One source frame: part turns from the T-pose and part points, canonical
// axes scaled by k into target units.
void SourceParts(const Motion& source, const RetargetRig& from, int f, double k,
                 std::vector<Quat>* sworld, std::vector<Vec>* spts,
                 std::array<Quat, kNumBodyParts>* q,
                 std::array<Vec, kNumBodyParts>* sp) {
  SourceFrame(source, f, sworld, spts);
  *q = PartTurns(from, *sworld);
  *sp = PartPositions(from.mapping, spts->data());
  for (Vec& v : *sp) v = k * (from.to_canonical * v);
}

// How far to lift the target so that its soles stand where the source's
// stand (scaled): the mean, over the frames each foot is in contact (every
// frame when none is), of how much higher the target's ankle stands above
// its sole than the source's. The feet's poses, not the rest's, decide:
// CMU's long foot pointed as the default's stands on its toes.
double GroundLift(const Motion& source, const RetargetRig& from,
                  const RetargetRig& onto, double k,
                  const std::array<std::vector<bool>, 2>& contacts) {
  std::vector<Quat> sworld(source.num_joints()), g(onto.skeleton.num_joints());
  std::vector<Vec> spts(source.num_joints() + source.skeleton.end_sites.size());
  std::vector<Vec> tpts(onto.skeleton.num_joints() +
                        onto.skeleton.end_sites.size());
  std::array<Quat, kNumBodyParts> q;
  std::array<Vec, kNumBodyParts> sp;
  for (int pass = 0; pass < 2; ++pass) {
    double sum = 0;
    int count = 0;
    for (int f = 0; f < source.num_frames; ++f) {
      const bool any = contacts[0][f] || contacts[1][f];
      if (pass == 0 && !any) continue;
      SourceParts(source, from, f, k, &sworld, &spts, &q, &sp);
      TransferFrame(from, onto, q, sp, &g, &tpts);
      for (int side = 0; side < 2; ++side) {
        if (pass == 0 && !contacts[side][f]) continue;
        sum += MeasureFoot(tpts, onto.sole[side], Quat::Identity())
                   .ankle_above_sole -
               k * MeasureFoot(spts, from.sole[side], from.to_canonical)
                       .ankle_above_sole;
        ++count;
      }
    }
    if (count > 0) return sum / count;
  }
  return 0;
}

}  // namespace

namespace {

Result<RetargetRig> BuildRetargetRig(const Skeleton& skeleton,
                                     const SkeletonMapping& mapping,
                                     const Motion* motion) {
  if (!mapping.complete()) return MissingParts(mapping);
  if (mapping.num_joints != skeleton.num_joints()) {
    return InvalidArgument(
        "the skeleton mapping was made for another skeleton");
  }
  RetargetRig rig;
  rig.skeleton = skeleton;
  rig.mapping = mapping;
  const int nj = skeleton.num_joints();
  const std::vector<Vec> pts = RestPoints(skeleton);
  rig.to_canonical = ToCanonical(mapping, pts);
  rig.part_of_joint.assign(nj, -1);
  for (int p = 0; p < kNumBodyParts; ++p) {
    const int pt = OwnPoint(mapping, p);
    rig.carrier[p] = pt >= 0 && pt < nj && rig.part_of_joint[pt] < 0 ? pt : -1;
    if (rig.carrier[p] >= 0) rig.part_of_joint[pt] = p;
    rig.aim[p] = -1;
    rig.aim_offset[p] = Vec::Zero();
    if (rig.carrier[p] < 0 || p == kPelvis || p == kChest) continue;
    rig.aim[p] = NextPointPart(mapping, pts, p, pt);
    if (rig.aim[p] >= 0)
      rig.aim_offset[p] = pts[OwnPoint(mapping, rig.aim[p])] - pts[pt];
    if (p == kToe[0] || p == kToe[1])
      rig.aim_offset[p] = TipOffset(skeleton, pts, pt);
  }
  FindPaths(&rig, pts);
  for (int j = 0; j < nj; ++j) {
    if (rig.part_of_joint[j] < 0 && rig.path_aim[j] < 0)
      rig.kept_at_rest.push_back(skeleton.joints[j].name);
  }
  const int pelvis = rig.carrier[kPelvis];
  rig.mover = pelvis;
  if (pelvis > 0 && skeleton.joints[pelvis].num_position_channels() == 0)
    rig.mover = 0;
  if (pelvis < 0) return MissingParts(mapping);
  rig.tpose_world = CalibrateTPose(rig, pts, AnkleSides(rig, pts, motion));
  double legs = 0;
  for (int side = 0; side < 2; ++side) {
    const Vec& t = pts[OwnPoint(mapping, kThigh[side])];
    const Vec& s = pts[OwnPoint(mapping, kShin[side])];
    const Vec& f = pts[OwnPoint(mapping, kFoot[side])];
    legs += 0.5 * ((s - t).norm() + (f - s).norm());
  }
  if (!(legs > 0) || !std::isfinite(legs)) {
    return InvalidArgument("the skeleton's legs have no length");
  }
  rig.leg_units = legs;
  rig.sole = SolePoints(rig);
  const std::vector<Vec> posed =
      PosedPoints(skeleton, rig.tpose_world, Vec::Zero());
  rig.tpose_parts = PartPositions(mapping, posed.data());
  return rig;
}

}  // namespace

Result<RetargetRig> MakeRetargetRig(const Skeleton& skeleton,
                                    const SkeletonMapping& mapping) {
  return BuildRetargetRig(skeleton, mapping, nullptr);
}

Result<RetargetRig> MakeRetargetRig(const Motion& motion,
                                    const std::string& what,
                                    const MapOptions& options) {
  Result<SkeletonMapping> mapping = motion.num_frames > 0
                                        ? MapSkeleton(motion, options)
                                        : MapSkeleton(motion.skeleton, options);
  if (!mapping.ok()) {
    return Status(mapping.status().code(),
                  what + " skeleton: " + mapping.status().message());
  }
  Result<RetargetRig> rig =
      BuildRetargetRig(motion.skeleton, *mapping, &motion);
  if (!rig.ok()) {
    return Status(rig.status().code(),
                  what + " skeleton: " + rig.status().message());
  }
  return rig;
}

std::array<std::vector<bool>, 2> FootContacts(const Motion& motion,
                                              const RetargetRig& rig) {
  const FootTracks t = MakeFootTracks(motion, rig);
  return {DetectContacts(t.ankle[0], motion.fps),
          DetectContacts(t.ankle[1], motion.fps)};
}

FootFigures MeasureFeet(const Motion& motion, const RetargetRig& rig,
                        const std::array<std::vector<bool>, 2>& given) {
  const FootTracks t = MakeFootTracks(motion, rig);
  std::array<std::vector<bool>, 2> contacts = given;
  for (int side = 0; side < 2; ++side) {
    if (contacts[side].empty())
      contacts[side] = DetectContacts(t.ankle[side], motion.fps);
  }
  FootFigures out;
  double height = 0;
  int n = 0;
  for (int side = 0; side < 2; ++side) {
    out.slide += 0.5 * ContactSlide(t.ankle[side], contacts[side], motion.fps);
    for (std::size_t f = 0; f < t.sole[side].size(); ++f) {
      if (f < contacts[side].size() && contacts[side][f]) {
        height += t.sole[side][f];
        ++n;
      }
    }
  }
  out.height = n > 0 ? height / n : 0;
  return out;
}

Result<Motion> Retarget(const Motion& source, const RetargetRig& from,
                        const RetargetRig& onto, const RetargetOptions& options,
                        RetargetReport* report) {
  if (source.num_joints() != from.skeleton.num_joints()) {
    return InvalidArgument("the source rig was made for another skeleton");
  }
  const Skeleton& ts = onto.skeleton;
  const int nj = ts.num_joints();
  const double k = onto.leg_units / from.leg_units;
  const std::array<std::vector<bool>, 2> contacts = FootContacts(source, from);
  const Vec lift = options.match_ground
                       ? Vec(0, GroundLift(source, from, onto, k, contacts), 0)
                       : Vec::Zero();
  std::array<std::vector<double>, 2> weights;
  const int ramp = std::max(1, static_cast<int>(std::lround(0.1 * source.fps)));
  for (int side = 0; side < 2; ++side)
    weights[side] = ContactWeights(contacts[side], ramp);

  Motion out;
  out.skeleton = ts;
  out.fps = source.fps;
  out.Resize(source.num_frames);
  std::vector<bool> moved(nj, false);
  for (int j = 0; j < nj; ++j) {
    const int p = ts.joints[j].parent;
    moved[j] = j == onto.mover || (p >= 0 && moved[p]);
  }
  const int sj = source.num_joints();
  std::vector<Quat> sworld(sj), g(nj);
  std::vector<Vec> spts(sj + source.skeleton.end_sites.size());
  std::vector<Vec> tpts(nj + ts.end_sites.size());
  std::vector<Quat> local(nj);
  const Quat to_file = onto.to_canonical.conjugate();
  for (int f = 0; f < source.num_frames; ++f) {
    std::array<Quat, kNumBodyParts> q;
    std::array<Vec, kNumBodyParts> sp;
    SourceParts(source, from, f, k, &sworld, &spts, &q, &sp);
    TransferFrame(from, onto, q, sp, &g, &tpts);
    std::vector<Vec>& pts = tpts;
    // Placement: the hips' centre where the source's is, scaled.
    const auto point = [&](int part) {
      return pts[OwnPoint(onto.mapping, part)];
    };
    const Vec hips = 0.5 * (point(kThigh[0]) + point(kThigh[1]));
    const Vec want = 0.5 * (sp[kThigh[0]] + sp[kThigh[1]]) + lift;
    const Vec shift = want - hips;
    for (int j = 0; j < nj; ++j) {
      if (moved[j]) pts[j] += shift;
    }
    if (options.plant_feet) {
      const Vec bend = q[kPelvis] * Vec::UnitX();
      for (int j = 1; j < nj; ++j)
        local[j] = g[ts.joints[j].parent].conjugate() * g[j];
      bool changed = false;
      for (int side = 0; side < 2; ++side) {
        const double w = weights[side][f];
        if (w <= 0) continue;
        const int thigh = onto.carrier[kThigh[side]];
        const int shin = onto.carrier[kShin[side]];
        const Vec& ankle = point(kFoot[side]);
        const Vec target = ankle + w * (sp[kFoot[side]] + lift - ankle);
        const TwoBoneTurns t =
            SolveTwoBoneIk(pts[thigh], pts[shin], ankle, target, bend);
        g[thigh] = (t.upper * g[thigh]).normalized();
        g[shin] = (t.upper * t.lower * g[shin]).normalized();
        changed = true;
      }
      if (changed) {
        for (int j = 1; j < nj; ++j) {
          const int parent = ts.joints[j].parent;
          if (onto.part_of_joint[j] < 0) g[j] = g[parent] * local[j];
          if (j != onto.mover)
            pts[j] = pts[parent] + g[parent] * ts.joints[j].offset;
        }
      }
    }
    // Locals, file axes (the canonical turn cancels between parent and child).
    for (int j = 0; j < nj; ++j) {
      const int parent = ts.joints[j].parent;
      out.rotation(f, j) = parent < 0
                               ? (to_file * g[j]).normalized()
                               : (g[parent].conjugate() * g[j]).normalized();
    }
    out.translation(f, 0) = to_file * pts[0];
    if (onto.mover > 0) {
      const int parent = ts.joints[onto.mover].parent;
      out.translation(f, onto.mover) =
          g[parent].conjugate() * (pts[onto.mover] - pts[parent]);
    }
  }
  if (report != nullptr) {
    report->scale = k;
    report->kept_at_rest = onto.kept_at_rest;
    report->contact_frames = 0;
    for (int f = 0; f < source.num_frames; ++f)
      report->contact_frames += contacts[0][f] || contacts[1][f] ? 1 : 0;
    report->source = MeasureFeet(source, from, contacts);
    report->output = MeasureFeet(out, onto, contacts);
  }
  return out;
}

double MeanPartDistance(const Motion& a, const Motion& b,
                        const RetargetRig& rig) {
  const int n = std::min(a.num_frames, b.num_frames);
  if (n == 0 || a.num_joints() != rig.skeleton.num_joints() ||
      b.num_joints() != rig.skeleton.num_joints()) {
    return std::nan("");
  }
  const int nj = rig.skeleton.num_joints();
  std::vector<Quat> world(nj);
  std::vector<Vec> pa(nj + rig.skeleton.end_sites.size()), pb(pa.size());
  double sum = 0;
  for (int f = 0; f < n; ++f) {
    SourceFrame(a, f, &world, &pa);
    SourceFrame(b, f, &world, &pb);
    const auto xa = PartPositions(rig.mapping, pa.data());
    const auto xb = PartPositions(rig.mapping, pb.data());
    for (int p = 0; p < kNumBodyParts; ++p) sum += (xa[p] - xb[p]).norm();
  }
  return sum / (static_cast<double>(n) * kNumBodyParts) / rig.leg_units;
}

}  // namespace mocapdb
