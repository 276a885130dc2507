// Cubic-spline smoothing kernel (REFERENCE §1; Yamashita & Komurasaki eq. 2,
// Monaghan & Lattanzio 1985), support 2h, normalised in 3D with sigma = 1/(pi h^3).
#pragma once

#include <cmath>

#include "glacier/types.hpp"

namespace glacier {

struct CubicSpline {
  real h;
  real inv_h;
  real sigma;

  explicit CubicSpline(real smoothing_length)
      : h(smoothing_length), inv_h(1 / smoothing_length), sigma(1 / (M_PI * h * h * h)) {}

  real support() const { return 2 * h; }

  /// W(r), units 1/length^3.
  real W(real r) const {
    const real q = r * inv_h;
    if (q < 1) return sigma * (1 - real(1.5) * q * q * (1 - real(0.5) * q));
    if (q < 2) {
      const real t = 2 - q;
      return real(0.25) * sigma * t * t * t;
    }
    return 0;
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
  real dWdr_over_r(real r) const {
    const real q = r * inv_h;
    if (q < 1) return sigma * inv_h * inv_h * (-3 + real(2.25) * q);
    if (q < 2) {
      if (r <= 0) return 0;
      const real t = 2 - q;
      return real(-0.75) * sigma * t * t * inv_h / r;
    }
    return 0;
  }
};

}  // namespace glacier
