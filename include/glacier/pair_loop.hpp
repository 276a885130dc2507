// The pair loop every kernel sum is written with: a particle's listed
// neighbours inside the kernel support, handed over as plain arrays with the
// kernel terms the caller asked for already evaluated over them in one
// vectorized loop.
#pragma once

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

namespace detail {

// The batches of i's listed pairs with r2 < r2max, kernel terms T filled in.
template <KernelTerms T, bool Slots = false, class F>
inline void kernel_batches(const NeighborList& nl, const NeighborGrid& grid,
                           const CubicSpline& kernel, const std::vector<Vec3>& x, Index i,
                           real r2max, F& f) {
  KernelBatch b;
  for_each_listed_batch<Slots>(nl, grid, x, i, r2max, b, [&](const PairBatch&) {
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

}  // namespace detail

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
template <KernelTerms T, class F>
inline void for_each_kernel_pair(const NeighborList& nl, const NeighborGrid& grid,
                                 const CubicSpline& kernel, const std::vector<Vec3>& x, Index i,
                                 F&& f) {
  const real support = kernel.support();
  detail::kernel_batches<T>(nl, grid, kernel, x, i, support * support, f);
}

/// As for_each_kernel_pair, with b.slot[k] the position in i's list of batch
/// element k: for a pass that keeps a value per listed pair for a later one
/// (NeighborList::pair_index).
template <KernelTerms T, class F>
inline void for_each_slotted_kernel_pair(const NeighborList& nl, const NeighborGrid& grid,
                                         const CubicSpline& kernel, const std::vector<Vec3>& x,
                                         Index i, F&& f) {
  const real support = kernel.support();
  detail::kernel_batches<T, true>(nl, grid, kernel, x, i, support * support, f);
}

/// Calls f(k, j, r_ij) for list entry k (neighbour j) of i, in list order, with
/// r_ij the minimum-image displacement x_i - x_j, the periodic test taken out
/// of the loop: for a pass that reads values a kernel pass kept per pair.
template <class F>
inline void for_each_listed_displacement(const NeighborList& nl, const NeighborGrid& grid,
                                         const std::vector<Vec3>& x, Index i, F&& f) {
  const Vec3& xi = x[i];
  const Index* js = nl.neighbors(i);
  const Index count = nl.counts[i];
  if (grid.any_periodic()) {
    for (Index k = 0; k < count; ++k) f(k, js[k], grid.displacement(xi, x[js[k]]));
  } else {
    for (Index k = 0; k < count; ++k) f(k, js[k], Vec3(xi - x[js[k]]));
  }
}

}  // namespace glacier
