// The Stokes regime (docs/model.md §1.16, §2.4): Glen's flow law on a
// parallel-sided slab against its analytic profile at three resolutions, on a
// no-slip and on a sliding bed; Glen with n = 1 against the Newtonian film;
// the extremes of n and of the strain-rate floor, a stagnant slab, a solve
// that does not converge; and the config's checks.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <sstream>

#include "glacier/app/config.hpp"
#include "glacier/app/run.hpp"
#include "glacier/physics/rheology.hpp"
#include "glacier/scene/scenes.hpp"
#include "glacier/solver/solver.hpp"
#include "support/film.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
constexpr real kPi = 3.14159265358979323846;

// The Glen slab of configs/glen_slab.ini: H = 100 m at alpha = 10 deg,
// A = 2.4e-24 Pa^-3 s^-1, n = 3, `layers` particles through the depth.
FilmSetup slab(int layers) {
  FilmSetup f;
  f.layers = layers;
  f.width = 6;
  f.bed_layers = 3;
  f.spacing = 100.0 / layers;
  return f;
}

// The slab's solver: the Laplacian form, exact on the slab and 6-8 times
// cheaper than the full stress, as configs/glen_slab.ini has it (the full
// stress on the slab has a test of its own below).
SolverParams glen_solver(const FilmSetup& f, real n = 3) {
  SolverParams sp;
  sp.stokes.full_stress = false;
  sp.regime = Regime::Stokes;
  sp.h = f.spacing;
  sp.rho0 = 910;
  const real a = 10 * kPi / 180;
  sp.gravity = 9.81 * Vec3(std::sin(a), 0, -std::cos(a));
  sp.rheology.law = RheologyLaw::Glen;
  sp.rheology.n = n;
  sp.rheology.A = 2.4e-24 * kSecondsPerYear;
  sp.dt = 0.1;
  sp.correction = false;
  sp.exec = Exec::Serial;
  return sp;
}

struct SlabRun {
  FilmProfile profile;
  StepStats stats;
};

// One Stokes step from rest: the diagnostic solve, on the unsheared lattice.
SlabRun solve_slab(const FilmSetup& f, const SolverParams& sp) {
  Scene sc = make_film(f, sp, sp.dt);
  Solver solver(sc.solver);
  SlabRun r;
  r.stats = solver.step(sc.particles);
  r.profile = measure_film(sc.particles, f, sc.solver);
  return r;
}

FrictionParams sliding_law(FrictionLaw law, const SolverParams& sp, real H, real u_b) {
  FrictionParams fr;
  fr.law = law;
  fr.m = law == FrictionLaw::Linear ? 1.0 : 1.0 / 3;
  fr.u0 = law == FrictionLaw::Linear ? 0.0 : 1e-3;
  fr.beta2 = beta2_for_speed(fr.m, sp.rho0, sp.gravity.x(), H, u_b);
  return fr;
}

fs::path write_ini(const std::string& name, const std::string& text) {
  const fs::path dir = fs::temp_directory_path() / "glacier_test_stokes";
  fs::create_directories(dir);
  const fs::path path = dir / name;
  std::ofstream(path) << text;
  return path;
}
}  // namespace

TEST_CASE("Glen's rate factor follows Cuffey and Paterson's Arrhenius relation", "[stokes]") {
  // Their Table 3.4: 2.4e-24 Pa^-3 s^-1 at 0 C; A* = 3.5e-25 at T* = -10 C.
  CHECK(rate_factor_cuffey_paterson(0) == Approx(2.4e-24).epsilon(0.01));
  CHECK(rate_factor_cuffey_paterson(-10) == Approx(3.5e-25).epsilon(1e-12));
  CHECK(rate_factor_cuffey_paterson(-30) < rate_factor_cuffey_paterson(-10));
}

TEST_CASE("Glen's viscosity and the pair means", "[stokes]") {
  RheologyParams r;
  r.law = RheologyLaw::Glen;
  r.n = 3;
  r.A = 1e-16;
  r.rate_floor = 0;
  // tau = 2 eta e = A^(-1/n) e^(1/n): e = A tau^n.
  const real tau = 1e5, e = r.A * tau * tau * tau;
  CHECK(2 * r.eta(e * e) * e == Approx(tau).epsilon(1e-12));
  r.rate_floor = 1e-6;
  CHECK(std::isfinite(r.eta(0)));
  CHECK(r.pair(1, 3) == Approx(1.5));
  r.mean = PairMean::Arithmetic;
  CHECK(r.pair(1, 3) == Approx(2));
}

TEST_CASE("a Glen slab reaches the analytic profile, its error falling with resolution",
          "[stokes][physics]") {
  // Measured (docs/validation.md): relative L2 1.38 %, 0.49 %, 0.14 % at 8,
  // 16 and 32 particles through the depth, order 1.5 then 1.8. Bounds: half
  // the 2 % at 16, and an order of at least 1.2 over each doubling.
  real err[3] = {0, 0, 0};
  const int layers[3] = {8, 16, 32};
  for (int k = 0; k < 3; ++k) {
    const FilmSetup f = slab(layers[k]);
    const SlabRun r = solve_slab(f, glen_solver(f));
    INFO(layers[k] << " layers: L2 " << r.profile.rel_l2 << " in " << r.stats.stokes.iterations
                   << " outer iterations");
    CHECK(r.stats.stokes.converged);
    err[k] = r.profile.rel_l2;
    // The surface speed about 14 m/a, as the issue says.
    CHECK(r.profile.u_exact.back() == Approx(14.1).epsilon(0.01));
  }
  CHECK(err[1] < 0.01);
  CHECK(std::log2(err[0] / err[1]) > 1.2);
  CHECK(std::log2(err[1] / err[2]) > 1.2);
}

TEST_CASE("the harmonic pair mean is the more accurate on the Glen slab", "[stokes][physics]") {
  // Measured at 16 layers: harmonic 0.49 %, arithmetic 1.37 %.
  const FilmSetup f = slab(16);
  SolverParams sp = glen_solver(f);
  const real harmonic = solve_slab(f, sp).profile.rel_l2;
  sp.rheology.mean = PairMean::Arithmetic;
  const real arithmetic = solve_slab(f, sp).profile.rel_l2;
  CHECK(harmonic < 0.6 * arithmetic);
}

TEST_CASE("a Glen slab on a sliding bed moves at the law's speed plus the deformation",
          "[stokes][physics]") {
  // u_b = 10 m/a under tau_b = rho g sin a H; measured at 16 layers: L2
  // 0.81 % (linear and Weertman alike), the basal layer within 1e-5 of u_b.
  for (FrictionLaw law : {FrictionLaw::Linear, FrictionLaw::Weertman}) {
    const FilmSetup f = slab(16);
    SolverParams sp = glen_solver(f);
    sp.friction = sliding_law(law, sp, f.depth(), 10);
    const SlabRun r = solve_slab(f, sp);
    INFO((law == FrictionLaw::Linear ? "linear" : "weertman")
         << ": L2 " << r.profile.rel_l2 << ", basal layer " << r.profile.u[0]);
    CHECK(r.stats.stokes.converged);
    CHECK(r.profile.u[0] == Approx(10).epsilon(1e-3));
    CHECK(r.profile.rel_l2 < 0.015);
  }
}

TEST_CASE("Glen with n = 1 and A = 1/(2 mu) reproduces the Newtonian film", "[stokes][physics]") {
  // The film of test_solver (10 layers of 0.1 m, nu = 1 m^2/s, g sin a = 2
  // m/s^2, u_s = 1 m/s) in SI: mu = rho nu = 1 Pa s, Glen's A = 1/(2 mu).
  const FilmSetup f = test::film_setup();
  SolverParams inertial = test::film_solver(f);
  Scene film = make_film(f, inertial, 2.5);
  run_scene(film, nullptr);
  const FilmProfile newtonian = measure_film(film.particles, f, film.solver);

  SolverParams sp = inertial;
  sp.regime = Regime::Stokes;
  sp.dt = 1e-12;  // a: the particles stay where the profile is measured
  sp.nu = 0;
  sp.correction = false;
  sp.rheology.law = RheologyLaw::Glen;
  sp.rheology.n = 1;
  const real mu = 1.0 / kSecondsPerYear;  // 1 Pa s in Pa a
  sp.rheology.A = 1 / (2 * mu);
  const SlabRun glen = solve_slab(f, sp);
  sp.rheology.law = RheologyLaw::Newtonian;
  sp.rheology.viscosity = mu;
  const SlabRun stokes_newtonian = solve_slab(f, sp);
  // Both within the film's own bound (0.7 % relative L2, test_solver;
  // measured 0.346 % inertial, 0.332 % Glen), and layer by layer within 1 % of
  // u_s of each other (measured at most 0.61 %: the
  // Stokes operator divides by the Morris moment, 1.3 % on this lattice, the
  // inertial one does not); n = 1 is the Newtonian law exactly, so the Stokes
  // solves agree to their tolerance.
  INFO("inertial L2 " << newtonian.rel_l2 << ", Glen n = 1 L2 " << glen.profile.rel_l2);
  CHECK(newtonian.rel_l2 < 0.007);
  CHECK(glen.profile.rel_l2 < 0.007);
  REQUIRE(glen.profile.u.size() == newtonian.u.size());
  for (std::size_t k = 0; k < newtonian.u.size(); ++k) {
    CHECK(glen.profile.u[k] / kSecondsPerYear == Approx(newtonian.u[k]).margin(0.01));
    CHECK(glen.profile.u[k] == Approx(stokes_newtonian.profile.u[k]).epsilon(1e-5));
  }
}

TEST_CASE("the Glen slab converges over n from 1 to 4 and the floor from 1e-10 to 1e-6",
          "[stokes][extremes]") {
  // The analytic profile ignores the floor: at 1e-6 a^-1 the top particle's
  // strain rate (~5e-6 a^-1 at n = 3) is near it, which the bounds allow.
  // Measured (2026-12-24, both floors alike to 1e-9): n = 1 0.131 %, 2 0.100 %,
  // 3 0.489 %, 4 1.165 %; each bound is about twice its n's.
  const std::map<real, real> bound = {{1.0, 0.003}, {2.0, 0.003}, {3.0, 0.01}, {4.0, 0.02}};
  for (real n : {1.0, 2.0, 3.0, 4.0})
    for (real floor : {1e-10, 1e-6}) {
      const FilmSetup f = slab(16);
      SolverParams sp = glen_solver(f, n);
      // A scaled so that the surface speed stays ~14 m/a: 2A/(n+1) tau^n H = u_s.
      const real tau_b = sp.rho0 * sp.gravity.x() * 100;
      sp.rheology.A = 14.1 * (n + 1) / (2 * std::pow(tau_b, n) * 100);
      sp.rheology.rate_floor = floor;
      const SlabRun r = solve_slab(f, sp);
      INFO("n " << n << " floor " << floor << ": L2 " << r.profile.rel_l2 << " in "
                << r.stats.stokes.iterations << " outer iterations");
      CHECK(r.stats.stokes.converged);
      CHECK(r.profile.rel_l2 < bound.at(n));
    }
}

TEST_CASE("a slab on a flat bed stays at rest under its hydrostatic pressure",
          "[stokes][extremes]") {
  // No down-slope gravity: zero strain rate everywhere (the floor alone sets
  // the viscosity). Measured: the largest speed 3.3e-5 of the scene's scale
  // (the speed |g| would drive down a slope, 82 m/a; discretization, not
  // convergence: the tolerance is 1e-6 of it), the pressure's mean gradient
  // 1.2 % below rho g (the layers' pressures alternate about it, up to a
  // quarter of a layer's head next to the bed).
  const FilmSetup f = slab(16);
  SolverParams sp = glen_solver(f);
  sp.gravity = Vec3(0, 0, -9.81);
  Scene sc = make_film(f, sp, sp.dt);
  Solver solver(sc.solver);
  const StepStats st = solver.step(sc.particles);
  CHECK(st.stokes.converged);
  real worst = 0, z_lo = 1e9, z_hi = -1e9, p_lo = 0, p_hi = 0;
  for (Index i = 0; i < sc.particles.size(); ++i) {
    if (sc.particles.kind[i] != Kind::Fluid) continue;
    worst = std::max(worst, sc.particles.v[i].norm());
    const real z = sc.particles.x[i].z();
    if (z < z_lo) z_lo = z, p_lo = solver.pressure()[i];
    if (z > z_hi) z_hi = z, p_hi = solver.pressure()[i];
  }
  const real gradient = (p_lo - p_hi) / (z_hi - z_lo);
  INFO("largest speed " << worst << " m/a of the scale " << sc.velocity_scale
                        << ", mean pressure gradient " << gradient << " Pa/m");
  CHECK(worst < 1e-4 * sc.velocity_scale);
  CHECK(gradient == Approx(910 * 9.81).epsilon(0.02));
}

TEST_CASE("a Stokes solve that does not converge stops the step clearly", "[stokes][extremes]") {
  const FilmSetup f = slab(16);
  SolverParams sp = glen_solver(f);
  sp.stokes.max_iterations = 3;
  Scene sc = make_film(f, sp, sp.dt);
  Solver solver(sc.solver);
  CHECK_THROWS_AS(solver.step(sc.particles), NumericalError);
  Scene sc2 = make_film(f, sp, sp.dt);
  Solver solver2(sc2.solver);
  CHECK_THROWS_WITH(solver2.step(sc2.particles),
                    Catch::Contains("did not converge in 3 outer iterations") &&
                        Catch::Contains("stokes.max_iterations"));
  // The error carries the outer loop's history, for stokes_convergence.csv.
  Scene sc3 = make_film(f, sp, sp.dt);
  Solver solver3(sc3.solver);
  try {
    solver3.step(sc3.particles);
    FAIL("no error");
  } catch (const StokesConvergenceError& e) {
    CHECK(e.step() == 1);
    CHECK(e.stats().change_history.size() == 3u);
    CHECK(e.stats().divergence_history.size() == 3u);
    CHECK(e.stats().change_history.back() == e.stats().change);
  }
}

TEST_CASE("a stop asked for inside the Stokes solve abandons it at the next outer iteration",
          "[stokes][signals]") {
  const FilmSetup f = slab(16);
  SolverParams sp = glen_solver(f);
  int asked = 0;
  sp.stokes.stop_requested = [&asked] { return ++asked > 3; };
  Scene sc = make_film(f, sp, sp.dt);
  Solver solver(sc.solver);
  CHECK_THROWS_AS(solver.step(sc.particles), InterruptedError);
  CHECK(asked == 4);  // asked before each outer iteration: three ran
  CHECK(solver.step_count() == 0);
  sp.stokes.stop_requested = [] { return false; };
  Scene sc2 = make_film(f, sp, sp.dt);
  Solver solver2(sc2.solver);
  CHECK(solver2.step(sc2.particles).stokes.iterations > 3);
}

TEST_CASE("StokesParams' defaults are the config's", "[stokes][config]") {
  const fs::path path = write_ini("defaults.ini",
                                  "[scene]\ntype = film\nlayers = 8\nwidth = 6\nwall_layers = 3\n"
                                  "spacing = 12.5\n[physics]\nregime = stokes\nrho0 = 910\n"
                                  "gravity = 1.7 0 -9.66\n[rheology]\nlaw = glen\nA = 1e-16\n"
                                  "[time]\ndt = 0.1\nend = 0.1\n");
  const StokesParams from_config = make_scene(load_config(path.string(), {})).solver.stokes;
  const StokesParams plain;
  CHECK(plain.tolerance == from_config.tolerance);
  CHECK(plain.max_iterations == from_config.max_iterations);
  CHECK(plain.cg_tolerance == from_config.cg_tolerance);
  CHECK(plain.cg_max_iterations == from_config.cg_max_iterations);
  CHECK(plain.pressure_step == from_config.pressure_step);
  CHECK(plain.anderson_depth == from_config.anderson_depth);
  CHECK(plain.full_stress == from_config.full_stress);
}

TEST_CASE("the Stokes keys are checked", "[stokes][config]") {
  const std::string base =
      "[scene]\ntype = film\nlayers = 8\nwidth = 6\nwall_layers = 3\nspacing = 12.5\n"
      "[physics]\nregime = stokes\nrho0 = 910\ngravity = 1.7 0 -9.66\n";
  struct Case {
    std::string text, expect;
  };
  const Case cases[] = {
      {base + "[rheology]\nlaw = newtonian\n", "rheology.viscosity = 0"},
      {base + "[rheology]\nlaw = glen\nA = 1e-16\ntemperature = -5\n", "both given"},
      {base + "[rheology]\nlaw = glen\nn = 4\ntemperature = -5\n", "is for n = 3"},
      {base + "nu = 2\n[rheology]\nlaw = glen\nA = 1e-16\n", "physics.nu = 2 is not used"},
      {base + "[rheology]\nlaw = glen\nA = 1e-16\nviscosity = 3\n",
       "rheology.viscosity = 3 is not used"},
      {base + "[rheology]\nlaw = glen\nA = 1e-16\n[clusters]\nenabled = true\n",
       "clusters.enabled = true with physics.regime = stokes"},
      {"[scene]\ntype = column\n[physics]\nregime = stokes\n", "not supported by scene.type"},
      {"[scene]\ntype = film\n[rheology]\nlaw = glen\n", "with physics.regime = inertial"},
  };
  int k = 0;
  for (const Case& c : cases) {
    const fs::path path = write_ini("case" + std::to_string(k++) + ".ini", c.text);
    INFO(c.text);
    CHECK_THROWS_WITH(make_scene(load_config(path.string(), {})), Catch::Contains(c.expect));
  }
  // Glen's A from the temperature: 0 C gives Cuffey and Paterson's 2.4e-24 Pa^-3 s^-1.
  const fs::path ok = write_ini("ok.ini", base + "[rheology]\nlaw = glen\ntemperature = 0\n");
  const Scene sc = make_scene(load_config(ok.string(), {}));
  CHECK(sc.solver.regime == Regime::Stokes);
  CHECK(sc.solver.rheology.A == Approx(2.4e-24 * kSecondsPerYear).epsilon(0.01));
  CHECK(sc.solver.nu == 0);
}

TEST_CASE("the shipped Glen slab configs run to the analytic profile", "[stokes][physics]") {
  // Their first step, the diagnostic solve on the unsheared lattice.
  for (const char* name : {"glen_slab.ini", "glen_slab_sliding.ini"}) {
    const fs::path path = fs::path(GLACIER_SOURCE_DIR) / "configs" / name;
    Scene sc = make_scene(load_config(path.string(), {}));
    sc.solver.correction = false;
    Solver solver(sc.solver);
    solver.step(sc.particles);
    const FilmSetup f = slab(16);
    const FilmProfile prof = measure_film(sc.particles, f, sc.solver);
    INFO(name << ": L2 " << prof.rel_l2);
    CHECK(prof.rel_l2 < 0.01);
  }
}

namespace {
// ISMIP-HOM B (configs/ismip_hom_b.ini) at `layers` particles through the
// mean depth, its wavelength L [m]; the diagnostic solve's surface profile.
SurfaceProfile ismip_b(real L, int layers, const std::string& stress) {
  const fs::path path = fs::path(GLACIER_SOURCE_DIR) / "configs" / "ismip_hom_b.ini";
  const real r = layers / 16.0;
  const std::vector<std::string> sets = {
      "bed.wavelength=" + std::to_string(L),
      "scene.resolution=" + std::to_string(r),
      "scene.width=" + std::to_string(static_cast<int>(std::lround(6 / r))),
      "time.dt=" + std::to_string(0.01 * r * r),
      "stokes.stress=" + stress,
      "stokes.tolerance=1e-4",
      "correction.enabled=false"};
  Scene sc = make_scene(load_config(path.string(), sets));
  Solver solver(sc.solver);
  solver.step(sc.particles);
  FilmSetup f;
  f.layers = layers;
  f.width = static_cast<int>(std::lround(6 / r));
  f.spacing = 62.5 / r;
  f.length = static_cast<int>(std::lround(L / f.spacing));
  f.amplitude = 500;
  return measure_surface(sc.particles, f);
}

// The finite-element reference's surface velocity at L [km]
// (docs/data/reference/ismip_hom_b_fe.csv: L_km, x_over_L, u_s), as
// (x / L, u_s) points from 0 to 1.
std::vector<std::pair<real, real>> ismip_reference(real L_km) {
  std::ifstream in(fs::path(GLACIER_SOURCE_DIR) / "docs" / "data" / "reference" /
                   "ismip_hom_b_fe.csv");
  std::vector<std::pair<real, real>> pts;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line[0] == 'L') continue;
    std::istringstream row(line);
    real L = 0, x = 0, u = 0;
    char comma = 0;
    row >> L >> comma >> x >> comma >> u;
    if (L == L_km) pts.emplace_back(x, u);
  }
  return pts;
}

// The relative L2 difference of a surface profile from the reference,
// interpolated linearly to each column (as scripts/ismip_hom_b.py).
real ismip_difference(const SurfaceProfile& prof, real L,
                      const std::vector<std::pair<real, real>>& ref) {
  real num = 0, den = 0;
  for (std::size_t k = 0; k < prof.u.size(); ++k) {
    const real x = prof.x[k] / L;
    std::size_t b = 1;
    while (b + 1 < ref.size() && ref[b].first < x) ++b;
    const auto& [xa, ua] = ref[b - 1];
    const auto& [xb, ub] = ref[b];
    const real u = ua + (ub - ua) * (x - xa) / (xb - xa);
    num += (prof.u[k] - u) * (prof.u[k] - u);
    den += u * u;
  }
  return std::sqrt(num / den);
}

// x / L of the profile's largest and smallest speed.
std::pair<real, real> extremes(const SurfaceProfile& p, real L) {
  std::size_t hi = 0, lo = 0;
  for (std::size_t k = 0; k < p.u.size(); ++k) {
    if (p.u[k] > p.u[hi]) hi = k;
    if (p.u[k] < p.u[lo]) lo = k;
  }
  return {p.x[hi] / L, p.x[lo] / L};
}
}  // namespace

TEST_CASE("the full stress leaves the Glen slab as the Laplacian has it", "[stokes][physics]") {
  // On the slab u = u(z) x: div(eta (grad u)^T) = 0 and n.D.n = 0 at the
  // surface, so the transposed part of the stress and the surface's normal
  // stress must add nothing beyond the solve's tolerance (1e-6 in the change
  // and the divergence; measured 2e-6 at the bed, where u is smallest).
  const FilmSetup f = slab(8);
  SolverParams sp = glen_solver(f);
  sp.stokes.full_stress = false;
  const SlabRun lap = solve_slab(f, sp);
  sp.stokes.full_stress = true;
  const SlabRun full = solve_slab(f, sp);
  REQUIRE(lap.profile.u.size() == full.profile.u.size());
  for (std::size_t k = 0; k < lap.profile.u.size(); ++k)
    CHECK(full.profile.u[k] == Approx(lap.profile.u[k]).epsilon(1e-5));
}

TEST_CASE("ISMIP-HOM B at L = 5 km: the full stress carries the ice over the bump",
          "[stokes][physics][slow]") {
  // Full Stokes (docs/data/reference/ismip_hom_b_fe.csv): at L = 5 km the
  // longitudinal stress makes the surface fastest over the thin ice, x / L =
  // 0.225 (11.70 m/a), and slowest over the thick, 0.725 (10.22), x-average
  // 10.98 m/a. A local (shallow-ice) balance puts the maximum over the thick
  // ice instead; so does the Laplacian form div(eta grad u), which misses the
  // transposed part of the stress (measured at 8 particles deep: maximum at
  // x / L = 0.71, x-average 14.4 m/a).
  const real L = 5000;
  const SurfaceProfile full = ismip_b(L, 8, "full");
  const auto [hi, lo] = extremes(full, L);
  INFO("full stress: mean " << full.mean << ", max at " << hi << ", min at " << lo);
  CHECK(hi > 0.1);
  CHECK(hi < 0.35);
  CHECK(lo > 0.6);
  CHECK(lo < 0.85);
  const SurfaceProfile lap = ismip_b(L, 8, "laplacian");
  const auto [lhi, llo] = extremes(lap, L);
  INFO("Laplacian: mean " << lap.mean << ", max at " << lhi << ", min at " << llo);
  CHECK(lhi > 0.5);  // the test tells the two apart
}

TEST_CASE("ISMIP-HOM B at L = 10 km matches full Stokes within 3 %", "[stokes][physics][slow]") {
  // The finite-element reference's x-average is 19.16 m/a (the published
  // full-Stokes ensemble's median about 19.2), from 12.19 over the thin ice
  // to 22.43 over the thick. Measured at 8 particles deep and a tolerance of
  // 1e-4: relative L2 difference 1.67 %, x-average 1.2 % low (16 particles
  // deep: 0.5 %, docs/validation.md). The bounds, 3 % and 2.5 %, are about
  // twice that; without the surface's viscous normal
  // traction (docs/model.md §1.16) the difference was 10.9 % and the average
  // 10 % low, with a surface pressure of 0 the average 14 % high.
  const real L = 10000;
  const auto ref = ismip_reference(10);
  REQUIRE(ref.size() == 21);
  real ref_mean = 0;
  for (std::size_t k = 0; k + 1 < ref.size(); ++k) ref_mean += ref[k].second;
  ref_mean /= static_cast<real>(ref.size() - 1);
  const SurfaceProfile full = ismip_b(L, 8, "full");
  const real diff = ismip_difference(full, L, ref);
  INFO("mean " << full.mean << " (reference " << ref_mean << "), max " << full.max << ", min "
               << full.min << ", L2 difference " << diff);
  CHECK(diff < 0.03);
  CHECK(full.mean == Approx(ref_mean).epsilon(0.025));
  const auto [hi, lo] = extremes(full, L);
  INFO("max at x / L = " << hi << ", min at " << lo);
  CHECK(lo > 0.15);  // the slowest ice over the thin ice, x / L = 0.25
  CHECK(lo < 0.35);
}

TEST_CASE("friction.beta2 takes an expression of the bed position", "[stokes][config]") {
  const fs::path cfg = fs::path(GLACIER_SOURCE_DIR) / "configs" / "glen_slab_sliding.ini";
  auto scene = [&](const std::vector<std::string>& sets) {
    std::vector<std::string> all = {"scene.resolution=0.5", "scene.width=3", "time.dt=0.0125",
                                    "correction.enabled=false"};
    all.insert(all.end(), sets.begin(), sets.end());
    return make_scene(load_config(cfg.string(), all));
  };
  auto fails = [&](const std::vector<std::string>& sets) {
    try {
      scene(sets);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  // The shipped law through friction.speed, and the same beta2 as a number
  // and as a constant expression: one value, bit for bit.
  const real beta2 = scene({}).solver.friction.beta2;
  std::ostringstream num;
  num << std::setprecision(17) << beta2;
  const Scene a = scene({"friction.speed=0", "friction.beta2=" + num.str()});
  const Scene b = scene({"friction.speed=0", "friction.beta2=2 * (" + num.str() + ") / 2"});
  CHECK(a.solver.friction.uniform());
  CHECK(b.solver.friction.uniform());
  CHECK(a.solver.friction.beta2 == b.solver.friction.beta2);
  // A field: L is the scene's x extent, and the drag follows x.
  const Scene c = scene({"friction.speed=0", "bed.wavelength=400",
                         "friction.beta2=1000 * (1 + 0.5 * sin(2 * pi * x / L))"});
  REQUIRE_FALSE(c.solver.friction.uniform());
  CHECK(c.solver.friction.period == Approx(400));
  CHECK(c.solver.friction.beta2_at(Vec3(100, 0, 0)) == Approx(1500));
  CHECK(c.solver.friction.beta2_mean == Approx(1000).epsilon(1e-9));
  CHECK(c.solver.friction.on());
  // Errors name the key, where it was set, and what is wrong.
  CHECK_THAT(fails({"friction.speed=0", "friction.beta2=1000 + sin(2*pi*x/L"}),
             Catch::Contains("friction.beta2 = 1000 + sin(2*pi*x/L") && Catch::Contains("column") &&
                 Catch::Contains("expected ')'"));
  CHECK_THAT(fails({"friction.speed=0", "friction.beta2=1000 * z"}), Catch::Contains("'z'"));
  CHECK_THAT(fails({"friction.speed=0", "friction.beta2=1000 * sin(2 * pi * x / L)"}),
             Catch::Contains("allowed: finite and >= 0 all over the bed"));
  CHECK_THAT(fails({"friction.speed=0", "friction.beta2=-3"}), Catch::Contains("out of range"));
  CHECK_THAT(fails({"friction.beta2=1000 + x"}), Catch::Contains("needs exactly one"));
}

TEST_CASE("the undulating bed's keys are checked", "[stokes][config]") {
  const fs::path cfg = fs::path(GLACIER_SOURCE_DIR) / "configs" / "ismip_hom_b.ini";
  auto fails = [&](const std::vector<std::string>& sets) {
    try {
      make_scene(load_config(cfg.string(), sets));
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(fails({"bed.wavelength=10010"}), Catch::Contains("not a whole number of spacings"));
  CHECK_THAT(fails({"bed.amplitude=900"}), Catch::Contains("leaves the thinnest column"));
  CHECK_THAT(fails({"bed.wavelength=0"}), Catch::Contains("needs bed.wavelength"));
  const fs::path col = write_ini("bedcol.ini", "[scene]\ntype = column\n[bed]\namplitude = 1\n");
  CHECK_THROWS_WITH(make_scene(load_config(col.string(), {})),
                    Catch::Contains("bed.amplitude = 1 is not used by scene.type = column"));
  // The shipped scene: 160 columns of 8 to 24 particles over the bed.
  const Scene sc = make_scene(load_config(cfg.string(), {}));
  CHECK(sc.particles.count(Kind::Fluid) == 15360);
  CHECK(sc.thickness == Approx(1000));
  CHECK(sc.thickness_max == Approx(1500));
}
