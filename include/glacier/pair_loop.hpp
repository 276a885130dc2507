// The pair loop every kernel sum is written with: a particle's listed
// neighbours inside the kernel support, handed over as plain arrays with the
// kernel terms the caller asked for already evaluated over them in one
// vectorized loop.
#pragma once

#include <cassert>
#include <utility>

#include "glacier/kernel.hpp"
#include "glacier/neighbor_grid.hpp"

namespace glacier {

/// The kernel terms a pair loop evaluates.
enum class KernelTerms {
  W,     ///< W(r) into `w`
  Grad,  ///< (dW/dr)/r into `f`
  Both,  ///< both, sharing the square root
};

/// A batch of pairs (i, j) with their kernel terms, indexed like the batch.
struct KernelBatch : PairBatch {
  real w[kMax];  ///< W(r_ij) (KernelTerms::W and Both)
  real f[kMax];  ///< (dW/dr)/r at r_ij, so grad_i W_ij = f r_ij (Grad and Both)
};

/// Calls f(batch) for the listed neighbours j of i inside the support of
/// `kernel` (|r_ij| < 2h), at most KernelBatch::kMax at a time, in list order,
/// with the kernel terms `T` filled in. A pair beyond the support adds nothing
/// to any kernel sum (W and its gradient vanish there), so leaving it out
/// changes no sum.
///
/// A sum over the batch belongs in a local variable of f, copied from the
/// caller's and back around the loop over the batch: the caller's own variable
/// is reached through the closure's pointer, which the compiler must assume
/// the loop's loads (m_j, x_j: doubles too) may alias, so it would load and
/// store it on every pair, and the chain of additions would wait on memory.
///
/// The overload with `begin` and `end` visits i's entries [begin, end) only
/// (the groups of a split list, ListSplit).
template <KernelTerms T, class F>
inline void for_each_kernel_pair(const NeighborList& nl, const NeighborGrid& grid,
                                 const CubicSpline& kernel, const std::vector<Vec3>& x, Index i,
                                 Index begin, Index end, F&& f) {
  KernelBatch b;
  const real support = kernel.support();
  for_each_listed_batch(nl, grid, x, i, begin, end, support * support, b, [&](const PairBatch&) {
    if constexpr (T == KernelTerms::W) {
      kernel.W_batch(b.r2, b.w, b.n);
    } else if constexpr (T == KernelTerms::Grad) {
      kernel.dWdr_over_r_batch(b.r2, b.f, b.n);
    } else {
      kernel.W_dWdr_over_r_batch(b.r2, b.w, b.f, b.n);
    }
    f(static_cast<const KernelBatch&>(b));
  });
}

template <KernelTerms T, class F>
inline void for_each_kernel_pair(const NeighborList& nl, const NeighborGrid& grid,
                                 const CubicSpline& kernel, const std::vector<Vec3>& x, Index i,
                                 F&& f) {
  // A fluid particle's list in a half list holds only some of its neighbours.
  assert(!nl.split.half || nl.split.forward[i] + nl.split.walls[i] == 0);
  for_each_kernel_pair<T>(nl, grid, kernel, x, i, 0, nl.counts[i], std::forward<F>(f));
}

}  // namespace glacier
