// SPH density summation (docs/model.md §1.4; paper eq. 4):
// rho_i = sum_j m_j W_ij over fluid and boundary neighbours, i itself included.
#pragma once

#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

/// The density sum's pair term: m_j W_ij to i and, for a forward pair,
/// m_i W_ij to j (written to `rho`).
struct DensityTerm {
  static constexpr KernelTerms kTerms = KernelTerms::W;
  const real* mass;
  real* rho;  ///< what a forward pair's term to j is added to

  struct Self {
    real m;
  };
  struct Sum {
    real rho;
  };
  Self self(Index i) const { return {mass[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    s.rho += mass[q.j] * q.w;
    if constexpr (G == Group::Forward) rho[q.j] += me.m * q.w;
  }
};

inline DensityTerm density_term(Particles& p) {
  return {p.mass.data(), p.rho.data()};
}

/// The density at particle i from its whole list.
inline real density_at(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                       const CubicSpline& kernel, Index i) {
  // The term writes to j only for forward pairs, which a whole list has none of.
  const DensityTerm term{p.mass.data(), nullptr};
  return sum_whole_list(PairContext{nl, grid, p.x, &kernel}, term, i, {p.mass[i] * kernel.W(0)})
      .rho;
}

/// Density of every fluid particle; boundary particles keep their stored density.
/// Over a split list (ListSplit) each fluid pair is evaluated once and added
/// to both particles, in the order the correction's lambda pass adds it, so
/// the two give the same density to the bit.
inline void compute_fluid_density(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                  const CubicSpline& kernel, Exec exec) {
  const PairContext c{nl, grid, p.x, &kernel};
  const DensityTerm term = density_term(p);
  const real w0 = kernel.W(0);
  if (!nl.split.on) {
    whole_list_pass(
        c, p, exec, ParticleSet::fluid(p), term,
        [&](Index i) { return DensityTerm::Sum{p.mass[i] * w0}; },
        [&](Index i, const DensityTerm::Sum& s) { p.rho[i] = s.rho; });
    return;
  }
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) p.rho[i] = p.mass[i] * w0;
  });
  split_pass(c, exec, term, [&](Index i, const DensityTerm::Sum& s) { p.rho[i] += s.rho; });
}

}  // namespace glacier
