// SPH density summation (REFERENCE §1, paper eq. 4): rho_i = sum_j m_j W_ij over
// fluid and boundary neighbours, i itself included.
#pragma once

#include <cmath>
#include <vector>

#include "glacier/kernel.hpp"
#include "glacier/neighbor_grid.hpp"
#include "glacier/particles.hpp"

namespace glacier {

inline real density_at(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                       const CubicSpline& kernel, Index i) {
  real rho = p.mass[i] * kernel.W(0);
  PairBatch b;
  real w[PairBatch::kMax];
  for_each_listed_batch(nl, grid, p.x, i, b, [&](const PairBatch& bt) {
    kernel.W_batch(bt.r2, w, bt.n);
    for (int k = 0; k < bt.n; ++k) rho += p.mass[bt.j[k]] * w[k];
  });
  return rho;
}

/// Density of every fluid particle; boundary particles keep their stored density.
inline void compute_fluid_density(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                  const CubicSpline& kernel, Exec exec) {
  parallel_for(exec, p.size(), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) p.rho[i] = density_at(p, nl, grid, kernel, i);
  });
}

}  // namespace glacier
