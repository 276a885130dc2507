// The density correction's shared data (docs/model.md §1.7): the buffers its
// passes read and write, kept between steps to avoid reallocation, and the
// measures of the error the tolerance tests. Each method's passes
// (position_based.hpp, gradient_shift.hpp, linearized.hpp) take it by
// reference; corrector.hpp owns it.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/frozen_pairs.hpp"
#include "glacier/correction/params.hpp"

namespace glacier {

struct CorrectionState {
  /// Each fluid particle's lambda (the position-based multiplier, or the
  /// kernel-weighted shift's -alpha h^2 C_i); a wall's, extrapolated from
  /// the fluid around it.
  std::vector<real> lambda;
  /// The paper's shift: the density each particle is compared with (a
  /// wall's never below rest density).
  std::vector<real> compared;
  /// The positions being written by a displacement pass, swapped with the
  /// particles' afterwards; before the pass it holds the positions one
  /// iteration back, which the Chebyshev acceleration reads.
  std::vector<Vec3> next;
  /// A split list's sums (ListSplit): sum_j m_j grad W_ij in the lambda pass,
  /// then the displacement.
  std::vector<Vec3> acc;
  /// The position-based denominators (kept from the step's first evaluation
  /// with Denominator::First; each round's, linearized).
  std::vector<real> denom;
  /// Linearized rounds: the displacement D of the fluid being iterated.
  std::vector<Vec3> displacement;
  /// Linearized rounds: each fluid particle's kernel gradients grad_i W_ij,
  /// held as the factor (dW/dr)/r of x_i - x_j (zero beyond the support; the
  /// positions stay put during a round's updates, so the difference is
  /// taken again where a pass needs it: 4 bytes an entry, not 12), one per
  /// entry of its forward and wall groups, at grad[goff[i - f] + k]; the
  /// density at the round's start; and the displacement one update back
  /// (Chebyshev) or the last direction (Orthomin).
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
  /// WallLambda::Linear: each wet boundary particle's pseudo-inverse of its
  /// fluid neighbours' position covariance (xx, xy, xz, yy, yz, zz), formed
  /// at the first extrapolation of a correction and kept for its later ones
  /// (`wall_fit_current`), indexed as the particles.
  std::vector<std::array<real, 6>> wall_fit;
  bool wall_fit_current = false;
  /// Where a correction is given frozen pairs (frozen_pairs.hpp): their
  /// sums, added to the ones its passes take over the list without them.
  const FrozenPairs* frozen = nullptr;

  std::size_t bytes() const {
    return (lambda.capacity() + compared.capacity() + denom.capacity() + rho_start.capacity() +
            bdir.capacity() + bz.capacity()) *
               sizeof(real) +
           (next.capacity() + acc.capacity() + displacement.capacity() + back.capacity()) *
               sizeof(Vec3) +
           grad.capacity() * sizeof(float) + goff.capacity() * sizeof(Index) +
           gmask.capacity() * sizeof(std::uint64_t) +
           wall_fit.capacity() * sizeof(std::array<real, 6>);
  }
};

/// The constraint C_i = rho_i / rho0 - 1, compression only where clamped.
inline real density_constraint(real rho, real rho0, bool clamp) {
  const real c = rho / rho0 - 1;
  return clamp ? std::max(c, real(0)) : c;
}

/// The error the tolerance applies to.
inline real error_norm(const CorrectionStats& s, const CorrectionParams& prm) {
  return prm.norm == ErrorNorm::Max ? s.max_error : s.mean_error;
}

/// Whether errors s are below `tol` in the norm and, where max_tol > 0,
/// below max_tol in the max error.
inline bool meets_tolerance(const CorrectionStats& s, const CorrectionParams& prm, real tol,
                            real max_tol) {
  return error_norm(s, prm) < tol && (max_tol <= 0 || s.max_error < max_tol);
}

/// How far errors s are from meeting (tol, max_tol): the larger of the norm
/// over tol and, where max_tol > 0, the max error over max_tol.
inline real tolerance_shortfall(const CorrectionStats& s, const CorrectionParams& prm, real tol,
                                real max_tol) {
  const real a = error_norm(s, prm) / tol;
  return max_tol > 0 ? std::max(a, s.max_error / max_tol) : a;
}

/// The max and mean density error of the fluid, in one pass, into st.
/// `each` is called with every fluid particle and its constraint value on
/// the way (the linearized correction sets lambda from it).
template <class Each>
inline void measure_density_error(const Particles& p, real rho0, const CorrectionParams& prm,
                                  Index nfluid, Exec exec, CorrectionStats& st, Each&& each) {
  const auto [sum, worst] = parallel_sum_max(exec, p.span(Kind::Fluid), 0, [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return real(0);
    const real c = density_constraint(p.rho[i], rho0, prm.clamp);
    each(i, c);
    return std::abs(c);
  });
  st.max_error = worst;
  st.mean_error = nfluid > 0 ? sum / nfluid : 0;
}

inline void measure_density_error(const Particles& p, real rho0, const CorrectionParams& prm,
                                  Index nfluid, Exec exec, CorrectionStats& st) {
  measure_density_error(p, rho0, prm, nfluid, exec, st, [](Index, real) {});
}

}  // namespace glacier
