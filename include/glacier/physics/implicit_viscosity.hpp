// Implicit (backward-Euler) viscosity: the provisional velocity solves
//   (I - dt nu L) v = v*,   v* = v^n + dt g,
// with L the Morris SPH Laplacian (morris.hpp; docs/model.md §1.6), for
// every fluid particle at once. It has no time-step limit, which is what a
// viscosity 10^4 times above the explicit limit needs.
//
// Boundary neighbours j enter L with a velocity of their own, known before the
// solve, so each contributes only to the diagonal and the right-hand side:
//   Own      u_j = v_j                 -> c_ij (v_i - v_j)
//   Mirrored u_j = 2 v_j - v_i         -> 2 c_ij (v_i - v_j)
// (the pairwise mirror: for the pair i, j, the no-slip plane lies midway
// between them; on a lattice wall at h = spacing it is Adami's mirror of the
// explicit step, whose Shepard average sees only the first fluid layer).
//
// With c_ij = -w_ij >= 0 the Morris pair weight, m_i c_ij is symmetric, so the
// operator is symmetric positive definite in the mass-weighted inner product
// <x, y> = sum_i m_i x_i . y_i, and the conjugate gradient applies. The
// operator acts on each velocity component alike, so its 3x3 diagonal blocks
// are multiples of the identity: the block-Jacobi preconditioner is the
// Jacobi one. The solve starts from v* plus the viscous increment of the last
// step (warm start), which is the solution itself once the flow is steady.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/physics/morris.hpp"
#include "glacier/physics/wall_velocity.hpp"

namespace glacier {

struct ImplicitViscosityParams {
  real tolerance = 1e-6;     ///< stop at |r|_M <= tolerance |b|_M
  int max_iterations = 200;  ///< conjugate-gradient iteration cap
  bool warm_start = true;    ///< start from v* + the last step's increment
  real regularization = kMorrisRegularization;  ///< eta^2 / h^2 of the Morris weight (morris.hpp)
};

struct ImplicitViscosityStats {
  int iterations = 0;
  real residual = 0;  ///< final |r|_M / |b|_M
  bool converged = true;
};

/// The pair terms of the backward-Euler system, with c_ij = -(the Morris
/// weight of j in i's sum) >= 0. Row i's diagonal sum and right-hand side: a
/// fluid j adds c_ij to the diagonal; a wall j, whose velocity is known,
/// kappa c_ij to the diagonal and a kappa c_ij v_j to the right-hand side.
/// A bed particle under a friction law adds nothing: the bed is free-slip in
/// the viscous term, and the law grips the ice instead (friction.hpp).
struct ImplicitDiagonalTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  MorrisWeight weight;
  const real* mass;
  const real* rho;
  const Kind* kind;
  const Vec3* v;
  real a, kappa;  ///< dt nu, and the walls' factor (1 own velocity, 2 mirrored)
  const std::uint64_t* id;
  FrictionParams slide;  ///< its bed is free-slip where the law is on

  struct Self {
    real rho;
  };
  struct Sum {
    Vec3 rhs;
    real dsum;
  };
  Self self(Index i) const { return {rho[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the implicit viscosity reads whole fluid lists");
    const real c = -weight(mass[q.j], me.rho, rho[q.j], q.f, q.r2);
    if (kind[q.j] == Kind::Fluid) {
      s.dsum += c;
    } else if (!(slide.on() && slide.is_bed(id[q.j]))) {
      s.dsum += kappa * c;
      s.rhs += a * kappa * c * v[q.j];
    }
  }
};

/// Row i's off-diagonal product: sum over fluid j of c_ij x_j.
struct ImplicitOffDiagonalTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  MorrisWeight weight;
  const real* mass;
  const real* rho;
  const Kind* kind;
  const Vec3* x;

  struct Self {
    real rho;
  };
  struct Sum {
    Vec3 off;
  };
  Self self(Index i) const { return {rho[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the implicit viscosity reads whole fluid lists");
    if (kind[q.j] == Kind::Fluid) s.off += -weight(mass[q.j], me.rho, rho[q.j], q.f, q.r2) * x[q.j];
  }
};

/// The friction law the implicit system holds (none where `law` is null):
/// the law, bed_column_weight for its area shares, and the clusters' ids
/// (members are slid as bodies after the solve).
struct BasalDrag {
  const FrictionParams* law = nullptr;
  real column_weight = 1;
  const std::int32_t* cluster = nullptr;
};

class ImplicitViscosity {
 public:
  /// Solves for the provisional velocity of every fluid particle: on entry
  /// p.v holds v*, on return the solution. Boundary particles are unchanged.
  /// The list must hold each fluid particle's neighbours within the support,
  /// and p.rho the current densities.
  ImplicitViscosityStats solve(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                               const CubicSpline& kernel, real nu, real dt, WallVelocity mode,
                               const ImplicitViscosityParams& prm, Exec exec,
                               const BasalDrag& basal = {}) {
    ImplicitViscosityStats st;
    const Index n = p.size();
    const auto sn = static_cast<std::size_t>(n);
    const real a = dt * nu;
    const real kappa = mode == WallVelocity::Mirrored ? real(2) : real(1);
    b_.resize(sn);
    diag_.resize(sn);
    x_.resize(sn);
    r_.resize(sn);
    z_.resize(sn);
    d_.resize(sn);
    q_.resize(sn);
    const bool warm = prm.warm_start && warm_layout_ == p.layout && dv_.size() == sn;

    const PairContext c{nl, grid, p.x, &kernel};
    const MorrisWeight weight(kernel, prm.regularization);
    // The friction law inside the system: dt c_i (I - n_i n_i^T) on the row
    // of each fluid particle near a sliding bed (not a cluster member: its
    // cluster is slid as a body after the clusters' mean), c_i = beta^2
    // phi(u) A_i / m_i taken at the first guess (the last step's solution,
    // once warm: at a steady state exactly the law's).
    const FrictionParams& slide = basal.law ? *basal.law : FrictionParams{};
    // Without the law nothing is stored or read: the solve is the plain one.
    const bool with_drag = slide.on();
    if (with_drag)
      drag_.assign(sn, 0);
    else
      drag_.clear();
    if (with_drag) {
      normal_.resize(sn);
      const BedContactTerm bed{p.kind.data(), p.id.data(), p.mass.data(), p.rho.data(), slide};
      const real area_per_gamma = slide.spacing * slide.spacing / basal.column_weight;
      parallel_for(exec, n, [&](Index i) {
        if (p.kind[i] != Kind::Fluid || (basal.cluster && basal.cluster[i] != kNoCluster)) return;
        const BedContactTerm::Sum s = sum_whole_list(c, bed, i, {});
        const Vec3 g(s.gx, s.gy, s.gz);
        if (!(s.gamma > 0) || !(g.norm() > 0)) return;
        const Vec3 nrm = -g / g.norm();
        const Vec3 guess = warm ? Vec3(p.v[i] + dv_[i]) : p.v[i];
        const real speed = (guess - guess.dot(nrm) * nrm).norm();
        drag_[i] = dt * drag_coefficient(slide, slide.beta2_at(p.x[i]), speed) * area_per_gamma *
                   s.gamma / p.mass[i];
        normal_[i] = nrm;
      });
    }
    // Right-hand side, diagonal and first guess.
    const ImplicitDiagonalTerm diag_term{weight,        p.mass.data(), p.rho.data(),
                                         p.kind.data(), p.v.data(),    a,
                                         kappa,         p.id.data(),   slide};
    parallel_for(exec, n, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) {
        b_[i] = x_[i] = Vec3::Zero();
        diag_[i] = 1;
        return;
      }
      const ImplicitDiagonalTerm::Sum s = sum_whole_list(c, diag_term, i, {p.v[i], 0});
      b_[i] = s.rhs;
      diag_[i] = 1 + a * s.dsum;
      x_[i] = warm ? Vec3(p.v[i] + dv_[i]) : p.v[i];
    });
    // q = A x over fluid particles (boundary entries stay zero).
    auto apply = [&](const std::vector<Vec3>& x, std::vector<Vec3>& q) {
      const ImplicitOffDiagonalTerm term{weight, p.mass.data(), p.rho.data(), p.kind.data(),
                                         x.data()};
      parallel_for(exec, n, [&](Index i) {
        if (p.kind[i] != Kind::Fluid) {
          q[i] = Vec3::Zero();
          return;
        }
        const Vec3 off = sum_whole_list(c, term, i, {Vec3::Zero()}).off;
        q[i] = diag_[i] * x[i] - a * off;
        if (with_drag && drag_[i] > 0)
          q[i] += drag_[i] * (x[i] - x[i].dot(normal_[i]) * normal_[i]);
      });
    };
    auto dot = [&](const std::vector<Vec3>& u, const std::vector<Vec3>& w) {
      return parallel_sum(exec, n, [&](Index i) {
        return p.kind[i] == Kind::Fluid ? p.mass[i] * u[i].dot(w[i]) : real(0);
      });
    };

    const real bnorm = std::sqrt(dot(b_, b_));
    apply(x_, q_);
    parallel_for(exec, n, [&](Index i) {
      r_[i] = b_[i] - q_[i];
      z_[i] = r_[i] / (with_drag ? diag_[i] + drag_[i] : diag_[i]);
      d_[i] = z_[i];
    });
    real rz = dot(r_, z_);
    real rnorm = std::sqrt(dot(r_, r_));
    const real target = prm.tolerance * bnorm;
    int k = 0;
    while (rnorm > target && k < prm.max_iterations) {
      apply(d_, q_);
      const real dq = dot(d_, q_);
      if (!(dq > 0)) break;  // d = 0 (exact solution) or a lost direction
      const real alpha = rz / dq;
      parallel_for(exec, n, [&](Index i) {
        x_[i] += alpha * d_[i];
        r_[i] -= alpha * q_[i];
        z_[i] = r_[i] / (with_drag ? diag_[i] + drag_[i] : diag_[i]);
      });
      const real rz_new = dot(r_, z_);
      const real beta = rz_new / rz;
      rz = rz_new;
      parallel_for(exec, n, [&](Index i) { d_[i] = z_[i] + beta * d_[i]; });
      rnorm = std::sqrt(dot(r_, r_));
      ++k;
    }
    st.iterations = k;
    st.residual = bnorm > 0 ? rnorm / bnorm : rnorm;
    st.converged = rnorm <= target;

    // The increment over v* seeds the next step's solve.
    dv_.resize(sn);
    parallel_for(exec, n, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) {
        dv_[i] = Vec3::Zero();
        return;
      }
      dv_[i] = x_[i] - p.v[i];
      p.v[i] = x_[i];
    });
    warm_layout_ = p.layout;
    return st;
  }

  /// Keeps the warm start through a reordering of the particles (new index k
  /// holds old index order[k]); `before` and `after` are p.layout around it.
  void permute(const std::vector<Index>& order, std::uint64_t before, std::uint64_t after) {
    if (warm_layout_ != before || dv_.size() != order.size()) return;
    Particles::permute_field(dv_, order);
    warm_layout_ = after;
  }

  /// The warm start for particles of layout `layout` (empty when it is not theirs).
  std::vector<Vec3> increment(std::uint64_t layout) const {
    return warm_layout_ == layout ? dv_ : std::vector<Vec3>();
  }
  /// Takes a warm start saved by increment(); an empty one starts cold.
  void restore_increment(const std::vector<Vec3>& dv, std::uint64_t layout) {
    dv_ = dv;
    warm_layout_ = dv.empty() ? ~std::uint64_t(0) : layout;
  }

  std::size_t bytes() const {
    return (b_.capacity() + x_.capacity() + r_.capacity() + z_.capacity() + d_.capacity() +
            q_.capacity() + dv_.capacity()) *
               sizeof(Vec3) +
           (diag_.capacity() + drag_.capacity()) * sizeof(real) + normal_.capacity() * sizeof(Vec3);
  }

 private:
  std::vector<Vec3> b_, x_, r_, z_, d_, q_, dv_, normal_;
  std::vector<real> diag_, drag_;  ///< drag_: dt c_i of the friction law (0 off the bed)
  std::uint64_t warm_layout_ = ~std::uint64_t(0);
};

}  // namespace glacier
