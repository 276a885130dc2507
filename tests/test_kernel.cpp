// Cubic-spline kernel: normalisation, lattice sums, continuity, support.
#include <catch2/catch.hpp>
#include <cmath>

#include "glacier/core/kernel.hpp"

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

TEST_CASE("the branchless kernel is the piecewise spline, and the batch forms match it bit for bit",
          "[kernel]") {
  const real h = 0.7;
  const CubicSpline k(h);
  const real sigma = 1 / (M_PI * h * h * h);
  // The textbook piecewise form (Monaghan & Lattanzio 1985).
  auto w_ref = [&](real r) {
    const real q = r / h;
    if (q < 1) return sigma * (1 - 1.5 * q * q + 0.75 * q * q * q);
    if (q < 2) return 0.25 * sigma * (2 - q) * (2 - q) * (2 - q);
    return real(0);
  };
  auto f_ref = [&](real r) {  // (dW/dr) / r
    const real q = r / h;
    if (q < 1) return sigma / (h * h) * (-3 + 2.25 * q);
    if (q < 2) return -0.75 * sigma * (2 - q) * (2 - q) / (h * r);
    return real(0);
  };
  // Includes r = 0, q = 1 and q = 2 exactly, and beyond the support.
  constexpr int n = 101;
  real r2[n], w[n], f[n], w2[n], f2[n];
  for (int i = 0; i < n; ++i) {
    const real r = 2.5 * h * i / (n - 1);
    r2[i] = r * r;
  }
  r2[40] = h * h;
  r2[80] = 4 * h * h;
  k.W_batch(r2, w, n);
  k.dWdr_over_r_batch(r2, f, n);
  k.W_dWdr_over_r_batch(r2, w2, f2, n);
  for (int i = 0; i < n; ++i) {
    const real r = std::sqrt(r2[i]);
    INFO("r = " << r);
    CHECK(w[i] == k.W(r));  // bit for bit: the batch is the scalar form, vectorized
    CHECK(f[i] == k.dWdr_over_r(r));
    CHECK(w2[i] == w[i]);
    CHECK(f2[i] == f[i]);
    CHECK(std::abs(w[i] - w_ref(r)) <= 1e-14 * sigma);
    CHECK(std::abs(f[i] - f_ref(r)) <= 1e-13 * sigma / (h * h));
  }
  CHECK(w[80] == 0);
  CHECK(f[80] == 0);
  CHECK(f[0] == Approx(-3 * sigma / (h * h)));  // finite at r = 0
}
