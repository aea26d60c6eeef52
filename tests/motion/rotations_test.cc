#include "engine/motion/rotations.h"

#include <gtest/gtest.h>

#include <random>

namespace mocapdb {
namespace {

constexpr double kTol = 1e-9;

Eigen::Quaterniond RandomQuaternion(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Quaterniond(
      Eigen::Vector4d(n(rng), n(rng), n(rng), n(rng)).normalized());
}

Eigen::Vector3d RandomAngles(std::mt19937_64& rng, double max_mid) {
  std::uniform_real_distribution<double> full(-kPi, kPi);
  std::uniform_real_distribution<double> mid(-max_mid, max_mid);
  return {full(rng), mid(rng), full(rng)};
}

TEST(RotationsTest, IntrinsicOrderIsMatrixProductInListedOrder) {
  // ZXY with (a, b, c) must be Rz(a) * Rx(b) * Ry(c), the BVH convention.
  const Eigen::Vector3d angles(0.3, -0.7, 1.1);
  const Eigen::Matrix3d expected =
      (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(-0.7, Eigen::Vector3d::UnitX()) *
       Eigen::AngleAxisd(1.1, Eigen::Vector3d::UnitY()))
          .toRotationMatrix();
  EXPECT_TRUE(EulerToMatrix(angles, EulerOrder::kZXY).isApprox(expected, kTol));
  EXPECT_TRUE(EulerToQuaternion(angles, EulerOrder::kZXY)
                  .toRotationMatrix()
                  .isApprox(expected, kTol));
  // A quarter turn about Z maps X to Y (right-handed, column vectors).
  const Eigen::Vector3d y =
      EulerToQuaternion({kPi / 2, 0, 0}, EulerOrder::kZXY) *
      Eigen::Vector3d::UnitX();
  EXPECT_NEAR((y - Eigen::Vector3d::UnitY()).norm(), 0.0, kTol);
}

class EulerOrderTest : public ::testing::TestWithParam<EulerOrder> {};

TEST_P(EulerOrderTest, RoundTripsThroughMatrixAndQuaternion) {
  const EulerOrder order = GetParam();
  std::mt19937_64 rng(42 + static_cast<int>(order));
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector3d angles = RandomAngles(rng, kPi / 2 - 1e-3);
    const Eigen::Matrix3d m = EulerToMatrix(angles, order);
    const Eigen::Quaterniond q = EulerToQuaternion(angles, order);
    ASSERT_TRUE(q.toRotationMatrix().isApprox(m, kTol)) << i;
    // Away from gimbal lock the angles themselves come back.
    const Eigen::Vector3d back = MatrixToEuler(m, order);
    ASSERT_NEAR((back - angles).norm(), 0.0, 1e-7) << "sample " << i;
    const Eigen::Vector3d back_q = QuaternionToEuler(q, order);
    ASSERT_NEAR((back_q - angles).norm(), 0.0, 1e-7) << "sample " << i;
  }
}

TEST_P(EulerOrderTest, GimbalLockStillReproducesTheRotation) {
  const EulerOrder order = GetParam();
  std::mt19937_64 rng(7 + static_cast<int>(order));
  std::uniform_real_distribution<double> full(-kPi, kPi);
  for (double mid : {kPi / 2, -kPi / 2, kPi / 2 - 1e-9, -kPi / 2 + 1e-12}) {
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector3d angles(full(rng), mid, full(rng));
      const Eigen::Matrix3d m = EulerToMatrix(angles, order);
      const Eigen::Vector3d back = MatrixToEuler(m, order);
      ASSERT_TRUE(EulerToMatrix(back, order).isApprox(m, 1e-7))
          << "mid " << mid << " sample " << i;
    }
  }
}

TEST_P(EulerOrderTest, AnyRotationDecomposes) {
  const EulerOrder order = GetParam();
  std::mt19937_64 rng(99);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Quaterniond q = RandomQuaternion(rng);
    const Eigen::Vector3d e = QuaternionToEuler(q, order);
    ASSERT_LT(QuaternionAngleBetween(EulerToQuaternion(e, order), q), 1e-7);
  }
}

INSTANTIATE_TEST_SUITE_P(AllOrders, EulerOrderTest,
                         ::testing::ValuesIn(kAllEulerOrders),
                         [](const auto& info) {
                           return std::string(EulerOrderName(info.param));
                         });

TEST(RotationsTest, SixDRoundTripAndGramSchmidt) {
  std::mt19937_64 rng(3);
  for (int i = 0; i < 500; ++i) {
    const Eigen::Matrix3d r = RandomQuaternion(rng).toRotationMatrix();
    ASSERT_TRUE(MatrixFrom6d(MatrixTo6d(r)).isApprox(r, 1e-12));
    // A perturbed, unnormalised 6D vector still maps to a proper rotation
    // whose first column is the normalised first half.
    Rotation6d v = MatrixTo6d(r) * 3.0;
    std::normal_distribution<double> n(0.0, 0.2);
    for (int k = 0; k < 6; ++k) v[k] += n(rng);
    const Eigen::Matrix3d g = MatrixFrom6d(v);
    ASSERT_TRUE((g.transpose() * g).isIdentity(1e-12));
    ASSERT_NEAR(g.determinant(), 1.0, 1e-12);
    ASSERT_TRUE(g.col(0).isApprox(v.head<3>().normalized(), 1e-12));
  }
}

TEST(RotationsTest, SlerpEndpointsMidpointAndShortestArc) {
  const Eigen::Quaterniond a =
      EulerToQuaternion({0.2, 0.1, -0.3}, EulerOrder::kXYZ);
  const Eigen::Quaterniond b =
      EulerToQuaternion({1.2, -0.4, 0.5}, EulerOrder::kXYZ);
  EXPECT_LT(QuaternionAngleBetween(Slerp(a, b, 0.0), a), 1e-12);
  EXPECT_LT(QuaternionAngleBetween(Slerp(a, b, 1.0), b), 1e-12);
  const double full = QuaternionAngleBetween(a, b);
  const Eigen::Quaterniond mid = Slerp(a, b, 0.5);
  EXPECT_NEAR(QuaternionAngleBetween(a, mid), full / 2, 1e-12);
  EXPECT_NEAR(QuaternionAngleBetween(mid, b), full / 2, 1e-12);
  // The same rotation written with the opposite sign takes the short way.
  Eigen::Quaterniond b_neg = b;
  b_neg.coeffs() = -b.coeffs();
  EXPECT_LT(QuaternionAngleBetween(Slerp(a, b_neg, 0.5), mid), 1e-12);
}

TEST(RotationsTest, SlerpIsStableNearZeroAndHalfTurn) {
  const Eigen::Quaterniond a =
      EulerToQuaternion({0.5, 0.2, 0.1}, EulerOrder::kZXY);
  for (double eps : {1e-15, 1e-10, 1e-7, 1e-4}) {
    const Eigen::Quaterniond b = a * AxisQuaternion(1, eps);
    const Eigen::Quaterniond m = Slerp(a, b, 0.25);
    ASSERT_TRUE(std::isfinite(m.w()));
    EXPECT_NEAR(m.norm(), 1.0, 1e-14);
    EXPECT_NEAR(QuaternionAngleBetween(a, m), 0.25 * eps, 1e-12) << eps;
  }
  // 180 degrees apart: the path is well defined and halfway is 90 degrees.
  for (double eps : {0.0, 1e-9, 1e-6}) {
    const Eigen::Quaterniond b = a * AxisQuaternion(2, kPi - eps);
    const Eigen::Quaterniond m = Slerp(a, b, 0.5);
    EXPECT_NEAR(m.norm(), 1.0, 1e-14);
    EXPECT_NEAR(QuaternionAngleBetween(a, m), (kPi - eps) / 2, 1e-9) << eps;
  }
}

TEST(RotationsTest, HeadingIsYawEquivariant) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> yaw(-3.0, 3.0);
  for (const Eigen::Vector3d& up :
       {Eigen::Vector3d::UnitY().eval(), Eigen::Vector3d::UnitZ().eval()}) {
    for (int i = 0; i < 500; ++i) {
      const Eigen::Quaterniond q = RandomQuaternion(rng);
      const double h = yaw(rng);
      const double before = HeadingRad(q, up);
      const double after = HeadingRad(YawQuaternion(h, up) * q, up);
      const double diff = std::remainder(after - before - h, 2 * kPi);
      ASSERT_NEAR(diff, 0.0, 1e-9);
    }
  }
  // A pure yaw has that heading.
  EXPECT_NEAR(HeadingRad(YawQuaternion(0.75, Eigen::Vector3d::UnitY()),
                         Eigen::Vector3d::UnitY()),
              0.75, 1e-12);
}

TEST(RotationsTest, AngleBetweenIsAccurateForTinyAngles) {
  const Eigen::Quaterniond a =
      EulerToQuaternion({0.5, 0.2, 0.1}, EulerOrder::kZXY);
  const Eigen::Quaterniond b = a * AxisQuaternion(0, 1e-9);
  EXPECT_NEAR(QuaternionAngleBetween(a, b), 1e-9, 1e-15);
  Eigen::Quaterniond neg = a;
  neg.coeffs() = -a.coeffs();
  EXPECT_NEAR(QuaternionAngleBetween(a, neg), 0.0, 1e-15);
}

}  // namespace
}  // namespace mocapdb
