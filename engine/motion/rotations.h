// Rotation conventions and conversions. Header-only value code on Eigen.
//
// Conventions used throughout mocapdb:
//  - Angles are radians unless a name ends in _deg.
//  - Quaternions are Eigen::Quaterniond, constructed w-first: (w, x, y, z).
//  - Rotation matrices act on column vectors: v_parent = R * v_child.
//  - Euler angles are intrinsic and applied in the order named, so order ZXY
//    with angles (a, b, c) is R = Rz(a) * Rx(b) * Ry(c) — the BVH convention.
//    An angle triple is always stored in that same order ("angles_in_order").
//  - 6D rotation = the first two columns of the matrix, stacked [c0; c1].
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <array>
#include <cmath>
#include <optional>
#include <string_view>
#include <vector>

namespace mocapdb {

constexpr double kPi = 3.14159265358979323846;
constexpr double DegToRad(double deg) { return deg * (kPi / 180.0); }
constexpr double RadToDeg(double rad) { return rad * (180.0 / kPi); }

enum class EulerOrder : unsigned char { kXYZ, kXZY, kYXZ, kYZX, kZXY, kZYX };

constexpr std::array<EulerOrder, 6> kAllEulerOrders = {
    EulerOrder::kXYZ, EulerOrder::kXZY, EulerOrder::kYXZ,
    EulerOrder::kYZX, EulerOrder::kZXY, EulerOrder::kZYX};

// Axis indices (0 = X, 1 = Y, 2 = Z) in application order.
constexpr std::array<int, 3> EulerAxes(EulerOrder order) {
  switch (order) {
    case EulerOrder::kXYZ:
      return {0, 1, 2};
    case EulerOrder::kXZY:
      return {0, 2, 1};
    case EulerOrder::kYXZ:
      return {1, 0, 2};
    case EulerOrder::kYZX:
      return {1, 2, 0};
    case EulerOrder::kZXY:
      return {2, 0, 1};
    case EulerOrder::kZYX:
      return {2, 1, 0};
  }
  return {0, 1, 2};
}

constexpr std::string_view EulerOrderName(EulerOrder order) {
  switch (order) {
    case EulerOrder::kXYZ:
      return "XYZ";
    case EulerOrder::kXZY:
      return "XZY";
    case EulerOrder::kYXZ:
      return "YXZ";
    case EulerOrder::kYZX:
      return "YZX";
    case EulerOrder::kZXY:
      return "ZXY";
    case EulerOrder::kZYX:
      return "ZYX";
  }
  return "?";
}

// The order whose axes are a0, a1, a2 (a permutation of 0, 1, 2).
inline std::optional<EulerOrder> EulerOrderFromAxes(int a0, int a1, int a2) {
  for (EulerOrder o : kAllEulerOrders) {
    const auto ax = EulerAxes(o);
    if (ax[0] == a0 && ax[1] == a1 && ax[2] == a2) return o;
  }
  return std::nullopt;
}

// Quaternion of a rotation by angle_rad about coordinate axis 0/1/2.
inline Eigen::Quaterniond AxisQuaternion(int axis, double angle_rad) {
  const double h = 0.5 * angle_rad;
  const double s = std::sin(h), c = std::cos(h);
  Eigen::Quaterniond q(c, 0, 0, 0);
  q.coeffs()[axis] = s;  // coeffs() is (x, y, z, w)
  return q;
}

inline Eigen::Quaterniond EulerToQuaternion(
    const Eigen::Vector3d& angles_in_order_rad, EulerOrder order) {
  const auto ax = EulerAxes(order);
  return AxisQuaternion(ax[0], angles_in_order_rad[0]) *
         AxisQuaternion(ax[1], angles_in_order_rad[1]) *
         AxisQuaternion(ax[2], angles_in_order_rad[2]);
}

inline Eigen::Matrix3d EulerToMatrix(const Eigen::Vector3d& angles_in_order_rad,
                                     EulerOrder order) {
  const auto ax = EulerAxes(order);
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  for (int i = 0; i < 3; ++i) {
    r = r *
        Eigen::AngleAxisd(angles_in_order_rad[i], Eigen::Vector3d::Unit(ax[i]))
            .toRotationMatrix();
  }
  return r;
}

// Decomposes r = R_i(a) R_j(b) R_k(c) for the order's axes (i, j, k).
// b is in [-pi/2, pi/2]; a, c in (-pi, pi]. At gimbal lock (|b| = pi/2) the
// split between a and c is not unique: c is set to 0.
inline Eigen::Vector3d MatrixToEuler(const Eigen::Matrix3d& r,
                                     EulerOrder order) {
  const auto ax = EulerAxes(order);
  const int i = ax[0], j = ax[1], k = ax[2];
  // +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others.
  const double s = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  const double sin_b = s * r(i, k);
  const double cos_b = std::hypot(r(i, i), r(i, j));
  const double b = std::atan2(sin_b, cos_b);
  double a, c;
  if (cos_b > 1e-10) {
    a = std::atan2(-s * r(j, k), r(k, k));
    c = std::atan2(-s * r(i, j), r(i, i));
  } else {
    // Column j of r is R_i(a) e_j when c = 0.
    a = std::atan2(s * r(k, j), r(j, j));
    c = 0.0;
  }
  return {a, b, c};
}

inline Eigen::Vector3d QuaternionToEuler(const Eigen::Quaterniond& q,
                                         EulerOrder order) {
  return MatrixToEuler(q.normalized().toRotationMatrix(), order);
}

// 6D representation: first two columns of the rotation matrix, [c0; c1].
using Rotation6d = Eigen::Matrix<double, 6, 1>;

inline Rotation6d MatrixTo6d(const Eigen::Matrix3d& r) {
  Rotation6d v;
  v << r.col(0), r.col(1);
  return v;
}

// Gram–Schmidt back to a proper rotation. Any 6-vector whose two halves are
// linearly independent is accepted (network outputs are not orthonormal).
inline Eigen::Matrix3d MatrixFrom6d(const Rotation6d& v) {
  const Eigen::Vector3d b1 = v.head<3>().normalized();
  const Eigen::Vector3d a2 = v.tail<3>();
  const Eigen::Vector3d b2 = (a2 - b1.dot(a2) * b1).normalized();
  Eigen::Matrix3d r;
  r.col(0) = b1;
  r.col(1) = b2;
  r.col(2) = b1.cross(b2);
  return r;
}

// Angle of the relative rotation between two unit quaternions, in [0, pi].
inline double QuaternionAngleBetween(const Eigen::Quaterniond& a,
                                     const Eigen::Quaterniond& b) {
  // |a-b| = 2 sin(phi/2) and |a+b| = 2 cos(phi/2) for the 4D angle phi between
  // the quaternions; the rotation angle is 2 phi. Unlike 2 acos(dot), this
  // stays accurate near 0.
  const Eigen::Vector4d va = a.coeffs();
  const Eigen::Vector4d vb =
      a.dot(b) < 0 ? Eigen::Vector4d(-b.coeffs()) : Eigen::Vector4d(b.coeffs());
  return 4.0 * std::atan2((va - vb).norm(), (va + vb).norm());
}

// Spherical interpolation along the shortest arc; t in [0, 1].
// Falls back to normalised lerp when the arc is tiny (stable near 0 deg); the
// shortest-arc flip keeps the quaternion arc <= 90 deg, so 180 deg rotations
// are well conditioned too.
inline Eigen::Quaterniond Slerp(const Eigen::Quaterniond& a,
                                Eigen::Quaterniond b, double t) {
  double cos_theta = a.dot(b);
  if (cos_theta < 0) {
    b.coeffs() = -b.coeffs();
    cos_theta = -cos_theta;
  }
  Eigen::Vector4d out;
  if (cos_theta > 1.0 - 1e-9) {
    out = (1 - t) * a.coeffs() + t * b.coeffs();
  } else {
    const double theta = std::acos(std::min(cos_theta, 1.0));
    const double sin_theta = std::sin(theta);
    out = (std::sin((1 - t) * theta) / sin_theta) * a.coeffs() +
          (std::sin(t * theta) / sin_theta) * b.coeffs();
  }
  Eigen::Quaterniond q;
  q.coeffs() = out.normalized();
  return q;
}

// Heading: the twist of q about the unit up axis, as an angle (radians,
// counter-clockwise seen from above). Yaw-equivariant: heading(yaw(h) * q) =
// heading(q) + h. Returns 0 for the degenerate case of a 180 deg rotation about
// a horizontal axis.
inline double HeadingRad(const Eigen::Quaterniond& q,
                         const Eigen::Vector3d& up) {
  const double along = q.vec().dot(up);
  if (std::abs(along) < 1e-12 && std::abs(q.w()) < 1e-12) return 0.0;
  return 2.0 * std::atan2(along, q.w());
}

inline Eigen::Quaterniond YawQuaternion(double angle_rad,
                                        const Eigen::Vector3d& up) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle_rad, up));
}

// The rotation R that best takes each a[i] onto b[i] (least squares over
// sum |R a[i] - b[i]|^2, Kabsch): the exact one when such a rotation exists.
// Fewer than two independent vectors leave the answer under-determined
// (SVD picks one); callers pass at least two.
inline Eigen::Matrix3d BestFitRotation(const std::vector<Eigen::Vector3d>& a,
                                       const std::vector<Eigen::Vector3d>& b) {
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < a.size() && i < b.size(); ++i)
    h += a[i] * b[i].transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(
      h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0)
    d(2, 2) = -1;
  return svd.matrixV() * d * svd.matrixU().transpose();
}

}  // namespace mocapdb
