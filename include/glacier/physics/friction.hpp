// Basal friction (docs/model.md §1.14): a sliding law at the ice-bed
// contact, tau_b = beta^2 |u_b|^(m-1) u_b against the bed's tangential
// velocity; linear (m = 1) or power-law (Weertman, m = 1/3).
//
// The traction acts on the ice particles near the bed. Each carries a share of
// the bed's area, A_i = s^2 gamma_i / Gamma, with gamma_i = sum_j V_j W_ij over
// the bed particles j (the bed's volume fraction in i's kernel) and Gamma the
// sum of gamma over one column of a perfect ice lattice on a perfect bed
// lattice, so that the shares of a column add up to its bed area s^2 exactly.
// The bed's normal at i is n_i = -sum_j V_j grad_i W_ij / |...| (from the bed
// into the ice). The bed particles are free-slip in the viscous term (the wall
// velocity is the fluid's own average there, wall_velocity.hpp): the
// friction law alone grips the ice.
//
// The update is backward Euler in the tangential speed: the new speed u
// solves u + dt (A_i / m_i) beta^2 |u|^(m-1) u = |u_t*| (u_t* the provisional
// tangential velocity), in closed form for the linear law and by Newton's
// method for Weertman's; stable at any dt, and its steady state is the law's
// exactly (a drag taken at the provisional speed would not be: for m < 1 it
// is too weak by the factor (1 + dt g / u)^(m-1)).
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include "glacier/core/expression.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

enum class FrictionLaw { Off, Linear, Weertman };

struct FrictionParams {
  FrictionLaw law = FrictionLaw::Off;
  real beta2 = 0;  ///< beta^2 [stress (time/length)^m], where it is uniform
  /// beta^2 as a function of the position, of (x, y, L), where it varies
  /// (friction.beta2 an expression); null where it is the constant beta2.
  std::shared_ptr<const Expression> beta2_field;
  real period = 0;      ///< L, the scene's extent along x (the builder sets it)
  real beta2_mean = 0;  ///< beta2_field's mean over the bed (the builder sets it)
  real m = 1;           ///< the law's exponent (1 for Linear)
  /// Weertman: |u| is regularized as sqrt(|u|^2 + u0^2), so that the drag
  /// coefficient stays finite at rest [length/time].
  real u0 = 0;
  /// The bed: the boundary particles whose persistent id lies in
  /// [bed_id_begin, bed_id_end) (the scene's builder sets them).
  std::uint64_t bed_id_begin = 0, bed_id_end = 0;
  real spacing = 0;  ///< the lattice spacing s of the ice and the bed (the builder sets it)
  /// friction.grip = column: the ice thickness H whose column's bed area each
  /// ice particle shares by its mass (m_i / (rho0 H)); 0: the basal grip.
  real column_thickness = 0;
  bool on() const { return law != FrictionLaw::Off && (beta2 > 0 || beta2_field); }
  bool is_bed(std::uint64_t id) const { return id >= bed_id_begin && id < bed_id_end; }
  bool uniform() const { return !beta2_field; }
  /// beta^2 at the position x.
  real beta2_at(const Vec3& x) const {
    return beta2_field ? (*beta2_field)({x.x(), x.y(), period}) : beta2;
  }
};

/// The law's traction over the speed, beta^2 |u|^(m-1) (regularized for
/// Weertman), with the coefficient beta2 where the ice is: tau_b =
/// drag_coefficient(u) u.
inline real drag_coefficient(const FrictionParams& f, real beta2, real speed) {
  if (f.law == FrictionLaw::Linear) return beta2;
  return beta2 * std::pow(speed * speed + f.u0 * f.u0, real(0.5) * (f.m - 1));
}

/// The backward-Euler tangential speed: u >= 0 with u + dt c drag(u) u / beta2
/// = V, for the coefficient c = beta^2 A_i / m_i. f(u) = u + dt c phi(u) u - V
/// is increasing (f' >= 1) and, for m <= 1, concave, so Newton's method from
/// u = V overshoots the root once, to the left, and then climbs to it.
inline real sliding_speed_after(const FrictionParams& f, real V, real dtc) {
  if (f.law == FrictionLaw::Linear) return V / (1 + dtc);
  const real u02 = f.u0 * f.u0;
  real u = V;
  for (int it = 0; it < 50; ++it) {
    const real s2 = u * u + u02;
    const real phi = std::pow(s2, real(0.5) * (f.m - 1));
    const real fu = u + dtc * phi * u - V;
    const real dfu = 1 + dtc * phi * (1 + (f.m - 1) * u * u / s2);
    const real next = std::max(real(0), u - fu / dfu);
    if (std::abs(next - u) <= real(1e-14) * V) return next;
    u = next;
  }
  return u;
}

/// The steady sliding speed of a slab of thickness H, density rho on a slope
/// with down-slope gravity g_t: rho g_t H = beta^2 u^m, so
/// u = (rho g_t H / beta^2)^(1/m) (unregularized; beta^2's mean over the bed
/// where it varies).
inline real steady_sliding_speed(const FrictionParams& f, real rho, real g_t, real H) {
  return std::pow(rho * g_t * H / (f.uniform() ? f.beta2 : f.beta2_mean), 1 / f.m);
}

/// beta^2 for a steady sliding speed u: rho g_t H / u^m.
inline real beta2_for_speed(real m, real rho, real g_t, real H, real u) {
  return rho * g_t * H / std::pow(u, m);
}

/// Gamma: the bed's volume fraction gamma summed over a column of ice lattice
/// sites at heights (k + 1/2) s above a bed of lattice sites at depths
/// (c + 1/2) s below it, the two lattices aligned across the bed.
inline real bed_column_weight(const CubicSpline& kernel, real s) {
  const real support = kernel.support();
  const int reach = static_cast<int>(std::ceil(support / s)) + 1;
  real sum = 0;
  for (int k = 0; k <= reach; ++k)
    for (int c = 0; c <= reach; ++c)
      for (int a = -reach; a <= reach; ++a)
        for (int b = -reach; b <= reach; ++b) {
          const real dz = (k + real(0.5)) * s + (c + real(0.5)) * s;
          const real r = std::sqrt(real(a * a + b * b) * s * s + dz * dz);
          sum += s * s * s * kernel.W(r);
        }
  return sum;
}

/// The bed contact as a pair term: over i's boundary neighbours in the bed,
/// gamma_i = sum V_j W_ij and the sum V_j grad_i W_ij (V_j = m_j / rho_j).
struct BedContactTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Both;
  const Kind* kind;
  const std::uint64_t* id;
  const real* mass;
  const real* rho;
  FrictionParams law;
  /// Solids with ids in [obstacle_begin, obstacle_end) are the obstacle.
  std::uint64_t obstacle_begin = 0, obstacle_end = 0;

  struct Self {};
  struct Sum {
    real gamma, gx, gy, gz;
    real obstacle;  ///< the obstacle's volume fraction: contact with it
  };
  Self self(Index) const { return {}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self&, const Pair& q) const {
    if constexpr (G == Group::Forward) {
      return;  // fluid pairs: no bed here
    } else {
      const Index j = q.j;
      if (kind[j] != Kind::Boundary) return;
      if (!law.is_bed(id[j])) {
        if (id[j] >= obstacle_begin && id[j] < obstacle_end) s.obstacle += mass[j] / rho[j] * q.w;
        return;
      }
      const real V = mass[j] / rho[j];
      s.gamma += V * q.w;
      s.gx += V * q.f * q.dx;
      s.gy += V * q.f * q.dy;
      s.gz += V * q.f * q.dz;
    }
  }
};

/// Where the clusters are when the friction law is applied: each member's
/// compact cluster id in `id` (kNoCluster for fluid), each cluster's mass,
/// and per-cluster scratch the pass sums into.
struct FrictionBodies {
  const std::int32_t* id;
  const std::vector<real>* mass;
  std::vector<real>* area;         ///< scratch: each cluster's bed area (x beta^2 where it varies)
  std::vector<Vec3>* normal;       ///< scratch: its members' area-weighted bed normals
  std::vector<real>* member_area;  ///< scratch, per particle: a member's (x beta^2 where it varies)
  std::vector<Vec3>* member_normal;
};

/// Slides velocity v along the bed of normal n by the backward-Euler
/// update with coefficient dt c (sliding_speed_after).
inline void slide_on_bed(const FrictionParams& law, Vec3& v, const Vec3& n, real dtc) {
  const Vec3 vn = v.dot(n) * n;
  const Vec3 vt = v - vn;
  const real speed = vt.norm();
  if (!(speed > 0)) return;
  v = vn + vt * (sliding_speed_after(law, speed, dtc) / speed);
}

/// Applies the friction law to the provisional velocity of every fluid
/// particle near the bed (docs/model.md §1.14). `column_weight` is
/// bed_column_weight(kernel, law.spacing). Where `bodies` is given, the
/// members of a cluster (which share one velocity) are not slowed one by
/// one, which their cluster's mean would dilute by 1/(1 + dt c): each cluster
/// is slowed as one body, by the backward-Euler update with its members'
/// summed beta^2 A_i over its mass, along the area-weighted mean of their bed
/// normals. With `bodies_only` the fluid outside clusters is left alone: the
/// implicit viscous step has the law inside its system (implicit_viscosity.hpp).
inline void apply_basal_friction(Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                                 const CubicSpline& kernel, const FrictionParams& law,
                                 real column_weight, real dt, Exec exec,
                                 const FrictionBodies* bodies = nullptr, bool bodies_only = false) {
  const BedContactTerm term{p.kind.data(), p.id.data(), p.mass.data(), p.rho.data(), law};
  const real area_per_gamma = law.spacing * law.spacing / column_weight;
  const bool clustered = bodies && !bodies->mass->empty();
  if (clustered) {
    bodies->member_area->assign(static_cast<std::size_t>(p.size()), 0);
    bodies->member_normal->resize(static_cast<std::size_t>(p.size()));
  }
  boundary_pass(PairContext{nl, grid, p.x, &kernel}, p, exec, term,
                [&](Index i, const BedContactTerm::Sum& s) {
                  if (!(s.gamma > 0)) return;
                  const Vec3 g(s.gx, s.gy, s.gz);
                  const real gn = g.norm();
                  const Vec3 n = gn > 0 ? Vec3(-g / gn) : Vec3::Zero();  // bed into ice
                  const real area = area_per_gamma * s.gamma;
                  const real beta2 = law.beta2_at(p.x[i]);
                  if (clustered && bodies->id[i] != kNoCluster) {
                    // i's entries alone: no race
                    (*bodies->member_area)[i] = law.uniform() ? area : beta2 * area;
                    (*bodies->member_normal)[i] = n;
                    return;
                  }
                  if (bodies_only) return;  // the implicit viscous step slid it (below)
                  slide_on_bed(law, p.v[i], n, dt * beta2 * area / p.mass[i]);
                });
  if (!clustered) return;
  // The clusters' sums, in index order: the same bits on any thread count.
  const std::size_t count = bodies->mass->size();
  std::vector<real>& area = *bodies->area;
  std::vector<Vec3>& normal = *bodies->normal;
  area.assign(count, 0);
  normal.assign(count, Vec3::Zero());
  for (Index i = 0; i < p.size(); ++i) {
    const std::int32_t c = bodies->id[i];
    const real a = (*bodies->member_area)[i];
    if (c == kNoCluster || p.kind[i] != Kind::Fluid || !(a > 0)) continue;
    area[c] += a;
    normal[c] += a * (*bodies->member_normal)[i];
  }
  // Every member holds its cluster's velocity (the mean the solver gave
  // them), so each, slid by its cluster's coefficient, keeps holding it.
  for (Index i = 0; i < p.size(); ++i) {
    const std::int32_t c = bodies->id[i];
    if (c == kNoCluster || p.kind[i] != Kind::Fluid || !(area[c] > 0)) continue;
    const real gn = normal[c].norm();
    const Vec3 n = gn > 0 ? Vec3(normal[c] / gn) : Vec3::Zero();
    const real beta2 = law.uniform() ? law.beta2 : real(1);  // else inside area[c]
    slide_on_bed(law, p.v[i], n, dt * beta2 * area[c] / (*bodies->mass)[c]);
  }
}

/// friction.grip = column (docs/model.md §1.14): the law's drag on every ice
/// particle, each carrying its column's bed area by its mass, m_i / (rho0 H)
/// (a column of the ice's thickness H then carries its bed area exactly),
/// tangential to the flat bed of normal n. Every particle of a cluster has
/// its cluster's velocity and the same coefficient (beta^2 uniform), so the
/// cluster stays one velocity.
inline void apply_column_friction(Particles& p, const FrictionParams& law, real rho0, const Vec3& n,
                                  real dt, Exec exec) {
  const real dtc = dt * law.beta2 / (rho0 * law.column_thickness);
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) slide_on_bed(law, p.v[i], n, dtc);
  });
}

}  // namespace glacier
