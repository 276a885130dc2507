// The extremes matrix (docs/stability.md): each case runs the whole step at a
// parameter at or past the edge of its range and asserts an invariant or an
// exact answer. Fast rows are tagged [extremes] and run in CI; the longer set
// is tagged [.long] (hidden) and runs on demand:
//   build/release/tests/test_extremes "[long]"
#include <sys/resource.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/run.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/scenes.hpp"
#include "support/run_app.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
const std::string kConfigs = std::string(GLACIER_SOURCE_DIR) + "/configs/";

struct Outcome {
  RunSummary sum;
  std::vector<real> ke;         ///< kinetic energy after each step
  std::vector<int> iterations;  ///< correction iterations of each step
  std::vector<real> max_error;  ///< max density error of each step
  std::vector<real> dt;         ///< each step's dt
  std::vector<std::string> dt_limit;
  std::vector<Index> clusters, cluster_particles, fluid;
  real ke_max() const { return ke.empty() ? 0 : *std::max_element(ke.begin(), ke.end()); }
};

Outcome run(Scene& sc, long max_steps = 0) {
  Outcome o;
  o.sum = run_scene(
      sc, nullptr, 0,
      [&](const Solver&, const Particles& p, const StepStats& st) {
        o.ke.push_back(st.kinetic_energy);
        o.iterations.push_back(st.iterations);
        o.max_error.push_back(st.max_density_error);
        o.dt.push_back(st.dt);
        o.dt_limit.push_back(st.dt_limit);
        o.clusters.push_back(st.clusters);
        o.cluster_particles.push_back(st.cluster_particles);
        o.fluid.push_back(p.count(Kind::Fluid));
      },
      max_steps);
  return o;
}

Scene scene(const std::string& config, const std::vector<std::string>& sets) {
  return make_scene(load_config(kConfigs + config, sets));
}

// A 6 x 6 x 12 column (spacing 1, g = 1, dt = 0.05) with nu = r h^2 / dt.
std::vector<std::string> column_sets(const std::string& method, real r) {
  char nu[64];
  std::snprintf(nu, sizeof nu, "physics.nu=%.17g", r / 0.05);
  return {"scene.width=6", "scene.layers=12", "viscosity.method=" + method, nu, "time.end=5"};
}

real mean_fluid_z(const Particles& p) {
  real z = 0;
  Index n = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) z += p.x[i].z(), ++n;
  return n ? z / n : 0;
}

// A scene of fluid only, no walls, no periodic axes.
Scene free_scene(real dt, const Vec3& g) {
  Scene sc;
  sc.name = "free";
  sc.solver.h = 1;
  sc.solver.dt = dt;
  sc.solver.gravity = g;
  sc.solver.nu = 0.1;
  sc.solver.exec = Exec::Serial;
  sc.time_stepping.dt_max = dt;
  return sc;
}
}  // namespace

TEST_CASE("viscosity from nu dt / h^2 = 1e-8 to 1e4: the column stays at rest",
          "[extremes][viscosity][slow]") {
  // Explicit within its limit (0.125), implicit throughout. Asserted: the run
  // completes (the watchdog stops any non-finite value or runaway speed), the
  // kinetic energy stays below 8e-4 of M g H (measured at most 3.9e-4: the
  // lattice start settling, undamped at low viscosity), the rms speed at the
  // end below 5% of sqrt(g H) (measured at most 2.3%), and the column's mean
  // height moves less than 0.03 spacings (measured at most 0.014). Measured
  // on 2026-12-24; each bound about twice the worst case's value.
  struct Case {
    const char* method;
    real r;
  };
  const Case cases[] = {{"explicit", 1e-8}, {"explicit", 1e-6}, {"explicit", 1e-4},
                        {"explicit", 1e-2}, {"explicit", 0.1},  {"implicit", 1e-8},
                        {"implicit", 1e-6}, {"implicit", 1e-4}, {"implicit", 1e-2},
                        {"implicit", 1},    {"implicit", 1e2},  {"implicit", 1e4}};
  for (const Case& c : cases) {
    Scene sc = scene("column.ini", column_sets(c.method, c.r));
    REQUIRE(exceeded_dt_limits(sc).empty());
    const real z0 = mean_fluid_z(sc.particles);
    const Index nf = sc.particles.count(Kind::Fluid);
    const real H = 12, g = 1, M = static_cast<real>(nf);
    const Outcome o = run(sc);
    const real rms = std::sqrt(2 * o.ke.back() / M);
    INFO(c.method << " nu dt / h^2 = " << c.r << ": KE max / MgH " << o.ke_max() / (M * g * H)
                  << ", rms speed / sqrt(gH) " << rms / std::sqrt(g * H) << ", height change "
                  << mean_fluid_z(sc.particles) - z0);
    CHECK(o.sum.steps == 100);
    CHECK(o.ke_max() < 8e-4 * M * g * H);
    CHECK(rms < 0.05 * std::sqrt(g * H));
    CHECK(std::abs(mean_fluid_z(sc.particles) - z0) < 0.03);
    CHECK(o.sum.viscosity_unconverged_steps == 0);
  }
  // Explicit past its limit is refused before it runs, the limit named.
  for (const real r : {0.2, 1.0, 1e4}) {
    const std::vector<DtLimit> over =
        exceeded_dt_limits(scene("column.ini", column_sets("explicit", r)));
    REQUIRE(over.size() == 1u);
    CHECK(std::string(over[0].name) == "viscous");
  }
}

TEST_CASE("inviscid (nu = 0): 1000 steps with the density error bounded",
          "[extremes][viscosity][slow]") {
  // Nothing damps the settling of the lattice start; the correction must
  // still hold every step to its tolerance, and the energy must not grow.
  Scene sc =
      scene("column.ini", {"scene.width=6", "scene.layers=12", "physics.nu=0", "time.end=50"});
  const real tol = sc.solver.correction_params.tolerance;
  const Outcome o = run(sc);
  REQUIRE(o.sum.steps == 1000);
  CHECK(o.sum.worst_density_error <= tol);
  CHECK(o.sum.unconverged_steps == 0);
  const real M = static_cast<real>(sc.particles.count(Kind::Fluid));
  const real first = *std::max_element(o.ke.begin(), o.ke.begin() + 500);
  const real second = *std::max_element(o.ke.begin() + 500, o.ke.end());
  INFO("KE max over steps 1-500 " << first << ", 501-1000 " << second);
  // Measured: the second half's peak 1.15 of the first's, the peak 7.0e-4 of
  // M g H. The factor 2 stays loose: a check that the energy does not run
  // away, not a measure of the settling.
  CHECK(second <= 2 * first);
  CHECK(o.ke_max() < 1e-3 * M * 12);
}

TEST_CASE("epsilon 0 forms no cluster, a huge epsilon one per connected body",
          "[extremes][clusters]") {
  SECTION("epsilon 0 in the column: never a cluster") {
    Scene sc = scene("column.ini", {"scene.width=6", "scene.layers=12", "clusters.enabled=true",
                                    "clusters.epsilon=0", "time.end=1"});
    const Outcome o = run(sc);
    CHECK(*std::max_element(o.clusters.begin(), o.clusters.end()) == 0);
  }
  SECTION("a huge epsilon in the column: one cluster of all the ice, which comes to rest") {
    Scene sc = scene("column.ini", {"scene.width=6", "scene.layers=12", "clusters.enabled=true",
                                    "clusters.epsilon=1e30", "time.end=5"});
    const Index nf = sc.particles.count(Kind::Fluid);
    const real z0 = mean_fluid_z(sc.particles);
    const Outcome o = run(sc);
    for (std::size_t k = 0; k < o.clusters.size(); ++k) {
      CHECK(o.clusters[k] == 1);
      CHECK(o.cluster_particles[k] == nf);
    }
    // The rigid column rests on the floor, never sinking into it (measured on
    // 2026-12-24: the height moves 0.0051, the last max speed 3.8e-4 of
    // sqrt(g H); each bound about twice that).
    CHECK(std::abs(mean_fluid_z(sc.particles) - z0) < 0.01);
    CHECK(o.sum.last.max_speed < 8e-4 * std::sqrt(12.0));
  }
  SECTION("a huge epsilon, two separate blocks falling: two rigid clusters") {
    Scene sc = free_scene(0.05, Vec3(0, 0, -1));
    std::uint64_t id = 0;
    add_lattice(sc.particles, Kind::Fluid, Vec3::Zero(), 4, 4, 4, 1, 1, id);
    add_lattice(sc.particles, Kind::Fluid, Vec3(10, 0, 0), 4, 4, 4, 1, 1, id);
    sc.solver.clusters = true;
    sc.solver.cluster_epsilon = 1e30;
    sc.end_time = 1;
    const std::vector<Vec3> x0 = sc.particles.x;
    const Outcome o = run(sc);
    CHECK(o.clusters.back() == 2);
    CHECK(o.sum.last.largest_cluster == 64);
    // Each block moved as one body: every particle by the same displacement.
    const Particles& p = sc.particles;
    for (Index i = 0; i < p.size(); ++i) {
      const Index ref = p.id[i] < 64 ? 0 : 64;
      Index r = 0;
      while (p.id[r] != static_cast<std::uint64_t>(ref)) ++r;
      CHECK((p.x[i] - x0[p.id[i]] - (p.x[r] - x0[ref])).norm() < 1e-12);
    }
  }
}

TEST_CASE("density tolerance 0, a huge tolerance, an iteration cap of 1",
          "[extremes][correction]") {
  const std::vector<std::string> base = {"scene.width=6", "scene.layers=12", "time.end=1"};
  SECTION("tolerance 0: the cap ends every step, and each is counted") {
    auto sets = base;
    sets.push_back("correction.tolerance=0");
    sets.push_back("correction.max_iterations=30");
    Scene sc = scene("column.ini", sets);
    const Outcome o = run(sc);
    for (int it : o.iterations) CHECK(it == 30);
    CHECK(o.sum.unconverged_steps == o.sum.steps);
  }
  SECTION("a tolerance of 1 (100%): no iteration") {
    auto sets = base;
    sets.push_back("correction.tolerance=1");
    Scene sc = scene("column.ini", sets);
    const Outcome o = run(sc);
    for (int it : o.iterations) CHECK(it == 0);
    CHECK(o.sum.unconverged_steps == 0);
  }
  SECTION("a cap of 1: it runs, the compression and the energy level off") {
    // One iteration cannot hold the column: it compresses until the error
    // levels off near 2.5% (measured: 3.7% at worst over the 400 steps) with
    // the kinetic energy at most 1.9e-3 M g H (bound about twice that); neither
    // grows after that (the second half's peak measured 0.63 of the first's;
    // the factor 1.5 is a check against a runaway, left loose).
    auto sets = base;
    sets.push_back("correction.max_iterations=1");
    sets.push_back("time.end=20");
    Scene sc = scene("column.ini", sets);
    const real M = static_cast<real>(sc.particles.count(Kind::Fluid));
    const Outcome o = run(sc);
    REQUIRE(o.sum.steps == 400);
    for (int it : o.iterations) CHECK(it <= 1);
    const real first = *std::max_element(o.ke.begin(), o.ke.begin() + 200);
    const real second = *std::max_element(o.ke.begin() + 200, o.ke.end());
    CHECK(second <= 1.5 * first);
    CHECK(o.ke_max() < 4e-3 * M * 12);
    CHECK(o.sum.worst_density_error < 0.05);
  }
}

TEST_CASE("Orthomin updates under a max norm: a stalled round finishes with Jacobi updates",
          "[extremes][correction]") {
  // The column's tolerance is 1e-3 on the max error, with the clamp. Orthomin
  // minimises the summed squared compression, and there its rounds stall: in
  // steps 5 to 8 the predicted max error stays near 2e-3 and, without the
  // fallback, each of them ends at the cap of 100 updates with the measured
  // max error at 0.23 % to 0.63 %. With it, a round whose shortfall has not
  // fallen in two updates finishes with Jacobi updates: every step meets the
  // tolerance (measured: one fallback, at most 14 updates a step, the worst
  // max error 0.091 %; over the column's 200 steps at most 51 updates).
  Scene sc = scene("column.ini", {"correction.linearize=true", "correction.linear_update=orthomin",
                                  "correction.linear_target=1.0", "time.end=0.5"});
  const real tol = sc.solver.correction_params.tolerance;
  REQUIRE(sc.solver.correction_params.norm == ErrorNorm::Max);
  REQUIRE(sc.solver.correction_params.clamp);
  long fallbacks = 0;
  int most = 0;
  real worst = 0;
  const RunSummary sum =
      run_scene(sc, nullptr, 0, [&](const Solver&, const Particles&, const StepStats& st) {
        fallbacks += st.correction_fallbacks;
        most = std::max(most, st.iterations);
        worst = std::max(worst, st.max_density_error);
      });
  INFO("fallbacks " << fallbacks << ", most updates " << most << ", worst max error " << worst);
  REQUIRE(sum.steps == 10);
  CHECK(fallbacks > 0);
  CHECK(sum.unconverged_steps == 0);
  CHECK(worst <= tol);
}

TEST_CASE("dt at 1e-6 of the limit agrees with the normal dt, and above it adaptive shrinks it",
          "[extremes][timestep]") {
  // The film from rest: before the wall's drag reaches into it, every fluid
  // particle accelerates at g_x. Over 10 steps of 1e-6 x the viscous limit
  // (t = 1.1e-8) the mean x velocity is g_x t to 2.5e-7; over 10 normal steps
  // (0.9 x the limit, t = 0.011) the drag has reached the first layers and the
  // mean acceleration is a little below g_x -- the analytic film gives
  // 1 - 2 sqrt(nu t / pi) / depth = 0.88 g_x; the SPH wall measures 0.935
  // (2026-12-24, 6 % above it); the band 0.85-0.95 holds both. The tiny dt's
  // departure from g_x t measures 1.1e-7; its bound about twice that.
  const real limit = explicit_viscous_dt_limit(0.1, 1);
  auto mean_ux = [](const Particles& p) {
    real u = 0;
    Index n = 0;
    for (Index i = 0; i < p.size(); ++i)
      if (p.kind[i] == Kind::Fluid) u += p.v[i].x(), ++n;
    return u / n;
  };
  char tiny[64], end[64];
  std::snprintf(tiny, sizeof tiny, "time.dt=%.17g", 1e-6 * limit);
  std::snprintf(end, sizeof end, "time.end=%.17g", 10 * 1e-6 * limit);
  Scene small = scene("film.ini", {tiny, end});
  const Outcome os = run(small);
  REQUIRE(os.sum.steps == 10);
  const real t_small = small.particles.size() > 0 ? os.sum.time : 0;
  const real a_small = mean_ux(small.particles) / t_small;
  Scene normal = scene("film.ini", {"time.end=0.01125"});
  const Outcome on = run(normal);
  REQUIRE(on.sum.steps == 10);
  const real a_normal = mean_ux(normal.particles) / on.sum.time;
  INFO("mean acceleration / g_x: tiny dt " << a_small / 2 << ", normal dt " << a_normal / 2);
  CHECK(a_small == Approx(2).epsilon(2.5e-7));
  CHECK(a_normal / 2 > 0.85);
  CHECK(a_normal / 2 < 0.95);

  // 100 x the limit: adaptive takes the viscous limit every step; fixed is refused.
  Scene adaptive = scene("film.ini", {"time.dt=0.125", "time.dt_policy=adaptive", "time.end=0.05"});
  const Outcome oa = run(adaptive);
  for (std::size_t k = 0; k + 2 < oa.dt.size(); ++k) {  // the last two share what is left
    CHECK(oa.dt[k] <= limit * (1 + 1e-12));
    CHECK(oa.dt_limit[k] == "viscous");
  }
  CHECK_FALSE(exceeded_dt_limits(scene("film.ini", {"time.dt=0.125"})).empty());
}

TEST_CASE("0 fluid particles: the run completes and writes snapshots without fluid",
          "[extremes][app]") {
  const fs::path out = fs::temp_directory_path() / "glacier_no_fluid";
  fs::remove_all(out);
  const test::AppRun r =
      test::run_app(kConfigs +
                    "dam_break_coarse.ini --quiet --set \"dam.size=0.01 0.01 0.01\" "
                    "--set time.end=0.05 --set output.dir=" +
                    out.string());
  REQUIRE(r.exit_code >= 0);
  CHECK(r.exit_code == kExitOk);
  const SnapshotData last = read_snapshot((out / "snapshot_000001.h5").string());
  CHECK(last.particles.count(Kind::Fluid) == 0);
  CHECK(last.particles.size() > 0);
  CHECK(last.meta.time == Approx(0.05));
}

TEST_CASE("one particle falls exactly as the integrator says, with every stage on",
          "[extremes][solver]") {
  // No neighbours: density below rest (no correction), no viscous pairs (an
  // implicit solve with A = I), a cluster of one is no cluster. Symplectic
  // Euler: v_n = n g dt, x_n = x_0 + g dt^2 n (n + 1) / 2.
  for (const ViscosityMethod m : {ViscosityMethod::Explicit, ViscosityMethod::Implicit}) {
    Scene sc = free_scene(0.01, Vec3(0.5, 0, -9.81));
    sc.particles.add(Kind::Fluid, Vec3(1, 2, 3), 1, 1, 0);
    sc.solver.viscosity = m;
    sc.solver.clusters = true;
    sc.solver.cluster_epsilon = 0.1;
    sc.end_time = 1;
    const Outcome o = run(sc);
    const long n = o.sum.steps;
    REQUIRE(n == 100);
    const Vec3 g = sc.solver.gravity;
    const real dt = sc.solver.dt;
    CHECK((sc.particles.x[0] - (Vec3(1, 2, 3) + g * dt * dt * n * (n + 1) / 2)).norm() < 1e-12);
    CHECK((sc.particles.v[0] - g * dt * n).norm() < 1e-10);
  }
}

TEST_CASE(
    "two particles at the support radius do not interact, and just inside they conserve momentum",
    "[extremes][solver]") {
  for (const ViscosityMethod m : {ViscosityMethod::Explicit, ViscosityMethod::Implicit}) {
    for (const real d : {2.0, 1.9}) {
      Scene sc = free_scene(0.01, Vec3::Zero());
      sc.solver.viscosity = m;
      sc.solver.nu = 1;
      sc.particles.add(Kind::Fluid, Vec3(0, 0, 0), 1, 1, 0);
      sc.particles.add(Kind::Fluid, Vec3(d, 0, 0), 1, 1, 1);
      sc.particles.v[0] = Vec3(0, 0.1, 0);  // shearing past each other
      sc.particles.v[1] = Vec3(0, -0.1, 0);
      sc.particles.v_prev = sc.particles.v;
      sc.end_time = 0.1;
      run(sc);
      const Particles& p = sc.particles;
      const Vec3 momentum = p.v[0] + p.v[1];
      CHECK(momentum.norm() < 1e-15);
      const real rel = (p.v[0] - p.v[1]).norm();
      if (d == 2.0) {
        CHECK(rel == 0.2);  // W and its gradient vanish at 2h: exactly nothing happens
      } else {
        CHECK(rel < 0.2);  // viscosity slows the shear, without overshoot
        CHECK(rel > 0);
      }
    }
  }
}

TEST_CASE("fluid leaving the domain with no outflow is removed and counted", "[extremes][solver]") {
  // A 4 x 4 x 4 block falling freely leaves the bound (its box grown by its
  // extent, 3) after about sqrt(2 x 3.5 / g) = 2.6 time units.
  Scene sc = free_scene(0.05, Vec3(0, 0, -1));
  std::uint64_t id = 0;
  add_lattice(sc.particles, Kind::Fluid, Vec3::Zero(), 4, 4, 4, 1, 1, id);
  sc.escape = EscapeBound::around(sc.particles, sc.solver.periodic);
  sc.end_time = 5;
  const Outcome o = run(sc);
  CHECK(o.sum.steps == 100);
  CHECK(o.sum.escaped == 64);
  CHECK(sc.particles.size() == 0);
  CHECK(o.fluid.back() == 0);
}

TEST_CASE("the seed (Re = 1585), the slope at 0 and 89 degrees, pillars 1 and 26 wide",
          "[extremes][slope]") {
  // 20 steps of the seed scene in the paper's literal regime each: the run
  // completes within the density tolerance, and no ice enters a solid.
  const Config seed = load_config(kConfigs + "obstacle_slope_balance.ini", {});
  const real tol = seed.real_value("correction.tolerance");
  // The balance gravity of the seed, in m/s^2, as a vector straight down.
  const real u = seed.real_value("scales.velocity"), l = seed.real_value("scales.length");
  const real g_run = make_scene(seed).solver.gravity.norm();
  char down[96];
  std::snprintf(down, sizeof down, "physics.gravity=0 0 %.17g", -g_run * u * u / l);
  const std::vector<std::vector<std::string>> cases = {
      {"scene.type=obstacle_slope"},  // the seed as shipped: Re = 1585
      {"slope.angle=0", "slope.gravity=vector", down, "time.dt_policy=adaptive"},
      {"slope.angle=89"},
      {"pillar.size=1"},
      {"pillar.size=26", "pillar.shape=square"},
  };
  for (const auto& sets : cases) {
    Scene sc = make_scene(load_config(kConfigs + "obstacle_slope_balance.ini", sets));
    INFO(sets.front());
    REQUIRE(exceeded_dt_limits(sc).empty());
    const Outcome o = run(sc, 20);
    CHECK(o.sum.steps == 20);
    CHECK(o.sum.worst_density_error <= tol);
  }
  // A flat bed has no balance gravity: refused with the fix named.
  CHECK_THROWS_WITH(
      make_scene(load_config(kConfigs + "obstacle_slope_balance.ini", {"slope.angle=0"})),
      Catch::Contains("slope.gravity = vector"));
}

TEST_CASE("the glacier regime at slopes of 3 and 45 degrees, Froude 0.1 and 0.6, pillars 1 and 26",
          "[extremes][slope][clusters]") {
  // The shipped config (bodies, friction, yield, members moving alone) on a
  // short bed with the pillar's face at x = 10 (x = 12 for the pillar 26
  // wide, on a bed 60 long), against the initial ice's front: the ice
  // presses on it from the first step. 30 steps each: every correction meets
  // its tolerance (none at the cap), the ice stays on its bed (none more than
  // 2H above it, the seed scene's observation 2), and none passes into a
  // solid. The full run presses ice to 0.39-0.69 spacings of a pillar
  // column's centre (2026-12-25, 14 snapshots); these runs to 0.34-1.0. An
  // ice particle crossing a column would come nearer than 0.25.
  const std::vector<std::string> shortbed = {"slope.length=30", "pillar.x=12"};
  const std::vector<std::vector<std::string>> cases = {
      shortbed,
      {"slope.length=30", "pillar.x=12", "slope.angle=3"},
      {"slope.length=30", "pillar.x=12", "slope.angle=45"},  // body-force limit 0.156 > dt
      {"slope.length=30", "pillar.x=12", "slope.froude=0.1", "time.dt=0.05"},  // limit 0.061
      {"slope.length=30", "pillar.x=12", "slope.froude=0.6"},
      {"slope.length=30", "pillar.x=12", "pillar.size=1"},
      {"slope.length=60", "pillar.x=25", "pillar.size=26", "pillar.shape=square"},
  };
  for (const auto& sets : cases) {
    Scene sc = make_scene(load_config(kConfigs + "obstacle_slope.ini", sets));
    INFO((sets.size() == 2 ? std::string("as shipped") : sets.back()));
    REQUIRE(exceeded_dt_limits(sc).empty());
    const real tol = sc.solver.correction_params.tolerance;
    const int cap = sc.solver.correction_params.max_iterations;
    const Outcome o = run(sc, 30);
    CHECK(o.sum.steps == 30);
    CHECK(*std::max_element(o.iterations.begin(), o.iterations.end()) < cap);
    CHECK(*std::max_element(o.max_error.begin(), o.max_error.end()) <= tol);
    const Particles& p = sc.particles;
    const real width = sc.solver.domain_hi.y() - sc.solver.domain_lo.y();
    real closest = 1e30, fastest = 0, highest = -1e30;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      fastest = std::max(fastest, p.v[i].norm());
      highest = std::max(highest, p.x[i].z());
      for (Index j = 0; j < p.size(); ++j) {
        if (p.kind[j] == Kind::Fluid) continue;
        Vec3 d = p.x[i] - p.x[j];
        d.y() -= width * std::round(d.y() / width);
        closest = std::min(closest, d.norm());
      }
    }
    INFO("closest ice-solid distance " << closest << ", highest ice " << highest
                                       << ", fastest ice " << fastest << " U");
    CHECK(closest > 0.25);
    CHECK(highest <= 2 * sc.thickness);  // the bed's surface is z = 0
  }
}

TEST_CASE("a pillar as wide as the domain holds the ice back", "[extremes][slope][.long]") {
  // A square pillar 26 wide (the periodic width) with its upstream face at
  // x = 12, just below the initial ice block (front at x = 9.5). Without the
  // pillar the ice front is at x = 15.8 after 1000 steps (t = 500); with it,
  // no ice centre passes the face.
  auto front_after = [](bool pillar) {
    Scene sc =
        make_scene(load_config(kConfigs + "obstacle_slope_balance.ini",
                               {"pillar.size=26", "pillar.shape=square", "pillar.x=25",
                                std::string("pillar.enabled=") + (pillar ? "true" : "false")}));
    const Outcome o = run(sc, 1000);
    // The correction meets its tolerance at every step. Group formation then
    // moves each cluster's members with their mean velocity: neighbours linked
    // in one cluster differ by less than epsilon in each velocity component,
    // so two linked members move relative to each other by less than
    // sqrt(3) epsilon dt (8.7e-3 spacings here). Were every neighbour to move
    // so, a density would change by sum_j m_j |grad W_ij| d / rho0, 2.55 d on
    // the lattice at h = s: the error where the step leaves the particles is
    // held below the tolerance plus that (2.3e-2; 5.8e-3 measured).
    CHECK(o.sum.unconverged_steps == 0);
    const real tol = sc.solver.correction_params.tolerance;
    CHECK(*std::max_element(o.max_error.begin(), o.max_error.end()) <= tol);
    const real eps_dt = sc.solver.cluster_epsilon * sc.solver.dt;
    CHECK(o.sum.worst_density_error <= tol + 2.55 * std::sqrt(real(3)) * eps_dt);
    real front = -1e30;
    for (Index i = 0; i < sc.particles.size(); ++i)
      if (sc.particles.kind[i] == Kind::Fluid) front = std::max(front, sc.particles.x[i].x());
    return front;
  };
  const real open = front_after(false), blocked = front_after(true);
  INFO("ice front without the pillar " << open << ", with it " << blocked << "; face at 12");
  CHECK(open > 12);
  CHECK(blocked < 12);
}

TEST_CASE("10^6 particles: a few steps within the dry-run memory estimate",
          "[extremes][memory][.long]") {
  // The dam break at spacing 0.012: 82^3 = 551 368 fluid and about 470 000
  // boundary particles. Peak resident size above the size before the scene is
  // built must stay within the estimate --dry-run prints.
  rusage before{};
  getrusage(RUSAGE_SELF, &before);
  Scene sc = scene("dam_break.ini", {"scene.spacing=0.012"});
  const Index n = sc.particles.size();
  REQUIRE(n > 1000000);
  const double estimate = memory_estimate_bytes(sc);
  const Outcome o = run(sc, 3);
  rusage after{};
  getrusage(RUSAGE_SELF, &after);
  const double used = (after.ru_maxrss - before.ru_maxrss) * 1024.0;
  INFO(n << " particles: peak " << used / n << " B/particle, estimate " << estimate / n);
  CHECK(o.sum.steps == 3);
  CHECK(used <= estimate);
}
