// Explicit viscosity: the SPH Laplacian of Morris, Fox & Zhu (1997, J. Comput.
// Phys. 136, eq. 8), which replaces the paper's eq. 3 (not dimensionally a
// Laplacian; see REFERENCE §1):
//   (nu lap v)_i = nu sum_j m_j (rho_i + rho_j)/(rho_i rho_j)
//                  * (r_ij . grad_i W_ij) / (|r_ij|^2 + 0.01 h^2) * (v_i - v_j).
// Boundary neighbours take part with a velocity that enforces no-slip (see
// WallVelocity).
// The pair terms are antisymmetric, so momentum is conserved among fluid pairs.
#pragma once

#include <limits>
#include <vector>

#include "glacier/kernel.hpp"
#include "glacier/neighbor_grid.hpp"
#include "glacier/pair_loop.hpp"
#include "glacier/parallel.hpp"
#include "glacier/particles.hpp"

namespace glacier {

/// Morris SPH Laplacian of a vector field `u` at particle i (units of u / length^2).
inline Vec3 laplacian_morris(const Particles& p, const std::vector<Vec3>& u, const NeighborList& nl,
                             const NeighborGrid& grid, const CubicSpline& kernel, Index i) {
  const real eta2 = real(0.01) * kernel.h * kernel.h;
  const real rho_i = p.rho[i];
  const Vec3 ui = u[i];
  real lx = 0, ly = 0, lz = 0;
  for_each_kernel_pair<KernelTerms::Grad>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
    real sx = lx, sy = ly, sz = lz;  // copied into the batch loop and back (pair_loop.hpp)
    for (int k = 0; k < b.n; ++k) {
      const Index j = b.j[k];
      // r_ij . grad W_ij = (dW/dr / r) r^2.
      const real rdotgrad = b.f[k] * b.r2[k];
      const real rho_j = p.rho[j];
      const real w = p.mass[j] * (rho_i + rho_j) / (rho_i * rho_j) * rdotgrad / (b.r2[k] + eta2);
      sx += w * (ui.x() - u[j].x());
      sy += w * (ui.y() - u[j].y());
      sz += w * (ui.z() - u[j].z());
    }
    lx = sx, ly = sy, lz = sz;
  });
  return Vec3(lx, ly, lz);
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
/// takes its own velocity in either mode.
inline void wall_velocity_field(const Particles& p, const NeighborList& nl,
                                const NeighborGrid& grid, const CubicSpline& kernel,
                                WallVelocity mode, std::vector<Vec3>& u, Exec exec) {
  u.resize(p.v.size());
  auto mirrored = [&](Index i) {
    real sx = 0, sy = 0, sz = 0, wsum = 0;
    for_each_kernel_pair<KernelTerms::W>(nl, grid, kernel, p.x, i, [&](const KernelBatch& b) {
      real ax = sx, ay = sy, az = sz, ws = wsum;  // copied in and back (pair_loop.hpp)
      for (int k = 0; k < b.n; ++k) {
        const Index j = b.j[k];
        const real wk = p.kind[j] == Kind::Fluid ? b.w[k] : real(0);
        ax += wk * p.v[j].x();
        ay += wk * p.v[j].y();
        az += wk * p.v[j].z();
        ws += wk;
      }
      sx = ax, sy = ay, sz = az, wsum = ws;
    });
    u[i] = wsum > 0 ? Vec3(2 * p.v[i] - Vec3(sx, sy, sz) / wsum) : p.v[i];
  };
  if (mode == WallVelocity::Mirrored && nl.has_wet) {
    // Every particle its own velocity, then the boundary particles with a
    // fluid neighbour (NeighborList::wet) the mirrored one: the rest have no
    // fluid to average.
    parallel_for(exec, p.size(), [&](Index i) { u[i] = p.v[i]; });
    parallel_for(exec, static_cast<Index>(nl.wet.size()), [&](Index t) { mirrored(nl.wet[t]); });
    return;
  }
  parallel_for(exec, p.size(), [&](Index i) {
    if (p.kind[i] == Kind::Fluid || mode == WallVelocity::Own)
      u[i] = p.v[i];
    else
      mirrored(i);
  });
}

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
/// particle it is forward of, and its term added to both: the Morris pair term
/// is antisymmetric but for the mass, m_j c (u_i - u_j) to i and
/// -m_i c (u_i - u_j) to j with c symmetric. `sums` is scratch there (resized;
/// any dead buffer of Vec3 serves); without a split it is not touched.
inline void apply_viscous_step(Particles& p, const std::vector<Vec3>& u, const NeighborList& nl,
                               const NeighborGrid& grid, const CubicSpline& kernel, real nu,
                               const Vec3& g, real dt, std::vector<Vec3>& sums, Exec exec) {
  if (!nl.split.on) {
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] != Kind::Fluid) return;
      const Vec3 acc = g + nu * laplacian_morris(p, u, nl, grid, kernel, i);
      p.v[i] += dt * acc;
    });
    return;
  }
  const real eta2 = real(0.01) * kernel.h * kernel.h;
  sums.resize(static_cast<std::size_t>(p.size()));
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] == Kind::Fluid) sums[i] = Vec3::Zero();
  });
  const ListSplit& sp = nl.split;
  for_each_split_particle(nl, exec, [&](Index i) {
    const real rho_i = p.rho[i], mi = p.mass[i];
    const Vec3 ui = u[i];
    real lx = 0, ly = 0, lz = 0;
    const Index nf = sp.forward[i];
    for_each_kernel_pair<KernelTerms::Grad>(
        nl, grid, kernel, p.x, i, 0, nf, [&](const KernelBatch& b) {
          real sx = lx, sy = ly, sz = lz;  // copied into the batch loop and back (pair_loop.hpp)
          for (int k = 0; k < b.n; ++k) {
            const Index j = b.j[k];
            const real rho_j = p.rho[j];
            const real c =
                (rho_i + rho_j) / (rho_i * rho_j) * (b.f[k] * b.r2[k]) / (b.r2[k] + eta2);
            const real dux = ui.x() - u[j].x(), duy = ui.y() - u[j].y(), duz = ui.z() - u[j].z();
            const real w = p.mass[j] * c, t = mi * c;
            sx += w * dux;
            sy += w * duy;
            sz += w * duz;
            Vec3& sj = sums[j];
            sj.x() -= t * dux;
            sj.y() -= t * duy;
            sj.z() -= t * duz;
          }
          lx = sx, ly = sy, lz = sz;
        });
    // The walls, with the velocity wall_velocity_field gave them: to i alone.
    for_each_kernel_pair<KernelTerms::Grad>(
        nl, grid, kernel, p.x, i, nf, nf + sp.walls[i], [&](const KernelBatch& b) {
          real sx = lx, sy = ly, sz = lz;
          for (int k = 0; k < b.n; ++k) {
            const Index j = b.j[k];
            const real rho_j = p.rho[j];
            const real w = p.mass[j] * (rho_i + rho_j) / (rho_i * rho_j) * (b.f[k] * b.r2[k]) /
                           (b.r2[k] + eta2);
            sx += w * (ui.x() - u[j].x());
            sy += w * (ui.y() - u[j].y());
            sz += w * (ui.z() - u[j].z());
          }
          lx = sx, ly = sy, lz = sz;
        });
    sums[i] += Vec3(lx, ly, lz);
  });
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    const Vec3 acc = g + nu * sums[i];
    p.v[i] += dt * acc;
  });
}

/// Largest stable explicit time step for kinematic viscosity nu (REFERENCE §3).
inline real explicit_viscous_dt_limit(real h, real nu) {
  return nu > 0 ? real(0.125) * h * h / nu : std::numeric_limits<real>::infinity();
}

}  // namespace glacier
