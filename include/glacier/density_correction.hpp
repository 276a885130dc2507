// Density uniformization (REFERENCE §1, paper §2.2): an iteration at fixed time
// that moves fluid particles until the density is uniform; it stands in for the
// pressure gradient. Boundary particles add to the density and never move.
//
// Two methods:
//  * PositionBased -- the density constraint of Macklin & Müller (2013, "Position
//    Based Fluids", eqs. 1-12): C_i = rho_i/rho0 - 1,
//    lambda_i = -C_i / (sum_k |grad_k C_i|^2 + eps_r),
//    dx_i = (1/rho0) sum_j m_j (lambda_i + lambda_j) grad W_ij; a boundary j has
//    no constraint and takes lambda extrapolated from the fluid around it.
//    The update is Jacobi (all lambda, then all dx); because neighbours move
//    together it overshoots, so lambda is under-relaxed by omega < 1.
//  * GradientShift -- the paper's shift (§2.2), which moves each particle down
//    the local density gradient with a fixed step. Two weights:
//    - Kernel (default): dx_i = -alpha h^2 sum_j V_j (C_i + C_j) grad W_ij, which
//      is exactly -alpha h^2 dE/dx_i for E = 1/2 sum C^2: gradient descent on the
//      density error, convergent for a small enough alpha.
//    - Paper: the paper's literal term -(rho_j - rho_m)(x_j - x_m)/sqrt|x_j - x_m|,
//      normalised into a gradient estimate
//      G_m = 3 sum_j w (rho_j - rho_m)/rho0 (x_j - x_m) / sum_j w |x_j - x_m|^2 with
//      w = (h/r)^(1/2), and dx_m = -alpha h^2 G_m. Not a descent direction: a
//      density pattern alternating particle by particle has G = 0, so it stalls
//      on disordered particles (docs/validation.md gives the measurement).
//
// With `clamp` on (the default) only compression is corrected and only
// compression counts as error, which keeps a free surface from clumping.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include "glacier/density.hpp"
#include "glacier/kernel.hpp"
#include "glacier/neighbor_grid.hpp"
#include "glacier/pair_loop.hpp"
#include "glacier/parallel.hpp"
#include "glacier/particles.hpp"

namespace glacier {

enum class CorrectionMethod { PositionBased, GradientShift };
/// Weight of the gradient shift: the kernel gradient (a descent direction of
/// the density error, the default) or the paper's literal sqrt(r) weight.
enum class ShiftWeight { Kernel, Paper };
enum class ErrorNorm { Max, Mean };
/// Where the position-based lambda's denominator sum_k |grad_k C_i|^2 + eps_r
/// is taken: at every evaluation (Newton-Jacobi on the constraint, the
/// default), or once, at the step's first evaluation, and kept for the step's
/// later ones, which then sum only the density. Kept, each iteration is a
/// Jacobi step on a diagonal fixed at the provisional positions, as implicit
/// incompressible SPH fixes its diagonal for a step.
enum class Denominator { Each, First };
/// How a linearized round updates its displacement: a Jacobi step (scaled
/// by omega, optionally Chebyshev-accelerated), or an Orthomin(1) step
/// (Vinsome 1976): the Jacobi direction made conjugate to the last step's
/// (in the density change it causes) and taken to the length that minimises
/// the predicted compression's sum of squares.
enum class LinearUpdate { Jacobi, Orthomin };

struct CorrectionParams {
  CorrectionMethod method = CorrectionMethod::PositionBased;
  real tolerance = 1e-3;            ///< stop when the error norm is below this
  ErrorNorm norm = ErrorNorm::Max;  ///< which error the tolerance applies to
  /// ... and, where positive, the max error below this too: with the mean
  /// norm, a bound on the worst particle that the mean does not see.
  real max_tolerance = 0;
  int min_iterations = 0;
  int max_iterations = 100;
  bool clamp = true;       ///< correct compression only
  real relaxation = 1e-3;  ///< eps_r h^2 of the position-based method (dimensionless)
  real omega = 0.6;        ///< under-relaxation of the position-based Jacobi update
  real shift_step = 1.0;   ///< alpha of the gradient shift (dimensionless)
  ShiftWeight shift_weight = ShiftWeight::Kernel;
  /// Chebyshev semi-iterative acceleration of the Jacobi update (Wang 2015,
  /// "A Chebyshev semi-iterative approach for accelerating projective and
  /// position-based dynamics"): the estimated spectral radius rho of the
  /// iteration, 0 for plain Jacobi. Each update becomes
  /// x_{k+1} = w_{k+1} (x_jacobi - x_{k-1}) + x_{k-1}, w from rho.
  real chebyshev_rho = 0;
  int chebyshev_delay = 2;                      ///< plain iterations before the acceleration starts
  Denominator denominator = Denominator::Each;  ///< position-based method only
  /// Position-based method over a split list only: each round fixes the
  /// kernel gradients at its start and iterates on the density predicted to
  /// first order from the displacement (DensityCorrector::apply_linearized);
  /// the rounds repeat until the density measured at the moved positions
  /// meets the tolerance. The denominator is each round's, whatever
  /// `denominator` says.
  bool linearize = false;
  /// Linearized: a round's iteration stops when the predicted error is below
  /// this fraction of the tolerance (the true density, measured next round,
  /// lies above the first-order prediction).
  real linear_target = 0.7;
  /// Linearized: ... and below this fraction of the error the round starts
  /// from, whichever is larger.
  real linear_forcing = 0.2;
  /// Linearized: rounds of updates made at least once the first is needed. A
  /// second one re-linearizes where the first-order model was poorest (the
  /// particles that moved most), which the mean error alone does not ask for.
  int linear_rounds = 1;
  /// Linearized: the update of a round's displacement.
  LinearUpdate linear_update = LinearUpdate::Jacobi;
};

struct CorrectionStats {
  int iterations = 0;   ///< position updates made (linearized: updates of the displacement)
  int rounds = 0;       ///< linearized: rounds begun (kernel gradients fixed anew), else 0
  int fallbacks = 0;    ///< linearized Orthomin: rounds finished with Jacobi updates
  real max_error = 0;   ///< max over fluid of |rho/rho0 - 1| (compression only when clamped)
  real mean_error = 0;  ///< mean of the same
  bool converged = false;
};

/// Scratch buffers of the iteration, kept between steps to avoid reallocation.
struct CorrectionScratch {
  std::vector<real> lambda;
  /// The positions being written by a displacement pass, swapped with the
  /// particles' afterwards; before the pass it holds the positions one
  /// iteration back, which the Chebyshev acceleration reads.
  std::vector<Vec3> next;
  /// A split list's sums (ListSplit): sum_j m_j grad W_ij in the lambda pass,
  /// then the displacement.
  std::vector<Vec3> acc;
  /// The position-based denominators kept from the step's first evaluation
  /// (Denominator::First only).
  std::vector<real> denom;
  /// Linearized rounds: each fluid particle's kernel gradients grad_i W_ij,
  /// held as the factor (dW/dr)/r of x_i - x_j (zero beyond the support; the
  /// positions stay put during a round's updates, so the difference is
  /// taken again where a pass needs it: 4 bytes an entry, not 12), one per
  /// entry of its forward and wall groups, at grad[goff[i - f] + k]; the
  /// density at the round's start; and the displacement one update back
  /// (Chebyshev).
  /// These and `denom` are indexed from the fluid span's start f.
  std::vector<float> grad;
  std::vector<Index> goff;
  std::vector<real> rho_start;
  std::vector<Vec3> back;
  /// Linearized rounds, indexed from f too: bit k of a fluid particle's word
  /// is set where entry k (k < 64) of its forward and wall groups has a
  /// nonzero stored factor, the pair within the support. The update passes
  /// visit only those entries (and every entry from the 65th on); a skipped
  /// term is an exact zero, so the sums are the same to the bit. The list's
  /// skin makes about a quarter of the entries such zeros.
  std::vector<std::uint64_t> gmask;
  /// Orthomin updates, indexed from f: the density change B p of the last
  /// direction p (p itself is held in `back`), and that of the new Jacobi
  /// direction.
  std::vector<real> bdir;
  std::vector<real> bz;
};

/// Calls f(k), in ascending k, for each k in [lo, hi) that is 64 or more or
/// whose bit is set in `mask`: the entries of a fluid particle's forward and
/// wall groups that a linearized round's kernel pass found within the
/// support (CorrectionScratch::gmask), the mask covering the first 64.
template <class F>
void for_each_masked_entry(std::uint64_t mask, Index lo, Index hi, F&& f) {
  constexpr Index kBits = 64;
  const Index top = std::min(hi, kBits);
  if (lo < top) {
    std::uint64_t m = mask >> lo;
    if (top - lo < kBits) m &= (std::uint64_t{1} << (top - lo)) - 1;
    for (; m != 0; m &= m - 1) f(lo + static_cast<Index>(__builtin_ctzll(m)));
  }
  for (Index k = std::max(lo, kBits); k < hi; ++k) f(k);
}

class DensityCorrector {
 public:
  /// Corrects p.x (each iteration writes the new positions to a scratch array
  /// and swaps it with p.x, so p.x's storage changes). `refresh()` is called
  /// before each density evaluation and may rebuild the neighbour list when
  /// particles moved far.
  CorrectionStats apply(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                        const CubicSpline& kernel, real rho0, const CorrectionParams& prm,
                        Exec exec, const std::function<void()>& refresh = {}) {
    const Index n = p.size();
    scratch_.lambda.assign(static_cast<std::size_t>(n), 0);
    const Index nfluid = p.count(Kind::Fluid);
    if (prm.linearize && prm.method == CorrectionMethod::PositionBased) {
      if (!nl.split.on)
        throw std::invalid_argument("linearized correction: the neighbour list is not split");
      return apply_linearized(p, nl, grid, kernel, rho0, prm, nfluid, exec, refresh);
    }
    CorrectionStats st;
    const bool paper_shift =
        prm.method == CorrectionMethod::GradientShift && prm.shift_weight == ShiftWeight::Paper;
    const bool cheb = prm.chebyshev_rho > 0 && !paper_shift;
    const bool newton = prm.method == CorrectionMethod::PositionBased;
    // The evaluations that need the density alone: the kernel-weighted shift's
    // (its lambda is a fixed multiple of the constraint), and a position-based
    // one after the first where the denominator is kept.
    const bool keep_denom = newton && prm.denominator == Denominator::First;
    if (keep_denom) scratch_.denom.resize(static_cast<std::size_t>(n));
    real w = 1;
    // Boundary entries are never written: they hold the fixed positions.
    scratch_.next = p.x;
    std::vector<Vec3>& next = scratch_.next;
    // The position after a displacement d of fluid particle i, written to
    // next[i] (only i's entry is read or written, so the passes stay
    // parallel). With the acceleration, next[i] holds x_i one iteration back.
    auto emit = [&](Index i, const Vec3& d) {
      if (!cheb) {
        next[i] = p.x[i] + d;
        return;
      }
      const Vec3 jacobi = p.x[i] + d;
      next[i] = w * (jacobi - next[i]) + next[i];
    };
    for (int it = 0;; ++it) {
      if (refresh) refresh();
      if (paper_shift)
        evaluate_density_all(p, nl, grid, kernel, rho0, prm, exec);
      else if (!newton || (keep_denom && it > 0))
        evaluate_lambda_from_density(p, nl, grid, kernel, rho0, prm, exec);
      else
        evaluate_lambda(p, nl, grid, kernel, rho0, prm, keep_denom, exec);
      measure(p, rho0, prm, nfluid, exec, st);
      st.converged = meets(st, prm, prm.tolerance, prm.max_tolerance);
      if ((st.converged && it >= prm.min_iterations) || it >= prm.max_iterations) break;
      if (cheb && it >= prm.chebyshev_delay) {
        const real r2 = prm.chebyshev_rho * prm.chebyshev_rho;
        w = it == prm.chebyshev_delay ? 2 / (2 - r2) : 4 / (4 - r2 * w);
      }
      if (paper_shift) {
        displace_paper_shift(p, nl, grid, kernel, rho0, prm, exec, emit);
      } else {
        // Only a displacement reads the walls' lambda: the last evaluation of
        // a step, which meets the tolerance, needs none.
        extrapolate_boundary_lambda(p, nl, grid, kernel, exec);
        displace_lambda(p, nl, grid, kernel, rho0, exec, emit);
      }
      p.x.swap(next);  // next now holds the positions one iteration back
      st.iterations = it + 1;
    }
    return st;
  }

  /// Exchanges the positions scratch array with `buffer`: a caller holding a
  /// buffer of the same size that is dead during the correction lends it here
  /// (and takes it back afterwards) instead of both keeping one.
  void swap_positions_buffer(std::vector<Vec3>& buffer) { scratch_.next.swap(buffer); }
  /// The same for the split passes' sums (dead outside the correction).
  void swap_sums_buffer(std::vector<Vec3>& buffer) { scratch_.acc.swap(buffer); }

  std::size_t bytes() const {
    return (scratch_.lambda.capacity() + scratch_.denom.capacity() + scratch_.rho_start.capacity() +
            scratch_.bdir.capacity() + scratch_.bz.capacity()) *
               sizeof(real) +
           (scratch_.next.capacity() + scratch_.acc.capacity() + scratch_.back.capacity()) *
               sizeof(Vec3) +
           scratch_.grad.capacity() * sizeof(float) + scratch_.goff.capacity() * sizeof(Index) +
           scratch_.gmask.capacity() * sizeof(std::uint64_t);
  }

 private:
  // The error the tolerance applies to.
  static real norm(const CorrectionStats& s, const CorrectionParams& prm) {
    return prm.norm == ErrorNorm::Max ? s.max_error : s.mean_error;
  }
  // Whether errors s are below `tol` in the norm and, where max_tol > 0,
  // below max_tol in the max error.
  static bool meets(const CorrectionStats& s, const CorrectionParams& prm, real tol, real max_tol) {
    return norm(s, prm) < tol && (max_tol <= 0 || s.max_error < max_tol);
  }
  // How far errors s are from meeting (tol, max_tol): the larger of the
  // norm over tol and, where max_tol > 0, the max error over max_tol.
  static real shortfall(const CorrectionStats& s, const CorrectionParams& prm, real tol,
                        real max_tol) {
    const real a = norm(s, prm) / tol;
    return max_tol > 0 ? std::max(a, s.max_error / max_tol) : a;
  }

  static real constraint(real rho, real rho0, bool clamp) {
    const real c = rho / rho0 - 1;
    return clamp ? std::max(c, real(0)) : c;
  }

  // The linearized position-based correction (CorrectionParams::linearize).
  // A round holds the particles at the positions x0 it starts from and takes,
  // at them, in one kernel pass: the density (which is also the test of
  // convergence), the denominators, and every pair's kernel gradient
  // g_ij = grad_i W_ij. It then iterates a displacement D of the fluid: lambda
  // from the density predicted to first order in D,
  //   rho_i(D) = rho_i(x0) + sum_j m_j (D_i - D_j) . g_ij   (D_j = 0 on walls),
  // and D += (1/rho0) sum_j m_j (lambda_i + lambda_j) g_ij, the nonlinear
  // iteration's Jacobi update over fixed gradients. An update is then two
  // passes of multiply-adds over stored gradients, with no kernel and no list
  // refresh. The round ends when the predicted error is below
  // max(linear_target tolerance, linear_forcing e0), e0 the error measured at
  // the round's start (and, with a max_tolerance, the predicted max error
  // below the same with max_tolerance and the start's max error), or at the
  // cap; the particles move by D, and the next
  // round measures the density they reached. Rounds repeat until that
  // density meets the tolerance and, once any update was needed, at least
  // linear_rounds rounds of updates were made. The stats report the measured
  // density, so the tolerance holds for the true density, not for the
  // prediction.
  CorrectionStats apply_linearized(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                   const CubicSpline& kernel, real rho0,
                                   const CorrectionParams& prm, Index nfluid, Exec exec,
                                   const std::function<void()>& refresh) {
    const std::size_t n = static_cast<std::size_t>(p.size());
    // The arrays of fluid particles alone are indexed from the fluid span's
    // start (a third of the particles in the dam break).
    const IndexRange fluid = p.span(Kind::Fluid);
    const std::size_t nf = static_cast<std::size_t>(fluid.size());
    const Index f0 = fluid.begin;
    std::vector<Vec3>& D = scratch_.next;
    std::vector<Vec3>& back = scratch_.back;
    D.resize(n);
    scratch_.acc.resize(n);
    scratch_.denom.resize(nf);
    scratch_.rho_start.resize(nf);
    const bool omin = prm.linear_update == LinearUpdate::Orthomin;
    const bool cheb = prm.chebyshev_rho > 0 && !omin;
    if (cheb || omin) back.resize(nf);
    if (omin) {
      scratch_.bdir.resize(nf);
      scratch_.bz.resize(nf);
    }
    CorrectionStats st;
    int it = 0;
    for (;;) {
      if (refresh) refresh();
      ++st.rounds;
      // Rounds of updates made so far: st.rounds - 1. Once one was needed,
      // at least linear_rounds are made.
      const bool enough_rounds = st.rounds == 1 || st.rounds > prm.linear_rounds;
      auto done = [&] {
        st.converged = meets(st, prm, prm.tolerance, prm.max_tolerance);
        return (st.converged && it >= prm.min_iterations && enough_rounds) ||
               it >= prm.max_iterations;
      };
      // After a round of updates the density alone is measured first, with
      // the sums linear_start makes in the same order (the same bits): the
      // round that meets the tolerance, most steps' last, needs no factors.
      if (st.rounds > 1 && enough_rounds) {
        compute_fluid_density(p, nl, grid, kernel, exec);
        measure(p, rho0, prm, nfluid, exec, st);
        if (done()) break;
      }
      linear_start(p, nl, grid, kernel, rho0, prm, exec);
      measure(p, rho0, prm, nfluid, exec, st);
      if (done()) break;
      // The round's start; the sums linear_displacement adds to start at zero,
      // and the density linear_density adds to starts at the measured one.
      parallel_for(exec, fluid, [&](Index i) {
        if (p.kind[i] != Kind::Fluid) return;
        scratch_.rho_start[i - f0] = p.rho[i];
        D[i] = Vec3::Zero();
        scratch_.acc[i] = Vec3::Zero();
        if (cheb) back[i - f0] = Vec3::Zero();
        if (omin) scratch_.bz[i - f0] = 0;
      });
      // The round's goal for the predicted error: a fraction of the tolerance,
      // but no less than a fraction of the error the round starts from (an
      // inexact Newton step: where the first-order model is poor, converging
      // it far is wasted).
      const real stop =
          std::max(prm.linear_target * prm.tolerance, prm.linear_forcing * norm(st, prm));
      const real stop_max = prm.max_tolerance > 0 ? std::max(prm.linear_target * prm.max_tolerance,
                                                             prm.linear_forcing * st.max_error)
                                                  : 0;
      real w = 1;
      // Orthomin's step minimises the predicted sum of squared compressions,
      // not the norm the round tests. Where an update fails to bring the
      // round nearer its goal (a max norm set by a few particles, or, with
      // the clamp, a compressed set that shifts under the step), the rest of
      // the round makes plain Jacobi updates, which lower each particle's own
      // error (docs/performance.md, Orthomin updates).
      bool jacobi = !omin;
      bool ended = false;
      real last = std::numeric_limits<real>::infinity();
      int stalled = 0;
      for (int k = 0; !jacobi; ++k) {
        extrapolate_boundary_lambda(p, nl, grid, kernel, exec);
        linear_displacement(p, nl, grid, exec);
        const CorrectionStats predicted = orthomin_update(p, nl, grid, rho0, prm, nfluid, k, exec);
        st.iterations = ++it;
        if (meets(predicted, prm, stop, stop_max) || it >= prm.max_iterations) {
          ended = true;
          break;
        }
        const real gap = shortfall(predicted, prm, stop, stop_max);
        stalled = gap < last ? 0 : stalled + 1;
        if (stalled >= 2) {
          jacobi = true;
          ++st.fallbacks;
        }
        last = gap;
      }
      for (int k = 0; jacobi && !ended; ++k) {
        if (cheb && k >= prm.chebyshev_delay) {
          const real r2 = prm.chebyshev_rho * prm.chebyshev_rho;
          w = k == prm.chebyshev_delay ? 2 / (2 - r2) : 4 / (4 - r2 * w);
        }
        extrapolate_boundary_lambda(p, nl, grid, kernel, exec);
        linear_displacement(p, nl, grid, exec);
        const real inv_rho0 = 1 / rho0;
        // The update of D, in the same pass as the zeroing of the sums and the
        // reset of the density that the next two passes add to.
        parallel_for(exec, fluid, [&](Index i) {
          if (p.kind[i] != Kind::Fluid) return;
          const Vec3 jacobi = D[i] + scratch_.acc[i] * inv_rho0;
          scratch_.acc[i] = Vec3::Zero();
          p.rho[i] = scratch_.rho_start[i - f0];
          if (!cheb) {
            D[i] = jacobi;
            return;
          }
          Vec3& b = back[i - f0];
          const Vec3 next = w * (jacobi - b) + b;
          b = D[i];
          D[i] = next;
        });
        st.iterations = ++it;
        linear_density(p, nl, grid, exec);
        // Lambda from the predicted density, in the pass that measures it.
        CorrectionStats predicted;
        measure(p, rho0, prm, nfluid, exec, predicted, [&](Index i, real c) {
          scratch_.lambda[i] = -prm.omega * c / scratch_.denom[i - f0];
        });
        if (meets(predicted, prm, stop, stop_max) || it >= prm.max_iterations) break;
      }
      parallel_for(exec, fluid, [&](Index i) {
        if (p.kind[i] == Kind::Fluid) p.x[i] += D[i];
      });
    }
    return st;
  }

  // A linearized round's kernel pass at the current positions: the density,
  // the denominator and lambda as evaluate_lambda_split gives them (the same
  // sums in the same order, but over every entry of the forward and wall
  // groups, those beyond the support adding zero), and each entry's gradient
  // factor (dW/dr)/r, stored in float (the prediction it serves is first
  // order; the density the tolerance tests is summed anew each round).
  void linear_start(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                    const CubicSpline& kernel, real rho0, const CorrectionParams& prm, Exec exec) {
    const ListSplit& sp = nl.split;
    const IndexRange fluid = p.span(Kind::Fluid);
    const Index f0 = fluid.begin;
    std::vector<Index>& goff = scratch_.goff;
    goff.resize(static_cast<std::size_t>(fluid.size()));
    scratch_.gmask.resize(static_cast<std::size_t>(fluid.size()));
    Index total = 0;
    for (Index i = fluid.begin; i < fluid.end; ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      goff[i - f0] = total;
      total += sp.forward[i] + sp.walls[i];
    }
    scratch_.grad.resize(static_cast<std::size_t>(total));
    const real eps_r = prm.relaxation / (kernel.h * kernel.h);
    const real inv_rho0 = 1 / rho0;
    const real w0 = kernel.W(0);
    std::vector<real>& lambda = scratch_.lambda;
    std::vector<Vec3>& acc = scratch_.acc;
    parallel_for(exec, fluid, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      p.rho[i] = p.mass[i] * w0;
      acc[i] = Vec3::Zero();
      lambda[i] = 0;
    });
    const bool periodic = grid.any_periodic();
    for_each_split_particle(nl, exec, [&](Index i) {
      const Vec3 xi = p.x[i];
      const real mi = p.mass[i];
      const Index* js = nl.neighbors(i);
      float* g = scratch_.grad.data() + static_cast<std::size_t>(goff[i - f0]);
      const Index nf = sp.forward[i], count = nf + sp.walls[i];
      real rho = 0, gx = 0, gy = 0, gz = 0, sum_grad2 = 0;
      std::uint64_t mask = 0;
      constexpr int kMax = PairBatch::kMax;
      static_assert(kMax == 64, "the first batch's entries are the mask's 64 bits");
      real dx[kMax], dy[kMax], dz[kMax], r2[kMax], w[kMax], f[kMax];
      for (Index k0 = 0; k0 < count; k0 += kMax) {
        const int m = static_cast<int>(std::min<Index>(kMax, count - k0));
        for (int k = 0; k < m; ++k) {
          const Vec3 xj = p.x[js[k0 + k]];
          const Vec3 d = periodic ? grid.displacement(xi, xj) : Vec3(xi - xj);
          dx[k] = d.x(), dy[k] = d.y(), dz[k] = d.z();
          r2[k] = d.squaredNorm();
        }
        kernel.W_dWdr_over_r_batch(r2, w, f, m);
        if (k0 == 0)
          for (int k = 0; k < m; ++k) mask |= static_cast<std::uint64_t>(f[k] != 0) << k;
        real r = rho, sx = gx, sy = gy, sz = gz, s2 = sum_grad2;
        for (int k = 0; k < m; ++k) {
          const Index e = k0 + k;
          const Index j = js[e];
          const real mj = p.mass[j];
          r += mj * w[k];
          const real s = mj * f[k];
          sx += s * dx[k];
          sy += s * dy[k];
          sz += s * dz[k];
          g[e] = static_cast<float>(f[k]);
          if (e >= nf) continue;  // a wall: i's sums alone
          s2 += s * s * r2[k];
          const real t = mi * f[k];
          p.rho[j] += mi * w[k];
          Vec3& aj = acc[j];
          aj.x() -= t * dx[k];
          aj.y() -= t * dy[k];
          aj.z() -= t * dz[k];
          lambda[j] += t * t * r2[k];
        }
        rho = r, gx = sx, gy = sy, gz = sz, sum_grad2 = s2;
      }
      p.rho[i] += rho;
      acc[i] += Vec3(gx, gy, gz);
      lambda[i] += sum_grad2;
      scratch_.gmask[i - f0] = mask;
    });
    parallel_for(exec, fluid, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const real denom = (lambda[i] + acc[i].squaredNorm()) * inv_rho0 * inv_rho0 + eps_r;
      scratch_.denom[i - f0] = denom;
      lambda[i] = -prm.omega * constraint(p.rho[i], rho0, prm.clamp) / denom;
    });
  }

  // Calls f with std::true_type where positions wrap, std::false_type where
  // they do not: the pair loops then take x_i - x_j without a test per pair.
  template <class F>
  static void with_periodic(bool periodic, F&& f) {
    if (periodic)
      f(std::true_type{});
    else
      f(std::false_type{});
  }

  // Adds sum_j m_j (lambda_i + lambda_j) g_ij to acc (zero on entry: the
  // caller zeroes it at the round's start and in each update of D) over the
  // stored gradients (g_ij the stored factor times x_i - x_j), as
  // displace_lambda_split sums it (no wall term where lambda_i = 0).
  void linear_displacement(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                           Exec exec) {
    const ListSplit& sp = nl.split;
    const Index f0 = p.span(Kind::Fluid).begin;
    const std::vector<real>& lambda = scratch_.lambda;
    std::vector<Vec3>& acc = scratch_.acc;
    with_periodic(grid.any_periodic(), [&](auto wraps) {
      for_each_split_particle(nl, exec, [&](Index i) {
        constexpr bool periodic = decltype(wraps)::value;
        const real li = lambda[i], mi = p.mass[i];
        const Vec3 xi = p.x[i];
        const Index* js = nl.neighbors(i);
        const float* g = scratch_.grad.data() + static_cast<std::size_t>(scratch_.goff[i - f0]);
        const std::uint64_t mask = scratch_.gmask[i - f0];
        const Index nf = sp.forward[i];
        real dx = 0, dy = 0, dz = 0;
        for_each_masked_entry(mask, 0, nf, [&](Index k) {
          const Index j = js[k];
          const real t = li + lambda[j];
          const real s = p.mass[j] * t, u = mi * t;
          const Vec3 d = periodic ? grid.displacement(xi, p.x[j]) : Vec3(xi - p.x[j]);
          const real fk = g[k];
          const real gx = fk * d.x(), gy = fk * d.y(), gz = fk * d.z();
          dx += s * gx;
          dy += s * gy;
          dz += s * gz;
          Vec3& aj = acc[j];
          aj.x() -= u * gx;
          aj.y() -= u * gy;
          aj.z() -= u * gz;
        });
        if (li != 0) {
          for_each_masked_entry(mask, nf, nf + sp.walls[i], [&](Index k) {
            const Index j = js[k];
            const Vec3 d = periodic ? grid.displacement(xi, p.x[j]) : Vec3(xi - p.x[j]);
            const real s = p.mass[j] * (li + lambda[j]) * g[k];
            dx += s * d.x();
            dy += s * d.y();
            dz += s * d.z();
          });
        }
        acc[i] += Vec3(dx, dy, dz);
      });
    });
  }

  // The density predicted from the displacement D (scratch_.next) to first
  // order, into p.rho: rho_i(x0) + sum_j m_j (D_i - D_j) . g_ij, a wall's D
  // being zero. The sum is added to p.rho, which holds rho_i(x0) on entry
  // (the caller resets it in each update of D).
  void linear_density(Particles& p, const NeighborList& nl, const NeighborGrid& grid, Exec exec) {
    linear_density(p, nl, grid, scratch_.next, p.rho.data(), 0, exec);
  }

  // The density change B v caused, to first order, by the displacement v of
  // the fluid (v_j = 0 on walls), added to out[i - shift] for each fluid i.
  void linear_density(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                      const std::vector<Vec3>& D, real* out, Index shift, Exec exec) {
    const ListSplit& sp = nl.split;
    const Index f0 = p.span(Kind::Fluid).begin;
    with_periodic(grid.any_periodic(), [&](auto wraps) {
      for_each_split_particle(nl, exec, [&](Index i) {
        constexpr bool periodic = decltype(wraps)::value;
        const real mi = p.mass[i];
        const Vec3 di = D[i];
        const Vec3 xi = p.x[i];
        const Index* js = nl.neighbors(i);
        const float* g = scratch_.grad.data() + static_cast<std::size_t>(scratch_.goff[i - f0]);
        const std::uint64_t mask = scratch_.gmask[i - f0];
        const Index nf = sp.forward[i];
        real rho = 0;
        for_each_masked_entry(mask, 0, nf, [&](Index k) {
          const Index j = js[k];
          const Vec3& dj = D[j];
          const Vec3 d = periodic ? grid.displacement(xi, p.x[j]) : Vec3(xi - p.x[j]);
          const real t = g[k] * ((di.x() - dj.x()) * d.x() + (di.y() - dj.y()) * d.y() +
                                 (di.z() - dj.z()) * d.z());
          rho += p.mass[j] * t;
          out[j - shift] += mi * t;
        });
        for_each_masked_entry(mask, nf, nf + sp.walls[i], [&](Index k) {
          const Vec3 d = periodic ? grid.displacement(xi, p.x[js[k]]) : Vec3(xi - p.x[js[k]]);
          const real t = g[k] * (di.x() * d.x() + di.y() * d.y() + di.z() * d.z());
          rho += p.mass[js[k]] * t;
        });
        out[i - shift] += rho;
      });
    });
  }

  // An Orthomin(1) update of a linearized round's displacement D. On entry
  // acc holds the Jacobi direction z (rho0 times the Jacobi step, from the
  // lambda of the predicted density in p.rho). q = B z is summed, then
  //   p = z + beta p_old,  B p = q + beta B p_old,
  //   beta = -<q, B p_old> / <B p_old, B p_old>   (0 at a round's first update),
  //   alpha = -<r, B p> / <B p, B p>,  D += alpha p,  rho += alpha B p,
  // r being the predicted compression rho - rho0: the step along p that
  // minimises the sum of r^2 to first order, and p conjugate to the last
  // direction in the density change it causes. With `clamp` the products run
  // over the compressed particles alone (the others' error is zero). The
  // pass that moves D also measures the predicted density (returned) and
  // sets lambda from it, and zeroes acc and q for the next update.
  CorrectionStats orthomin_update(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                  real rho0, const CorrectionParams& prm, Index nfluid, int k,
                                  Exec exec) {
    const IndexRange fluid = p.span(Kind::Fluid);
    const Index f0 = fluid.begin;
    std::vector<real>& q = scratch_.bz;
    std::vector<real>& bp = scratch_.bdir;
    std::vector<Vec3>& dir = scratch_.back;
    std::vector<Vec3>& D = scratch_.next;
    std::vector<Vec3>& acc = scratch_.acc;
    linear_density(p, nl, grid, acc, q.data(), f0, exec);
    const bool first = k == 0;
    // <q,q>, <q,bp>, <bp,bp>, <r,q>, <r,bp>
    const std::array<real, 5> s =
        parallel_sums<5>(exec, fluid, [&](Index i, std::array<real, 5>& a) {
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
      // As measure() takes it.
      const real c = constraint(p.rho[i], rho0, prm.clamp);
      scratch_.lambda[i] = -prm.omega * c / scratch_.denom[l];
      return std::abs(c);
    });
    CorrectionStats predicted;
    predicted.max_error = worst;
    predicted.mean_error = nfluid > 0 ? sum / nfluid : 0;
    return predicted;
  }

  // Fused pass of the position-based method: density, constraint and lambda of
  // every fluid particle, lambda scaled by the constraint's curvature (a Jacobi
  // Newton step). With `keep` the denominator is also stored for the step's
  // later evaluations (Denominator::First).
  void evaluate_lambda(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                       const CubicSpline& kernel, real rho0, const CorrectionParams& prm, bool keep,
                       Exec exec) {
    if (nl.split.on) {
      evaluate_lambda_split(p, nl, grid, kernel, rho0, prm, keep, exec);
      return;
    }
    const real eps_r = prm.relaxation / (kernel.h * kernel.h);
    const real inv_rho0 = 1 / rho0;
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      real rho = p.mass[i] * kernel.W(0);
      real gx = 0, gy = 0, gz = 0;  // sum_j m_j grad W_ij
      real sum_grad2 = 0;           // sum over fluid j of |m_j grad W_ij|^2
      for_each_kernel_pair<KernelTerms::Both>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
        // The sums are copied into the batch loop and back (see pair_loop.hpp).
        real r = rho, sx = gx, sy = gy, sz = gz, s2 = sum_grad2;
        for (int k = 0; k < b.n; ++k) {
          const Index j = b.j[k];
          const real m = p.mass[j];
          r += m * b.w[k];
          const real s = m * b.f[k];  // m_j |grad W_ij| / r_ij
          sx += s * b.dx[k];
          sy += s * b.dy[k];
          sz += s * b.dz[k];
          // Selected, not branched on: fluid and wall neighbours interleave.
          s2 += p.kind[j] == Kind::Fluid ? s * s * b.r2[k] : real(0);
        }
        rho = r, gx = sx, gy = sy, gz = sz, sum_grad2 = s2;
      });
      p.rho[i] = rho;
      const real c = constraint(rho, rho0, prm.clamp);
      const real denom = (sum_grad2 + (gx * gx + gy * gy + gz * gz)) * inv_rho0 * inv_rho0 + eps_r;
      if (keep) scratch_.denom[i] = denom;
      scratch_.lambda[i] = -prm.omega * c / denom;
    });
  }

  // The same sums over a split list (ListSplit): each fluid pair is evaluated
  // once, by the particle it is forward of, and its terms added to both; the
  // boundary neighbours add to the fluid particle alone. The density goes to
  // p.rho, sum_j m_j grad W_ij to acc and the sum of |m_j grad W_ij|^2 to
  // lambda, which the last loop turns into lambda.
  void evaluate_lambda_split(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                             const CubicSpline& kernel, real rho0, const CorrectionParams& prm,
                             bool keep, Exec exec) {
    const real eps_r = prm.relaxation / (kernel.h * kernel.h);
    const real inv_rho0 = 1 / rho0;
    const real w0 = kernel.W(0);
    std::vector<real>& lambda = scratch_.lambda;
    std::vector<Vec3>& acc = scratch_.acc;
    acc.resize(static_cast<std::size_t>(p.size()));
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      p.rho[i] = p.mass[i] * w0;
      acc[i] = Vec3::Zero();
      lambda[i] = 0;
    });
    const ListSplit& sp = nl.split;
    for_each_split_particle(nl, exec, [&](Index i) {
      const real mi = p.mass[i];
      real rho = 0, gx = 0, gy = 0, gz = 0, sum_grad2 = 0;
      const Index nf = sp.forward[i];
      for_each_kernel_pair<KernelTerms::Both>(
          nl, grid, kernel, p.x, i, 0, nf, [&](const KernelBatch& b) {
            real r = rho, sx = gx, sy = gy, sz = gz, s2 = sum_grad2;
            for (int k = 0; k < b.n; ++k) {
              const Index j = b.j[k];
              const real mj = p.mass[j];
              r += mj * b.w[k];
              const real s = mj * b.f[k];
              sx += s * b.dx[k];
              sy += s * b.dy[k];
              sz += s * b.dz[k];
              s2 += s * s * b.r2[k];
              // grad_j W_ji = -grad_i W_ij.
              const real t = mi * b.f[k];
              p.rho[j] += mi * b.w[k];
              Vec3& aj = acc[j];
              aj.x() -= t * b.dx[k];
              aj.y() -= t * b.dy[k];
              aj.z() -= t * b.dz[k];
              lambda[j] += t * t * b.r2[k];
            }
            rho = r, gx = sx, gy = sy, gz = sz, sum_grad2 = s2;
          });
      for_each_kernel_pair<KernelTerms::Both>(nl, grid, kernel, p.x, i, nf, nf + sp.walls[i],
                                              [&](const KernelBatch& b) {
                                                real r = rho, sx = gx, sy = gy, sz = gz;
                                                for (int k = 0; k < b.n; ++k) {
                                                  const real mj = p.mass[b.j[k]];
                                                  r += mj * b.w[k];
                                                  const real s = mj * b.f[k];
                                                  sx += s * b.dx[k];
                                                  sy += s * b.dy[k];
                                                  sz += s * b.dz[k];
                                                }
                                                rho = r, gx = sx, gy = sy, gz = sz;
                                              });
      p.rho[i] += rho;
      acc[i] += Vec3(gx, gy, gz);
      lambda[i] += sum_grad2;
    });
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const real c = constraint(p.rho[i], rho0, prm.clamp);
      const real denom = (lambda[i] + acc[i].squaredNorm()) * inv_rho0 * inv_rho0 + eps_r;
      if (keep) scratch_.denom[i] = denom;
      lambda[i] = -prm.omega * c / denom;
    });
  }

  // Lambda from the density alone: the position-based method with the
  // denominator kept from the step's first evaluation, or the kernel-weighted
  // gradient shift, which takes a fixed step alpha h^2 down the gradient of
  // E = 1/2 sum_i C_i^2; that gradient at x_i is sum_j V_j (C_i + C_j) grad W_ij,
  // so the position-based displacement pass serves both.
  void evaluate_lambda_from_density(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                    const CubicSpline& kernel, real rho0,
                                    const CorrectionParams& prm, Exec exec) {
    compute_fluid_density(p, nl, grid, kernel, exec);
    const bool newton = prm.method == CorrectionMethod::PositionBased;
    const real shift = prm.shift_step * kernel.h * kernel.h;
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const real c = constraint(p.rho[i], rho0, prm.clamp);
      scratch_.lambda[i] = newton ? -prm.omega * c / scratch_.denom[i] : -shift * c;
    });
  }

  // A boundary particle has no constraint of its own; it takes the Shepard
  // average of the lambda of the fluid around it, as Adami, Hu & Adams (2012,
  // eq. 27) extrapolate wall pressure. Mirroring lambda_i instead (lambda_j :=
  // lambda_i), or capping the extrapolation at lambda_i, gives side walls too
  // little support: particles along them sink while the interior rises
  // (docs/validation.md). Using lambda_i alone (lambda_j := 0) lets the fluid
  // terms, which carry lambda_i + lambda_j, outweigh the wall.
  void extrapolate_boundary_lambda(const Particles& p, const NeighborList& nl,
                                   const NeighborGrid& grid, const CubicSpline& kernel, Exec exec) {
    // Over the boundary particles with a fluid neighbour where the list
    // names them: the others are in no fluid particle's list, so their
    // lambda is never read.
    const bool wet = nl.has_wet;
    const IndexRange all = p.span(Kind::Boundary);
    const Index count = wet ? static_cast<Index>(nl.wet.size()) : all.size();
    parallel_for(exec, count, [&](Index t) {
      const Index i = wet ? nl.wet[t] : all.begin + t;
      if (p.kind[i] != Kind::Boundary) return;
      real sum = 0, wsum = 0;
      for_each_kernel_pair<KernelTerms::W>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
        real s = sum, ws = wsum;
        for (int k = 0; k < b.n; ++k) {
          const Index j = b.j[k];
          // Only a fluid neighbour's lambda is read: a boundary one's is being
          // written by this pass (on another thread, in parallel).
          const bool fluid = p.kind[j] == Kind::Fluid;
          s += fluid ? b.w[k] * scratch_.lambda[j] : real(0);
          ws += fluid ? b.w[k] : real(0);
        }
        sum = s, wsum = ws;
      });
      scratch_.lambda[i] = wsum > 0 ? sum / wsum : 0;
    });
  }

  template <class Emit>
  void displace_lambda(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                       const CubicSpline& kernel, real rho0, Exec exec, Emit& emit) {
    if (nl.split.on) {
      displace_lambda_split(p, nl, grid, kernel, rho0, exec, emit);
      return;
    }
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const real li = scratch_.lambda[i];
      real dx = 0, dy = 0, dz = 0;
      for_each_kernel_pair<KernelTerms::Grad>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
        real sx = dx, sy = dy, sz = dz;
        for (int k = 0; k < b.n; ++k) {
          const Index j = b.j[k];
          // A boundary neighbour's lambda is extrapolated from the fluid. A
          // particle that is not compressed (lambda_i = 0 under clamping, as at
          // a free surface) feels no wall: the extrapolation there averages
          // deeper, compressed fluid and would shove it off the wall.
          const real lj = (p.kind[j] == Kind::Fluid || li != 0) ? scratch_.lambda[j] : real(0);
          const real s = p.mass[j] * (li + lj) * b.f[k];
          sx += s * b.dx[k];
          sy += s * b.dy[k];
          sz += s * b.dz[k];
        }
        dx = sx, dy = sy, dz = sz;
      });
      emit(i, Vec3(dx, dy, dz) / rho0);
    });
  }

  // The same displacement over a split list: a fluid pair's term
  // m_j (lambda_i + lambda_j) grad W_ij is antisymmetric but for the mass, so
  // j takes -m_i (lambda_i + lambda_j) grad W_ij.
  template <class Emit>
  void displace_lambda_split(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                             const CubicSpline& kernel, real rho0, Exec exec, Emit& emit) {
    const std::vector<real>& lambda = scratch_.lambda;
    std::vector<Vec3>& acc = scratch_.acc;
    // Sized here too: a lambda taken from the density alone sizes nothing.
    acc.resize(static_cast<std::size_t>(p.size()));
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid) acc[i] = Vec3::Zero();
    });
    const ListSplit& sp = nl.split;
    for_each_split_particle(nl, exec, [&](Index i) {
      const real li = lambda[i], mi = p.mass[i];
      real dx = 0, dy = 0, dz = 0;
      const Index nf = sp.forward[i];
      for_each_kernel_pair<KernelTerms::Grad>(nl, grid, kernel, p.x, i, 0, nf,
                                              [&](const KernelBatch& b) {
                                                real sx = dx, sy = dy, sz = dz;
                                                for (int k = 0; k < b.n; ++k) {
                                                  const Index j = b.j[k];
                                                  const real t = (li + lambda[j]) * b.f[k];
                                                  const real s = p.mass[j] * t, u = mi * t;
                                                  sx += s * b.dx[k];
                                                  sy += s * b.dy[k];
                                                  sz += s * b.dz[k];
                                                  Vec3& aj = acc[j];
                                                  aj.x() -= u * b.dx[k];
                                                  aj.y() -= u * b.dy[k];
                                                  aj.z() -= u * b.dz[k];
                                                }
                                                dx = sx, dy = sy, dz = sz;
                                              });
      // The walls, as in displace_lambda: none where i is not compressed.
      if (li != 0) {
        for_each_kernel_pair<KernelTerms::Grad>(
            nl, grid, kernel, p.x, i, nf, nf + sp.walls[i], [&](const KernelBatch& b) {
              real sx = dx, sy = dy, sz = dz;
              for (int k = 0; k < b.n; ++k) {
                const Index j = b.j[k];
                const real s = p.mass[j] * (li + lambda[j]) * b.f[k];
                sx += s * b.dx[k];
                sy += s * b.dy[k];
                sz += s * b.dz[k];
              }
              dx = sx, dy = sy, dz = sz;
            });
      }
      acc[i] += Vec3(dx, dy, dz);
    });
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid) emit(i, acc[i] / rho0);
    });
  }

  // Density of every particle, boundary included (the shift compares densities
  // of neighbours). A boundary particle never counts as less than rest density,
  // so fluid is not drawn into thin walls.
  void evaluate_density_all(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                            const CubicSpline& kernel, real rho0, const CorrectionParams& prm,
                            Exec exec) {
    parallel_for(exec, p.size(), [&](Index i) {
      const real rho = density_at(p, nl, grid, kernel, i);
      if (p.kind[i] == Kind::Fluid) {
        p.rho[i] = rho;
        scratch_.lambda[i] = prm.clamp ? std::max(rho, rho0) : rho;  // the density compared
      } else {
        scratch_.lambda[i] = std::max(rho, rho0);
      }
    });
  }

  template <class Emit>
  void displace_paper_shift(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                            const CubicSpline& kernel, real rho0, const CorrectionParams& prm,
                            Exec exec, Emit& emit) {
    const real support = kernel.support();
    const real step = prm.shift_step * kernel.h * kernel.h;
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const real rho_i = scratch_.lambda[i];
      Vec3 num = Vec3::Zero();
      real den = 0;
      for_each_listed_neighbor(nl, grid, p.x, i, [&](Index j, const Vec3& rij, real r2) {
        const real r = std::sqrt(r2);
        if (r >= support || r <= 0) return;
        const real w = std::sqrt(kernel.h / r);
        num += (w * (scratch_.lambda[j] - rho_i) / rho0) * (-rij);  // (x_j - x_i)
        den += w * r2;
      });
      emit(i, den > 0 ? Vec3((-step * 3 / den) * num) : Vec3(Vec3::Zero()));
    });
  }

  // The max and mean density error of the fluid, in one pass. `each` is
  // called with every fluid particle and its constraint value on the way
  // (the linearized correction sets lambda from it).
  template <class Each>
  static void measure(const Particles& p, real rho0, const CorrectionParams& prm, Index nfluid,
                      Exec exec, CorrectionStats& st, Each&& each) {
    const auto [sum, worst] = parallel_sum_max(exec, p.span(Kind::Fluid), 0, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return real(0);
      const real c = constraint(p.rho[i], rho0, prm.clamp);
      each(i, c);
      return std::abs(c);
    });
    st.max_error = worst;
    st.mean_error = nfluid > 0 ? sum / nfluid : 0;
  }
  static void measure(const Particles& p, real rho0, const CorrectionParams& prm, Index nfluid,
                      Exec exec, CorrectionStats& st) {
    measure(p, rho0, prm, nfluid, exec, st, [](Index, real) {});
  }

  CorrectionScratch scratch_;
};

}  // namespace glacier
