// Cubic-spline smoothing kernel (docs/model.md §1.2; Yamashita & Komurasaki eq. 2,
// Monaghan & Lattanzio 1985), support 2h, normalised in 3D with sigma = 1/(pi h^3).
#pragma once

#include <algorithm>
#include <cmath>

#include "glacier/core/types.hpp"

namespace glacier {

struct CubicSpline {
  real h;
  real inv_h;
  real sigma;

  explicit CubicSpline(real smoothing_length)
      : h(smoothing_length), inv_h(1 / smoothing_length), sigma(1 / (M_PI * h * h * h)) {}

  real support() const { return 2 * h; }

  /// W(r), units 1/length^3. Written without branches, W = sigma/4 ((2-q)+^3 -
  /// 4 (1-q)+^3) with (u)+ = max(u, 0): the pair loops evaluate it for
  /// neighbours on both sides of q = 1 in no predictable order, and a branch
  /// there is mispredicted often enough to dominate the loop.
  real W(real r) const {
    const real q = r * inv_h;
    const real t = std::max(2 - q, real(0));
    const real a = std::max(1 - q, real(0));
    return real(0.25) * sigma * (t * t * t - 4 * a * a * a);
  }

  /// dW/dq (W differentiated with respect to q = r/h), units 1/length^3.
  real dW_dq(real q) const {
    if (q < 1) return sigma * (-3 * q + real(2.25) * q * q);
    if (q < 2) {
      const real t = 2 - q;
      return real(-0.75) * sigma * t * t;
    }
    return 0;
  }

  /// Gradient of W with respect to x_i, for r_ij = x_i - x_j and r = |r_ij|.
  /// Zero at r = 0, where the kernel is flat.
  Vec3 gradW(const Vec3& rij, real r) const { return dWdr_over_r(r) * rij; }

  /// (dW/dr)/r: the scalar that multiplies r_ij in gradW; finite at r -> 0.
  /// Both pieces are computed and one is selected, so the loop has no branch
  /// to mispredict; the outer piece divides by max(r, h), which equals r
  /// wherever that piece is selected (q >= 1).
  real dWdr_over_r(real r) const {
    const real q = r * inv_h;
    const real inner = sigma * inv_h * inv_h * (-3 + real(2.25) * q);
    const real t = std::max(2 - q, real(0));
    const real outer = real(-0.75) * sigma * t * t * inv_h / std::max(r, h);
    return q < 1 ? inner : outer;
  }

  /// W(r_k) for k < n, from squared distances; w may not alias r2. A plain
  /// loop over arrays, so the compiler vectorizes the square roots, the
  /// divisions and the selects (the elements match W exactly).
  void W_batch(const real* r2, real* w, int n) const {
    for (int k = 0; k < n; ++k) w[k] = W(std::sqrt(r2[k]));
  }

  /// (dW/dr)/r at r_k for k < n, from squared distances; matches dWdr_over_r.
  void dWdr_over_r_batch(const real* r2, real* f, int n) const {
    for (int k = 0; k < n; ++k) f[k] = dWdr_over_r(std::sqrt(r2[k]));
  }

  /// Both at once, sharing the square root.
  void W_dWdr_over_r_batch(const real* r2, real* w, real* f, int n) const {
    for (int k = 0; k < n; ++k) {
      const real r = std::sqrt(r2[k]);
      w[k] = W(r);
      f[k] = dWdr_over_r(r);
    }
  }
};

}  // namespace glacier
