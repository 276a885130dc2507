// The explicit viscous step (docs/model.md §1.5): v* = v + dt (g + nu lap v),
// with the Morris Laplacian (morris.hpp) and the walls' velocity for no-slip
// (wall_velocity.hpp), and its time-step limit.
#pragma once

#include <limits>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/morris.hpp"
#include "glacier/physics/wall_velocity.hpp"

namespace glacier {

/// acc_i += nu * lap(u)_i for every fluid particle, with u from wall_velocity_field.
inline void add_viscous_acceleration(const Particles& p, const std::vector<Vec3>& u,
                                     const NeighborList& nl, const NeighborGrid& grid,
                                     const CubicSpline& kernel, real nu, std::vector<Vec3>& acc,
                                     Exec exec) {
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) acc[i] += nu * laplacian_morris(p, u, nl, grid, kernel, i);
  });
}

/// The explicit step's velocity update in place: v_i += dt (g + nu lap(u)_i)
/// for every fluid particle, with u from wall_velocity_field (the Laplacian
/// reads u, never v, so updating v as it goes is safe). Rounds exactly as
/// accumulating g + nu lap(u) into an acceleration buffer and adding dt times
/// it. Over a split list (ListSplit) each fluid pair is evaluated once, by the
/// particle it is forward of, and its term added to both. `sums` is scratch
/// there (resized; the solver lends the correction's dead buffer); without a
/// split it is not touched.
inline void apply_viscous_step(Particles& p, const std::vector<Vec3>& u, const NeighborList& nl,
                               const NeighborGrid& grid, const CubicSpline& kernel, real nu,
                               const Vec3& g, real dt, std::vector<Vec3>& sums, Exec exec,
                               real regularization = kMorrisRegularization) {
  if (!nl.split.on) {
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const Vec3 acc = g + nu * laplacian_morris(p, u, nl, grid, kernel, i, regularization);
      p.v[i] += dt * acc;
    });
    return;
  }
  sums.resize(static_cast<std::size_t>(p.size()));
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) sums[i] = Vec3::Zero();
  });
  const MorrisLaplacianTerm term{MorrisWeight(kernel, regularization), p.mass.data(), p.rho.data(),
                                 u.data(), sums.data()};
  split_pass(PairContext{nl, grid, p.x, &kernel}, exec, term,
             [&](Index i, const MorrisLaplacianTerm::Sum& s) { sums[i] += Vec3(s.x, s.y, s.z); });
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    const Vec3 acc = g + nu * sums[i];
    p.v[i] += dt * acc;
  });
}

/// Largest stable explicit time step for kinematic viscosity nu (docs/model.md §3.1).
inline real explicit_viscous_dt_limit(real h, real nu) {
  return nu > 0 ? real(0.125) * h * h / nu : std::numeric_limits<real>::infinity();
}

}  // namespace glacier
