// The position-based density constraint (docs/model.md §1.8; Macklin & Müller
// 2013, "Position Based Fluids", eqs. 1-12): C_i = rho_i/rho0 - 1,
// lambda_i = -omega C_i / (sum_k |grad_k C_i|^2 + eps_r),
// dx_i = (1/rho0) sum_j m_j (lambda_i + lambda_j) grad W_ij; a boundary j has
// no constraint and takes lambda extrapolated from the fluid around it. The
// update is Jacobi (all lambda, then all dx); because neighbours move
// together it overshoots, so lambda is under-relaxed by omega < 1. The
// kernel-weighted gradient shift's displacement is the same pass with
// lambda_i = -alpha h^2 C_i.
#pragma once

#include <cstdint>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/params.hpp"
#include "glacier/correction/state.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/density.hpp"
#include "glacier/physics/wall_velocity.hpp"

namespace glacier {

/// The sums lambda is made of: the density, sum_j m_j grad W_ij and the sum
/// over fluid j of |m_j grad W_ij|^2. A forward pair adds to j too: m_i W_ij
/// to `rho`, -m_i grad W_ij (grad_j W_ji = -grad_i W_ij) to `acc`, and
/// |m_i grad W_ij|^2 to `sq`. With kRecord (a linearized round's kernel
/// pass, over every entry) each entry's factor (dW/dr)/r is stored in float
/// and the entries within the support are marked in i's mask.
template <bool kRecord = false>
struct LambdaSumsTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Both;
  const real* mass;
  const Kind* kind;
  real* rho;
  Vec3* acc;
  real* sq;
  /// kRecord: fluid particle i's factors go to grad + goff[i - f0].
  float* grad = nullptr;
  const Index* goff = nullptr;
  Index f0 = 0;

  struct Self {
    real m;
    float* g;  ///< kRecord: i's stored factors
  };
  struct Sum {
    real rho, gx, gy, gz, sum_grad2;
    std::uint64_t mask;
  };
  Self self(Index i) const {
    float* g = nullptr;
    if constexpr (kRecord) g = grad + static_cast<std::size_t>(goff[i - f0]);
    return {mass[i], g};
  }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    const Index j = q.j;
    const real mj = mass[j];
    s.rho += mj * q.w;
    const real t = mj * q.f;  // m_j |grad W_ij| / r_ij
    s.gx += t * q.dx;
    s.gy += t * q.dy;
    s.gz += t * q.dz;
    if constexpr (kRecord) {
      me.g[q.e] = static_cast<float>(q.f);
      if (q.e < 64) s.mask |= static_cast<std::uint64_t>(q.f != 0) << q.e;
    }
    if constexpr (G == Group::Whole) {
      // Selected, not branched on: fluid and wall neighbours interleave.
      s.sum_grad2 += kind[j] == Kind::Fluid ? t * t * q.r2 : real(0);
    } else if constexpr (G == Group::Forward) {
      s.sum_grad2 += t * t * q.r2;
      const real u = me.m * q.f;
      rho[j] += me.m * q.w;
      Vec3& aj = acc[j];
      aj.x() -= u * q.dx;
      aj.y() -= u * q.dy;
      aj.z() -= u * q.dz;
      sq[j] += u * u * q.r2;
    }
  }
};

/// The displacement's pair term: m_j (lambda_i + lambda_j) grad W_ij to i
/// and, for a forward pair, -m_i (lambda_i + lambda_j) grad W_ij to j
/// (written to `acc`). Under WallLambda::Shepard a particle that is not
/// compressed (lambda_i = 0 under clamping, as at a free surface) feels no
/// wall: the walls' Shepard lambda there averages deeper, compressed fluid
/// and would shove it off. Under WallLambda::Linear (`all_walls`) every
/// particle feels the walls, whose fitted lambda is the fluid's at their own
/// height.
struct LambdaDisplacementTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  const real* mass;
  const Kind* kind;
  const real* lambda;
  Vec3* acc;
  bool all_walls = false;

  struct Self {
    real l, m;
  };
  struct Sum {
    real x, y, z;
  };
  Self self(Index i) const { return {lambda[i], mass[i]}; }
  bool walls(const Self& me) const { return all_walls || me.l != 0; }
  // m (lambda_i + lambda_j) f: at m = 1 the factor a forward pair's two
  // terms share (1 times a number is that number exactly).
  static real weight(real m, real li, real lj, real f) { return m * (li + lj) * f; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    const Index j = q.j;
    if constexpr (G == Group::Forward) {
      const real t = weight(1, me.l, lambda[j], q.f);
      const real w = mass[j] * t, u = me.m * t;
      s.x += w * q.dx;
      s.y += w * q.dy;
      s.z += w * q.dz;
      Vec3& aj = acc[j];
      aj.x() -= u * q.dx;
      aj.y() -= u * q.dy;
      aj.z() -= u * q.dz;
    } else {
      // In a whole list the walls are mixed in: a wall's lambda only where
      // i is compressed, as walls() gives a split pass.
      const bool seen = G == Group::Wall || all_walls || kind[j] == Kind::Fluid || me.l != 0;
      const real lj = seen ? lambda[j] : real(0);
      const real w = weight(mass[j], me.l, lj, q.f);
      s.x += w * q.dx;
      s.y += w * q.dy;
      s.z += w * q.dz;
    }
  }
};

/// Density, constraint and lambda of every fluid particle (Newton-Jacobi on
/// the constraint). With `keep` the denominator is also stored for the step's
/// later evaluations (Denominator::First). Over a split list each fluid pair
/// is evaluated once, by the particle it is forward of; the walls add to the
/// fluid particle alone.
inline void evaluate_lambda(Particles& p, const PairContext& c, real rho0,
                            const CorrectionParams& prm, bool keep, CorrectionState& cs,
                            Exec exec) {
  const CubicSpline& kernel = *c.kernel;
  const real eps_r = prm.relaxation / (kernel.h * kernel.h);
  const real inv_rho0 = 1 / rho0;
  const real w0 = kernel.W(0);
  std::vector<real>& lambda = cs.lambda;
  // g2 = |sum_j m_j grad W_ij|^2.
  auto set_lambda = [&](Index i, real sum_grad2, real g2) {
    const real con = density_constraint(p.rho[i], rho0, prm.clamp);
    const real denom = (sum_grad2 + g2) * inv_rho0 * inv_rho0 + eps_r;
    if (keep) cs.denom[i] = denom;
    lambda[i] = -prm.omega * con / denom;
  };
  if (!c.nl.split.on) {
    const LambdaSumsTerm<> term{p.mass.data(), p.kind.data(), nullptr, nullptr, nullptr};
    using Sum = LambdaSumsTerm<>::Sum;
    whole_list_pass(
        c, p, exec, ParticleSet::fluid(p), term,
        [&](Index i) { return Sum{p.mass[i] * w0, 0, 0, 0, 0, 0}; },
        [&](Index i, const Sum& s) {
          p.rho[i] = s.rho;
          set_lambda(i, s.sum_grad2, s.gx * s.gx + s.gy * s.gy + s.gz * s.gz);
        });
    return;
  }
  // The sums to j go to p.rho, acc and lambda, which the last loop turns
  // into lambda.
  std::vector<Vec3>& acc = cs.acc;
  acc.resize(static_cast<std::size_t>(p.size()));
  const FrozenPairs* fz = cs.frozen;
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    p.rho[i] = p.mass[i] * w0;
    acc[i] = Vec3::Zero();
    lambda[i] = 0;
    if (fz) {
      p.rho[i] += fz->rho(i);
      acc[i] = fz->grad(i);
      lambda[i] = fz->sq(i);
    }
  });
  const LambdaSumsTerm<> term{p.mass.data(), p.kind.data(), p.rho.data(), acc.data(),
                              lambda.data()};
  split_pass(c, exec, term, [&](Index i, const LambdaSumsTerm<>::Sum& s) {
    p.rho[i] += s.rho;
    acc[i] += Vec3(s.gx, s.gy, s.gz);
    lambda[i] += s.sum_grad2;
  });
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) set_lambda(i, lambda[i], acc[i].squaredNorm());
  });
}

/// Lambda from the density alone: the position-based method with the
/// denominator kept from the step's first evaluation, or the kernel-weighted
/// gradient shift, which takes a fixed step alpha h^2 down the gradient of
/// E = 1/2 sum_i C_i^2; that gradient at x_i is sum_j V_j (C_i + C_j) grad W_ij,
/// so the position-based displacement pass serves both.
inline void evaluate_lambda_from_density(Particles& p, const PairContext& c, real rho0,
                                         const CorrectionParams& prm, CorrectionState& cs,
                                         Exec exec) {
  compute_fluid_density(p, c.nl, c.grid, *c.kernel, exec);
  const bool newton = prm.method == CorrectionMethod::PositionBased;
  const real shift = prm.shift_step * c.kernel->h * c.kernel->h;
  const FrozenPairs* fz = cs.frozen;
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    if (fz) p.rho[i] += fz->rho(i);
    const real con = density_constraint(p.rho[i], rho0, prm.clamp);
    cs.lambda[i] = newton ? -prm.omega * con / cs.denom[i] : -shift * con;
  });
}

/// A boundary particle has no constraint of its own; it takes the Shepard
/// average of the lambda of the fluid around it, as Adami, Hu & Adams (2012,
/// eq. 27) extrapolate wall pressure. Mirroring lambda_i instead (lambda_j :=
/// lambda_i), or capping the extrapolation at lambda_i, gives side walls too
/// little support: particles along them sink while the interior rises
/// (docs/validation.md). Using lambda_i alone (lambda_j := 0) lets the fluid
/// terms, which carry lambda_i + lambda_j, outweigh the wall.
/// WallLambda::Linear fits the fluid's lambda linearly around the boundary
/// particle and takes the fit at its centre (FluidLinearFitTerm). Near a free
/// surface beside a wall the Shepard average mixes the uncompressed top with
/// the compressed fluid below it and overstates lambda at the top; the fit
/// gives the value at the wall particle's own height, and so every fluid
/// particle can feel the wall. Under clamping a fitted lambda that would pull
/// (lambda > 0) is cut to 0. The fit's covariance is inverted at a
/// correction's first extrapolation and kept for the rest of it (the
/// positions move by a fraction of a spacing within one); an eigen
/// decomposition per wall particle and iteration would cost more than the
/// rest of the wall pass.
inline void extrapolate_boundary_lambda(const Particles& p, const PairContext& c,
                                        const CorrectionParams& prm, CorrectionState& cs,
                                        Exec exec) {
  if (prm.wall_lambda == WallLambda::Linear) {
    const bool refit = !cs.wall_fit_current;
    fluid_fit_at_walls(p, c.nl, c.grid, *c.kernel, cs.lambda, refit, cs.wall_fit, exec,
                       [&](Index i, real l) { cs.lambda[i] = prm.clamp && l > 0 ? real(0) : l; });
    cs.wall_fit_current = true;
    return;
  }
  fluid_average_at_walls(
      p, c.nl, c.grid, *c.kernel, cs.lambda, exec,
      [&](Index i, real sum, real wsum) { cs.lambda[i] = wsum > 0 ? sum / wsum : 0; });
}

/// The displacement of every fluid particle from lambda, handed to
/// emit(i, dx_i).
template <class Emit>
inline void displace_lambda(const Particles& p, const PairContext& c, real rho0,
                            const CorrectionParams& prm, CorrectionState& cs, Exec exec,
                            Emit& emit) {
  const bool all_walls = prm.wall_lambda == WallLambda::Linear;
  if (!c.nl.split.on) {
    const LambdaDisplacementTerm term{p.mass.data(), p.kind.data(), cs.lambda.data(), nullptr,
                                      all_walls};
    whole_list_pass(
        c, p, exec, ParticleSet::fluid(p), term,
        [](Index) { return LambdaDisplacementTerm::Sum{}; },
        [&](Index i, const LambdaDisplacementTerm::Sum& s) {
          emit(i, Vec3(s.x, s.y, s.z) / rho0);
        });
    return;
  }
  std::vector<Vec3>& acc = cs.acc;
  // Sized here too: a lambda taken from the density alone sizes nothing.
  acc.resize(static_cast<std::size_t>(p.size()));
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) acc[i] = Vec3::Zero();
  });
  const LambdaDisplacementTerm term{p.mass.data(), p.kind.data(), cs.lambda.data(), acc.data(),
                                    all_walls};
  split_pass(c, exec, term,
             [&](Index i, const LambdaDisplacementTerm::Sum& s) { acc[i] += Vec3(s.x, s.y, s.z); });
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) emit(i, acc[i] / rho0);
  });
}

}  // namespace glacier
