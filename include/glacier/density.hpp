// SPH density summation (REFERENCE §1, paper eq. 4): rho_i = sum_j m_j W_ij over
// fluid and boundary neighbours, i itself included.
#pragma once

#include <cmath>
#include <vector>

#include "glacier/kernel.hpp"
#include "glacier/neighbor_grid.hpp"
#include "glacier/pair_loop.hpp"
#include "glacier/particles.hpp"

namespace glacier {

inline real density_at(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                       const CubicSpline& kernel, Index i) {
  real rho = p.mass[i] * kernel.W(0);
  for_each_kernel_pair<KernelTerms::W>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
    real r = rho;  // copied into the batch loop and back (see pair_loop.hpp)
    for (int k = 0; k < b.n; ++k) r += p.mass[b.j[k]] * b.w[k];
    rho = r;
  });
  return rho;
}

/// Density of every fluid particle; boundary particles keep their stored density.
/// Over a split list (ListSplit) each fluid pair is evaluated once and added
/// to both particles, in the order the correction's lambda pass adds it, so
/// the two give the same density to the bit.
inline void compute_fluid_density(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                  const CubicSpline& kernel, Exec exec) {
  if (!nl.split.on) {
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid) p.rho[i] = density_at(p, nl, grid, kernel, i);
    });
    return;
  }
  const real w0 = kernel.W(0);
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) p.rho[i] = p.mass[i] * w0;
  });
  const ListSplit& sp = nl.split;
  for_each_split_particle(nl, exec, [&](Index i) {
    const real mi = p.mass[i];
    real rho = 0;
    const Index nf = sp.forward[i];
    for_each_kernel_pair<KernelTerms::W>(nl, grid, kernel, p.x, i, 0, nf,
                                         [&](const KernelBatch& b) {
                                           real r = rho;
                                           for (int k = 0; k < b.n; ++k) {
                                             const Index j = b.j[k];
                                             r += p.mass[j] * b.w[k];
                                             p.rho[j] += mi * b.w[k];
                                           }
                                           rho = r;
                                         });
    for_each_kernel_pair<KernelTerms::W>(nl, grid, kernel, p.x, i, nf, nf + sp.walls[i],
                                         [&](const KernelBatch& b) {
                                           real r = rho;
                                           for (int k = 0; k < b.n; ++k)
                                             r += p.mass[b.j[k]] * b.w[k];
                                           rho = r;
                                         });
    p.rho[i] += rho;
  });
}

}  // namespace glacier
