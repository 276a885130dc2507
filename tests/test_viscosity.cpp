// Morris SPH Laplacian: exactness for linear fields, accuracy for a quadratic
// field, momentum conservation, no-slip wall velocities.
#include <catch2/catch.hpp>
#include <random>

#include "glacier/physics/density.hpp"
#include "glacier/physics/explicit_viscosity.hpp"
#include "glacier/scene/lattice.hpp"

using namespace glacier;

namespace {
struct LatticeFixture {
  Particles p;
  NeighborGrid grid;
  NeighborList nl;
  CubicSpline kernel;
  Index centre = -1;

  LatticeFixture(real s, real h_over_s, int n = 11)
      : grid([&] {
          GridSpec g;
          g.radius = 2 * h_over_s * s;
          return g;
        }()),
        kernel(h_over_s * s) {
    std::uint64_t id = 0;
    add_lattice(p, Kind::Fluid, Vec3::Zero(), n, n, n, s, 1, id);
    centre = (n / 2) * (n * n + n + 1);
    grid.build(p.x, Exec::Serial);
    grid.build_list(p.x, nl, Exec::Serial);
    compute_fluid_density(p, nl, grid, kernel, Exec::Serial);
  }
};
}  // namespace

TEST_CASE("Laplacian of a linear field vanishes in a lattice interior", "[viscosity]") {
  LatticeFixture f(0.1, 1.0);
  std::vector<Vec3> u(f.p.x.size());
  for (std::size_t i = 0; i < u.size(); ++i) {
    const Vec3& x = f.p.x[i];
    u[i] = Vec3(1 + 2 * x.x() - x.z(), 3 * x.y(), -x.x() + 0.5 * x.y() + 4 * x.z());
  }
  const Vec3 lap = laplacian_morris(f.p, u, f.nl, f.grid, f.kernel, f.centre);
  CHECK(lap.norm() < 1e-9);
}

TEST_CASE("Laplacian of u = (z^2, 0, 0) is close to (2, 0, 0)", "[viscosity]") {
  // The Morris form is exact in the continuum limit; on a lattice its sum
  // replaces the second-moment integral by discrete shell sums, a fixed
  // relative error for a given h/s: +1.3% at h = s, -2.7% at h = 1.2 s. The
  // bound is 3% on both; the measured values are pinned to catch a change.
  const std::pair<real, real> cases[] = {{1.0, 2.02555}, {1.2, 1.94519}};
  for (const auto& [hs, measured] : cases) {
    LatticeFixture f(0.1, hs);
    std::vector<Vec3> u(f.p.x.size());
    for (std::size_t i = 0; i < u.size(); ++i) u[i] = Vec3(f.p.x[i].z() * f.p.x[i].z(), 0, 0);
    const Vec3 lap = laplacian_morris(f.p, u, f.nl, f.grid, f.kernel, f.centre);
    INFO("h/s = " << hs << ", lap = " << lap.transpose());
    CHECK(lap.x() == Approx(2.0).epsilon(0.03));
    CHECK(lap.x() == Approx(measured).epsilon(1e-4));
    CHECK(std::abs(lap.y()) < 1e-9);
    CHECK(std::abs(lap.z()) < 1e-9);
  }
}

TEST_CASE("the Morris regularization weakens the Laplacian by 1 % and 1e-6 removes it",
          "[viscosity]") {
  // At h = 2 s the cubic lattice's second-moment sum is the continuum's:
  // sum_j V_j (-F_ij) z_ij^2 = 0.99995 without the regularization, 0.99047
  // with eta^2 = 0.01 h^2 (the shell sums evaluated independently of this
  // code; the lattice wide enough that every neighbour's density is the
  // interior's). The Laplacian of z^2 is twice the moment over the lattice's
  // kernel sum, 1.00008 (V_j = m_j / rho_j).
  LatticeFixture f(0.1, 2.0, 17);
  std::vector<Vec3> u(f.p.x.size());
  for (std::size_t i = 0; i < u.size(); ++i) u[i] = Vec3(f.p.x[i].z() * f.p.x[i].z(), 0, 0);
  const Vec3 shipped = laplacian_morris(f.p, u, f.nl, f.grid, f.kernel, f.centre);
  const Vec3 bare = laplacian_morris(f.p, u, f.nl, f.grid, f.kernel, f.centre, 1e-6);
  CHECK(shipped.x() == Approx(2 * 0.99047 / 1.00008).epsilon(2e-5));
  CHECK(bare.x() == Approx(2 * 0.99995 / 1.00008).epsilon(2e-5));
}

TEST_CASE("viscous pair terms conserve momentum", "[viscosity]") {
  LatticeFixture f(0.1, 1.0, 7);
  std::mt19937 rng(7);
  std::uniform_real_distribution<real> U(-1, 1);
  // One draw per statement: argument order is unspecified.
  auto draw = [&] {
    const real z = U(rng), y = U(rng), x = U(rng);
    return Vec3(x, y, z);
  };
  for (auto& x : f.p.x) x += 0.02 * draw();
  for (auto& v : f.p.v) v = draw();
  f.grid.build(f.p.x, Exec::Serial);
  f.grid.build_list(f.p.x, f.nl, Exec::Serial);
  compute_fluid_density(f.p, f.nl, f.grid, f.kernel, Exec::Serial);
  std::vector<Vec3> acc(f.p.x.size(), Vec3::Zero());
  add_viscous_acceleration(f.p, f.p.v, f.nl, f.grid, f.kernel, 0.3, acc, Exec::Parallel);
  Vec3 total = Vec3::Zero();
  real scale = 0;
  for (Index i = 0; i < f.p.size(); ++i) {
    total += f.p.mass[i] * acc[i];
    scale += f.p.mass[i] * acc[i].norm();
  }
  REQUIRE(scale > 0);
  CHECK(total.norm() < 1e-12 * scale);
}

TEST_CASE("mirrored wall velocity vanishes on the interface", "[viscosity]") {
  // Fluid in z > 0 moving with u = (z, 0, 0): a boundary particle at depth d
  // below the interface sees about -(fluid average), so the velocity field
  // extrapolates through zero at z = 0; the 'own' mode keeps zero.
  const real s = 0.1;
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0, 0, 0.5 * s), 9, 9, 6, s, 1, id);
  add_lattice(p, Kind::Boundary, Vec3(0, 0, -2.5 * s), 9, 9, 3, s, 1, id);
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) p.v[i] = Vec3(p.x[i].z(), 0, 0);
  GridSpec g;
  g.radius = 2 * s;
  NeighborGrid grid(g);
  grid.build(p.x, Exec::Serial);
  NeighborList nl;
  grid.build_list(p.x, nl, Exec::Serial);
  const CubicSpline k(s);
  std::vector<Vec3> u;
  wall_velocity_field(p, nl, grid, k, WallVelocity::Mirrored, u, Exec::Serial);
  // First boundary layer under the middle of the block, at z = -s/2.
  Index b = -1;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Boundary && (p.x[i] - Vec3(4 * s, 4 * s, -0.5 * s)).norm() < 1e-9) b = i;
  REQUIRE(b >= 0);
  // Shepard average of the fluid it sees: at h = s only the first fluid layer,
  // at z = s/2, is in reach (the second, 2s away, has W = 0), so the mirror
  // is exactly -s/2 (measured to the rounding; it was bounded by 25 % before).
  CHECK(u[b].x() < 0);
  CHECK(u[b].x() == Approx(-0.5 * s).epsilon(1e-12));
  // A list built with kinds names the boundary particles with fluid
  // neighbours, and only those are averaged; the field is the same (to the
  // rounding of the sums' order: such a boundary list ascends), and the
  // lowest layer, 3 spacings from the fluid, keeps its own velocity.
  NeighborList with_kinds;
  grid.build_list(p.x, with_kinds, Exec::Serial, &p.kind);
  REQUIRE(with_kinds.has_wet);
  REQUIRE(with_kinds.wet.size() < static_cast<std::size_t>(p.count(Kind::Boundary)));
  std::vector<Vec3> u_wet(p.v.size(), Vec3::Constant(7));
  wall_velocity_field(p, with_kinds, grid, k, WallVelocity::Mirrored, u_wet, Exec::Parallel);
  for (Index i = 0; i < p.size(); ++i) {
    INFO("particle " << i);
    CHECK((u_wet[i] - u[i]).norm() <= 1e-14);
  }
  wall_velocity_field(p, nl, grid, k, WallVelocity::Own, u, Exec::Serial);
  CHECK(u[b].norm() == 0);
}

TEST_CASE("extrapolated wall velocity extends a linear profile through the wall", "[viscosity]") {
  // At h = 2 s every wall layer in reach sees several fluid layers, and the
  // Shepard mirror 2 v_w - (fluid average) is the profile's extension only
  // where the fluid's weighted centre is the particle's mirror image. The
  // extrapolated mode fits the fluid's velocity as linear in the distance
  // from the interface and vanishing on it, so for u - v_w = 2 zeta it gives
  // each wall particle v_w + 2 z exactly, at every depth; a wall particle
  // behind no listed plane is mirrored as before.
  const real s = 0.1, hs = 2;
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0, 0, 0.5 * s), 12, 12, 8, s, 1, id);
  add_lattice(p, Kind::Boundary, Vec3(0, 0, -3.5 * s), 12, 12, 4, s, 1, id);
  const Vec3 vw(0.3, -0.1, 0);
  for (Index i = 0; i < p.size(); ++i)
    p.v[i] = p.kind[i] == Kind::Fluid ? Vec3(vw + Vec3(2 * p.x[i].z(), 0.5 * p.x[i].z(), 0)) : vw;
  GridSpec g;
  g.radius = 2 * hs * s;
  NeighborGrid grid(g);
  grid.build(p.x, Exec::Serial);
  NeighborList nl;
  grid.build_list(p.x, nl, Exec::Serial);
  const CubicSpline k(hs * s);
  const std::vector<WallPlane> bed{{Vec3::Zero(), Vec3(0, 0, 1)}};
  std::vector<Vec3> ext, mir, none;
  wall_velocity_field(p, nl, grid, k, WallVelocity::Extrapolated, ext, Exec::Parallel, {}, bed);
  wall_velocity_field(p, nl, grid, k, WallVelocity::Mirrored, mir, Exec::Serial);
  wall_velocity_field(p, nl, grid, k, WallVelocity::Extrapolated, none, Exec::Serial);
  int checked = 0;
  for (Index i = 0; i < p.size(); ++i) {
    const Vec3& x = p.x[i];
    // Under the middle of the block, each of the four wall layers (three wet).
    const bool middle = (Vec3(x.x(), x.y(), 0) - Vec3(6 * s, 6 * s, 0)).norm() < 1e-9;
    if (p.kind[i] != Kind::Boundary || !middle) continue;
    INFO("wall particle at z = " << x.z());
    if (x.z() < -3 * s) {
      // The lowest layer, 4 spacings below the first fluid layer: no fluid in
      // reach, so its own velocity.
      CHECK((ext[i] - vw).norm() == 0);
      continue;
    }
    const Vec3 exact = vw + Vec3(2 * x.z(), 0.5 * x.z(), 0);
    CHECK((ext[i] - exact).norm() < 1e-12);
    CHECK((none[i] - mir[i]).norm() == 0);
    // The Shepard mirror misses the deeper layers' extension by far.
    if (x.z() < -s) CHECK((mir[i] - exact).norm() > 0.1 * std::abs(2 * x.z()));
    ++checked;
  }
  CHECK(checked == 3);
  // A plane that lies below the walls puts no wall particle behind it.
  const std::vector<WallPlane> deep{{Vec3(0, 0, -1), Vec3(0, 0, 1)}};
  wall_velocity_field(p, nl, grid, k, WallVelocity::Extrapolated, none, Exec::Serial, {}, deep);
  for (Index i = 0; i < p.size(); ++i) CHECK((none[i] - mir[i]).norm() == 0);
}

TEST_CASE("explicit viscous time-step limit", "[viscosity]") {
  CHECK(explicit_viscous_dt_limit(0.1, 2.0) == Approx(0.125 * 0.01 / 2.0));
  CHECK(std::isinf(explicit_viscous_dt_limit(0.1, 0)));
}

// The explicit step over a split list (each fluid pair evaluated once and
// added to both particles) against the same step over the full list, where
// each particle sums its own pairs through laplacian_morris: a perturbed
// lattice of fluid on a floor of boundary particles, random velocities, the
// walls' mirrored velocities.
TEST_CASE("the viscous step over a split list matches the full list's", "[viscosity]") {
  const real s = 0.1;
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0, 0, 0.5 * s), 8, 7, 6, s, 1, id);
  add_lattice(p, Kind::Boundary, Vec3(0, 0, -2.5 * s), 8, 7, 3, s, 1, id);
  std::mt19937 rng(11);
  std::uniform_real_distribution<real> U(-1, 1);
  auto draw = [&] {
    const real z = U(rng), y = U(rng), x = U(rng);
    return Vec3(x, y, z);
  };
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) {
      p.x[i] += 0.15 * s * draw();
      p.v[i] = draw();
      p.mass[i] = 1 + 0.2 * U(rng);  // unequal masses: the pair term is not symmetric in them
    }
  GridSpec gs;
  gs.radius = 2.2 * s;
  NeighborGrid grid(gs);
  grid.build(p.x, Exec::Serial);
  const CubicSpline kernel(s);
  NeighborList full, split, half;
  grid.build_list(p.x, full, Exec::Serial, &p.kind, false);
  grid.build_list(p.x, split, Exec::Serial, &p.kind, true);
  REQUIRE(split.split.on);
  // A half list (ListSplit::half) holds the split's groups alone.
  NeighborGrid by_kind(gs);
  by_kind.build(p.x, Exec::Serial, &p.kind);
  by_kind.build_list(p.x, half, Exec::Serial, &p.kind, true, true);
  REQUIRE(half.split.half);
  compute_fluid_density(p, full, grid, kernel, Exec::Serial);
  std::vector<Vec3> u;
  wall_velocity_field(p, full, grid, kernel, WallVelocity::Mirrored, u, Exec::Serial);
  const Vec3 g(0, 0, -9.81);
  const real nu = 0.05, dt = 1e-3;
  Particles a = p, b = p;
  std::vector<Vec3> scratch;
  apply_viscous_step(a, u, full, grid, kernel, nu, g, dt, scratch, Exec::Parallel);
  CHECK(scratch.empty());  // no split: the scratch is not touched
  apply_viscous_step(b, u, split, grid, kernel, nu, g, dt, scratch, Exec::Parallel);
  Particles c = p;
  apply_viscous_step(c, u, half, by_kind, kernel, nu, g, dt, scratch, Exec::Parallel);
  real largest = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) largest = std::max(largest, (a.v[i] - p.v[i] - dt * g).norm());
  REQUIRE(largest > 1e-3);  // the viscous part of the update is far from rounding
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) {
      CHECK(b.v[i] == p.v[i]);
      CHECK(c.v[i] == p.v[i]);
      continue;
    }
    // The same terms in another order: a rounding of a few ulps of the sums.
    CHECK((b.v[i] - a.v[i]).norm() <= 1e-12 * largest);
    CHECK((c.v[i] - a.v[i]).norm() <= 1e-12 * largest);
  }
}
