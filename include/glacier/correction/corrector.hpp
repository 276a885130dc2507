// Density uniformization (docs/model.md §1.7; paper §2.2): an iteration at
// fixed time that moves fluid particles until the density is uniform; it
// stands in for the pressure gradient. Boundary particles add to the density
// and never move. With `clamp` on (the default) only compression is
// corrected and only compression counts as error, which keeps a free surface
// from clumping. The methods' passes: position_based.hpp (the position-based
// constraint, and the kernel-weighted gradient shift, which shares its
// displacement), gradient_shift.hpp (the paper's literal shift),
// linearized.hpp (a round over fixed gradients); their shared data:
// state.hpp.
#pragma once

#include <algorithm>
#include <functional>
#include <limits>
#include <stdexcept>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/gradient_shift.hpp"
#include "glacier/correction/linearized.hpp"
#include "glacier/correction/params.hpp"
#include "glacier/correction/position_based.hpp"
#include "glacier/correction/state.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/density.hpp"

namespace glacier {

class DensityCorrector {
 public:
  /// Corrects p.x (each iteration writes the new positions to a scratch array
  /// and swaps it with p.x, so p.x's storage changes). `refresh()` is called
  /// before each density evaluation and may rebuild the neighbour list when
  /// particles moved far; `project()` after each move.
  ///
  /// With `frozen` (frozen_pairs.hpp, built from nl and kept current by the
  /// caller, refresh included) the passes run over its list and add its
  /// sums, and the particles it holds still do not move. `regroup()`, where
  /// given, is called after each measure of the density error and returns
  /// whether it rebuilt `frozen` (with other groups): the density is then
  /// evaluated again at the same positions.
  CorrectionStats apply(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                        const CubicSpline& kernel, real rho0, const CorrectionParams& prm,
                        Exec exec, const std::function<void()>& refresh = {},
                        const std::function<void()>& project = {},
                        const FrozenPairs* frozen = nullptr,
                        const std::function<bool()>& regroup = {}) {
    cs_.lambda.assign(static_cast<std::size_t>(p.size()), 0);
    cs_.wall_fit_current = false;
    const Index nfluid = p.count(Kind::Fluid);
    if (frozen && (linearized(prm) || !nl.split.on || paper_shift(prm)))
      throw std::invalid_argument(
          "frozen pairs: only for the nonlinear iteration over a split list, not the paper's "
          "shift");
    cs_.frozen = frozen;
    const PairContext c{frozen ? frozen->list() : nl, grid, p.x, &kernel};
    if (linearized(prm)) {
      if (!nl.split.on)
        throw std::invalid_argument("linearized correction: the neighbour list is not split");
      return apply_linearized(p, c, rho0, prm, nfluid, exec, refresh);
    }
    const CorrectionStats st =
        apply_jacobi(p, c, rho0, prm, nfluid, exec, refresh, project, regroup);
    cs_.frozen = nullptr;
    return st;
  }

  /// Lends the correction a buffer of Vec3 that the caller holds and that is
  /// dead during the correction (exchanged with the one the method iterates
  /// on: the positions being written, or a linearized round's displacement),
  /// instead of both keeping one; a second call with the same buffer and
  /// params takes it back.
  void lend_vector_buffer(std::vector<Vec3>& buffer, const CorrectionParams& prm) {
    (linearized(prm) ? cs_.displacement : cs_.next).swap(buffer);
  }
  /// The same for the split passes' sums (dead outside the correction).
  void lend_sums_buffer(std::vector<Vec3>& buffer) { cs_.acc.swap(buffer); }

  std::size_t bytes() const { return cs_.bytes(); }

 private:
  static bool linearized(const CorrectionParams& prm) {
    return prm.linearize && prm.method == CorrectionMethod::PositionBased;
  }
  static bool paper_shift(const CorrectionParams& prm) {
    return prm.method == CorrectionMethod::GradientShift && prm.shift_weight == ShiftWeight::Paper;
  }

  // The nonlinear iteration: each iteration evaluates lambda at the current
  // positions and moves the fluid by one Jacobi step (Chebyshev-accelerated
  // where chebyshev_rho > 0).
  CorrectionStats apply_jacobi(Particles& p, const PairContext& c, real rho0,
                               const CorrectionParams& prm, Index nfluid, Exec exec,
                               const std::function<void()>& refresh,
                               const std::function<void()>& project,
                               const std::function<bool()>& regroup) {
    CorrectionStats st;
    const bool paper_shift = DensityCorrector::paper_shift(prm);
    const bool cheb = prm.chebyshev_rho > 0 && !paper_shift;
    const bool newton = prm.method == CorrectionMethod::PositionBased;
    // The evaluations that need the density alone: the kernel-weighted shift's
    // (its lambda is a fixed multiple of the constraint), and a position-based
    // one after the first where the denominator is kept.
    const bool keep_denom = newton && prm.denominator == Denominator::First;
    if (keep_denom) cs_.denom.resize(static_cast<std::size_t>(p.size()));
    real w = 1;
    // Boundary entries are never written: they hold the fixed positions.
    cs_.next = p.x;
    std::vector<Vec3>& next = cs_.next;
    // The position after a displacement d of fluid particle i, written to
    // next[i] (only i's entry is read or written, so the passes stay
    // parallel). With the acceleration, next[i] holds x_i one iteration back.
    const FrozenPairs* fz = cs_.frozen;
    const bool holds = fz && fz->holds_any();
    auto emit = [&](Index i, const Vec3& d) {
      if (holds && fz->held(i)) {
        next[i] = p.x[i];
        return;
      }
      if (!cheb) {
        next[i] = p.x[i] + d;
        return;
      }
      const Vec3 jacobi = p.x[i] + d;
      next[i] = w * (jacobi - next[i]) + next[i];
    };
    auto evaluate = [&](int it) {
      if (paper_shift)
        evaluate_density_all(p, c, rho0, prm, cs_, exec);
      else if (!newton || (keep_denom && it > 0))
        evaluate_lambda_from_density(p, c, rho0, prm, cs_, exec);
      else
        evaluate_lambda(p, c, rho0, prm, keep_denom, cs_, exec);
      measure_density_error(p, rho0, prm, nfluid, exec, st);
    };
    for (int it = 0;; ++it) {
      if (refresh) refresh();
      evaluate(it);
      if (regroup && regroup()) evaluate(it);
      st.converged = meets_tolerance(st, prm, prm.tolerance, prm.max_tolerance);
      if ((st.converged && it >= prm.min_iterations) || it >= prm.max_iterations) break;
      if (cheb && it >= prm.chebyshev_delay) {
        const real r2 = prm.chebyshev_rho * prm.chebyshev_rho;
        w = it == prm.chebyshev_delay ? 2 / (2 - r2) : 4 / (4 - r2 * w);
      }
      if (paper_shift) {
        displace_paper_shift(p, c, rho0, prm, cs_, exec, emit);
      } else {
        // Only a displacement reads the walls' lambda: the last evaluation of
        // a step, which meets the tolerance, needs none.
        extrapolate_boundary_lambda(p, c, prm, cs_, exec);
        displace_lambda(p, c, rho0, prm, cs_, exec, emit);
      }
      p.x.swap(next);  // next now holds the positions one iteration back
      if (project) project();
      st.iterations = it + 1;
    }
    return st;
  }

  // The linearized rounds (linearized.hpp). Each round ends when the
  // predicted error is below max(linear_target tolerance, linear_forcing
  // e0), e0 the error measured at the round's start (and, with a
  // max_tolerance, the predicted max error below the same with max_tolerance
  // and the start's max error), or at the cap; the particles move by D, and
  // the next round measures the density they reached. Rounds repeat until
  // that density meets the tolerance and, once any update was needed, at
  // least linear_rounds rounds of updates were made. The stats report the
  // measured density, so the tolerance holds for the true density, not for
  // the prediction.
  CorrectionStats apply_linearized(Particles& p, const PairContext& c, real rho0,
                                   const CorrectionParams& prm, Index nfluid, Exec exec,
                                   const std::function<void()>& refresh) {
    size_linear_buffers(p, prm);
    CorrectionStats st;
    int it = 0;
    for (;;) {
      if (refresh) refresh();
      ++st.rounds;
      // Rounds of updates made so far: st.rounds - 1. Once one was needed,
      // at least linear_rounds are made.
      const bool enough_rounds = st.rounds == 1 || st.rounds > prm.linear_rounds;
      auto done = [&] {
        st.converged = meets_tolerance(st, prm, prm.tolerance, prm.max_tolerance);
        return (st.converged && it >= prm.min_iterations && enough_rounds) ||
               it >= prm.max_iterations;
      };
      // After a round of updates the density alone is measured first, with
      // the sums linear_start makes in the same order (the same bits): the
      // round that meets the tolerance, most steps' last, needs no factors.
      if (st.rounds > 1 && enough_rounds) {
        compute_fluid_density(p, c.nl, c.grid, *c.kernel, exec);
        measure_density_error(p, rho0, prm, nfluid, exec, st);
        if (done()) break;
      }
      linear_start(p, c, rho0, prm, cs_, exec);
      measure_density_error(p, rho0, prm, nfluid, exec, st);
      if (done()) break;
      linear_round(p, c, rho0, prm, nfluid, exec, st, it);
    }
    return st;
  }

  void size_linear_buffers(const Particles& p, const CorrectionParams& prm) {
    // The arrays of fluid particles alone are indexed from the fluid span's
    // start (a third of the particles in the dam break).
    const std::size_t n = static_cast<std::size_t>(p.size());
    const std::size_t nf = static_cast<std::size_t>(p.span(Kind::Fluid).size());
    cs_.displacement.resize(n);
    cs_.acc.resize(n);
    cs_.denom.resize(nf);
    cs_.rho_start.resize(nf);
    const bool omin = prm.linear_update == LinearUpdate::Orthomin;
    if ((prm.chebyshev_rho > 0 && !omin) || omin) cs_.back.resize(nf);
    if (omin) {
      cs_.bdir.resize(nf);
      cs_.bz.resize(nf);
    }
  }

  // One round's updates of D from the measured density in p.rho, then the
  // move x += D.
  void linear_round(Particles& p, const PairContext& c, real rho0, const CorrectionParams& prm,
                    Index nfluid, Exec exec, CorrectionStats& st, int& it) {
    const IndexRange fluid = p.span(Kind::Fluid);
    const Index f0 = fluid.begin;
    const bool omin = prm.linear_update == LinearUpdate::Orthomin;
    const bool cheb = prm.chebyshev_rho > 0 && !omin;
    std::vector<Vec3>& D = cs_.displacement;
    // The round's start; the sums linear_displacement adds to start at zero,
    // and the density linear_density adds to starts at the measured one.
    parallel_for(exec, fluid, [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      cs_.rho_start[i - f0] = p.rho[i];
      D[i] = Vec3::Zero();
      cs_.acc[i] = Vec3::Zero();
      if (cheb) cs_.back[i - f0] = Vec3::Zero();
      if (omin) cs_.bz[i - f0] = 0;
    });
    // The round's goal for the predicted error: a fraction of the tolerance,
    // but no less than a fraction of the error the round starts from (an
    // inexact Newton step: where the first-order model is poor, converging
    // it far is wasted).
    const real stop =
        std::max(prm.linear_target * prm.tolerance, prm.linear_forcing * error_norm(st, prm));
    const real stop_max = prm.max_tolerance > 0 ? std::max(prm.linear_target * prm.max_tolerance,
                                                           prm.linear_forcing * st.max_error)
                                                : 0;
    // Orthomin's step minimises the predicted sum of squared compressions,
    // not the norm the round tests. Where an update fails to bring the
    // round nearer its goal (a max norm set by a few particles, or, with
    // the clamp, a compressed set that shifts under the step), the rest of
    // the round makes plain Jacobi updates, which lower each particle's own
    // error (docs/performance.md, Orthomin updates).
    bool ended = false;
    if (omin) ended = orthomin_updates(p, c, rho0, prm, nfluid, exec, stop, stop_max, st, it);
    real w = 1;
    for (int k = 0; !ended; ++k) {
      if (cheb && k >= prm.chebyshev_delay) {
        const real r2 = prm.chebyshev_rho * prm.chebyshev_rho;
        w = k == prm.chebyshev_delay ? 2 / (2 - r2) : 4 / (4 - r2 * w);
      }
      extrapolate_boundary_lambda(p, c, prm, cs_, exec);
      linear_displacement(p, c, cs_, prm.wall_lambda == WallLambda::Linear, exec);
      const CorrectionStats predicted = jacobi_update(p, c, rho0, prm, nfluid, cheb, w, cs_, exec);
      st.iterations = ++it;
      if (meets_tolerance(predicted, prm, stop, stop_max) || it >= prm.max_iterations) break;
    }
    parallel_for(exec, fluid, [&](Index i) {
      if (p.kind[i] == Kind::Fluid) p.x[i] += D[i];
    });
  }

  // Orthomin updates until the round's goal or the cap (returns true), or
  // until two updates in a row fail to bring the round nearer its goal
  // (returns false: the round goes on with Jacobi updates, a fallback).
  bool orthomin_updates(Particles& p, const PairContext& c, real rho0, const CorrectionParams& prm,
                        Index nfluid, Exec exec, real stop, real stop_max, CorrectionStats& st,
                        int& it) {
    real last = std::numeric_limits<real>::infinity();
    int stalled = 0;
    for (int k = 0;; ++k) {
      extrapolate_boundary_lambda(p, c, prm, cs_, exec);
      linear_displacement(p, c, cs_, prm.wall_lambda == WallLambda::Linear, exec);
      const CorrectionStats predicted = orthomin_update(p, c, rho0, prm, nfluid, k, cs_, exec);
      st.iterations = ++it;
      if (meets_tolerance(predicted, prm, stop, stop_max) || it >= prm.max_iterations) return true;
      const real gap = tolerance_shortfall(predicted, prm, stop, stop_max);
      stalled = gap < last ? 0 : stalled + 1;
      if (stalled >= 2) {
        ++st.fallbacks;
        return false;
      }
      last = gap;
    }
  }

  CorrectionState cs_;
};

}  // namespace glacier
