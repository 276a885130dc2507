// The linearized position-based correction (docs/model.md §1.9;
// CorrectionParams::linearize). A round holds the particles at the positions
// x0 it starts from and takes, at them, in one kernel pass: the density
// (which is also the test of convergence), the denominators, and every pair's
// kernel gradient g_ij = grad_i W_ij. It then iterates a displacement D of
// the fluid: lambda from the density predicted to first order in D,
//   rho_i(D) = rho_i(x0) + sum_j m_j (D_i - D_j) . g_ij   (D_j = 0 on walls),
// and D += (1/rho0) sum_j m_j (lambda_i + lambda_j) g_ij, the nonlinear
// iteration's Jacobi update over fixed gradients. An update is then two
// passes of multiply-adds over stored gradients, with no kernel and no list
// refresh. This file holds a round's passes; corrector.hpp runs the rounds.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/params.hpp"
#include "glacier/correction/position_based.hpp"
#include "glacier/correction/state.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

/// Where the round's stored factors of cs lie, for split_pass_stored.
inline StoredFactors stored_factors(const Particles& p, const CorrectionState& cs) {
  return {cs.grad.data(), cs.goff.data(), cs.gmask.data(), p.span(Kind::Fluid).begin};
}

/// The Jacobi displacement over stored gradients g_ij = f_ij r_ij (f the
/// stored factor): m_j (lambda_i + lambda_j) g_ij to i and, for a forward
/// pair, -m_i (lambda_i + lambda_j) g_ij to j (written to `acc`); the walls
/// as the nonlinear pass sees them (none where lambda_i = 0 unless
/// all_walls). The gradient is formed first: it rounds as its own
/// expression, not as LambdaDisplacementTerm's, whose fields, i's values and
/// sums it shares.
struct LinearDisplacementTerm : LambdaDisplacementTerm {
  static constexpr KernelTerms kTerms = KernelTerms::None;
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    const Index j = q.j;
    if constexpr (G == Group::Forward) {
      const real t = me.l + lambda[j];
      const real w = mass[j] * t, u = me.m * t;
      const real gx = q.f * q.dx, gy = q.f * q.dy, gz = q.f * q.dz;
      s.x += w * gx;
      s.y += w * gy;
      s.z += w * gz;
      Vec3& aj = acc[j];
      aj.x() -= u * gx;
      aj.y() -= u * gy;
      aj.z() -= u * gz;
    } else {
      static_assert(G == Group::Wall, "over a split list's groups");
      const real w = mass[j] * (me.l + lambda[j]) * q.f;
      s.x += w * q.dx;
      s.y += w * q.dy;
      s.z += w * q.dz;
    }
  }
};

/// The density change caused, to first order, by a displacement D of the
/// fluid (D_j = 0 on walls): m_j (D_i - D_j) . g_ij to i and, for a forward
/// pair, m_i (D_i - D_j) . g_ij to j (written to out[j - shift]).
struct LinearDensityTerm {
  static constexpr KernelTerms kTerms = KernelTerms::None;
  const real* mass;
  const Vec3* D;
  real* out;
  Index shift;

  struct Self {
    real m;
    Vec3 d;
  };
  struct Sum {
    real rho;
  };
  Self self(Index i) const { return {mass[i], D[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    const Index j = q.j;
    if constexpr (G == Group::Forward) {
      const Vec3& dj = D[j];
      const real t = q.f * ((me.d.x() - dj.x()) * q.dx + (me.d.y() - dj.y()) * q.dy +
                            (me.d.z() - dj.z()) * q.dz);
      s.rho += mass[j] * t;
      out[j - shift] += me.m * t;
    } else {
      static_assert(G == Group::Wall, "over a split list's groups");
      const real t = q.f * (me.d.x() * q.dx + me.d.y() * q.dy + me.d.z() * q.dz);
      s.rho += mass[j] * t;
    }
  }
};

/// A round's kernel pass at the current positions: the density, the
/// denominator and lambda as evaluate_lambda gives them over a split list
/// (the same sums in the same order, but over every entry of the forward and
/// wall groups, those beyond the support adding zero), and each entry's
/// gradient factor (dW/dr)/r, stored in float (the prediction it serves is
/// first order; the density the tolerance tests is summed anew each round).
inline void linear_start(Particles& p, const PairContext& c, real rho0, const CorrectionParams& prm,
                         CorrectionState& cs, Exec exec) {
  const ListSplit& sp = c.nl.split;
  const IndexRange fluid = p.span(Kind::Fluid);
  const Index f0 = fluid.begin;
  cs.goff.resize(static_cast<std::size_t>(fluid.size()));
  cs.gmask.resize(static_cast<std::size_t>(fluid.size()));
  Index total = 0;
  for (Index i = fluid.begin; i < fluid.end; ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    cs.goff[i - f0] = total;
    total += sp.forward[i] + sp.walls[i];
  }
  cs.grad.resize(static_cast<std::size_t>(total));
  const CubicSpline& kernel = *c.kernel;
  const real eps_r = prm.relaxation / (kernel.h * kernel.h);
  const real inv_rho0 = 1 / rho0;
  const real w0 = kernel.W(0);
  std::vector<real>& lambda = cs.lambda;
  std::vector<Vec3>& acc = cs.acc;
  parallel_for(exec, fluid, [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    p.rho[i] = p.mass[i] * w0;
    acc[i] = Vec3::Zero();
    lambda[i] = 0;
  });
  const LambdaSumsTerm<true> term{p.mass.data(), p.kind.data(),  p.rho.data(),   acc.data(),
                                  lambda.data(), cs.grad.data(), cs.goff.data(), f0};
  split_pass<Entries::Every>(c, exec, term, [&](Index i, const LambdaSumsTerm<true>::Sum& s) {
    p.rho[i] += s.rho;
    acc[i] += Vec3(s.gx, s.gy, s.gz);
    lambda[i] += s.sum_grad2;
    cs.gmask[i - f0] = s.mask;
  });
  parallel_for(exec, fluid, [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    const real denom = (lambda[i] + acc[i].squaredNorm()) * inv_rho0 * inv_rho0 + eps_r;
    cs.denom[i - f0] = denom;
    lambda[i] = -prm.omega * density_constraint(p.rho[i], rho0, prm.clamp) / denom;
  });
}

/// Adds sum_j m_j (lambda_i + lambda_j) g_ij to cs.acc (zero on entry: the
/// round's start and each update of D zero it) over the stored gradients.
inline void linear_displacement(const Particles& p, const PairContext& c, CorrectionState& cs,
                                bool all_walls, Exec exec) {
  std::vector<Vec3>& acc = cs.acc;
  const LinearDisplacementTerm term{
      {p.mass.data(), p.kind.data(), cs.lambda.data(), acc.data(), all_walls}};
  split_pass_stored(
      c, exec, stored_factors(p, cs), term,
      [&](Index i, const LinearDisplacementTerm::Sum& s) { acc[i] += Vec3(s.x, s.y, s.z); });
}

/// The density change B D caused, to first order, by the displacement D of
/// the fluid, added to out[i - shift] for each fluid i.
inline void linear_density(const Particles& p, const PairContext& c, const CorrectionState& cs,
                           const std::vector<Vec3>& D, real* out, Index shift, Exec exec) {
  const LinearDensityTerm term{p.mass.data(), D.data(), out, shift};
  split_pass_stored(c, exec, stored_factors(p, cs), term,
                    [&](Index i, const LinearDensityTerm::Sum& s) { out[i - shift] += s.rho; });
}

/// An Orthomin(1) update of a linearized round's displacement D. On entry
/// acc holds the Jacobi direction z (rho0 times the Jacobi step, from the
/// lambda of the predicted density in p.rho). q = B z is summed, then
///   p = z + beta p_old,  B p = q + beta B p_old,
///   beta = -<q, B p_old> / <B p_old, B p_old>   (0 at a round's first update),
///   alpha = -<r, B p> / <B p, B p>,  D += alpha p,  rho += alpha B p,
/// r being the predicted compression rho - rho0: the step along p that
/// minimises the sum of r^2 to first order, and p conjugate to the last
/// direction in the density change it causes. With `clamp` the products run
/// over the compressed particles alone (the others' error is zero). The
/// pass that moves D also measures the predicted density (returned) and
/// sets lambda from it, and zeroes acc and q for the next update.
inline CorrectionStats orthomin_update(Particles& p, const PairContext& c, real rho0,
                                       const CorrectionParams& prm, Index nfluid, int k,
                                       CorrectionState& cs, Exec exec) {
  const IndexRange fluid = p.span(Kind::Fluid);
  const Index f0 = fluid.begin;
  std::vector<real>& q = cs.bz;
  std::vector<real>& bp = cs.bdir;
  std::vector<Vec3>& dir = cs.back;
  std::vector<Vec3>& D = cs.displacement;
  std::vector<Vec3>& acc = cs.acc;
  linear_density(p, c, cs, acc, q.data(), f0, exec);
  const bool first = k == 0;
  // <q,q>, <q,bp>, <bp,bp>, <r,q>, <r,bp>
  const std::array<real, 5> s = parallel_sums<5>(exec, fluid, [&](Index i, std::array<real, 5>& a) {
    if (p.kind[i] != Kind::Fluid) return;
    const real r = p.rho[i] - rho0;
    if (prm.clamp && !(r > 0)) return;
    const real qi = q[i - f0], bi = first ? real(0) : bp[i - f0];
    a[0] += qi * qi;
    a[1] += qi * bi;
    a[2] += bi * bi;
    a[3] += r * qi;
    a[4] += r * bi;
  });
  const real beta = !first && s[2] > 0 ? -s[1] / s[2] : 0;
  const real pp = s[0] + 2 * beta * s[1] + beta * beta * s[2];
  const real alpha = pp > 0 ? -(s[3] + beta * s[4]) / pp : 0;
  const auto [sum, worst] = parallel_sum_max(exec, fluid, 0, [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return real(0);
    const Index l = i - f0;
    const Vec3 pi = first ? acc[i] : Vec3(acc[i] + beta * dir[l]);
    const real bpi = first ? q[l] : q[l] + beta * bp[l];
    dir[l] = pi;
    bp[l] = bpi;
    D[i] += alpha * pi;
    p.rho[i] += alpha * bpi;
    acc[i] = Vec3::Zero();
    q[l] = 0;
    // As measure_density_error() takes it.
    const real con = density_constraint(p.rho[i], rho0, prm.clamp);
    cs.lambda[i] = -prm.omega * con / cs.denom[l];
    return std::abs(con);
  });
  CorrectionStats predicted;
  predicted.max_error = worst;
  predicted.mean_error = nfluid > 0 ? sum / nfluid : 0;
  return predicted;
}

/// A Jacobi update of D (scaled by omega through lambda; with the
/// Chebyshev weight w where cheb), in the same pass as the zeroing of the
/// sums and the reset of the density that the next two passes add to; then
/// the predicted density and lambda from it. Returns the predicted errors.
inline CorrectionStats jacobi_update(Particles& p, const PairContext& c, real rho0,
                                     const CorrectionParams& prm, Index nfluid, bool cheb, real w,
                                     CorrectionState& cs, Exec exec) {
  const IndexRange fluid = p.span(Kind::Fluid);
  const Index f0 = fluid.begin;
  std::vector<Vec3>& D = cs.displacement;
  const real inv_rho0 = 1 / rho0;
  parallel_for(exec, fluid, [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    const Vec3 jacobi = D[i] + cs.acc[i] * inv_rho0;
    cs.acc[i] = Vec3::Zero();
    p.rho[i] = cs.rho_start[i - f0];
    if (!cheb) {
      D[i] = jacobi;
      return;
    }
    Vec3& b = cs.back[i - f0];
    const Vec3 next = w * (jacobi - b) + b;
    b = D[i];
    D[i] = next;
  });
  linear_density(p, c, cs, D, p.rho.data(), 0, exec);
  // Lambda from the predicted density, in the pass that measures it.
  CorrectionStats predicted;
  measure_density_error(p, rho0, prm, nfluid, exec, predicted, [&](Index i, real con) {
    cs.lambda[i] = -prm.omega * con / cs.denom[i - f0];
  });
  return predicted;
}

}  // namespace glacier
