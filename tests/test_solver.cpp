// One time step and the two physics checks of docs/model.md §1.1 and §2: a hydrostatic
// column and a Newtonian film on an incline.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>
#include <set>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/run.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/physics/density.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/scene_params.hpp"
#include "glacier/scene/scenes.hpp"
#include "glacier/solver/solver.hpp"
#include "support/film.hpp"
#include "support/run_app.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
// The message a scene's config with `sets` is refused with ("no error" where it is not).
std::string config_error(const std::string& path, const std::vector<std::string>& sets) {
  try {
    make_scene(load_config(path, sets));
  } catch (const ConfigError& e) {
    return std::string(e.what());
  }
  return std::string("no error");
}

// The column: 8 x 8 x 20 fluid particles of spacing 1 in an open box with
// walls 3 layers thick, g = 1, nu = 1, dt = 0.05, 200 steps, h = the spacing.
constexpr real kColumnG = 1, kColumnNu = 1, kColumnDt = 0.05;
constexpr int kColumnSteps = 200;

ColumnSetup column_setup() {
  ColumnSetup c;
  c.nx = c.ny = 8;
  c.nz = 20;
  c.wall_layers = 3;
  c.spacing = 1;
  return c;
}

Scene make_test_column(const ColumnSetup& c) {
  SolverParams sp;
  sp.h = c.spacing;
  sp.gravity = Vec3(0, 0, -kColumnG);
  sp.nu = kColumnNu;
  sp.dt = kColumnDt;
  return make_column(c, sp, kColumnDt * kColumnSteps);
}

// The film (tests/support/film.hpp).
using test::film_setup;
using test::film_solver;
}  // namespace

TEST_CASE("one particle falls exactly as the integrator says", "[solver]") {
  // No neighbours: the density correction finds nothing to do, viscosity has no
  // pairs, so the step is symplectic Euler: v_n = n g dt, x_n = x_0 + g dt^2 n(n+1)/2.
  Particles p;
  p.add(Kind::Fluid, Vec3(1, 2, 3), 1, 1, 0);
  SolverParams sp;
  sp.dt = 0.01;
  sp.gravity = Vec3(0.5, 0, -9.81);
  sp.nu = 1e-3;
  Solver s(sp);
  const int n = 100;
  for (int k = 0; k < n; ++k) s.step(p);
  const Vec3 x = Vec3(1, 2, 3) + sp.gravity * sp.dt * sp.dt * n * (n + 1) / 2;
  // The velocity is (x_new - x_old)/dt: rounding of order eps |x| / dt.
  CHECK((p.x[0] - x).norm() < 1e-12);
  CHECK((p.v[0] - sp.gravity * sp.dt * n).norm() < 1e-10);
  CHECK(s.time() == Approx(1.0));
}

TEST_CASE("under a gravity ramp a particle gains g dt (1 - cos(pi t / T)) / 2 each step",
          "[solver]") {
  // The ramp's share is taken at each step's end t_k = k dt: after n steps
  // v_n = g dt sum_k f(t_k), with f = (1 - cos(pi t / T)) / 2 up to T and 1
  // after it. T = 0.5 with dt = 0.01: 50 steps of ramp, 50 at full gravity.
  Particles p;
  p.add(Kind::Fluid, Vec3(1, 2, 3), 1, 1, 0);
  SolverParams sp;
  sp.dt = 0.01;
  sp.gravity = Vec3(0.5, 0, -9.81);
  sp.gravity_ramp = 0.5;
  Solver s(sp);
  real share = 0, after_first = 0;
  for (int k = 1; k <= 100; ++k) {
    s.step(p);
    const real t = k * sp.dt;
    share += t < sp.gravity_ramp ? 0.5 * (1 - std::cos(kPi * t / sp.gravity_ramp)) : 1;
    if (k == 1) after_first = p.v[0].norm() / (sp.gravity.norm() * sp.dt);
  }
  CHECK(after_first == Approx(0.5 * (1 - std::cos(kPi * 0.02))));  // 9.9e-4 of full gravity
  CHECK((p.v[0] - sp.gravity * sp.dt * share).norm() < 1e-10);
  // 25 steps' worth short of free fall: the ramp's mean share is one half.
  CHECK(share == Approx(75.5).epsilon(1e-12));
}

TEST_CASE("an empty scene steps", "[solver]") {
  Particles p;
  SolverParams sp;
  sp.clusters = true;
  Solver s(sp);
  const StepStats st = s.step(p);
  CHECK(st.kinetic_energy == 0);
  CHECK(st.clusters == 0);
  CHECK(p.size() == 0);
}

TEST_CASE("a non-finite velocity stops the step, naming particle and stage", "[solver]") {
  Particles p;
  p.add(Kind::Fluid, Vec3(0, 0, 0), 1, 1, 42);
  p.v[0] = Vec3(NAN, 0, 0);
  SolverParams sp;
  Solver s(sp);
  CHECK_THROWS_WITH(s.step(p),
                    Catch::Contains("particle id 42") && Catch::Contains("viscosity and gravity"));
}

TEST_CASE("the speed watchdog stops the step, naming particle, stage, step and fix",
          "[solver][watchdog]") {
  // Free fall at g = 1 from rest: after step k the speed is k dt. A limit of
  // 2.5 dt lets two steps through and stops the third.
  Particles p;
  p.add(Kind::Fluid, Vec3(0, 0, 0), 1, 1, 7);
  SolverParams sp;
  sp.correction = false;
  sp.viscosity = ViscosityMethod::Off;
  sp.dt = 0.01;
  sp.max_speed = 2.5 * sp.dt;
  Solver s(sp);
  s.step(p);
  s.step(p);
  try {
    s.step(p);
    FAIL("no watchdog");
  } catch (const NumericalError& e) {
    // The core describes the state; the app's message adds the settings to change.
    const std::string core = e.what();
    CHECK_THAT(core, Catch::Contains("particle id 7 moves at speed 0.03"));
    CHECK_THAT(core, !Catch::Contains("watchdog.speed_factor") && !Catch::Contains("time.dt"));
    const std::string m = explain_failure(e);
    CHECK_THAT(m, Catch::Contains("particle id 7 moves at speed 0.03"));
    CHECK_THAT(m, Catch::Contains("after the viscosity and gravity stage of step 3"));
    CHECK_THAT(m, Catch::Contains("watchdog.speed_factor"));
    CHECK_THAT(m, Catch::Contains("likely fix: lower time.dt"));
    CHECK(e.step() == 3);
    CHECK(e.time() == Approx(0.03));
    CHECK(e.exit_code() == kExitNumerical);
  }
  // Off (0): only non-finite values stop it.
  sp.max_speed = 0;
  Solver free(sp);
  for (int k = 0; k < 100; ++k) free.step(p);
  CHECK(p.v[0].norm() > 1);
}

TEST_CASE("a watchdog stop writes the failing state beside the last good snapshot",
          "[solver][watchdog][app]") {
  // The film without viscosity or correction falls through its bed and
  // speeds up; at speed_factor 2 (2 u_s) the watchdog stops it at step 155.
  const fs::path out = fs::temp_directory_path() / "glacier_watchdog";
  fs::remove_all(out);
  const test::AppRun r = test::run_app(std::string(GLACIER_SOURCE_DIR) +
                                       "/configs/film.ini --quiet --set correction.enabled=false "
                                       "--set viscosity.method=off --set time.end=0.5 "
                                       "--set watchdog.speed_factor=2 --set output.dir=" +
                                       out.string());
  REQUIRE(r.exit_code >= 0);
  CHECK(r.exit_code == kExitNumerical);
  const std::string& msg = r.err;
  CHECK_THAT(msg, Catch::Contains("watchdog: particle id"));
  CHECK_THAT(msg, Catch::Contains("snapshot_failure.h5"));
  CHECK_THAT(msg, Catch::Contains("the last good snapshot is"));
  const SnapshotData bad = read_snapshot((out / "snapshot_failure.h5").string());
  const SnapshotData good = read_snapshot((out / "snapshot_000000.h5").string());
  CHECK(bad.meta.step > 1);
  CHECK(bad.particles.size() == good.particles.size());
  real fastest = 0;
  for (Index i = 0; i < bad.particles.size(); ++i)
    fastest = std::max(fastest, bad.particles.v[i].norm());
  CHECK(fastest > 2);  // the state that tripped it
  // The diagnostics hold every step before the failing one.
  std::ifstream csv(out / "diagnostics.csv");
  long rows = -1;
  for (std::string line; std::getline(csv, line);) ++rows;
  CHECK(rows == bad.meta.step - 1);
  // summary.json says so, with the step the run got to (the one before the failing one).
  {
    std::ifstream in(out / "summary.json");
    const std::string summary((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    CHECK_THAT(summary, Catch::Contains("\"status\": \"failed\"") &&
                            Catch::Contains("\"exit_code\": 4") &&
                            Catch::Contains("\"steps\": " + std::to_string(bad.meta.step - 1) +
                                            ",") &&
                            Catch::Contains("watchdog: particle id"));
  }
  // A successful rerun into the folder leaves no failure snapshot behind.
  const test::AppRun again = test::run_app(std::string(GLACIER_SOURCE_DIR) +
                                           "/configs/film.ini --quiet --overwrite --set "
                                           "time.end=0.01 --set output.dir=" +
                                           out.string());
  REQUIRE(again.exit_code >= 0);
  CHECK(again.exit_code == kExitOk);
  CHECK_FALSE(fs::exists(out / "snapshot_failure.h5"));
}

TEST_CASE("stages that are off leave their state untouched", "[solver]") {
  ColumnSetup c = column_setup();
  c.nx = c.ny = 4;
  c.nz = 4;
  Scene sc = make_test_column(c);
  sc.solver.correction = false;
  sc.solver.viscosity = ViscosityMethod::Off;
  Solver s(sc.solver);
  const StepStats st = s.step(sc.particles);
  CHECK(st.iterations == 0);
  CHECK(st.clusters == 0);
  for (Index i = 0; i < sc.particles.size(); ++i) {
    CHECK(sc.particles.cluster[i] == kNoCluster);
    if (sc.particles.kind[i] == Kind::Fluid)  // free fall, no correction
      CHECK(sc.particles.v[i].z() == Approx(-kColumnG * kColumnDt));
  }
}

TEST_CASE("a stage that is off holds no memory", "[solver]") {
  ColumnSetup c = column_setup();
  c.nx = c.ny = 4;
  c.nz = 4;
  for (int mask = 0; mask < 8; ++mask) {
    Scene sc = make_test_column(c);
    sc.solver.viscosity = (mask & 1) ? ViscosityMethod::Explicit : ViscosityMethod::Off;
    sc.solver.correction = (mask & 2) != 0;
    sc.solver.clusters = (mask & 4) != 0;
    sc.solver.cluster_epsilon = 1e-3;
    Solver s(sc.solver);
    for (int k = 0; k < 3; ++k) s.step(sc.particles);
    const SolverMemory m = s.memory();
    INFO("viscosity " << (mask & 1) << " correction " << (mask & 2) << " clusters " << (mask & 4));
    CHECK((m.viscosity > 0) == ((mask & 1) != 0));
    CHECK((m.correction > 0) == ((mask & 2) != 0));
    CHECK((m.clusters > 0) == ((mask & 4) != 0));
    CHECK(m.grid > 0);
  }
}

TEST_CASE("the last step's velocity is kept only where clusters read it", "[solver]") {
  for (bool clusters : {false, true}) {
    Particles p;
    std::uint64_t id = 0;
    add_lattice(p, Kind::Fluid, Vec3::Zero(), 4, 4, 4, 1, 1, id);
    p.keep_v_prev(!clusters);  // the opposite of what the solver needs
    SolverParams sp;
    sp.dt = 0.05;
    sp.nu = 0.1;
    sp.clusters = clusters;
    sp.cluster_epsilon = 1e-3;
    Solver s(sp);
    s.step(p);
    INFO("clusters " << clusters);
    CHECK(p.kept_v_prev == clusters);
    if (clusters) {
      CHECK(p.v_prev == p.v);  // the velocity at the end of the step
    } else {
      CHECK(p.v_prev.empty());
      CHECK(p.v_prev.capacity() == 0);
    }
  }
}

namespace {
// A cube of n^3 fluid particles at spacing 1 on a floor of boundary particles
// three layers thick, reaching three spacings past the cube on every side.
Particles block_on_floor(int n) {
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3::Zero(), n, n, n, 1, 1, id);
  add_lattice(p, Kind::Boundary, Vec3(-3, -3, -3), n + 6, n + 6, 3, 1, 1, id);
  return p;
}
}  // namespace

// A half list (ListSplit::half) holds only the pairs a fluid particle is
// forward of, which only the split passes read: a stage that reads a fluid
// particle's whole list (the clusters, the implicit viscosity) must get a
// whole one, holding every neighbour inside the support.
TEST_CASE("the list is half only where no stage reads whole fluid lists", "[solver]") {
  struct Case {
    const char* name;
    bool correction, clusters, implicit, paper_shift, split, half;
  };
  const Case cases[] = {{"correction, explicit viscosity", true, false, false, false, true, true},
                        {"with clusters", true, true, false, false, true, false},
                        {"with implicit viscosity", true, false, true, false, true, false},
                        {"the paper's shift", true, false, false, true, false, false},
                        {"no correction", false, false, false, false, false, false}};
  for (const Case& c : cases) {
    INFO(c.name);
    Particles p = block_on_floor(5);
    SolverParams sp;
    sp.dt = 0.05;
    sp.nu = 0.1;
    sp.correction = c.correction;
    sp.clusters = c.clusters;
    sp.cluster_epsilon = 1e-3;
    if (c.implicit) sp.viscosity = ViscosityMethod::Implicit;
    if (c.paper_shift) {
      sp.correction_params.method = CorrectionMethod::GradientShift;
      sp.correction_params.shift_weight = ShiftWeight::Paper;
    }
    Solver s(sp);
    for (int k = 0; k < 3; ++k) s.step(p);
    const NeighborList& nl = s.neighbor_list();
    REQUIRE(nl.split.on == c.split);
    REQUIRE(nl.split.half == c.half);
    // Every fluid particle's list holds every neighbour inside the support
    // unless it is half, where it holds about half of its fluid ones.
    GridSpec gs = s.grid().spec();
    gs.radius = s.kernel().support();
    NeighborGrid fresh(gs);
    fresh.build(p.x, Exec::Serial);
    std::size_t missing = 0, fluid_pairs = 0;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      const std::set<Index> listed(nl.neighbors(i), nl.neighbors(i) + nl.count(i));
      fresh.for_each_neighbor(p.x, i, [&](Index j, const Vec3&, real) {
        if (p.kind[j] == Kind::Fluid) ++fluid_pairs;
        if (!listed.count(j)) ++missing;
      });
    }
    REQUIRE(fluid_pairs > 1000);
    if (c.half) {
      CHECK(missing * 3 > fluid_pairs);  // the backward half of the fluid pairs
      CHECK(missing * 5 < 3 * fluid_pairs);
    } else {
      CHECK(missing == 0);
    }
  }
}

TEST_CASE("parallel_top2 gives the two largest values, a repeated maximum twice", "[solver]") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<real> u(0, 1);
  for (const Index n : {0, 1, 2, 255, 256, 257, 5000}) {
    for (const bool repeat_max : {false, true}) {
      INFO("n = " << n << (repeat_max ? ", the maximum twice" : ""));
      std::vector<real> v(static_cast<std::size_t>(n));
      for (real& x : v) x = u(rng);
      // The maximum again, in a different block of kBlock values.
      if (repeat_max && n > 1) v[0] = v[n - 1] = 2;
      std::vector<real> sorted = v;
      std::sort(sorted.begin(), sorted.end(), std::greater<real>());
      const real first = n > 0 ? sorted[0] : -1, second = n > 1 ? sorted[1] : -1;
      for (const Exec e : {Exec::Serial, Exec::Parallel}) {
        const auto [a, b] = parallel_top2(e, n, -1, [&](Index i) { return v[i]; });
        CHECK(a == first);
        CHECK(b == second);
      }
    }
  }
}

TEST_CASE("parallel_sum_max: the sum of parallel_sum to the bit, the maximum, f once each",
          "[solver]") {
  std::mt19937 rng(12);
  std::uniform_real_distribution<real> u(-1, 1);
  for (const Index n : {0, 1, 255, 256, 257, 5000}) {
    INFO("n = " << n);
    // Values of mixed sign and scale: a sum taken in another order would
    // round differently.
    std::vector<real> v(static_cast<std::size_t>(n));
    for (real& x : v) x = u(rng) * std::pow(10.0, 8 * u(rng));
    const IndexRange r{3, 3 + n};
    auto f = [&](Index i) { return v[static_cast<std::size_t>(i - 3)]; };
    const real max = n > 0 ? std::max(-7.0, *std::max_element(v.begin(), v.end())) : -7;
    for (const Exec e : {Exec::Serial, Exec::Parallel}) {
      std::vector<int> calls(static_cast<std::size_t>(n), 0);
      const auto [sum, m] = parallel_sum_max(e, r, -7, [&](Index i) {
        ++calls[static_cast<std::size_t>(i - 3)];
        return f(i);
      });
      CHECK(sum == parallel_sum(Exec::Serial, r, f));
      CHECK(m == max);
      CHECK(std::all_of(calls.begin(), calls.end(), [](int c) { return c == 1; }));
    }
  }
}

namespace {
// The list-reuse tests' two fluid particles on the x axis, at 0 and at
// `gap`, with x velocities u0 and u1, and their solver: h = 1 (support 2,
// skin 0.2), dt = 1, no gravity, no correction, no reordering.
Particles pair_on_x(real gap, real u0, real u1) {
  Particles p;
  p.add(Kind::Fluid, Vec3(0, 0, 0), 1, 1, 0);
  p.add(Kind::Fluid, Vec3(gap, 0, 0), 1, 1, 1);
  p.v[0] = Vec3(u0, 0, 0);
  p.v[1] = Vec3(u1, 0, 0);
  return p;
}
SolverParams drift_params() {
  SolverParams sp;
  sp.dt = 1;
  sp.gravity = Vec3::Zero();
  sp.correction = false;
  sp.sort_interval = 1000;
  return sp;
}
}  // namespace

TEST_CASE("a list is reused while the two largest moves since it was built fit in the skin",
          "[solver]") {
  // h = 1: support 2, skin 0.2, so the list holds the pairs within 2.2 where
  // it was built. Two particles start 2.21 apart, unlisted, and close in along
  // x at constant speed (no gravity, no viscosity, no correction).
  struct Case {
    const char* name;
    real u_a, u_b;     // each one's move per step, toward the other
    int rebuilt_step;  // the first step after the first that rebuilds
  };
  // Both moving 0.06 a step: after one step the moves sum to 0.12 (the list
  // serves; twice the largest move, 0.12 too, would also let it), after two
  // to 0.24 > 0.2, and the pair, now 1.97 apart, is inside the support.
  // One moving 0.16 a step, the other at rest: after one step 0.16 fits the
  // skin (twice the largest, 0.32, would rebuild), after two 0.32 does not.
  const Case cases[] = {{"both moving", 0.06, 0.06, 2}, {"one moving", 0.16, 0, 2}};
  for (const Case& c : cases) {
    INFO(c.name);
    Particles p = pair_on_x(2.21, c.u_a, -c.u_b);
    Solver s(drift_params());
    for (int k = 0; k < 4; ++k) {
      INFO("step " << k);
      const real d = (p.x[1] - p.x[0]).norm();  // where this step's list serves
      const StepStats st = s.step(p);
      CHECK(st.list_builds == (k == 0 || k == c.rebuilt_step ? 1 : 0));
      // Inside the support means listed, and a pair is listed both ways.
      const NeighborList& nl = s.neighbor_list();
      const bool listed = nl.count(0) == 1 && nl.count(1) == 1;
      if (d < s.kernel().support()) CHECK(listed);
    }
  }
}

TEST_CASE("past the skin a list serves while no particle that moved far has an unlisted neighbour",
          "[solver]") {
  // h = 1: support 2, skin 0.2. B starts 2.6 from A, unlisted, and closes in
  // 0.14 a step. From step 2 its move exceeds the skin, but the list still
  // holds every pair within the support (none) until step 5, when B is 1.90
  // from A: only then is the list built again. The top-two test alone would
  // build it every second step.
  Particles p = pair_on_x(2.6, 0, -0.14);
  Solver s(drift_params());
  for (int k = 0; k < 8; ++k) {
    INFO("step " << k);
    const real d = (p.x[1] - p.x[0]).norm();
    const StepStats st = s.step(p);
    CHECK(st.list_builds == (k == 0 || k == 5 ? 1 : 0));
    const NeighborList& nl = s.neighbor_list();
    const bool listed = nl.count(0) == 1 && nl.count(1) == 1;
    if (d < s.kernel().support()) CHECK(listed);
    if (k < 5) CHECK_FALSE(listed);
  }
}

TEST_CASE("the density a correction leaves serves the next step while it is current", "[solver]") {
  // A 6^3 block settling on a floor three layers thick.
  Particles p = block_on_floor(6);
  SolverParams sp;
  sp.dt = 0.05;
  sp.gravity = Vec3(0, 0, -1);
  sp.nu = 0.1;
  sp.sort_interval = 8;
  Solver s(sp);
  const int steps = 26;
  for (int k = 0; k < steps; ++k) {
    s.step(p);
    // The density held at the end of a step is the sum a density pass would
    // take over the same list at the same positions, to the bit (over the
    // split list, each pair once; ListSplit), and the sum over each
    // particle's own neighbours, found afresh, to rounding. (The solver's
    // list is a half one: a fluid particle's entries are not all of its
    // neighbours.)
    REQUIRE(s.neighbor_list().split.on);
    REQUIRE(s.neighbor_list().split.half);
    Particles q = p;
    compute_fluid_density(q, s.neighbor_list(), s.grid(), s.kernel(), Exec::Serial);
    NeighborGrid fresh(s.grid().spec());
    fresh.build(p.x, Exec::Serial);
    NeighborList whole;
    fresh.build_list(p.x, whole, Exec::Serial, &p.kind);
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      REQUIRE(p.rho[i] == q.rho[i]);
      REQUIRE(p.rho[i] == Approx(density_at(p, whole, fresh, s.kernel(), i)).epsilon(1e-13));
    }
  }
  // Summed afresh only after a reordering (steps 1, 9, 17, 25) or a rebuilt list.
  INFO("density passes " << s.density_passes());
  CHECK(s.density_passes() >= 4);
  CHECK(s.density_passes() < steps / 2);
  Index i = 0;
  while (p.kind[i] != Kind::Fluid) ++i;
  auto passes_of_one_step = [&] {
    const long before = s.density_passes();
    s.step(p);
    return s.density_passes() - before;
  };
  // Step 27 reuses it; a caller that moves a particle, or changes a density
  // or a mass, between steps makes the next step sum it afresh.
  CHECK(passes_of_one_step() == 0);
  p.x[i].x() += 1e-9;
  CHECK(passes_of_one_step() == 1);
  p.rho[i] *= 1.5;
  CHECK(passes_of_one_step() == 1);
  p.mass[i] *= 1.0000001;
  CHECK(passes_of_one_step() == 1);
  CHECK(passes_of_one_step() == 0);
}

TEST_CASE("a block moving as one forms one cluster that keeps its velocity", "[solver]") {
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3::Zero(), 5, 5, 5, 1, 1, id);
  for (auto& v : p.v) v = Vec3(0.3, -0.1, 0.05);
  p.v_prev = p.v;
  SolverParams sp;
  sp.dt = 0.1;
  sp.gravity = Vec3::Zero();
  sp.nu = 0.1;
  sp.clusters = true;
  sp.cluster_epsilon = 1e-3;
  Solver s(sp);
  StepStats st;
  for (int k = 0; k < 5; ++k) st = s.step(p);
  CHECK(st.clusters == 1);
  CHECK(st.largest_cluster == 125);
  CHECK(st.fluidized == 0);
  for (Index i = 0; i < p.size(); ++i) {
    CHECK(p.cluster[i] == 0);
    CHECK(p.cluster_size[i] == 125);
    CHECK((p.v[i] - Vec3(0.3, -0.1, 0.05)).norm() < 1e-12);
  }
  // A kick on one particle is shared by the whole rigid cluster: its velocity
  // moves by the kick over the cluster's particle count, and nothing fluidizes.
  p.v[0] += Vec3(0.0625, 0, 0);
  st = s.step(p);
  CHECK(st.fluidized == 0);
  CHECK(st.clusters == 1);
  for (Index i = 0; i < p.size(); ++i)
    CHECK((p.v[i] - Vec3(0.3 + 0.0625 / 125, -0.1, 0.05)).norm() < 1e-12);
}

TEST_CASE("a cluster driven into a wall breaks up at the contact and never enters it", "[solver]") {
  // A 5 x 5 x 5 block moving at 0.3 in +x towards a wall of three particle
  // layers, the first at x = 6, spanning y and z from -3 to 7.
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3::Zero(), 5, 5, 5, 1, 1, id);
  add_lattice(p, Kind::Boundary, Vec3(6, -3, -3), 3, 11, 11, 1, 1, id);
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) p.v[i] = Vec3(0.3, 0, 0);
  p.v_prev = p.v;
  SolverParams sp;
  sp.dt = 0.5;
  sp.gravity = Vec3::Zero();
  sp.nu = 0.01;
  sp.clusters = true;
  sp.cluster_epsilon = 1e-2;
  sp.correction_params.max_iterations = 200;
  Solver s(sp);
  // The closest a converged correction can let a centre come to the wall: a
  // lone particle facing it at distance d has density W(0) + sum over the wall
  // of W, which reaches rho0 = 1 at d_min; any closer and the wall alone
  // over-compresses it. Found by bisection on that sum.
  const CubicSpline W(1);
  auto lone_density = [&](real d) {
    real rho = W.W(0);
    for (Index i = 0; i < p.size(); ++i)
      if (p.kind[i] == Kind::Boundary) rho += W.W((p.x[i] - Vec3(6 - d, 2, 2)).norm());
    return rho;
  };
  real lo = 0, hi = 1;
  for (int k = 0; k < 50; ++k) (lone_density(0.5 * (lo + hi)) > 1 ? lo : hi) = 0.5 * (lo + hi);
  const real d_min = hi;
  REQUIRE(d_min > 0.2);
  REQUIRE(d_min < 0.4);
  Index fluidized = 0;
  real deepest = -1e9;
  bool converged = true;
  for (int k = 0; k < 40; ++k) {
    const StepStats st = s.step(p);
    fluidized += st.fluidized;
    converged = converged && st.converged;
    for (Index i = 0; i < p.size(); ++i) {
      const Vec3& x = p.x[i];
      const bool facing = x.y() > -2.5 && x.y() < 6.5 && x.z() > -2.5 && x.z() < 6.5;
      if (p.kind[i] == Kind::Fluid && facing) deepest = std::max(deepest, x.x());
    }
  }
  INFO("deepest fluid centre " << deepest << ", bound " << 6 - d_min << ", particles fluidized "
                               << fluidized);
  CHECK(converged);
  CHECK(fluidized > 0);        // the contact broke the cluster
  CHECK(deepest < 6 - d_min);  // and no centre came closer than a converged correction allows
}

namespace {
struct ColumnResult {
  real max_speed = 0;  ///< the largest speed at the last step
  real peak_speed = 0;   ///< the largest speed over the run, and its step
  int peak_step = 0;
  real late_peak = 0;  ///< the largest speed over the second half of the run
  real worst_error = 0;
  bool inside_wall = false;
  real wall_sink = 0;  ///< drop of the mean height of fluid beside the side walls
};

// Mean height of the fluid within one spacing of a side wall.
real wall_band_height(const Particles& p, const ColumnSetup& c) {
  const real s = c.spacing;
  real sum = 0;
  int n = 0;
  for (Index i = 0; i < p.size(); ++i) {
    const Vec3& x = p.x[i];
    if (p.kind[i] != Kind::Fluid) continue;
    if (x.x() < s || x.y() < s || x.x() > (c.nx - 1) * s || x.y() > (c.ny - 1) * s) {
      sum += x.z();
      ++n;
    }
  }
  return n ? sum / n : 0;
}

ColumnResult run_column(Scene& sc, const ColumnSetup& c, bool side_walls) {
  ColumnResult r;
  const real s = c.spacing;
  const real band0 = wall_band_height(sc.particles, c);
  run_scene(sc, nullptr, 0, [&](const Solver& solver, const Particles& p, const StepStats& st) {
    r.max_speed = st.max_speed;
    if (st.max_speed > r.peak_speed) {
      r.peak_speed = st.max_speed;
      r.peak_step = solver.step_count();
    }
    if (solver.step_count() > kColumnSteps / 2) r.late_peak = std::max(r.late_peak, st.max_speed);
    r.worst_error = std::max(r.worst_error, st.final_max_density_error);
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      const Vec3& x = p.x[i];
      // The wall surfaces lie half a spacing outside the outermost fluid layer.
      bool out = x.z() < 0;
      if (side_walls) out = out || x.x() < 0 || x.y() < 0 || x.x() > c.nx * s || x.y() > c.ny * s;
      r.inside_wall = r.inside_wall || out;
    }
  });
  r.wall_sink = band0 - wall_band_height(sc.particles, c);
  return r;
}

// The settings under which a column stays at rest at every step
// (configs/column_at_rest.ini, docs/validation.md): the walls' lambda fitted linearly
// (every fluid particle feels the walls), gravity ramped in over t = 5 (100
// steps), and a correction converged to 1e-6, so that the compression the
// clamp leaves unresisted is 1e-6, not 1e-3. Chebyshev acceleration keeps
// that to about 95 iterations a step.
void set_at_rest(SolverParams& sp) {
  sp.gravity_ramp = 5;
  sp.correction_params.wall_lambda = WallLambda::Linear;
  sp.correction_params.tolerance = 1e-6;
  sp.correction_params.chebyshev_rho = 0.98;
  sp.correction_params.max_iterations = 300;
}

Scene make_floor_column(const ColumnSetup& c) {
  Scene sc;
  std::uint64_t id = 0;
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5, 0.5, 0.5), c.nx, c.ny, c.nz, 1, 1, id);
  add_lattice(sc.particles, Kind::Boundary, Vec3(0.5, 0.5, -2.5), c.nx, c.ny, 3, 1, 1, id);
  sc.solver.h = 1;
  sc.solver.nu = kColumnNu;
  sc.solver.dt = kColumnDt;
  sc.solver.gravity = Vec3(0, 0, -kColumnG);
  sc.solver.periodic = {true, true, false};
  sc.solver.domain_hi = Vec3(c.nx, c.ny, 0);
  sc.end_time = kColumnDt * kColumnSteps;
  return sc;
}
}  // namespace

TEST_CASE("hydrostatic column under a free surface stays at rest", "[solver][physics][slow]") {
  // 8 x 8 x 20 fluid on a three-layer floor, periodic sideways, g = 1, nu = 1,
  // dt = 0.05, 200 steps, the default settings.
  const ColumnSetup c = column_setup();
  Scene sc = make_floor_column(c);
  const ColumnResult r = run_column(sc, c, false);
  const real scale = std::sqrt(kColumnG * c.nz);
  INFO("max speed " << r.max_speed << " = " << r.max_speed / scale << " sqrt(gH); peak "
                     << r.peak_speed / scale << " at step " << r.peak_step << ", late peak "
                     << r.late_peak / scale);
  // Measured (2026-12-24): 0.20e-3 sqrt(gH) at the last step, 0.21e-3 at
  // most over steps 101-200, and 2.37e-2 at step 3: the start-up, in which
  // the column falls until it is compressed by the correction's tolerance
  // (docs/validation.md). Each bound is about twice its measurement.
  CHECK(r.max_speed < 1e-3 * scale);
  CHECK(r.late_peak < 5e-4 * scale);
  CHECK(r.peak_speed < 5e-2 * scale);
  CHECK(r.worst_error <= sc.solver.correction_params.tolerance);
  CHECK_FALSE(r.inside_wall);
}

TEST_CASE("hydrostatic column in a closed-sided box", "[solver][physics][slow]") {
  // The same column between side walls. Side walls leave a slow motion near
  // the free surface at the walls (docs/validation.md): bound 1e-2 sqrt(gH),
  // measured 0.50e-2 at step 200. The fluid along the walls must not sink (a
  // wall that gives it too little support lowers it by 0.24 spacings in 200
  // steps; measured here 0.017).
  const ColumnSetup c = column_setup();
  Scene sc = make_test_column(c);
  const ColumnResult r = run_column(sc, c, true);
  const real scale = std::sqrt(kColumnG * c.nz);
  INFO("max speed " << r.max_speed << " = " << r.max_speed / scale << " sqrt(gH); wall band sank "
                    << r.wall_sink << "; peak " << r.peak_speed / scale << " at step "
                    << r.peak_step << ", late peak " << r.late_peak / scale);
  // Measured (2026-12-24): 0.50e-2 sqrt(gH) at the last step, 1.98e-2 at
  // most over steps 101-200 (the motion beside the walls comes and goes),
  // 2.49e-2 at step 3. Each bound is about twice its measurement.
  CHECK(r.max_speed < 1e-2 * scale);
  CHECK(r.late_peak < 4e-2 * scale);
  CHECK(r.peak_speed < 5e-2 * scale);
  CHECK(std::abs(r.wall_sink) < 0.1 * c.spacing);
  CHECK(r.worst_error <= sc.solver.correction_params.tolerance);
  CHECK_FALSE(r.inside_wall);
}

TEST_CASE("a column at rest stays within 1e-3 sqrt(gH) at every step on a floor and in a box",
          "[solver][physics][slow]") {
  // The largest fluid speed of each of the 200 steps, the 100 of the ramp
  // included, under set_at_rest. Measured (2026-12-24), in sqrt(gH): floor
  // only 7.8e-4 at step 9 (the column settles by 1e-6 while gravity rises)
  // and 2.3e-7 over steps 101-200; boxed 9.16e-4 at step 88 and 8.6e-4 over
  // steps 101-200, the fluid beside the walls. The bound is the one the
  // column is asked to meet, 1e-3: 9 % above the boxed measurement, and the
  // default walls (the test above) give 2e-2. The walls' fit is what holds
  // it: with the Shepard walls and these settings the boxed column reaches
  // 2e-2 again (docs/validation.md).
  const ColumnSetup c = column_setup();
  const real scale = std::sqrt(kColumnG * c.nz);
  for (const bool box : {false, true}) {
    Scene sc = box ? make_test_column(c) : make_floor_column(c);
    set_at_rest(sc.solver);
    const ColumnResult r = run_column(sc, c, box);
    INFO((box ? "boxed" : "floor only") << ": peak " << r.peak_speed / scale << " sqrt(gH) at step "
                                        << r.peak_step << ", over steps 101-200 "
                                        << r.late_peak / scale << ", wall band sank "
                                        << r.wall_sink);
    CHECK(r.peak_speed < 1e-3 * scale);
    CHECK(r.worst_error <= sc.solver.correction_params.tolerance);
    CHECK_FALSE(r.inside_wall);
    if (box) CHECK(std::abs(r.wall_sink) < 2e-3 * c.spacing);  // measured 5.9e-4
  }
}

TEST_CASE("the column's config holds the at-rest settings, and the new keys are checked",
          "[solver][config]") {
  const std::string dir = std::string(GLACIER_SOURCE_DIR) + "/configs/";
  const Scene sc = make_scene(load_config(dir + "column_at_rest.ini", {}));
  SolverParams rest;
  set_at_rest(rest);
  const CorrectionParams& cp = sc.solver.correction_params;
  CHECK(sc.solver.gravity_ramp == rest.gravity_ramp);
  CHECK(cp.wall_lambda == rest.correction_params.wall_lambda);
  CHECK(cp.tolerance == rest.correction_params.tolerance);
  CHECK(cp.chebyshev_rho == rest.correction_params.chebyshev_rho);
  CHECK(cp.max_iterations == rest.correction_params.max_iterations);
  auto fails = [&](const std::string& file, const std::vector<std::string>& sets) {
    return config_error(dir + file, sets);
  };
  CHECK_THAT(fails("glen_slab.ini", {"physics.gravity_ramp=1"}),
             Catch::Contains("command line: physics.gravity_ramp = 1 is not used with "
                             "physics.regime = stokes"));
  const std::string rest_ini = "column_at_rest.ini";
  CHECK_THAT(fails(rest_ini, {"physics.gravity_ramp=-1"}), Catch::Contains("physics.gravity_ramp"));
  CHECK_THAT(
      fails(rest_ini, {"correction.method=gradient_shift", "correction.shift_weight=paper"}),
      Catch::Contains("configs/column_at_rest.ini:16: correction.wall_lambda = linear is not used "
                      "by correction.shift_weight = paper"));
  CHECK_THAT(fails(rest_ini, {"correction.wall_lambda=mirror"}),
             Catch::Contains("correction.wall_lambda") && Catch::Contains("shepard"));
}

TEST_CASE("the extrapolated walls and the Morris regularization reach the solver where they act",
          "[solver][config]") {
  const std::string dir = std::string(GLACIER_SOURCE_DIR) + "/configs/";
  const std::vector<std::string> consistent{"physics.wall_velocity=extrapolated",
                                            "viscosity.regularization=1e-6"};
  const Scene film = make_scene(load_config(dir + "film.ini", consistent));
  CHECK(film.solver.wall_velocity == WallVelocity::Extrapolated);
  CHECK(film.solver.morris_regularization == 1e-6);
  REQUIRE(film.solver.wall_planes.size() == 1);
  CHECK(film.solver.wall_planes[0].normal == Vec3(0, 0, 1));
  const Scene column = make_scene(load_config(dir + "column.ini", consistent));
  CHECK(column.solver.wall_planes.size() == 5);
  // The shipped defaults: Adami's mirror and Morris's 0.01.
  const Scene plain = make_scene(load_config(dir + "film.ini", {}));
  CHECK(plain.solver.wall_velocity == WallVelocity::Mirrored);
  CHECK(plain.solver.morris_regularization == 0.01);
  auto fails = [&](const std::string& file, const std::vector<std::string>& sets) {
    return config_error(dir + file, sets);
  };
  const std::string head =
      "command line: physics.wall_velocity = extrapolated is not supported with ";
  CHECK_THAT(fails("film.ini", {consistent[0], "viscosity.method=implicit"}),
             Catch::Contains(head + "viscosity.method = implicit") &&
                 Catch::Contains("allowed here: mirrored, own"));
  CHECK_THAT(fails("obstacle_slope.ini", {consistent[0]}),
             Catch::Contains(head + "scene.type = obstacle_slope"));
  CHECK_THAT(fails("glen_slab.ini", {consistent[0]}),
             Catch::Contains(head + "physics.regime = stokes"));
  CHECK_THAT(fails("dam_break.ini", {consistent[0]}),
             Catch::Contains(head + "scene.type = dam_break"));
  CHECK_THAT(fails("column.ini", {consistent[0], "viscosity.method=implicit"}),
             Catch::Contains(head + "viscosity.method = implicit"));
  CHECK_THAT(fails("film.ini", {consistent[0], "friction.law=linear", "friction.speed=1"}),
             Catch::Contains(head + "friction.law = linear"));
  CHECK_THAT(fails("ismip_hom_b.ini", {consistent[0]}),
             Catch::Contains(head + "a bed built in columns (bed.wavelength > 0)"));
  // The regularization reaches both viscous steps: a step from the same start differs.
  for (const char* method : {"viscosity.method=explicit", "viscosity.method=implicit"}) {
    auto first_step = [&](const char* reg) {
      Scene sc = make_scene(load_config(dir + "film.ini", {method, reg, "time.end=0.01"}));
      run_scene(sc, nullptr);
      return sc.particles.v;
    };
    const std::vector<Vec3> a = first_step("viscosity.regularization=0.01");
    const std::vector<Vec3> b = first_step("viscosity.regularization=1e-6");
    real diff = 0;
    for (std::size_t i = 0; i < a.size(); ++i) diff = std::max(diff, (a[i] - b[i]).norm());
    INFO(method);
    CHECK(diff > 1e-6);
  }
  CHECK_THAT(fails("film.ini", {"viscosity.regularization=0"}),
             Catch::Contains("viscosity.regularization = \"0\" is out of range; allowed: (0, 1]"));
}

TEST_CASE("Newtonian film on an incline reaches the analytic profile", "[solver][physics]") {
  // 10 particles across the depth 1, 6 x 6 periodic cross-section,
  // g sin(alpha) = 2 with alpha = 10 deg, nu = 1 (u_s = 1), dt = 0.9 x the
  // explicit limit, t = 2.5 (~6 decay times of the slowest mode). Measured
  // relative L2 error 0.346 % and the top layer 0.51 % slow (2026-12-24);
  // the bounds, 0.7 % and 1 %, are twice that, so a 1 % regression fails.
  const FilmSetup f = film_setup();
  Scene sc = make_film(f, film_solver(f), 2.5);
  const RunSummary sum = run_scene(sc, nullptr);
  const FilmProfile prof = measure_film(sc.particles, f, sc.solver);
  INFO("relative L2 error " << prof.rel_l2 << " after " << sum.steps << " steps");
  CHECK(prof.rel_l2 < 0.007);
  CHECK(prof.z.size() == 10u);
  CHECK(sum.worst_density_error <= sc.solver.correction_params.tolerance);
  // The top layer's speed within 1 % of the analytic one at its height.
  CHECK(prof.u.back() == Approx(film_velocity(f, sc.solver, prof.z.back())).epsilon(0.01));
}

// The film at h = 2 spacings, where the cubic spline's lattice sums are the
// continuum's (docs/model.md §1.5), with the walls extrapolated and the
// Morris regularization at 1e-6 (docs/validation.md, the film's error against
// resolution; scripts/film_resolution.py runs the same on one thread).
// Measured on 2026-12-24: relative L2 error 0.975 % at 10 layers and 0.383 %
// at 15, order 2.3; the bed layer 5.2 % fast at 15 layers. Asserted: at most
// twice each, and order 1 at least. The other settings at 15 layers fail a
// bound: shipped 1.27 %, walls alone 1.27 %, regularization alone 0.46 % with
// the bed layer 16 % fast.
TEST_CASE("the film at h = 2 spacings converges at order 1 at least with consistent walls",
          "[solver][physics][slow]") {
  const std::string ini = std::string(GLACIER_SOURCE_DIR) + "/configs/film.ini";
  auto run = [&](int layers) {
    const real s = real(1) / layers, dt = 0.9 * 0.125 * (2 * s) * (2 * s);
    char spacing[48], step[48];
    std::snprintf(spacing, sizeof spacing, "scene.spacing=%.12g", s);
    std::snprintf(step, sizeof step, "time.dt=%.12g", dt);
    const SceneParams sp = scene_params(load_config(
        ini, {"scene.layers=" + std::to_string(layers), spacing, step, "scene.width=10",
              "scene.wall_layers=4", "kernel.h_factor=2", "time.end=4", "correction.omega=0.1",
              "output.snapshots=false", "physics.wall_velocity=extrapolated",
              "viscosity.regularization=1e-6"}));
    Scene sc = build_scene(sp);
    run_scene(sc, nullptr);
    return measure_film(sc.particles, std::get<FilmSetup>(sp.geometry), sc.solver);
  };
  const FilmProfile p10 = run(10), p15 = run(15);
  const real e10 = p10.rel_l2, e15 = p15.rel_l2;
  REQUIRE(!p15.u.empty());
  const real bed = p15.u.front() / p15.u_exact.front() - 1;
  INFO("relative L2 error " << e10 << " at 10 layers, " << e15 << " at 15; bed layer " << bed);
  CHECK(e10 < 0.0195);
  CHECK(e15 < 0.0077);
  CHECK(std::log(e10 / e15) / std::log(1.5) >= 1);
  CHECK(std::abs(bed) < 0.104);
}

// The collapse of a water column of width a and height 2a on a dry floor
// (configs/martin_moyce.ini, docs/model.md §2.6, a / spacing = 20) against the
// front Martin & Moyce (1952) measured (docs/data/martin_moyce_1952.csv).
// Measured on 2026-12-24 (docs/validation.md): the model's front moves at
// dZ/dT = 1.35 over 1.5 <= T <= 3 (its fronts at every step), the
// experiment's at 1.27 (both widths' points in 1.2 <= T <= 3.4), 6 % apart:
// asserted within 12 %. It leads the
// measured points by 11-18 %: the experiment lags by 0.16-0.28 in T (0.24 on
// average), by as much at its first points (T = 0.84) as later, and the same
// at a / spacing = 30 and 40. The model does not explain that lag; it is a
// change detector here: 0.1-0.4 at every point in 1 <= T <= 3, 0.18-0.30 on
// average.
TEST_CASE("the collapse of a water column runs at Martin & Moyce's measured front speed",
          "[solver][slow]") {
  constexpr real a = 0.05715, g = 9.81;
  Scene sc = make_scene(load_config(std::string(GLACIER_SOURCE_DIR) + "/configs/martin_moyce.ini",
                                    {"output.snapshots=false"}));
  const real half = 0.5 * sc.spacing;
  std::vector<real> T, Z;
  T.push_back(0);
  Z.push_back(1);
  run_scene(sc, nullptr, 0, [&](const Solver& s, const Particles& p, const StepStats&) {
    T.push_back(s.time() * std::sqrt(2 * g / a));
    Z.push_back((surge_front(p, 0.2 * a) + half) / a);
  });
  REQUIRE(T.back() > 3.4);
  // The time at which the model's front first reached z.
  auto model_time = [&](real z) {
    std::size_t k = 1;
    while (k < Z.size() && Z[k] < z) ++k;
    REQUIRE(k < Z.size());
    return T[k - 1] + (T[k] - T[k - 1]) * (z - Z[k - 1]) / (Z[k] - Z[k - 1]);
  };
  // The measured points.
  std::ifstream in(std::string(GLACIER_SOURCE_DIR) + "/docs/data/martin_moyce_1952.csv");
  REQUIRE(in);
  std::vector<std::array<real, 3>> pts;  // a [in], T, Z
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#' || line[0] == 'a') continue;
    std::array<real, 3> v{};
    REQUIRE(std::sscanf(line.c_str(), "%lf,%lf,%lf", &v[0], &v[1], &v[2]) == 3);
    pts.push_back(v);
  }
  REQUIRE(pts.size() == 25);
  // Least-squares slopes dZ/dT: the model's over 1.5 <= T <= 3, the
  // experiment's over its points in 1.2 <= T <= 3.4.
  auto slope = [](const std::vector<real>& x, const std::vector<real>& y) {
    const auto n = static_cast<real>(x.size());
    real sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (std::size_t k = 0; k < x.size(); ++k)
      sx += x[k], sy += y[k], sxx += x[k] * x[k], sxy += x[k] * y[k];
    return (n * sxy - sx * sy) / (n * sxx - sx * sx);
  };
  std::vector<real> mt, mz, et, ez;
  for (std::size_t k = 0; k < T.size(); ++k)
    if (T[k] >= 1.5 && T[k] <= 3) mt.push_back(T[k]), mz.push_back(Z[k]);
  for (const auto& v : pts)
    if (v[1] >= 1.2 && v[1] <= 3.4) et.push_back(v[1]), ez.push_back(v[2]);
  REQUIRE(et.size() == 8);
  CHECK(slope(mt, mz) == Approx(slope(et, ez)).epsilon(0.12));
  int compared = 0;
  real lag_sum = 0;
  for (const auto& v : pts) {
    if (v[1] < 1 || v[1] > 3) continue;
    const real lag = v[1] - model_time(v[2]);
    INFO("a = " << v[0] << " in, T = " << v[1] << ", Z = " << v[2] << ": lag " << lag);
    CHECK(lag > 0.1);
    CHECK(lag < 0.4);
    lag_sum += lag;
    ++compared;
  }
  REQUIRE(compared == 7);
  CHECK(lag_sum / compared > 0.18);
  CHECK(lag_sum / compared < 0.30);
}
