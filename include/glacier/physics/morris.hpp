// The SPH Laplacian of Morris, Fox & Zhu (1997, J. Comput. Phys. 136, eq. 8),
// which replaces the paper's eq. 3 (not dimensionally a Laplacian;
// docs/model.md §1.5):
//   (lap u)_i = sum_j m_j (rho_i + rho_j)/(rho_i rho_j)
//               * (r_ij . grad_i W_ij) / (|r_ij|^2 + 0.01 h^2) * (u_i - u_j).
// Its pair weight is written here once; the explicit step (explicit_viscosity
// .hpp) and the implicit one (implicit_viscosity.hpp) both take it.
#pragma once

#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

/// eta^2 / h^2 in the Morris denominator |r_ij|^2 + eta^2 (Morris, Fox & Zhu's
/// 0.01). It avoids 0/0 at r = 0 (the cubic spline's (dW/dr)/r is finite
/// there, so any eta > 0 bounds the weight), and it weakens the Laplacian by
/// about 1 % at any h / spacing (docs/model.md §1.5): a smaller value
/// (viscosity.regularization) removes that bias.
inline constexpr real kMorrisRegularization = 0.01;

/// The Morris pair weight m (rho_i + rho_j)/(rho_i rho_j) (r_ij . grad_i W_ij)
/// / (|r_ij|^2 + eta^2), with r_ij . grad_i W_ij = f r^2. With m = m_j it
/// is j's weight in i's sum; with m = 1 it is the factor c_ij symmetric in i
/// and j (1 times a number is that number exactly, so m_j c_ij rounds as the
/// weight with m = m_j does not: a split pass takes m_j c_ij and m_i c_ij).
struct MorrisWeight {
  real eta2;  ///< eta^2 = regularization h^2
  explicit MorrisWeight(const CubicSpline& kernel, real regularization = kMorrisRegularization)
      : eta2(regularization * kernel.h * kernel.h) {}
  real operator()(real m, real rho_i, real rho_j, real f, real r2) const {
    return m * (rho_i + rho_j) / (rho_i * rho_j) * (f * r2) / (r2 + eta2);
  }
};

/// The Laplacian of a vector field u as a pair term: j's weight times
/// (u_i - u_j) to i and, for a forward pair, -m_i c_ij (u_i - u_j) to j
/// (written to `sums`): antisymmetric but for the mass, so momentum is
/// conserved among fluid pairs.
struct MorrisLaplacianTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Grad;
  MorrisWeight weight;
  const real* mass;
  const real* rho;
  const Vec3* u;
  Vec3* sums;  ///< what a forward pair's term to j is added to

  struct Self {
    real rho, m;
    Vec3 u;
  };
  struct Sum {
    real x, y, z;
  };
  Self self(Index i) const { return {rho[i], mass[i], u[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    const Index j = q.j;
    const real dux = me.u.x() - u[j].x(), duy = me.u.y() - u[j].y(), duz = me.u.z() - u[j].z();
    if constexpr (G == Group::Forward) {
      const real c = weight(1, me.rho, rho[j], q.f, q.r2);
      const real w = mass[j] * c, t = me.m * c;
      s.x += w * dux;
      s.y += w * duy;
      s.z += w * duz;
      Vec3& sj = sums[j];
      sj.x() -= t * dux;
      sj.y() -= t * duy;
      sj.z() -= t * duz;
    } else {
      const real w = weight(mass[j], me.rho, rho[j], q.f, q.r2);
      s.x += w * dux;
      s.y += w * duy;
      s.z += w * duz;
    }
  }
};

/// Morris SPH Laplacian of a vector field `u` at particle i from its whole
/// list (units of u / length^2).
inline Vec3 laplacian_morris(const Particles& p, const std::vector<Vec3>& u, const NeighborList& nl,
                             const NeighborGrid& grid, const CubicSpline& kernel, Index i,
                             real regularization = kMorrisRegularization) {
  const MorrisLaplacianTerm term{MorrisWeight(kernel, regularization), p.mass.data(),
                                 p.rho.data(), u.data(), nullptr};
  const MorrisLaplacianTerm::Sum s =
      sum_whole_list(PairContext{nl, grid, p.x, &kernel}, term, i, {});
  return Vec3(s.x, s.y, s.z);
}

}  // namespace glacier
