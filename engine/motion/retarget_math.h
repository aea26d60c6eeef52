// The math of retargeting (retarget.h): frames from two directions, a
// two-bone IK solve, foot contacts and their slide. Header-only value code
// on Eigen, no I/O. Vectors are in any one world; heights are along +Y
// (callers turn their up axis to +Y first); lengths in the caller's units.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <vector>

namespace mocapdb {

// The rotation taking `left` to +X and `up` to +Y (up is kept, left is made
// orthogonal to it): the canonical body's axes (left +X, up +Y, facing +Z)
// for a pelvis or a chest given its spine and its left-right direction.
// Degenerate input (left along up) gives the turn of up alone.
inline Eigen::Quaterniond FrameToCanonical(const Eigen::Vector3d& up,
                                           const Eigen::Vector3d& left) {
  const Eigen::Vector3d y = up.normalized();
  Eigen::Vector3d x = left - left.dot(y) * y;
  if (x.norm() < 1e-9 * (1 + left.norm())) {
    return Eigen::Quaterniond::FromTwoVectors(y, Eigen::Vector3d::UnitY());
  }
  x.normalize();
  Eigen::Matrix3d m;
  m.row(0) = x.transpose();
  m.row(1) = y.transpose();
  m.row(2) = x.cross(y).transpose();
  return Eigen::Quaterniond(m).normalized();
}

// The smallest turn taking direction `from` onto `to` (identity when either
// is zero).
inline Eigen::Quaterniond SwingBetween(const Eigen::Vector3d& from,
                                       const Eigen::Vector3d& to) {
  if (from.norm() < 1e-12 || to.norm() < 1e-12) {
    return Eigen::Quaterniond::Identity();
  }
  return Eigen::Quaterniond::FromTwoVectors(from, to);
}

// The turn taking direction `aim` onto `to_aim` exactly and the plane of
// `aim` and `side` onto the plane of `to_aim` and `to_side` (each side on
// the same hand of its aim). Where either side lies along its aim, the
// smallest turn of the aim alone (SwingBetween).
inline Eigen::Quaterniond AlignTwoDirections(const Eigen::Vector3d& aim,
                                             const Eigen::Vector3d& side,
                                             const Eigen::Vector3d& to_aim,
                                             const Eigen::Vector3d& to_side) {
  const auto basis = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                        Eigen::Matrix3d* m) {
    const Eigen::Vector3d x = a.normalized();
    Eigen::Vector3d y = b - b.dot(x) * x;
    if (!(y.norm() > 1e-9 * (1 + b.norm()))) return false;
    y.normalize();
    m->col(0) = x;
    m->col(1) = y;
    m->col(2) = x.cross(y);
    return true;
  };
  Eigen::Matrix3d from, to;
  if (aim.norm() < 1e-12 || to_aim.norm() < 1e-12 || !basis(aim, side, &from) ||
      !basis(to_aim, to_side, &to)) {
    return SwingBetween(aim, to_aim);
  }
  return Eigen::Quaterniond(Eigen::Matrix3d(to * from.transpose()))
      .normalized();
}

// World turns that bring the end `c` of the chain a -> b -> c (hip, knee,
// ankle) onto `target`, the bone lengths kept: `lower` turns the lower bone
// about b (bending within the chain's plane, or about `bend_axis` when the
// chain is straight), then `upper` turns the whole chain about a. New world
// rotations: upper bone upper * R, lower bone upper * lower * R. A target
// out of reach is met as nearly as the lengths allow.
struct TwoBoneTurns {
  Eigen::Quaterniond upper = Eigen::Quaterniond::Identity();
  Eigen::Quaterniond lower = Eigen::Quaterniond::Identity();
};
inline TwoBoneTurns SolveTwoBoneIk(const Eigen::Vector3d& a,
                                   const Eigen::Vector3d& b,
                                   const Eigen::Vector3d& c,
                                   const Eigen::Vector3d& target,
                                   const Eigen::Vector3d& bend_axis) {
  TwoBoneTurns out;
  const double l1 = (b - a).norm(), l2 = (c - b).norm();
  if (l1 < 1e-9 || l2 < 1e-9) return out;
  const Eigen::Vector3d u = (b - a) / l1, w = (c - b) / l2;
  const double reach_min = std::abs(l1 - l2) + 1e-6 * (l1 + l2);
  const double reach_max = (l1 + l2) * (1 - 1e-6);
  const double d = std::clamp((target - a).norm(), reach_min, reach_max);
  Eigen::Vector3d n = u.cross(w);
  if (n.norm() < 1e-6) n = bend_axis;
  if (n.norm() < 1e-12) return out;
  n.normalize();
  // Bend now (0 = straight) and the bend that puts c at distance d from a.
  const double bend = std::atan2(u.cross(w).dot(n), u.dot(w));
  const double cos_inner =
      std::clamp((l1 * l1 + l2 * l2 - d * d) / (2 * l1 * l2), -1.0, 1.0);
  const double want = M_PI - std::acos(cos_inner);
  out.lower = Eigen::Quaterniond(Eigen::AngleAxisd(want - bend, n));
  const Eigen::Vector3d c2 = b + out.lower * (c - b);
  out.upper = SwingBetween(c2 - a, target - a);
  return out;
}

// Foot contacts of one foot point over a take, Y-up, in leg lengths: a
// frame is in contact when the point is within `height_tol` of its lowest
// height over the take (the take's own ground for that foot) and moves
// slower than `speed_tol` leg lengths per second horizontally.
struct ContactOptions {
  double height_tol = 0.06;  // leg lengths (5.6 cm on a 93 cm leg)
  double speed_tol = 0.5;    // leg lengths per second
};
inline std::vector<bool> DetectContacts(const std::vector<Eigen::Vector3d>& p,
                                        double fps,
                                        const ContactOptions& o = {}) {
  const int n = static_cast<int>(p.size());
  std::vector<bool> contact(n, false);
  if (n < 2) return contact;
  double ground = p[0].y();
  for (const Eigen::Vector3d& v : p) ground = std::min(ground, v.y());
  for (int f = 0; f < n; ++f) {
    const int a = std::max(0, f - 1), b = std::min(n - 1, f + 1);
    Eigen::Vector3d dv = p[b] - p[a];
    dv.y() = 0;
    const double speed = dv.norm() * fps / (b - a);
    contact[f] = p[f].y() - ground <= o.height_tol && speed <= o.speed_tol;
  }
  return contact;
}

// Per-frame weights in [0, 1] from contacts: 1 in contact, ramping down
// linearly over `ramp` frames on either side, so an IK pull fades in and out.
inline std::vector<double> ContactWeights(const std::vector<bool>& contact,
                                          int ramp) {
  const int n = static_cast<int>(contact.size());
  std::vector<double> w(n, 0.0);
  for (int f = 0; f < n; ++f) {
    if (!contact[f]) continue;
    for (int g = std::max(0, f - ramp); g <= std::min(n - 1, f + ramp); ++g) {
      const double v = 1.0 - static_cast<double>(std::abs(g - f)) / (ramp + 1);
      w[g] = std::max(w[g], v);
    }
  }
  return w;
}

// Horizontal travel of a foot point while in contact (pairs of consecutive
// contact frames), per second of contact: the foot's slide, in the units of
// `p` per second. 0 when there is no contact.
inline double ContactSlide(const std::vector<Eigen::Vector3d>& p,
                           const std::vector<bool>& contact, double fps) {
  double travel = 0;
  int pairs = 0;
  for (std::size_t f = 1; f < p.size() && f < contact.size(); ++f) {
    if (!contact[f] || !contact[f - 1]) continue;
    Eigen::Vector3d d = p[f] - p[f - 1];
    d.y() = 0;
    travel += d.norm();
    ++pairs;
  }
  return pairs == 0 ? 0.0 : travel * fps / pairs;
}

}  // namespace mocapdb
