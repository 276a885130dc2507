// What the walls carry into the fluid's pair terms (docs/model.md §4.1): a
// boundary particle takes an average of the fluid around it. The Shepard
// average over fluid neighbours is one pair term here, used for the walls'
// velocity (no-slip) and for their lambda in the density correction.
#pragma once

#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/friction.hpp"

namespace glacier {

/// The Shepard average of a field over the fluid neighbours of a particle:
/// sum_j W_ij field_j / sum_j W_ij over fluid j. A boundary neighbour's value
/// is selected away, never multiplied by a zero weight: a pass over the
/// boundary may be writing it on another thread (a data race even when its
/// value is discarded).
template <class T>
struct FluidAverageTerm {
  static constexpr KernelTerms kTerms = KernelTerms::W;
  const Kind* kind;
  const T* field;

  struct Self {};
  struct Sum {
    T sum;
    real wsum;
  };
  Self self(Index) const { return {}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self&, const Pair& q) const {
    static_assert(G == Group::Whole, "an average over a boundary particle's whole list");
    const bool fluid = kind[q.j] == Kind::Fluid;
    if constexpr (std::is_same_v<T, Vec3>) {
      s.sum.x() += fluid ? q.w * field[q.j].x() : real(0);
      s.sum.y() += fluid ? q.w * field[q.j].y() : real(0);
      s.sum.z() += fluid ? q.w * field[q.j].z() : real(0);
    } else {
      s.sum += fluid ? q.w * field[q.j] : real(0);
    }
    s.wsum += fluid ? q.w : real(0);
  }
  static Sum zero() {
    if constexpr (std::is_same_v<T, Vec3>)
      return {Vec3::Zero(), 0};
    else
      return {0, 0};
  }
};

/// Over the boundary particles with a fluid neighbour: f(i, sum, wsum) with
/// the Shepard sums of `field` over i's fluid neighbours.
template <class T, class F>
inline void fluid_average_at_walls(const Particles& p, const NeighborList& nl,
                                   const NeighborGrid& grid, const CubicSpline& kernel,
                                   const std::vector<T>& field, Exec exec, F&& f) {
  const FluidAverageTerm<T> term{p.kind.data(), field.data()};
  using Sum = typename FluidAverageTerm<T>::Sum;
  whole_list_pass(
      PairContext{nl, grid, p.x, &kernel}, p, exec, ParticleSet::wet_boundary(p, nl), term,
      [](Index) { return FluidAverageTerm<T>::zero(); },
      [&](Index i, const Sum& s) { f(i, s.sum, s.wsum); });
}

/// How boundary particles enter the viscous term.
enum class WallVelocity {
  /// Each boundary particle takes 2 v_wall - (Shepard average of the fluid
  /// velocity around it) (Adami, Hu & Adams 2012, J. Comput. Phys. 231, eq. 23):
  /// the velocity then vanishes at the fluid-solid interface, half a spacing
  /// outside the last fluid layer.
  Mirrored,
  /// Boundary particles take their own velocity: the no-slip plane then lies on
  /// the first boundary layer, half a spacing too deep.
  Own,
};

/// Velocity field seen by the viscous term: fluid particles their own velocity,
/// boundary particles per `mode`. A boundary particle with no fluid neighbour
/// takes its own velocity in either mode. Where `friction` is on, its bed
/// particles take the Shepard average of the fluid around them in either
/// mode: the bed is free-slip in the viscous term, and the friction law grips
/// the ice instead (friction.hpp).
inline void wall_velocity_field(const Particles& p, const NeighborList& nl,
                                const NeighborGrid& grid, const CubicSpline& kernel,
                                WallVelocity mode, std::vector<Vec3>& u, Exec exec,
                                const FrictionParams& friction = {}) {
  u.resize(p.v.size());
  parallel_for(exec, p.size(), [&](Index i) { u[i] = p.v[i]; });
  const bool sliding_bed = friction.on();
  if (mode != WallVelocity::Mirrored && !sliding_bed) return;
  fluid_average_at_walls(p, nl, grid, kernel, p.v, exec, [&](Index i, const Vec3& s, real wsum) {
    if (!(wsum > 0)) return;
    if (sliding_bed && friction.is_bed(p.id[i]))
      u[i] = s / wsum;
    else if (mode == WallVelocity::Mirrored)
      u[i] = 2 * p.v[i] - s / wsum;
  });
}

}  // namespace glacier
