// Implicit viscosity: the solve against the explicit operator, its invariants,
// the warm start, and the inclined film far above the explicit viscous limit.
#include <catch2/catch.hpp>
#include <cstdlib>
#include <filesystem>
#include <random>

#include "glacier/app/config.hpp"
#include "glacier/app/run.hpp"
#include "glacier/physics/density.hpp"
#include "glacier/physics/implicit_viscosity.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/scene_params.hpp"
#include "glacier/scene/scenes.hpp"
#include "support/run_app.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
// A 8 x 8 x 6 fluid block on a 3-layer floor, random velocities.
struct Block {
  Particles p;
  NeighborGrid grid;
  NeighborList nl;
  CubicSpline kernel;
  real s = 0.1;

  explicit Block(bool floor = true)
      : grid([] {
          GridSpec g;
          g.radius = 2 * 0.1;
          return g;
        }()),
        kernel(0.1) {
    std::uint64_t id = 0;
    add_lattice(p, Kind::Fluid, Vec3(0.05, 0.05, 0.05), 8, 8, 6, s, 1, id);
    if (floor) add_lattice(p, Kind::Boundary, Vec3(0.05, 0.05, -0.25), 8, 8, 3, s, 1, id);
    std::mt19937 rng(7);
    std::uniform_real_distribution<real> u(-1, 1);
    for (Index i = 0; i < p.size(); ++i) {
      // One draw per statement: argument order is unspecified.
      const real dx = u(rng), dy = u(rng), dz = u(rng);
      p.x[i] += 0.01 * Vec3(dx, dy, dz);  // off the lattice, unequal weights
      if (p.kind[i] == Kind::Fluid) {
        const real vx = u(rng), vy = u(rng), vz = u(rng);
        p.v[i] = Vec3(vx, vy, vz);
      }
    }
    grid.build(p.x, Exec::Serial);
    grid.build_list(p.x, nl, Exec::Serial);
    compute_fluid_density(p, nl, grid, kernel, Exec::Serial);
  }

  // nu lap(v) of the explicit step, boundary particles at their own velocity.
  std::vector<Vec3> explicit_laplacian(const std::vector<Vec3>& v, real nu) const {
    std::vector<Vec3> acc(v.size(), Vec3::Zero());
    add_viscous_acceleration(p, v, nl, grid, kernel, nu, acc, Exec::Serial);
    return acc;
  }
};

const std::string kFilm = std::string(GLACIER_SOURCE_DIR) + "/configs/film.ini";
}  // namespace

TEST_CASE("at a small dt the implicit increment is the explicit one", "[viscosity][implicit]") {
  // (I - a L) x = v*  =>  x - v* = a L v* + O(a^2 |L|^2 v*): with a = dt nu
  // = 1e-5 h^2, a |L| ~ 1e-5 x 40, so the two increments agree to ~1e-3.
  Block b;
  const real nu = 1, dt = 1e-5 * b.s * b.s;
  const std::vector<Vec3> vstar = b.p.v;
  const std::vector<Vec3> lap = b.explicit_laplacian(vstar, nu);
  ImplicitViscosityParams prm;
  prm.tolerance = 1e-12;
  ImplicitViscosity solver;
  const ImplicitViscosityStats st =
      solver.solve(b.p, b.nl, b.grid, b.kernel, nu, dt, WallVelocity::Own, prm, Exec::Serial);
  CHECK(st.converged);
  real num = 0, den = 0;
  for (Index i = 0; i < b.p.size(); ++i) {
    if (b.p.kind[i] != Kind::Fluid) continue;
    num += (b.p.v[i] - vstar[i] - dt * lap[i]).squaredNorm();
    den += (dt * lap[i]).squaredNorm();
  }
  INFO("relative difference " << std::sqrt(num / den));
  CHECK(std::sqrt(num / den) < 5e-3);
}

TEST_CASE("far above the explicit limit the solution satisfies the backward-Euler equation",
          "[viscosity][implicit]") {
  // a = 100 h^2 (800 x the explicit limit): x - a nu L x = v*, checked with
  // the explicit operator, to the solver's tolerance.
  Block b;
  const real nu = 1, dt = 100 * b.s * b.s;
  const std::vector<Vec3> vstar = b.p.v;
  ImplicitViscosityParams prm;
  prm.tolerance = 1e-10;
  prm.max_iterations = 2000;
  ImplicitViscosity solver;
  const ImplicitViscosityStats st =
      solver.solve(b.p, b.nl, b.grid, b.kernel, nu, dt, WallVelocity::Own, prm, Exec::Serial);
  REQUIRE(st.converged);
  CHECK(st.iterations > 1);
  const std::vector<Vec3> lap = b.explicit_laplacian(b.p.v, nu);
  real worst = 0, scale = 0;
  for (Index i = 0; i < b.p.size(); ++i) {
    if (b.p.kind[i] != Kind::Fluid) continue;
    worst = std::max(worst, (b.p.v[i] - dt * lap[i] - vstar[i]).norm());
    scale = std::max(scale, vstar[i].norm());
  }
  INFO("worst residual " << worst << " of " << scale << " after " << st.iterations);
  CHECK(worst < 1e-6 * scale);
  // The wall drags: the solution is smoother and smaller than v*.
  real e0 = 0, e1 = 0;
  for (Index i = 0; i < b.p.size(); ++i) e0 += vstar[i].squaredNorm(), e1 += b.p.v[i].squaredNorm();
  CHECK(e1 < 0.5 * e0);
}

TEST_CASE("without walls the implicit step conserves momentum", "[viscosity][implicit]") {
  // Fluid-fluid terms cancel in sum_i m_i (A x)_i, so sum m x = sum m v* up
  // to the residual: |dP| <= |r|_M sqrt(M) <= tol |b|_M sqrt(M).
  Block b(false);
  Vec3 p0 = Vec3::Zero();
  real mass = 0, bnorm2 = 0;
  for (Index i = 0; i < b.p.size(); ++i) {
    p0 += b.p.mass[i] * b.p.v[i];
    mass += b.p.mass[i];
    bnorm2 += b.p.mass[i] * b.p.v[i].squaredNorm();
  }
  ImplicitViscosityParams prm;
  prm.tolerance = 1e-9;
  ImplicitViscosity solver;
  solver.solve(b.p, b.nl, b.grid, b.kernel, 1, 10 * b.s * b.s, WallVelocity::Mirrored, prm,
               Exec::Serial);
  Vec3 p1 = Vec3::Zero();
  for (Index i = 0; i < b.p.size(); ++i) p1 += b.p.mass[i] * b.p.v[i];
  CHECK((p1 - p0).norm() <= prm.tolerance * std::sqrt(bnorm2 * mass));
}

TEST_CASE("the warm start makes a repeated solve free", "[viscosity][implicit]") {
  // Same v*, same particles: the guess v* + last increment is the solution.
  Block b;
  const std::vector<Vec3> vstar = b.p.v;
  ImplicitViscosityParams prm;
  prm.tolerance = 1e-8;
  ImplicitViscosity solver;
  const real dt = 10 * b.s * b.s;
  const auto first =
      solver.solve(b.p, b.nl, b.grid, b.kernel, 1, dt, WallVelocity::Mirrored, prm, Exec::Serial);
  b.p.v = vstar;
  const auto again =
      solver.solve(b.p, b.nl, b.grid, b.kernel, 1, dt, WallVelocity::Mirrored, prm, Exec::Serial);
  CHECK(first.iterations > 5);
  CHECK(again.iterations <= 1);
  // Without the warm start it costs as much as the first time.
  b.p.v = vstar;
  prm.warm_start = false;
  const auto cold =
      solver.solve(b.p, b.nl, b.grid, b.kernel, 1, dt, WallVelocity::Mirrored, prm, Exec::Serial);
  CHECK(cold.iterations == first.iterations);
}

TEST_CASE("the film 100x and 1e4x above the explicit viscous limit reaches the analytic profile",
          "[viscosity][implicit][physics]") {
  // dt = 1.25e-3 stays within the CFL and body-force limits; nu = 100 and
  // 1e4 put it 100x and 1e4x above 0.125 h^2 / nu (h = 0.1). u_s = g_x / (2 nu)
  // is 0.01 and 1e-4; t = 0.1 is 25 and 2500 decay times 4 / (pi^2 nu).
  // Measured relative L2 errors 1.15 % and 1.01 % (2026-12-24); the bound,
  // 2.5 %, is about twice that.
  for (const real ratio : {1e2, 1e4}) {
    const real nu = ratio;  // explicit limit 0.125 * 0.01 / nu = 1.25e-3 / ratio
    const std::vector<std::string> sets = {"viscosity.method=implicit",
                                           "physics.nu=" + std::to_string(nu), "time.dt=0.00125",
                                           "time.end=0.1"};
    const Config cfg = load_config(kFilm, sets);
    Scene sc = make_scene(cfg);
    CHECK(sc.solver.dt == Approx(ratio * explicit_viscous_dt_limit(sc.solver.h, nu)));
    CHECK(exceeded_dt_limits(sc).empty());
    const RunSummary sum = run_scene(sc, nullptr);
    const FilmProfile prof =
        measure_film(sc.particles, std::get<FilmSetup>(scene_params(cfg).geometry), sc.solver);
    INFO("dt / limit " << ratio << ": relative L2 error " << prof.rel_l2 << ", CG iterations "
                       << sum.viscosity_iterations << " in " << sum.steps << " steps");
    CHECK(prof.rel_l2 < 0.025);
    CHECK(sum.viscosity_unconverged_steps == 0);
    CHECK(sum.viscosity_iterations > 0);

    // The explicit method at the same settings is refused, the limit named.
    Config ex = load_config(kFilm, {"physics.nu=" + std::to_string(nu), "time.dt=0.00125"});
    const std::vector<DtLimit> over = exceeded_dt_limits(make_scene(ex));
    REQUIRE(over.size() == 1u);
    CHECK(std::string(over[0].name) == "viscous");
    const test::AppRun r = test::run_app(kFilm + " --set physics.nu=" + std::to_string(nu) +
                                         " --set time.dt=0.00125 --dry-run");
    CHECK(r.exit_code == kExitConfig);
    CHECK_THAT(r.err, Catch::Contains("explicit viscous limit 0.125 h^2 / nu"));
    CHECK_THAT(r.err, Catch::Contains("viscosity.method = implicit"));
    CHECK_THAT(r.err, Catch::Contains("command line: time.dt = 0.00125"));
  }
}

TEST_CASE("allow-unstable runs a fixed dt above a limit, with a warning", "[viscosity][app]") {
  const fs::path out = fs::temp_directory_path() / "glacier_allow_unstable";
  fs::remove_all(out);
  const std::string args = kFilm + " --set time.dt=0.0015 --set time.end=0.003 --quiet " +
                           "--set output.dir=" + out.string();
  CHECK(test::run_app(args).exit_code == kExitConfig);
  const test::AppRun r = test::run_app(args + " --allow-unstable");
  CHECK(r.exit_code == kExitOk);
  CHECK_THAT(r.err, Catch::Contains("warning (--allow-unstable)"));
  CHECK_THAT(r.err, Catch::Contains("explicit viscous limit"));
}
