// What the walls carry into the fluid's pair terms (docs/model.md §4.1): a
// boundary particle takes an average of the fluid around it. The Shepard
// average over fluid neighbours is one pair term here, used for the walls'
// velocity (no-slip) and for their lambda in the density correction.
#pragma once

#include <Eigen/Eigenvalues>
#include <array>
#include <limits>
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

/// The kernel-weighted linear least-squares fit of a field over the fluid
/// neighbours of a particle: minimise sum_j W_ij (f_j - a - g . (x_j - x_i))^2
/// over a and g, and take a, the fit's value at x_i. Only directions in which
/// the fluid's positions spread by more than sqrt(kMinSpread) h enter g: a
/// wall particle with one fluid layer in reach sees no spread across it, and
/// along that direction the fit is the Shepard average. With kCovariance the
/// pass also sums the positions' second moments, from which the
/// pseudo-inverse of their covariance is formed; without, it reuses one
/// formed before.
template <bool kCovariance>
struct FluidLinearFitTerm {
  static constexpr KernelTerms kTerms = KernelTerms::W;
  static constexpr real kMinSpread = 0.05;
  const Kind* kind;
  const real* field;

  struct Self {};
  /// Weighted sums over fluid j of 1, f, r, f r and (kCovariance) r r^T
  /// (r = x_j - x_i).
  struct Sum {
    real w, f;
    real rx, ry, rz, fx, fy, fz;
    real xx, xy, xz, yy, yz, zz;
  };
  /// The covariance's pseudo-inverse: xx, xy, xz, yy, yz, zz.
  using Inverse = std::array<real, 6>;
  Self self(Index) const { return {}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self&, const Pair& q) const {
    static_assert(G == Group::Whole, "a fit over a boundary particle's whole list");
    // As FluidAverageTerm: a boundary neighbour's value is selected away.
    const bool fluid = kind[q.j] == Kind::Fluid;
    const real w = fluid ? q.w : real(0);
    const real wf = fluid ? q.w * field[q.j] : real(0);
    const real x = -q.dx, y = -q.dy, z = -q.dz;
    s.w += w;
    s.f += wf;
    s.rx += w * x;
    s.ry += w * y;
    s.rz += w * z;
    s.fx += wf * x;
    s.fy += wf * y;
    s.fz += wf * z;
    if constexpr (kCovariance) {
      s.xx += w * x * x;
      s.xy += w * x * y;
      s.xz += w * x * z;
      s.yy += w * y * y;
      s.yz += w * y * z;
      s.zz += w * z * z;
    }
  }
  /// The pseudo-inverse of the positions' weighted covariance, with the
  /// directions of variance at most kMinSpread h^2 left out.
  static Inverse inverse(const Sum& s, real h) {
    static_assert(kCovariance, "the second moments are summed with kCovariance");
    Inverse out{};
    if (!(s.w > 0)) return out;
    const real inv = 1 / s.w;
    const Vec3 rm(s.rx * inv, s.ry * inv, s.rz * inv);
    Eigen::Matrix<real, 3, 3> cov;
    cov << s.xx, s.xy, s.xz, s.xy, s.yy, s.yz, s.xz, s.yz, s.zz;
    cov = cov * inv - rm * rm.transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<real, 3, 3>> es;
    es.computeDirect(cov);
    Eigen::Matrix<real, 3, 3> pinv = Eigen::Matrix<real, 3, 3>::Zero();
    for (int k = 0; k < 3; ++k) {
      const real ev = es.eigenvalues()(k);
      if (ev > kMinSpread * h * h) {
        const Vec3 e = es.eigenvectors().col(k);
        pinv += e * e.transpose() / ev;
      }
    }
    return {pinv(0, 0), pinv(0, 1), pinv(0, 2), pinv(1, 1), pinv(1, 2), pinv(2, 2)};
  }
  /// The fit's value at the particle (0 with no fluid neighbour).
  static real value(const Sum& s, const Inverse& a) {
    if (!(s.w > 0)) return 0;
    const real inv = 1 / s.w;
    const Vec3 rm(s.rx * inv, s.ry * inv, s.rz * inv);  // the fluid's weighted centre
    const real fm = s.f * inv;
    const Vec3 c = Vec3(s.fx, s.fy, s.fz) * inv - rm * fm;  // covariance of r and f
    const Vec3 g(a[0] * c.x() + a[1] * c.y() + a[2] * c.z(),
                 a[1] * c.x() + a[3] * c.y() + a[4] * c.z(),
                 a[2] * c.x() + a[4] * c.y() + a[5] * c.z());
    return fm - g.dot(rm);
  }
};

/// Over the boundary particles with a fluid neighbour: f(i, value) with the
/// linear fit of `field` over i's fluid neighbours, at x_i. With `refit` the
/// covariances' pseudo-inverses are formed and stored in `inverses` (one per
/// particle); without, the stored ones are used with the sums at the present
/// positions.
template <class F>
inline void fluid_fit_at_walls(const Particles& p, const NeighborList& nl,
                               const NeighborGrid& grid, const CubicSpline& kernel,
                               const std::vector<real>& field, bool refit,
                               std::vector<std::array<real, 6>>& inverses, Exec exec, F&& f) {
  const PairContext c{nl, grid, p.x, &kernel};
  const ParticleSet wet = ParticleSet::wet_boundary(p, nl);
  if (refit) {
    // Zeroed first: a particle that turns wet within the correction (the list
    // rebuilt) has no inverse and takes the Shepard average.
    inverses.assign(static_cast<std::size_t>(p.size()), {});
    using Term = FluidLinearFitTerm<true>;
    const Term term{p.kind.data(), field.data()};
    const real h = kernel.h;
    whole_list_pass(
        c, p, exec, wet, term, [](Index) { return Term::Sum{}; },
        [&](Index i, const Term::Sum& s) {
          auto& a = inverses[static_cast<std::size_t>(i)];
          a = Term::inverse(s, h);
          f(i, Term::value(s, a));
        });
    return;
  }
  using Term = FluidLinearFitTerm<false>;
  const Term term{p.kind.data(), field.data()};
  whole_list_pass(
      c, p, exec, wet, term, [](Index) { return Term::Sum{}; },
      [&](Index i, const Term::Sum& s) {
        f(i, Term::value(s, inverses[static_cast<std::size_t>(i)]));
      });
}

/// A plane wall's fluid-solid interface: the fluid lies on the side `normal`
/// (a unit vector) points to. A scene with plane walls lists them
/// (SolverParams::wall_planes) for WallVelocity::Extrapolated.
struct WallPlane {
  Vec3 point;   ///< a point on the interface
  Vec3 normal;  ///< unit, into the fluid
};

/// The nearest interface a boundary particle at x lies behind: its normal n and
/// the particle's depth d > 0 behind it; false where it lies behind none.
inline bool nearest_interface(const std::vector<WallPlane>& planes, const Vec3& x, Vec3& n,
                              real& d) {
  d = std::numeric_limits<real>::infinity();
  for (const WallPlane& w : planes) {
    const real depth = -w.normal.dot(x - w.point);
    if (depth > 0 && depth < d) {
      d = depth;
      n = w.normal;
    }
  }
  return d < std::numeric_limits<real>::infinity();
}

/// The fluid's velocity relative to a wall particle's, fitted as linear in
/// the distance zeta from the wall's interface and vanishing on it: the slope
/// a = sum_j W_ij zeta_j (u_j - v_i) / sum_j W_ij zeta_j^2 over fluid j, with
/// zeta_j = n . (x_j - x_i) - d (n, d: the particle's interface and depth).
/// The pass also sums the Shepard average, which a particle behind no listed
/// interface (d = 0) takes instead.
struct InterfaceSlopeTerm {
  static constexpr KernelTerms kTerms = KernelTerms::W;
  const Kind* kind;
  const Vec3* v;
  const std::vector<WallPlane>* planes;
  const std::vector<Vec3>* x;

  struct Self {
    Vec3 n, v;
    real d;  ///< 0: behind no listed interface
  };
  struct Sum {
    real w, ux, uy, uz;      ///< Shepard sums
    real zz, zux, zuy, zuz;  ///< sum W zeta^2 and sum W zeta (u - v_i)
  };
  Self self(Index i) const {
    Self me{Vec3::Zero(), v[i], 0};
    if (!nearest_interface(*planes, (*x)[static_cast<std::size_t>(i)], me.n, me.d)) me.d = 0;
    return me;
  }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "a fit over a boundary particle's whole list");
    // As FluidAverageTerm: a boundary neighbour's value is selected away.
    const bool fluid = kind[q.j] == Kind::Fluid;
    const Vec3 uj = fluid ? v[q.j] : me.v;
    const real w = fluid ? q.w : real(0);
    s.w += w;
    s.ux += w * uj.x();
    s.uy += w * uj.y();
    s.uz += w * uj.z();
    const real zeta = -(me.n.x() * q.dx + me.n.y() * q.dy + me.n.z() * q.dz) - me.d;
    const real wz = w * zeta;
    s.zz += wz * zeta;
    s.zux += wz * (uj.x() - me.v.x());
    s.zuy += wz * (uj.y() - me.v.y());
    s.zuz += wz * (uj.z() - me.v.z());
  }
};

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
  /// Each boundary particle behind a plane wall (WallPlane) takes v_wall - a d:
  /// the fluid's velocity extended through the wall, with a its slope fitted as
  /// linear in the distance from the interface and vanishing on it
  /// (InterfaceSlopeTerm) and d the particle's depth behind the interface. The
  /// no-slip plane is then the interface for every wall layer in reach, not
  /// only where the fluid's Shepard centre mirrors the particle (docs/model.md
  /// §1.5). A boundary particle behind no listed plane is mirrored as above.
  Extrapolated,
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
                                const FrictionParams& friction = {},
                                const std::vector<WallPlane>& planes = {}) {
  u.resize(p.v.size());
  parallel_for(exec, p.size(), [&](Index i) { u[i] = p.v[i]; });
  const bool sliding_bed = friction.on();
  if (mode == WallVelocity::Own && !sliding_bed) return;
  if (mode == WallVelocity::Extrapolated) {
    const InterfaceSlopeTerm term{p.kind.data(), p.v.data(), &planes, &p.x};
    whole_list_pass(
        PairContext{nl, grid, p.x, &kernel}, p, exec, ParticleSet::wet_boundary(p, nl), term,
        [](Index) { return InterfaceSlopeTerm::Sum{}; },
        [&](Index i, const InterfaceSlopeTerm::Sum& s) {
          if (!(s.w > 0)) return;
          const Vec3 mean = Vec3(s.ux, s.uy, s.uz) / s.w;
          Vec3 n;
          real d;
          if (sliding_bed && friction.is_bed(p.id[i]))
            u[i] = mean;
          else if (nearest_interface(planes, p.x[i], n, d) && s.zz > 0)
            u[i] = p.v[i] - (d / s.zz) * Vec3(s.zux, s.zuy, s.zuz);
          else
            u[i] = 2 * p.v[i] - mean;
        });
    return;
  }
  fluid_average_at_walls(p, nl, grid, kernel, p.v, exec, [&](Index i, const Vec3& s, real wsum) {
    if (!(wsum > 0)) return;
    if (sliding_bed && friction.is_bed(p.id[i]))
      u[i] = s / wsum;
    else if (mode == WallVelocity::Mirrored)
      u[i] = 2 * p.v[i] - s / wsum;
  });
}

}  // namespace glacier
