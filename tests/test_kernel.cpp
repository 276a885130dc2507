// Cubic-spline kernel: normalisation, lattice sums, continuity, support.
#include <catch2/catch.hpp>
#include <cmath>

#include "glacier/kernel.hpp"

using glacier::CubicSpline;
using glacier::real;
using glacier::Vec3;

namespace {
// Sums V_j W_ij and V_j grad W_ij over a cubic lattice of spacing s around a
// lattice point (the point itself included), V_j = s^3.
void lattice_sums(const CubicSpline& k, real s, real& sum_w, Vec3& sum_grad) {
  sum_w = 0;
  sum_grad.setZero();
  const int n = static_cast<int>(std::ceil(k.support() / s)) + 1;
  for (int a = -n; a <= n; ++a)
    for (int b = -n; b <= n; ++b)
      for (int c = -n; c <= n; ++c) {
        const Vec3 rij = -s * Vec3(a, b, c);  // x_i - x_j with x_i at the origin
        const real r = rij.norm();
        sum_w += s * s * s * k.W(r);
        sum_grad += s * s * s * k.gradW(rij, r);
      }
}
}  // namespace

TEST_CASE("kernel integrates to one", "[kernel]") {
  for (real h : {0.5, 1.0, 1.7}) {
    const CubicSpline k(h);
    const int n = 160;  // midpoint rule on [-2h, 2h]^3, cell h/40
    const real d = 4 * h / n;
    real sum = 0;
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b)
        for (int c = 0; c < n; ++c) {
          const Vec3 x = Vec3(a + 0.5, b + 0.5, c + 0.5) * d - Vec3::Constant(2 * h);
          sum += k.W(x.norm());
        }
    CHECK(std::abs(sum * d * d * d - 1) < 1e-3);
  }
}

TEST_CASE("lattice partition of unity and zero gradient sum", "[kernel]") {
  const real s = 0.1;
  real sum_w;
  Vec3 sum_grad;
  SECTION("h = s") {
    // (1/pi) [1 + 6/4 + 12 (2 - sqrt2)^3/4 + 8 (2 - sqrt3)^3/4] = 0.999972:
    // the self term and the three shells inside the support.
    lattice_sums(CubicSpline(s), s, sum_w, sum_grad);
    CHECK(sum_w == Approx(0.9999725).margin(1e-6));
    CHECK(sum_grad.norm() < 1e-10);
  }
  SECTION("h = 1.2 s") {
    lattice_sums(CubicSpline(1.2 * s), s, sum_w, sum_grad);
    CHECK(sum_w == Approx(1.0008095).margin(1e-6));  // shells up to |j| = 2.4 s
    CHECK(sum_grad.norm() < 1e-10);
  }
}

TEST_CASE("W and dW/dq are continuous at q = 1 and q = 2", "[kernel]") {
  const CubicSpline k(1.3);
  const real d = 1e-9;
  for (real q : {1.0, 2.0}) {
    const real r = q * k.h;
    CHECK(std::abs(k.W(r - d) - k.W(r + d)) < 1e-8);
    CHECK(std::abs(k.dW_dq(q - d) - k.dW_dq(q + d)) < 1e-8);
  }
  // W(q) = sigma/4 (2-q)^3 at q = 1: sigma/4; dW/dq = -3 sigma/4.
  CHECK(k.W(k.h) == Approx(0.25 * k.sigma));
  CHECK(k.dW_dq(1.0) == Approx(-0.75 * k.sigma));
}

TEST_CASE("W vanishes at and beyond the support", "[kernel]") {
  const CubicSpline k(0.7);
  CHECK(k.W(2 * k.h) == 0);
  CHECK(k.W(2.5 * k.h) == 0);
  CHECK(k.dW_dq(2.0) == 0);
  CHECK(k.gradW(Vec3(2 * k.h, 0, 0), 2 * k.h).norm() == 0);
  CHECK(k.W(0) == Approx(1 / (M_PI * k.h * k.h * k.h)));
  CHECK(k.W(1.99 * k.h) > 0);
}

TEST_CASE("gradient matches a finite difference of W", "[kernel]") {
  const CubicSpline k(1.1);
  const Vec3 rij(0.3, -0.8, 0.5);
  const real r = rij.norm();
  const Vec3 g = k.gradW(rij, r);
  const real e = 1e-6;
  for (int a = 0; a < 3; ++a) {
    Vec3 p = rij, m = rij;
    p[a] += e;
    m[a] -= e;
    CHECK(g[a] == Approx((k.W(p.norm()) - k.W(m.norm())) / (2 * e)).epsilon(1e-6));
  }
  CHECK(k.gradW(Vec3::Zero(), 0).norm() == 0);
}
