#include "engine/model/features.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "engine/motion/motion_ops.h"

namespace mocapdb {
namespace {

// Rotation about +Y by `angle` applied to a ground-plane vector (x, z):
// R_y(a) maps +Z to (sin a, 0, cos a).
inline Eigen::Vector3d TurnY(const Eigen::Vector3d& v, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c * v.x() + s * v.z(), v.y(), -s * v.x() + c * v.z()};
}

double WrapAngle(double a) {
  while (a > M_PI) a -= 2 * M_PI;
  while (a < -M_PI) a += 2 * M_PI;
  return a;
}

// Facing of a frame's body: the hips' and shoulders' left-minus-right axis
// on the ground, crossed with up; radians from +Z towards +X. NaN when the
// body gives no axis (all four points stacked).
double FacingAngle(const BodyTrack& t, int f) {
  const Eigen::Vector3d across = (t.at(f, PartIndex(BodyPart::kThighL)) -
                                  t.at(f, PartIndex(BodyPart::kThighR))) +
                                 (t.at(f, PartIndex(BodyPart::kUpperArmL)) -
                                  t.at(f, PartIndex(BodyPart::kUpperArmR)));
  const double ax = across.x(), az = across.z();
  if (ax * ax + az * az < 1e-12) return std::nan("");
  return std::atan2(-az, ax);  // forward = across x up = (-az, 0, ax)
}

std::array<int, kNumBones> MakeBoneParents() {
  std::array<int, kNumBones> parents{};
  for (int b = 0; b < kNumBones; ++b) {
    parents[b] = PartIndex(*BodyPartParent(PartAt(BoneChildPart(b))));
  }
  return parents;
}

const std::array<int, kNumBones>& BoneParents() {
  static const std::array<int, kNumBones> parents = MakeBoneParents();
  return parents;
}

// Units per leg length of a take: its mean thigh -> shin -> foot length
// over frames and sides, times the canonical leg's ratio to it. `fallback`
// when the bones have no length.
double LegUnitsFromBones(
    const std::vector<std::array<Eigen::Vector3d, kNumBodyParts>>& frames,
    double fallback) {
  static const double canonical_ratio = [] {
    const auto at = [](BodyPart b) { return CanonicalRestPosition(b); };
    return kCanonicalLegLengthM /
           ((at(BodyPart::kShinL) - at(BodyPart::kThighL)).norm() +
            (at(BodyPart::kFootL) - at(BodyPart::kShinL)).norm());
  }();
  double sum = 0;
  for (const auto& p : frames) {
    for (const auto& [thigh, shin, foot] :
         {std::array<BodyPart, 3>{BodyPart::kThighL, BodyPart::kShinL,
                                  BodyPart::kFootL},
          std::array<BodyPart, 3>{BodyPart::kThighR, BodyPart::kShinR,
                                  BodyPart::kFootR}}) {
      sum += 0.5 * ((p[PartIndex(shin)] - p[PartIndex(thigh)]).norm() +
                    (p[PartIndex(foot)] - p[PartIndex(shin)]).norm());
    }
  }
  const double units =
      frames.empty() ? 0 : canonical_ratio * sum / frames.size();
  return units > 0 && std::isfinite(units) ? units : fallback;
}

Eigen::Vector3d RestDirection(int bone) {
  return (CanonicalisedRestParts()[BoneChildPart(bone)] -
          CanonicalisedRestParts()[BoneParentPart(bone)])
      .normalized();
}

}  // namespace

int BoneParentPart(int bone) { return BoneParents()[bone]; }

const std::array<Eigen::Vector3d, kNumBodyParts>& CanonicalisedRestParts() {
  static const std::array<Eigen::Vector3d, kNumBodyParts> rest = [] {
    std::array<Eigen::Vector3d, kNumBodyParts> r;
    for (int p = 0; p < kNumBodyParts; ++p)
      r[p] = CanonicalRestPosition(PartAt(p));
    CanonicaliseParts(r.data());
    return r;
  }();
  return rest;
}

void CanonicaliseParts(Eigen::Vector3d* p) {
  static const double lower = RestFractionBetween(
      BodyPart::kSpineLower, BodyPart::kPelvis, BodyPart::kSpineUpper);
  static const double mid = RestFractionBetween(
      BodyPart::kSpineMid, BodyPart::kPelvis, BodyPart::kSpineUpper);
  static const double clavicle = RestFractionBetween(
      BodyPart::kClavicleL, BodyPart::kSpineUpper, BodyPart::kUpperArmL);
  // The neck's share of the shoulders -> neck -> head reach at rest.
  static const double neck_share = [] {
    const Eigen::Vector3d shoulders =
        0.5 * (CanonicalRestPosition(BodyPart::kUpperArmL) +
               CanonicalRestPosition(BodyPart::kUpperArmR));
    const Eigen::Vector3d neck = CanonicalRestPosition(BodyPart::kNeck);
    const double a = (neck - shoulders).norm();
    const double b = (CanonicalRestPosition(BodyPart::kHead) - neck).norm();
    return a / (a + b);
  }();
  const auto at = [&](BodyPart b) -> Eigen::Vector3d& {
    return p[PartIndex(b)];
  };
  const Eigen::Vector3d hips =
      0.5 * (at(BodyPart::kThighL) + at(BodyPart::kThighR));
  const Eigen::Vector3d shoulders =
      0.5 * (at(BodyPart::kUpperArmL) + at(BodyPart::kUpperArmR));
  const Eigen::Vector3d raw_neck = at(BodyPart::kNeck);
  const Eigen::Vector3d raw_head = at(BodyPart::kHead);
  at(BodyPart::kPelvis) = hips;
  at(BodyPart::kSpineUpper) = shoulders;
  at(BodyPart::kSpineLower) = hips + lower * (shoulders - hips);
  at(BodyPart::kSpineMid) = hips + mid * (shoulders - hips);
  at(BodyPart::kClavicleL) =
      shoulders + clavicle * (at(BodyPart::kUpperArmL) - shoulders);
  at(BodyPart::kClavicleR) =
      shoulders + clavicle * (at(BodyPart::kUpperArmR) - shoulders);
  // The neck continues the spine; the head lies along the skeleton's own
  // neck -> head bone. Where the head joint sits relative to the shoulders
  // is a convention (UE's is 3 cm behind them, 18 degrees off the default's)
  // but that bone's direction is the head's pitch in every convention.
  const double reach = (raw_head - shoulders).norm();
  Eigen::Vector3d up = shoulders - hips;
  up = up.norm() > 1e-9 ? Eigen::Vector3d(up.normalized())
                        : Eigen::Vector3d::UnitY();
  Eigen::Vector3d along = raw_head - raw_neck;
  if (along.norm() < 1e-6 * std::max(reach, 1e-9)) along = raw_head - shoulders;
  along = along.norm() > 1e-12 ? Eigen::Vector3d(along.normalized()) : up;
  at(BodyPart::kNeck) = shoulders + neck_share * reach * up;
  at(BodyPart::kHead) = at(BodyPart::kNeck) + (1 - neck_share) * reach * along;
}

int WindowSpec::frames() const {
  return static_cast<int>(std::lround(window_s * fps));
}
int WindowSpec::keyframes() const {
  return std::max(2, static_cast<int>(std::lround(window_s * keyframes_per_s)));
}
int WindowSpec::min_frames() const {
  return std::max(3, static_cast<int>(std::lround(min_window_s * fps)));
}
int WindowSpec::KeyframesFor(int n) const {
  const int kf = static_cast<int>(std::lround(n / fps * keyframes_per_s));
  return std::clamp(std::min(kf, n - 1), 2, keyframes());
}
std::vector<int> WindowSpec::ClassFrames() const {
  std::vector<int> out;
  const int lo = std::min(min_frames(), frames());
  for (double w = window_s;; w /= 2) {
    const int n = static_cast<int>(std::lround(w * fps));
    if (n < lo) break;
    out.push_back(n);
  }
  if (out.empty() || out.back() != lo) out.push_back(lo);
  return out;
}
int WindowSpec::ClassFor(int clip_frames) const {
  for (int n : ClassFrames()) {
    if (n <= clip_frames) return n;
  }
  return 0;
}

Result<BodyTrack> MakeBodyTrack(const Motion& motion,
                                const SkeletonMapping& mapping) {
  if (!mapping.complete()) {
    return InvalidArgument("the skeleton mapping is incomplete");
  }
  if (mapping.num_joints != motion.num_joints()) {
    return InvalidArgument(
        "the skeleton mapping was made for another "
        "skeleton (" +
        std::to_string(mapping.num_joints) +
        " joints, the "
        "motion has " +
        std::to_string(motion.num_joints()) + ")");
  }
  if (!(mapping.leg_length > 0) || !std::isfinite(mapping.leg_length)) {
    return InvalidArgument("the skeleton mapping has no leg length");
  }
  BodyTrack t;
  t.fps = motion.fps;
  t.num_frames = motion.num_frames;
  const Eigen::Matrix3d to_y_up =
      Eigen::Quaterniond::FromTwoVectors(mapping.up(), Eigen::Vector3d::UnitY())
          .toRotationMatrix();
  const auto world = ComputePartPositions(motion, mapping);
  // Leg lengths from the thigh and shin bones alone (scaled to the whole
  // canonical leg): the ankle's height above the ground depends on where a
  // convention puts the foot joint and toe, and moved the standing pelvis
  // height by up to 0.08 leg lengths between conventions.
  const double units_per_leg = LegUnitsFromBones(world, mapping.leg_length);
  t.units_per_leg = units_per_leg;
  t.cm_per_leg = mapping.units_to_m > 0
                     ? units_per_leg * mapping.units_to_m * 100
                     : kCanonicalLegLengthM * 100;
  const double scale = 1.0 / units_per_leg;
  t.parts.reserve(world.size() * kNumBodyParts);
  for (const auto& frame : world) {
    const std::size_t at = t.parts.size();
    for (const Eigen::Vector3d& p : frame)
      t.parts.push_back(scale * to_y_up * p);
    CanonicaliseParts(&t.parts[at]);
  }
  return t;
}

PreparedTake PrepareTake(const BodyTrack& track) {
  PreparedTake t;
  const int n = track.num_frames;
  t.num_frames = n;
  t.fps = track.fps;
  t.track = track;
  t.rows.assign(static_cast<std::size_t>(n) * kFeatureDim, 0.0f);
  t.heading.assign(n, 0.0);
  // Heading, unwrapped; frames without a facing keep the previous one.
  double previous = 0;
  bool have = false;
  for (int f = 0; f < n; ++f) {
    const double raw = FacingAngle(track, f);
    if (std::isnan(raw)) {
      t.heading[f] = previous;
      continue;
    }
    t.heading[f] = have ? previous + WrapAngle(raw - previous) : raw;
    previous = t.heading[f];
    if (!have) {
      for (int g = 0; g < f; ++g) t.heading[g] = t.heading[f];
      have = true;
    }
  }
  const auto& parents = BoneParents();
  std::array<double, kNumBones> length_sum{};
  const int pelvis = PartIndex(BodyPart::kPelvis);
  for (int f = 0; f < n; ++f) {
    float* row = &t.rows[static_cast<std::size_t>(f) * kFeatureDim];
    const double h = t.heading[f];
    const Eigen::Vector3d& p = track.at(f, pelvis);
    row[kFeatureHeight] = static_cast<float>(p.y());
    // World ground position and heading; ExtractWindow makes them relative.
    row[kFeatureGround] = static_cast<float>(p.x());
    row[kFeatureGround + 1] = static_cast<float>(p.z());
    row[kFeatureHeading] = static_cast<float>(h);
    for (int bone = 0; bone < kNumBones; ++bone) {
      const Eigen::Vector3d v =
          track.at(f, BoneChildPart(bone)) - track.at(f, parents[bone]);
      const double len = v.norm();
      length_sum[bone] += len;
      const Eigen::Vector3d dir =
          len > 1e-6 ? TurnY(v / len, -h) : RestDirection(bone);
      for (int k = 0; k < 3; ++k) {
        row[kFeatureBones + 3 * bone + k] = static_cast<float>(dir[k]);
      }
    }
  }
  for (int bone = 0; bone < kNumBones; ++bone) {
    t.bone_lengths[bone] =
        n > 0 ? length_sum[bone] / n : CanonicalBoneLengths()[bone];
  }
  return t;
}

Result<PreparedTake> PrepareMotion(const Motion& motion, double fps,
                                   const SkeletonMapping* mapping,
                                   const MapOptions& options) {
  SkeletonMapping made;
  if (mapping == nullptr) {
    Result<SkeletonMapping> m = MapSkeleton(motion, options);
    if (!m.ok()) return m.status();
    made = std::move(*m);
    mapping = &made;
  }
  Result<Motion> resampled = Resample(motion, fps);
  if (!resampled.ok()) return resampled.status();
  Result<BodyTrack> track = MakeBodyTrack(*resampled, *mapping);
  if (!track.ok()) return track.status();
  return PrepareTake(*track);
}

void ExtractWindow(const PreparedTake& t, int start, int num_frames,
                   float* out) {
  std::copy_n(t.row(start), static_cast<std::size_t>(num_frames) * kFeatureDim,
              out);
  const float* first = t.row(start);
  const double x0 = first[kFeatureGround], z0 = first[kFeatureGround + 1];
  const double h0 = t.heading[start];
  const double c = std::cos(h0), s = std::sin(h0);
  for (int i = 0; i < num_frames; ++i) {
    float* row = out + static_cast<std::size_t>(i) * kFeatureDim;
    // The turn by -h0 of (dx, dz), as TurnY does.
    const double dx = row[kFeatureGround] - x0,
                 dz = row[kFeatureGround + 1] - z0;
    row[kFeatureGround] = static_cast<float>(c * dx - s * dz);
    row[kFeatureGround + 1] = static_cast<float>(s * dx + c * dz);
    row[kFeatureHeading] = static_cast<float>(t.heading[start + i] - h0);
  }
}

std::vector<int> WindowStarts(int take_frames, int window_frames, int stride) {
  std::vector<int> starts;
  if (take_frames < window_frames || window_frames <= 0 || stride <= 0) {
    return starts;
  }
  const int last = take_frames - window_frames;
  for (int s = 0; s <= last; s += stride) starts.push_back(s);
  if (starts.back() != last) starts.push_back(last);
  return starts;
}

void PositionsFromFeatures(const float* rows, int num_frames, double,
                           const std::array<double, kNumBones>& lengths,
                           Eigen::Vector3d* out) {
  const auto& parents = BoneParents();
  for (int f = 0; f < num_frames; ++f) {
    const float* row = rows + static_cast<std::size_t>(f) * kFeatureDim;
    Eigen::Vector3d* parts = out + static_cast<std::size_t>(f) * kNumBodyParts;
    const double heading = row[kFeatureHeading];
    parts[0] = {row[kFeatureGround], row[kFeatureHeight],
                row[kFeatureGround + 1]};
    for (int bone = 0; bone < kNumBones; ++bone) {
      Eigen::Vector3d d(row[kFeatureBones + 3 * bone],
                        row[kFeatureBones + 3 * bone + 1],
                        row[kFeatureBones + 3 * bone + 2]);
      const double norm = d.norm();
      d = norm > 1e-9 ? Eigen::Vector3d(d / norm) : RestDirection(bone);
      parts[BoneChildPart(bone)] =
          parts[parents[bone]] + lengths[bone] * TurnY(d, heading);
    }
  }
}

std::vector<Eigen::Vector3d> WindowTruth(const PreparedTake& t, int start,
                                         int num_frames) {
  std::vector<Eigen::Vector3d> out(static_cast<std::size_t>(num_frames) *
                                   kNumBodyParts);
  Eigen::Vector3d origin = t.track.at(start, PartIndex(BodyPart::kPelvis));
  origin.y() = 0;
  const double h0 = t.heading[start];
  for (int f = 0; f < num_frames; ++f) {
    for (int p = 0; p < kNumBodyParts; ++p) {
      out[static_cast<std::size_t>(f) * kNumBodyParts + p] =
          TurnY(t.track.at(start + f, p) - origin, -h0);
    }
  }
  return out;
}

void PoseFromFeatures(const float* rows, int num_frames,
                      const std::array<double, kNumBones>& lengths,
                      Eigen::Vector3d* out) {
  const auto& parents = BoneParents();
  for (int f = 0; f < num_frames; ++f) {
    const float* row = rows + static_cast<std::size_t>(f) * kFeatureDim;
    Eigen::Vector3d* parts = out + static_cast<std::size_t>(f) * kNumBodyParts;
    parts[0] = Eigen::Vector3d::Zero();
    for (int bone = 0; bone < kNumBones; ++bone) {
      Eigen::Vector3d d(row[kFeatureBones + 3 * bone],
                        row[kFeatureBones + 3 * bone + 1],
                        row[kFeatureBones + 3 * bone + 2]);
      const double norm = d.norm();
      d = norm > 1e-9 ? Eigen::Vector3d(d / norm) : RestDirection(bone);
      parts[BoneChildPart(bone)] = parts[parents[bone]] + lengths[bone] * d;
    }
  }
}

std::vector<Eigen::Vector3d> PoseTruth(const PreparedTake& t, int start,
                                       int num_frames) {
  std::vector<Eigen::Vector3d> out(static_cast<std::size_t>(num_frames) *
                                   kNumBodyParts);
  const int pelvis = PartIndex(BodyPart::kPelvis);
  for (int f = 0; f < num_frames; ++f) {
    const Eigen::Vector3d origin = t.track.at(start + f, pelvis);
    for (int p = 0; p < kNumBodyParts; ++p) {
      out[static_cast<std::size_t>(f) * kNumBodyParts + p] =
          TurnY(t.track.at(start + f, p) - origin, -t.heading[start + f]);
    }
  }
  return out;
}

void MirrorFeatureRows(float* rows, int num_frames) {
  static const std::array<int, kNumBones> partner = [] {
    std::array<int, kNumBones> m{};
    for (int b = 0; b < kNumBones; ++b) {
      m[b] = PartIndex(MirrorPart(PartAt(BoneChildPart(b)))) - 1;
    }
    return m;
  }();
  for (int f = 0; f < num_frames; ++f) {
    float* row = rows + static_cast<std::size_t>(f) * kFeatureDim;
    row[kFeatureGround] = -row[kFeatureGround];
    row[kFeatureHeading] = -row[kFeatureHeading];
    float bones[3 * kNumBones];
    std::copy_n(row + kFeatureBones, 3 * kNumBones, bones);
    for (int b = 0; b < kNumBones; ++b) {
      const float* src = bones + 3 * partner[b];
      float* dst = row + kFeatureBones + 3 * b;
      dst[0] = -src[0];
      dst[1] = src[1];
      dst[2] = src[2];
    }
  }
}

void MirrorPreparedTake(PreparedTake* take) {
  MirrorFeatureRows(take->rows.data(), take->num_frames);
  for (double& h : take->heading) h = -h;
  const std::array<double, kNumBones> lengths = take->bone_lengths;
  for (int b = 0; b < kNumBones; ++b) {
    take->bone_lengths[b] =
        lengths[PartIndex(MirrorPart(PartAt(BoneChildPart(b)))) - 1];
  }
}

const std::array<double, kNumBones>& CanonicalBoneLengths() {
  static const std::array<double, kNumBones> lengths = [] {
    std::array<double, kNumBones> l{};
    for (int b = 0; b < kNumBones; ++b) {
      l[b] = (CanonicalisedRestParts()[BoneChildPart(b)] -
              CanonicalisedRestParts()[BoneParentPart(b)])
                 .norm() /
             kCanonicalLegLengthM;
    }
    return l;
  }();
  return lengths;
}

FeatureStats ComputeFeatureStats(const float* x, std::int64_t rows, int dim) {
  FeatureStats s;
  std::vector<double> sum(dim, 0.0), sq(dim, 0.0);
  for (std::int64_t r = 0; r < rows; ++r) {
    const float* row = x + r * dim;
    for (int d = 0; d < dim; ++d) {
      sum[d] += row[d];
      sq[d] += static_cast<double>(row[d]) * row[d];
    }
  }
  s.mean.resize(dim);
  s.std.resize(dim);
  for (int d = 0; d < dim; ++d) {
    const double n = static_cast<double>(std::max<std::int64_t>(rows, 1));
    const double mean = sum[d] / n;
    const double var = std::max(0.0, sq[d] / n - mean * mean);
    s.mean[d] = static_cast<float>(mean);
    s.std[d] = std::max(static_cast<float>(std::sqrt(var)), kStdFloor);
  }
  return s;
}

}  // namespace mocapdb
