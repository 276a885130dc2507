// The preconditioned conjugate gradient over particle fields (one Vec3 per
// particle), written once for the solvers that need it (the Stokes solve,
// physics/stokes.hpp). The operator, the preconditioner and the inner product
// are the caller's: the inner product must be the one the operator is
// self-adjoint in (a mass- or volume-weighted sum over the moving particles).
#pragma once

#include <cmath>
#include <vector>

#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"

namespace glacier {

struct CgResult {
  int iterations = 0;
  real residual = 0;  ///< final |r| / |b| (|r| where b = 0)
  bool converged = true;
};

/// The work vectors of one solve, kept between solves to save allocations.
struct CgBuffers {
  std::vector<Vec3> r, z, d, q;
  std::size_t bytes() const {
    return (r.capacity() + z.capacity() + d.capacity() + q.capacity()) * sizeof(Vec3);
  }
};

/// Solves A x = b from the x given, to |r| <= tolerance |b| or max_iterations.
/// apply(x, q) writes q = A x; precondition(i, r_i) returns (M^-1 r)_i;
/// dot(u, w) is the inner product. Entries the operator does not act on (the
/// boundary) must be zero in b, and apply must leave them zero.
template <class Apply, class Precondition, class Dot>
CgResult conjugate_gradient(Exec exec, Index n, Apply&& apply, Precondition&& precondition,
                            Dot&& dot, const std::vector<Vec3>& b, std::vector<Vec3>& x,
                            real tolerance, int max_iterations, CgBuffers& w) {
  const auto sn = static_cast<std::size_t>(n);
  w.r.resize(sn);
  w.z.resize(sn);
  w.d.resize(sn);
  w.q.resize(sn);
  CgResult res;
  const real bnorm = std::sqrt(dot(b, b));
  apply(x, w.q);
  parallel_for(exec, n, [&](Index i) {
    w.r[i] = b[i] - w.q[i];
    w.z[i] = precondition(i, w.r[i]);
    w.d[i] = w.z[i];
  });
  real rz = dot(w.r, w.z);
  real rnorm = std::sqrt(dot(w.r, w.r));
  const real target = tolerance * bnorm;
  int k = 0;
  while (rnorm > target && k < max_iterations) {
    apply(w.d, w.q);
    const real dq = dot(w.d, w.q);
    if (!(dq > 0)) break;  // d = 0 (exact solution) or a lost direction
    const real alpha = rz / dq;
    parallel_for(exec, n, [&](Index i) {
      x[i] += alpha * w.d[i];
      w.r[i] -= alpha * w.q[i];
      w.z[i] = precondition(i, w.r[i]);
    });
    const real rz_new = dot(w.r, w.z);
    const real beta = rz_new / rz;
    rz = rz_new;
    parallel_for(exec, n, [&](Index i) { w.d[i] = w.z[i] + beta * w.d[i]; });
    rnorm = std::sqrt(dot(w.r, w.r));
    ++k;
  }
  res.iterations = k;
  res.residual = bnorm > 0 ? rnorm / bnorm : rnorm;
  res.converged = rnorm <= target;
  return res;
}

}  // namespace glacier
