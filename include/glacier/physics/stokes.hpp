// The Stokes regime (docs/model.md §1.16): at Re ~ 1e-12 inertia is nothing,
// and at each instant the velocity u and the pressure p of the ice solve
//   -div(2 eta D) + grad p = rho0 g,   div u = 0,   2 D = grad u + (grad u)^T,
// with eta the rheology's (rheology.hpp), a no-slip bed or a friction law on
// it, and a free surface. The stress divergence div(2 eta D) is div(eta
// grad u) + div(eta (grad u)^T) (StokesParams::full_stress; without it the
// first part alone, exact where eta varies across the flow only, the slab).
// In SPH, per unit volume, on every fluid particle i (V_j = m_j / rho0, ice
// being incompressible):
//   sum_j c_ij (u_i - u_j) [+ (T u)_i] + (grad p)_i = rho0 g,
//   c_ij = -V_j 2 eta_ij F_ij / N_ij >= 0,  F_ij = r_ij . grad_i W_ij / (r_ij^2 + 0.01 h^2),
// the Morris Laplacian with the pair viscosity eta_ij (RheologyParams::pair),
// divided by its second moment along the pair N_ij (MorrisMomentTerm);
//   (grad p)_i = B_i sum_j V_j (p_j - p_i) grad_i W_ij,
//   (div u)_i = tr(sum_j V_j (u_j - u_i) (x) grad_i W_ij B_i),
// B_i the renormalization (exact for linear fields on any arrangement). The
// transposed part T is the weak form of -div(eta (grad u)^T) over the SPH
// gradient (G u)_i = sum_j V_j (u_j - u_i) (x) grad_i W_ij: <T x, y> = sum_i
// V_i eta~_i (G x)_i^T : (G y)_i (StressGradientTerm). V_i c_ij is
// symmetric, and so is T, so the velocity operator is self-adjoint in the
// volume-weighted inner product <x, y> = sum_i V_i x_i . y_i and the
// conjugate gradient solves it. A free-surface particle (its kernel holds
// less than 0.9 of ice) has no divergence constraint and the surface's
// pressure: 0, or with the full stress the normal stress 2 eta n.D.n (n =
// -grad(sum_j V_j W_ij) normalized) at the current u (Picard), together
// with the viscous normal traction 2 eta (n.D.n) n on its share of the
// surface (surface_column_weight), which neither the Morris sum nor T
// carries: both take no flux through the kernel's missing part.
//
// One solve is an outer loop, each iteration:
//   1. eta_i from the strain rate of the current u (Picard; Newtonian: fixed),
//      and from the same u the surface's pressure and normal traction;
//   2. the walls' pressure extrapolated from the fluid's (Adami, Hu & Adams
//      2012, eq. 27 at rest): p_w = (sum_f p_f W_wf + rho0 g . sum_f r_wf W_wf)
//      / sum_f W_wf;
//   3. u from the velocity system at the current p and eta (conjugate
//      gradient, Jacobi preconditioned, from the current u);
//   4. p_i <- p_i - omega eta_i (div u)_i (Uzawa: for a uniform eta the Schur
//      complement of the continuous problem is 1 / eta), and (u, p) mixed
//      with the last iterates by Anderson acceleration (core/anderson.hpp).
// It stops when the relative change of u and the divergence h |div u| / |u|
// (both volume-weighted norms, |u| at least the scene's velocity scale) are
// below the tolerance. Boundary walls enter the velocity system with their
// own (mirrored) velocity, as in the implicit viscosity
// (implicit_viscosity.hpp). A bed under a friction law keeps its wall term
// along the bed normal only (no flow through it, no shear stress from it),
// and the law's traction beta^2 phi(|u_t|) A_i / V_i acts on the tangential
// velocity, phi taken at the current u (Picard).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "glacier/core/anderson.hpp"
#include "glacier/core/conjugate_gradient.hpp"
#include "glacier/core/error.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/physics/morris.hpp"
#include "glacier/physics/rheology.hpp"
#include "glacier/physics/wall_velocity.hpp"

namespace glacier {

struct StokesParams {
  // The defaults are the config's (stokes.*; test_stokes checks they agree).
  real tolerance = 1e-6;     ///< outer loop: relative velocity change and h |div u| / |u|
  int max_iterations = 200;  ///< outer (Picard and Uzawa) iterations
  real cg_tolerance = 1e-9;  ///< velocity system: |r|_V <= this |b|_V
  int cg_max_iterations = 5000;
  real pressure_step = 1;  ///< omega of the Uzawa update
  int anderson_depth = 8;  ///< iterates the outer loop's Anderson acceleration mixes (0: none)
  /// The viscous stress: the full div(2 eta D), its transposed part T in the
  /// system, with the free surface's normal stress; or div(eta grad u) alone,
  /// exact where eta varies only across the flow (the slab).
  bool full_stress = true;
  /// The strain rate the first viscosity is taken at when the ice is at rest
  /// (the scene's velocity over its thickness) [a^-1].
  real initial_rate = 1;
  /// The lattice spacing across the free surface [m]: each surface particle's
  /// share of the surface is spacing^2 times its missing kernel fraction over
  /// surface_column_weight's (0: the kernel's h stands in).
  real spacing = 0;
  /// The scene's velocity scale [m/a]: the convergence tests divide by the
  /// larger of |u| and it, so that they mean something where the ice is at rest.
  real velocity_scale = 0;
  /// Asked before each outer iteration: true abandons the solve with an
  /// InterruptedError (the executable's SIGINT/SIGTERM flag); none: never.
  std::function<bool()> stop_requested;
};

struct StokesStats {
  int iterations = 0;     ///< outer iterations
  int cg_iterations = 0;  ///< conjugate-gradient iterations, all outer iterations together
  real change = 0;        ///< the last relative velocity change
  real divergence = 0;    ///< the last h |div u| / |u|
  bool converged = true;
  real rate_min = 0, rate_max = 0;  ///< effective strain rate over the fluid [a^-1]
  real eta_min = 0, eta_max = 0;    ///< viscosity over the fluid [Pa a]
  std::vector<real> change_history, divergence_history;  ///< per outer iteration
};

/// A Stokes solve that did not converge in stokes.max_iterations: the step
/// stops, and the outer loop's history goes with the error, for the run's
/// stokes_convergence.csv.
class StokesConvergenceError : public NumericalError {
 public:
  StokesConvergenceError(const std::string& what, long step, double time, StokesStats stats)
      : NumericalError(what, step, time), stats_(std::move(stats)) {}
  const StokesStats& stats() const noexcept { return stats_; }

 private:
  StokesStats stats_;
};

/// The friction law of the bed in the Stokes system (none where `law` is null).
struct StokesBed {
  const FrictionParams* law = nullptr;
  real column_weight = 1;  ///< bed_column_weight for the area shares
};

/// The second moment of the Morris weight around i, T_i = sum_j V_j (-F_ij)
/// r_ij r_ij^T over every neighbour (fluid and walls): the Laplacian of a
/// quadratic field along a direction e comes out e^T T_i e times the exact
/// one (1.0127 on a cubic lattice at h = s, 0.9966 with its layers sheared
/// by half a spacing). Stored as its 6 independent entries.
struct MorrisMomentTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Both;
  real eta2;  ///< 0.01 h^2
  const real* mass;
  real rho0;

  struct Self {};
  struct Sum {
    real xx, yy, zz, xy, xz, yz;
    Mat3 M;        ///< sum V_j (x_j - x_i) (x) grad_i W_ij, the gradients' renormalization
    real volume;   ///< sum V_j W_ij over the neighbours (i's own share added by the caller)
    Vec3 dvolume;  ///< its gradient, sum V_j grad_i W_ij (into the ice at a free surface)
  };
  Self self(Index) const { return {}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self&, const Pair& q) const {
    static_assert(G == Group::Whole, "the moment reads whole lists");
    const Vec3 r(q.dx, q.dy, q.dz);
    s.M.noalias() -= (mass[q.j] / rho0 * q.f * r) * r.transpose();
    s.volume += mass[q.j] / rho0 * q.w;
    s.dvolume += mass[q.j] / rho0 * q.f * r;
    const real w = -mass[q.j] / rho0 * q.f / (q.r2 + eta2) * q.r2;  // V_j (-F_ij)
    s.xx += w * q.dx * q.dx;
    s.yy += w * q.dy * q.dy;
    s.zz += w * q.dz * q.dz;
    s.xy += w * q.dx * q.dy;
    s.xz += w * q.dx * q.dz;
    s.yz += w * q.dy * q.dz;
  }
};

/// A particle whose kernel holds less than this fraction of ice (sum V_j W_ij,
/// itself included) is a free-surface one: 0.80 for the top layer of a lattice
/// at h = s, 1.00 for the next.
inline constexpr real kFreeSurfaceFraction = real(0.9);

/// Gamma_s: the missing kernel fraction 1 - sum_j V_j W_ij (itself included)
/// summed over a column of lattice sites at depths (k + 1/2) s under a flat
/// free surface, over the sites that count as free-surface ones (the kernel
/// holds less than kFreeSurfaceFraction of ice). A free-surface particle's
/// share of the surface is s^2 (1 - sum V_j W_ij) / Gamma_s, so that a lattice
/// column holds s^2 (docs/model.md §1.16).
inline real surface_column_weight(const CubicSpline& kernel, real s) {
  const int reach = static_cast<int>(std::ceil(kernel.support() / s)) + 1;
  real sum = 0;
  for (int k = 0; k <= reach; ++k) {
    real held = 0;
    for (int c = 0; c <= k + reach; ++c)
      for (int a = -reach; a <= reach; ++a)
        for (int b = -reach; b <= reach; ++b) {
          const real dz = real(c - k) * s;
          held += s * s * s * kernel.W(std::sqrt(real(a * a + b * b) * s * s + dz * dz));
        }
    if (held < kFreeSurfaceFraction) sum += 1 - held;
  }
  return sum;
}

/// r^T T r / r^2 for the moment T stored as {xx, yy, zz, xy, xz, yz}.
inline real moment_along(const std::array<real, 6>& T, real dx, real dy, real dz, real r2) {
  return (T[0] * dx * dx + T[1] * dy * dy + T[2] * dz * dz +
          2 * (T[3] * dx * dy + T[4] * dx * dz + T[5] * dy * dz)) /
         r2;
}

/// Row i of the velocity system and its pressure gradient, in one pass over
/// i's whole list, every entry: the operator's coefficient of each fluid
/// neighbour is stored at coef[first + e] (0 for a wall), and
///   c_ij = V_j 2 eta_ij (-F_ij) / N_ij,  N_ij = (m_i + m_j) / 2,
/// m_i = r^T T_i r / r^2 the moment along the pair (MorrisMomentTerm; a wall
/// takes i's), so that the Laplacian of a quadratic field is exact along the
/// pair directions whatever the arrangement. A fluid j adds c_ij to `a`; a
/// wall j kappa c_ij, to `a` with kappa c_ij v_j to the right-hand side, or,
/// for a bed under a friction law, to `s` (the coefficient of the bed-normal
/// part). V_i c_ij is symmetric.
struct StokesRowTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  real eta2;  ///< 0.01 h^2
  real rho0;
  const RheologyParams* rheo;
  const real* mass;
  const Kind* kind;
  const std::uint64_t* id;
  const Vec3* v;
  const real* eta;
  const real* rate;       ///< effective strain rate e_i
  const Vec3* grad_rate;  ///< its gradient
  const std::array<real, 6>* moment;
  const real* pressure;
  real kappa;  ///< the walls' factor (1 own velocity, 2 mirrored)
  const FrictionParams* slide;
  const Index* first;  ///< each particle's first entry in coef
  real* coef;

  struct Self {
    real eta, p, e;
    Vec3 ge;
    std::array<real, 6> T;
    Index first;
  };
  struct Sum {
    real a, s;
    real a1;  ///< a + s with every viscosity 1: (a + s) / a1 is i's mean pair viscosity
    Vec3 wall_rhs;
    Vec3 dp;  ///< sum V_j (p_j - p_i) grad_i W_ij (renormalized by the caller)
  };
  Self self(Index i) const {
    return {eta[i], pressure[i], rate[i], grad_rate[i], moment[i], first[i]};
  }
  bool walls(const Self&) const { return true; }
  /// The viscosity of the pair of i and wall j where the pair's difference
  /// quotient is centred: (u_i - u_j)/|r_ij| with the mirrored u_j is the mean
  /// shear between i and the no-slip face midway to j, centred a quarter of
  /// the way from i to j. The strain rate is extrapolated there along its
  /// gradient (kept within a factor 2 of i's own).
  real wall_eta(const Self& me, const Vec3& r) const {
    const real e = std::clamp(me.e - real(0.25) * me.ge.dot(r), real(0.5) * me.e, 2 * me.e);
    return rheo->eta(e * e);
  }
  template <Group G>
  void pair(Sum& sum, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the Stokes system reads whole fluid lists");
    const Index j = q.j;
    real& c_out = coef[me.first + q.e];
    c_out = 0;
    if (!(q.r2 > 0) || q.f == 0) return;  // beyond the support (every entry is visited)
    const real F = q.f * q.r2 / (q.r2 + eta2);
    const real V = mass[j] / rho0;
    const Vec3 r(q.dx, q.dy, q.dz);
    sum.dp += V * (pressure[j] - me.p) * q.f * r;
    const real mi = moment_along(me.T, q.dx, q.dy, q.dz, q.r2);
    if (kind[j] == Kind::Fluid) {
      const real mj = moment_along(moment[j], q.dx, q.dy, q.dz, q.r2);
      const real c1 = -V * 2 * F / (real(0.5) * (mi + mj));
      c_out = rheo->pair(me.eta, eta[j]) * c1;
      sum.a += c_out;
      sum.a1 += c1;
      return;
    }
    const real c1 = -V * 2 * F / mi;
    const real c = wall_eta(me, r) * c1;
    sum.a1 += kappa * c1;
    if (slide->on() && slide->is_bed(id[j])) {
      sum.s += kappa * c;
    } else {
      sum.a += kappa * c;
      sum.wall_rhs += kappa * c * v[j];
    }
  }
};

/// (div u)_i = tr(B_i sum_j V_j (u_j - u_i) (x) grad_i W_ij), walls at their
/// own velocity: the trace of the renormalized velocity gradient, which a
/// shear flow over a sheared lattice leaves at 0 (the plain sum does not).
struct DivergenceTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  const real* mass;
  real rho0;
  const Vec3* u;

  struct Self {
    Vec3 u;
  };
  struct Sum {
    Mat3 G;
  };
  Self self(Index i) const { return {u[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the divergence reads whole fluid lists");
    const Vec3 r(q.dx, q.dy, q.dz);
    s.G.noalias() += (mass[q.j] / rho0 * q.f * (u[q.j] - me.u)) * r.transpose();
  }
};

/// The transposed part of the stress, set up once per solve: each entry's
/// w_e = V_j grad_i W_ij (stored at dw[first + e], 0 for a wall) and i's sums
/// of it over the fluid and over the walls its velocity gradient reads (a bed
/// under a friction law left out, as in VelocityGradientTerm). With them
/// (G u)_i = sum_fluid u_j (x) w_e - u_i (x) s_i, s_i = sum_fluid w_e + kappa
/// sum_walls w_e (the walls at rest), and the weak form's adjoint is
///   (T x)_i = -sum_fluid tau_j w_e - tau_i s_i,  tau = eta~ (G x)^T,
/// eta~_i the mean of i's pair viscosities weighted as the Morris sum weighs
/// them (StokesRowTerm::Sum::a1), so that the two parts see one viscosity:
/// a constant tau in a full support gives 0 (to the arrangement's symmetry),
/// one cut by the free surface its traction. With i's own eta (up to ten
/// times its harmonic pair means where the strain rate falls to the surface)
/// the operator is indefinite; and the gradient is not
/// renormalized: cut by the surface as the Morris sum is, it keeps the
/// operator positive. A renormalized one sees a surface particle's rotation
/// whole where the Morris sum sees part of it, and there the two together
/// are indefinite (measured: the conjugate gradient breaks down, the outer
/// loop stalls; docs/model.md §1.16).
struct StressGradientTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  const real* mass;
  real rho0;
  const Kind* kind;
  const std::uint64_t* id;
  const FrictionParams* slide;
  const Index* first;
  Vec3* dw;

  struct Self {
    Index first;
  };
  struct Sum {
    Vec3 fluid, wall;
  };
  Self self(Index i) const { return {first[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the stress's gradients read whole lists");
    Vec3& out = dw[me.first + q.e];
    out = Vec3::Zero();
    if (!(q.r2 > 0) || q.f == 0) return;
    const Vec3 r(q.dx, q.dy, q.dz);
    const Vec3 w = mass[q.j] / rho0 * q.f * r;
    if (kind[q.j] == Kind::Fluid) {
      out = w;
      s.fluid += w;
    } else if (slide->on() && slide->is_bed(id[q.j])) {
      return;
    } else {
      s.wall += w;
    }
  }
};

/// A wall particle's pressure, from its fluid neighbours' (Adami et al. 2012):
/// sums of W p_f, W (g . r_wf) and W.
struct WallPressureTerm {
  static constexpr KernelTerms kTerms = KernelTerms::W;
  const Kind* kind;
  const real* pressure;
  Vec3 g;

  struct Self {};
  struct Sum {
    real p, head, w;
  };
  Self self(Index) const { return {}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self&, const Pair& q) const {
    static_assert(G == Group::Whole, "a wall's pressure reads its whole list");
    if (kind[q.j] != Kind::Fluid) return;
    s.p += q.w * pressure[q.j];
    s.head += q.w * (g.x() * q.dx + g.y() * q.dy + g.z() * q.dz);
    s.w += q.w;
  }
};

class StokesSolver {
 public:
  /// Solves for the velocity (into p.v, fluid particles) and the pressure
  /// (pressure()) of the Stokes problem at the particles' positions. p.rho
  /// must hold the current densities, the list every fluid particle's whole
  /// list within the support. The last solve's pressure (same layout) is the
  /// first guess, and p.v the velocity's.
  StokesStats solve(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                    const CubicSpline& kernel, const RheologyParams& rheo, real rho0, const Vec3& g,
                    WallVelocity mode, const StokesParams& prm, Exec exec,
                    const StokesBed& bed = {}) {
    StokesStats st;
    const Index n = p.size();
    const auto sn = static_cast<std::size_t>(n);
    const real kappa = mode == WallVelocity::Mirrored ? real(2) : real(1);
    const real eta2 = real(0.01) * kernel.h * kernel.h;
    if (warm_layout_ != p.layout || pressure_.size() != sn) pressure_.assign(sn, 0);
    eta_.resize(sn);
    rate_.resize(sn);
    a_.resize(sn);
    s_.resize(sn);
    drag_.assign(sn, 0);
    normal_.assign(sn, Vec3::Zero());
    surface_normal_.assign(sn, Vec3::Zero());
    surface_share_.assign(sn, 0);
    traction_.assign(sn, Vec3::Zero());
    area_.assign(sn, 0);
    b_.resize(sn);
    u_.resize(sn);
    div_.assign(sn, 0);
    const PairContext c{nl, grid, p.x, &kernel};
    const IndexRange fluid = p.span(Kind::Fluid);
    auto is_fluid = [&](Index i) { return p.kind[i] == Kind::Fluid; };
    // Ice is incompressible: every particle's volume is its rest volume m / rho0
    // (the SPH density of a particle at the free surface is short of rho0 by
    // the kernel's missing part, and m / rho there would inflate its volume).
    rest_rho_.assign(sn, rho0);
    const real* rrho = rest_rho_.data();
    auto volume = [&](Index i) { return p.mass[i] / rho0; };
    auto dot = [&](const std::vector<Vec3>& x, const std::vector<Vec3>& y) {
      return parallel_sum(
          exec, n, [&](Index i) { return is_fluid(i) ? volume(i) * x[i].dot(y[i]) : real(0); });
    };

    // The bed under a friction law: each fluid particle's normal and area share.
    const FrictionParams none{};
    const FrictionParams& slide = bed.law ? *bed.law : none;
    if (slide.on()) {
      const BedContactTerm term{p.kind.data(), p.id.data(), p.mass.data(), rrho, slide};
      const real area_per_gamma = slide.spacing * slide.spacing / bed.column_weight;
      parallel_for(exec, n, [&](Index i) {
        if (!is_fluid(i)) return;
        const BedContactTerm::Sum s = sum_whole_list(c, term, i, {});
        const Vec3 gv(s.gx, s.gy, s.gz);
        if (!(s.gamma > 0) || !(gv.norm() > 0)) return;
        normal_[i] = -gv / gv.norm();
        area_[i] = area_per_gamma * s.gamma;
      });
    }

    // The Morris weight's moments (the positions are fixed through the solve)
    // and where each fluid particle's coefficients are stored.
    moment_.assign(sn, std::array<real, 6>{});
    renorm_.assign(sn, Mat3::Identity());
    free_.assign(sn, 0);
    first_.assign(sn + 1, 0);
    for (Index i = 0; i < n; ++i) first_[i + 1] = first_[i] + (is_fluid(i) ? nl.counts[i] : 0);
    coef_.assign(static_cast<std::size_t>(first_[sn]), 0);
    const MorrisMomentTerm mterm{eta2, p.mass.data(), rho0};
    const real s_across = prm.spacing > 0 ? prm.spacing : kernel.h;
    const real gamma_s = prm.full_stress ? surface_column_weight(kernel, s_across) : real(1);
    parallel_for(exec, n, [&](Index i) {
      if (!is_fluid(i)) return;
      MorrisMomentTerm::Sum m{};
      m.M = Mat3::Zero();
      m.dvolume = Vec3::Zero();
      m = sum_whole_list(c, mterm, i, m);
      moment_[i] = {m.xx, m.yy, m.zz, m.xy, m.xz, m.yz};
      renorm_[i] =
          std::abs(m.M.determinant()) > real(1e-3) ? Mat3(m.M.inverse()) : Mat3::Identity();
      // The free surface (kFreeSurfaceFraction) carries the surface's
      // pressure, 0 until the full stress sets it.
      const real held = m.volume + volume(i) * kernel.W(0);
      free_[i] = held < kFreeSurfaceFraction ? 1 : 0;
      if (free_[i]) pressure_[i] = 0;
      if (free_[i] && m.dvolume.norm() > 0) surface_normal_[i] = -m.dvolume / m.dvolume.norm();
      // Its share of the surface per unit volume, A_i / V_i.
      if (free_[i]) {
        surface_share_[i] = s_across * s_across * (1 - held) / (gamma_s * volume(i));
      }
    });
    if (prm.full_stress) {
      dw_.assign(coef_.size(), Vec3::Zero());
      raw_.assign(sn, Vec3::Zero());
      tau_.assign(sn, Mat3::Zero());
      eta_t_.assign(sn, 0);
      const StressGradientTerm gterm{p.mass.data(), rho0,          p.kind.data(), p.id.data(),
                                     &slide,        first_.data(), dw_.data()};
      parallel_for(exec, n, [&](Index i) {
        if (!is_fluid(i)) return;
        const StressGradientTerm::Sum g = sum_whole_list<StressGradientTerm, Entries::Every>(
            c, gterm, i, {Vec3::Zero(), Vec3::Zero()});
        raw_[i] = g.fluid + kappa * g.wall;
      });
    }
    const real volume_total =
        parallel_sum(exec, n, [&](Index i) { return is_fluid(i) ? volume(i) : real(0); });
    const bool at_rest = parallel_max(exec, fluid, 0, [&](Index i) {
                           return is_fluid(i) ? p.v[i].norm() : real(0);
                         }) == 0;
    for (int k = 0; k < prm.max_iterations; ++k) {
      if (prm.stop_requested && prm.stop_requested())
        throw InterruptedError("stopped in the Stokes solve, at outer iteration " +
                               std::to_string(k) + " of the step");
      // 1. The viscosity at the current velocity (the first from the scene's
      // rate where the ice is at rest).
      const bool full = prm.full_stress;
      if (k == 0 && at_rest) {
        e2_.assign(sn, prm.initial_rate * prm.initial_rate);
        if (full) grad_u_.assign(sn, Mat3::Zero());
      } else {
        effective_strain_rate2(p, p.v, nl, grid, kernel, exec, mode == WallVelocity::Mirrored,
                               slide, normal_.data(), rrho, e2_, full ? &grad_u_ : nullptr);
      }
      parallel_for(exec, n, [&](Index i) {
        eta_[i] = is_fluid(i) ? rheo.eta(e2_[i]) : real(0);
        rate_[i] = std::sqrt(e2_[i]);
      });
      scalar_gradient(p, rate_, nl, grid, kernel, exec, rrho, grad_rate_);
      if (full) {
        // The free surface's normal stress, from the same u as eta: the
        // pressure, and the viscous normal traction on the particle's share
        // of the surface, which neither the Morris sum nor T carries (both
        // take no flux through the missing part of the kernel), so that the
        // surface's normal stress 2 eta n.D.n - p vanishes.
        parallel_for(exec, n, [&](Index i) {
          if (!is_fluid(i) || !free_[i]) return;
          const Vec3& nrm = surface_normal_[i];
          const real normal_stress = 2 * eta_[i] * nrm.dot(grad_u_[i] * nrm);  // n.(grad u) n
          pressure_[i] = normal_stress;
          traction_[i] = normal_stress * surface_share_[i] * nrm;
        });
      }
      // 2. The walls' pressure.
      const WallPressureTerm wterm{p.kind.data(), pressure_.data(), g};
      whole_list_pass(
          c, p, exec, ParticleSet::wet_boundary(p, nl), wterm,
          [](Index) {
            return WallPressureTerm::Sum{0, 0, 0};
          },
          [&](Index i, const WallPressureTerm::Sum& s) {
            pressure_[i] = s.w > 0 ? (s.p + rho0 * s.head) / s.w : real(0);
          });
      // 3. The velocity system: rows, drag, right-hand side.
      const StokesRowTerm row{eta2,           rho0,
                              &rheo,          p.mass.data(),
                              p.kind.data(),  p.id.data(),
                              p.v.data(),     eta_.data(),
                              rate_.data(),   grad_rate_.data(),
                              moment_.data(), pressure_.data(),
                              kappa,          &slide,
                              first_.data(),  coef_.data()};
      parallel_for(exec, n, [&](Index i) {
        u_[i] = p.v[i];
        if (!is_fluid(i)) {
          b_[i] = Vec3::Zero();
          a_[i] = 1;
          s_[i] = 0;
          return;
        }
        const StokesRowTerm::Sum s = sum_whole_list<StokesRowTerm, Entries::Every>(
            c, row, i, {0, 0, 0, Vec3::Zero(), Vec3::Zero()});
        a_[i] = s.a;
        s_[i] = s.s;
        if (full) eta_t_[i] = s.a1 > 0 ? (s.a + s.s) / s.a1 : eta_[i];
        // grad p = B_i sum V_j (p_j - p_i) grad W, exact for a linear p on any
        // arrangement (the symmetric SPH gradient is not: on a sheared lattice
        // it pushes along the shear, and its zeroth-order part, p_i sum V_j
        // grad W, is noise times the full depth's pressure in the bulk).
        b_[i] = rho0 * g - renorm_[i] * s.dp + s.wall_rhs + traction_[i];
        if (area_[i] > 0) {
          const Vec3& nrm = normal_[i];
          const real speed = (p.v[i] - p.v[i].dot(nrm) * nrm).norm();
          drag_[i] = drag_coefficient(slide, slide.beta2_at(p.x[i]), speed) * area_[i] / volume(i);
        }
      });
      // q = A x from the stored coefficients (boundary entries stay zero),
      // with the full stress's transposed part T x (StressGradientTerm).
      auto apply = [&](const std::vector<Vec3>& x, std::vector<Vec3>& q) {
        if (full)
          parallel_for(exec, n, [&](Index i) {
            if (!is_fluid(i)) return;
            const Index* js = nl.neighbors(i);
            const Vec3* w = dw_.data() + first_[i];
            Mat3 G = -x[i] * raw_[i].transpose();
            for (Index e = 0; e < nl.counts[i]; ++e) G.noalias() += x[js[e]] * w[e].transpose();
            tau_[i] = eta_t_[i] * G.transpose();
          });
        parallel_for(exec, n, [&](Index i) {
          if (!is_fluid(i)) {
            q[i] = Vec3::Zero();
            return;
          }
          const Index* js = nl.neighbors(i);
          const real* cs = coef_.data() + first_[i];
          // In scalars: left to Eigen, this sum is an out-of-line call per
          // entry wherever the compiler's inlining budget for solve() runs out.
          real ox = 0, oy = 0, oz = 0;
          for (Index e = 0; e < nl.counts[i]; ++e) {
            const Vec3& xj = x[js[e]];
            ox += cs[e] * xj[0];
            oy += cs[e] * xj[1];
            oz += cs[e] * xj[2];
          }
          const Vec3 off(ox, oy, oz);
          const Vec3& nrm = normal_[i];
          const Vec3 xn = x[i].dot(nrm) * nrm;
          q[i] = a_[i] * x[i] - off + s_[i] * xn + drag_[i] * (x[i] - xn);
        });
        // The transposed part, a pass of its own.
        if (full)
          parallel_for(exec, n, [&](Index i) {
            if (!is_fluid(i)) return;
            const Index* js = nl.neighbors(i);
            const Vec3* w = dw_.data() + first_[i];
            Vec3 t = -tau_[i] * raw_[i];
            for (Index e = 0; e < nl.counts[i]; ++e) t.noalias() -= tau_[js[e]] * w[e];
            q[i] += t;
          });
      };
      auto precondition = [&](Index i, const Vec3& r) -> Vec3 {
        if (!is_fluid(i)) return Vec3::Zero();
        const Vec3& nrm = normal_[i];
        const Vec3 rn = r.dot(nrm) * nrm;
        return (r - rn) / (a_[i] + drag_[i]) + rn / (a_[i] + s_[i]);
      };
      const CgResult cg = conjugate_gradient(exec, n, apply, precondition, dot, b_, u_,
                                             prm.cg_tolerance, prm.cg_max_iterations, cg_);
      st.cg_iterations += cg.iterations;
      // The change of u, the divergence of the new u, the Uzawa pressure.
      const real unorm2 = dot(u_, u_);
      const real du2 = parallel_sum(exec, n, [&](Index i) {
        return is_fluid(i) ? volume(i) * (u_[i] - p.v[i]).squaredNorm() : real(0);
      });
      const DivergenceTerm dterm{p.mass.data(), rho0, u_.data()};
      parallel_for(exec, n, [&](Index i) {
        if (!is_fluid(i)) return;
        const Mat3 G = sum_whole_list(c, dterm, i, {Mat3::Zero()}).G;
        div_[i] = (G * renorm_[i]).trace();
      });
      const real div2 = parallel_sum(exec, n, [&](Index i) {
        return is_fluid(i) && !free_[i] ? volume(i) * div_[i] * div_[i] : real(0);
      });
      // 4. The next iterate: (u, p) <- (u', p - omega eta div u'), Anderson-
      // mixed with the last iterates (core/anderson.hpp), in the norm that
      // weighs u by V and p by V (h / eta)^2 (p h / eta is a velocity).
      state_.resize(4 * sn);
      image_.resize(4 * sn);
      weight_.resize(4 * sn);
      parallel_for(exec, n, [&](Index i) {
        const auto k = 4 * static_cast<std::size_t>(i);
        const bool f = is_fluid(i);
        for (int a = 0; a < 3; ++a) {
          state_[k + a] = p.v[i][a];
          image_[k + a] = f ? u_[i][a] : p.v[i][a];
          weight_[k + a] = f ? volume(i) : real(0);
        }
        state_[k + 3] = pressure_[i];
        const bool constrained = f && !free_[i];
        image_[k + 3] =
            constrained ? pressure_[i] - prm.pressure_step * eta_[i] * div_[i] : pressure_[i];
        weight_[k + 3] =
            constrained ? volume(i) * (kernel.h / eta_[i]) * (kernel.h / eta_[i]) : real(0);
      });
      if (k == 0) mixer_ = AndersonMixer(prm.anderson_depth);
      mixer_.update(state_, image_, weight_);
      parallel_for(exec, n, [&](Index i) {
        if (!is_fluid(i)) return;
        const auto k4 = 4 * static_cast<std::size_t>(i);
        p.v[i] = Vec3(state_[k4], state_[k4 + 1], state_[k4 + 2]);
        pressure_[i] = state_[k4 + 3];
      });
      const real unorm = std::max(std::sqrt(unorm2), prm.velocity_scale * std::sqrt(volume_total));
      st.change = unorm > 0 ? std::sqrt(du2) / unorm : std::sqrt(du2);
      st.divergence = unorm > 0 ? kernel.h * std::sqrt(div2) / unorm : std::sqrt(div2);
      st.change_history.push_back(st.change);
      st.divergence_history.push_back(st.divergence);
      st.iterations = k + 1;
      if (!std::isfinite(st.change) || !std::isfinite(st.divergence)) break;
      if (st.change <= prm.tolerance && st.divergence <= prm.tolerance) break;
    }
    st.converged = st.change <= prm.tolerance && st.divergence <= prm.tolerance;
    // The ranges the last iteration's viscosity was taken at.
    st.rate_min = st.eta_min = kInfinity;
    for (Index i = fluid.begin; i < fluid.end; ++i) {
      if (!is_fluid(i)) continue;
      st.rate_min = std::min(st.rate_min, e2_[i]);
      st.rate_max = std::max(st.rate_max, e2_[i]);
      st.eta_min = std::min(st.eta_min, eta_[i]);
      st.eta_max = std::max(st.eta_max, eta_[i]);
    }
    st.rate_min = std::sqrt(st.rate_min);
    st.rate_max = std::sqrt(st.rate_max);
    warm_layout_ = p.layout;
    return st;
  }

  /// The pressure of the last solve, every particle (walls extrapolated) [Pa].
  const std::vector<real>& pressure() const { return pressure_; }
  /// The viscosity of the last solve's last iteration, fluid particles [Pa a].
  const std::vector<real>& viscosity() const { return eta_; }
  /// The squared effective strain rate it was taken at [a^-2].
  const std::vector<real>& strain_rate2() const { return e2_; }

  /// Keeps the pressure through a reordering (new index k holds old order[k]).
  void permute(const std::vector<Index>& order, std::uint64_t before, std::uint64_t after) {
    if (warm_layout_ != before || pressure_.size() != order.size()) return;
    Particles::permute_field(pressure_, order);
    if (eta_.size() == order.size()) Particles::permute_field(eta_, order);
    if (e2_.size() == order.size()) Particles::permute_field(e2_, order);
    warm_layout_ = after;
  }
  /// The pressure for particles of layout `layout` (empty when it is not theirs).
  std::vector<real> saved_pressure(std::uint64_t layout) const {
    return warm_layout_ == layout ? pressure_ : std::vector<real>();
  }
  /// Takes a pressure saved by saved_pressure(); an empty one starts from 0.
  void restore_pressure(const std::vector<real>& pr, std::uint64_t layout) {
    pressure_ = pr;
    warm_layout_ = pr.empty() ? ~std::uint64_t(0) : layout;
  }

  std::size_t bytes() const {
    return (pressure_.capacity() + eta_.capacity() + e2_.capacity() + rate_.capacity() +
            a_.capacity() + s_.capacity() + drag_.capacity() + area_.capacity() + div_.capacity() +
            eta_t_.capacity() + surface_share_.capacity()) *
               sizeof(real) +
           (normal_.capacity() + surface_normal_.capacity() + traction_.capacity() +
            b_.capacity() + u_.capacity() + grad_rate_.capacity() + dw_.capacity() +
            raw_.capacity()) *
               sizeof(Vec3) +
           (grad_u_.capacity() + tau_.capacity()) * sizeof(Mat3) +
           moment_.capacity() * sizeof(std::array<real, 6>) + renorm_.capacity() * sizeof(Mat3) +
           free_.capacity() + first_.capacity() * sizeof(Index) + coef_.capacity() * sizeof(real) +
           cg_.bytes() + mixer_.bytes() +
           (state_.capacity() + image_.capacity() + weight_.capacity()) * sizeof(real);
  }

 private:
  static constexpr real kInfinity = std::numeric_limits<real>::infinity();
  std::vector<real> pressure_, eta_, e2_, rate_, a_, s_, drag_, area_, div_, rest_rho_;
  std::vector<Vec3> normal_, surface_normal_, b_, u_, grad_rate_;
  std::vector<Vec3> traction_;       ///< the free surface's viscous normal traction [Pa/m]
  std::vector<real> surface_share_;  ///< a free-surface particle's A_i / V_i [1/m]
  // The full stress (StressGradientTerm): grad u of the current iterate, each
  // entry's w_e, each particle's s and tau.
  std::vector<Mat3> grad_u_, tau_;
  std::vector<Vec3> dw_, raw_;
  std::vector<real> eta_t_;
  std::vector<std::array<real, 6>> moment_;
  std::vector<Mat3> renorm_;        ///< B_i = M_i^-1 (MorrisMomentTerm)
  std::vector<std::uint8_t> free_;  ///< 1: a free-surface particle (kFreeSurfaceFraction)
  std::vector<Index> first_;  ///< fluid particle i's coefficients: coef_[first_[i] ..]
  std::vector<real> coef_;
  CgBuffers cg_;
  AndersonMixer mixer_;
  std::vector<real> state_, image_, weight_;  ///< the outer loop's (u, p) packed for mixing
  std::uint64_t warm_layout_ = ~std::uint64_t(0);
};

}  // namespace glacier
