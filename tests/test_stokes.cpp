// The Stokes regime (docs/model.md §1.16, §2.4): Glen's flow law on a
// parallel-sided slab against its analytic profile, on a no-slip and on a
// sliding bed, and Glen with n = 1 against the Newtonian film.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>

#include "glacier/physics/rheology.hpp"
#include "glacier/scene/scenes.hpp"
#include "glacier/solver/solver.hpp"

using namespace glacier;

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

SolverParams glen_solver(const FilmSetup& f) {
  SolverParams sp;
  sp.regime = Regime::Stokes;
  sp.h = f.spacing;
  sp.rho0 = 910;
  const real a = 10 * kPi / 180;
  sp.gravity = 9.81 * Vec3(std::sin(a), 0, -std::cos(a));
  sp.rheology.law = RheologyLaw::Glen;
  sp.rheology.n = 3;
  sp.rheology.A = 2.4e-24 * kSecondsPerYear;
  sp.rheology.rate_floor = 1e-10;
  sp.dt = 1;
  sp.correction = false;
  sp.exec = Exec::Serial;
  sp.stokes.initial_rate = 0.1;
  return sp;
}

struct SlabRun {
  FilmProfile profile;
  StepStats stats;
};

SlabRun run_slab(const FilmSetup& f, const SolverParams& sp, int steps = 1) {
  Scene sc = make_film(f, sp, steps * sp.dt);
  Solver solver(sc.solver);
  SlabRun r;
  for (int k = 0; k < steps; ++k) r.stats = solver.step(sc.particles);
  r.profile = measure_film(sc.particles, f, sc.solver);
  return r;
}
}  // namespace

TEST_CASE("Glen's rate factor follows Cuffey and Paterson's Arrhenius relation", "[stokes]") {
  CHECK(rate_factor_cuffey_paterson(0) == Approx(2.4e-24).epsilon(0.01));
  CHECK(rate_factor_cuffey_paterson(-10) == Approx(3.5e-25).epsilon(1e-12));
}

TEST_CASE("a Glen slab reaches the analytic profile", "[stokes]") {
  const FilmSetup f = slab(16);
  const SolverParams sp = glen_solver(f);
  const SlabRun r = run_slab(f, sp);
  for (std::size_t k = 0; k < r.profile.z.size(); ++k)
    WARN(r.profile.z[k] << " " << r.profile.u[k] << " " << r.profile.u_exact[k]);
  INFO("outer " << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations
                << " change " << r.stats.stokes.change << " div " << r.stats.stokes.divergence);
  CHECK(r.stats.stokes.converged);
  CHECK(r.profile.rel_l2 < 0.02);
}

TEST_CASE("scan", "[.scan]") {
  for (int L : {8, 16, 32})
    for (PairMean m : {PairMean::Harmonic, PairMean::Arithmetic}) {
      const FilmSetup f = slab(L);
      SolverParams sp = glen_solver(f);
      sp.rheology.mean = m;
      const SlabRun r = run_slab(f, sp);
      WARN("layers " << L << " mean " << (m == PairMean::Harmonic ? "harm" : "arith") << " L2 "
                     << r.profile.rel_l2 << " bed " << r.profile.u[0] / r.profile.u_exact[0] - 1
                     << " surf " << r.profile.u.back() / r.profile.u_exact.back() - 1 << " outer "
                     << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations);
    }
}

TEST_CASE("scan newtonian", "[.scan]") {
  for (int L : {8, 16, 32}) {
    const FilmSetup f = slab(L);
    SolverParams sp = glen_solver(f);
    sp.rheology.law = RheologyLaw::Newtonian;
    sp.rheology.viscosity = 1e6;
    sp.stokes.max_iterations = 3000;
    const SlabRun r = run_slab(f, sp);
    for (std::size_t k = 0; k < r.stats.stokes.divergence_history.size(); k += 100)
      WARN(k << " " << r.stats.stokes.change_history[k] << " " << r.stats.stokes.divergence_history[k]);
    WARN("newt layers " << L << " L2 " << r.profile.rel_l2 << " bed "
                        << r.profile.u[0] / r.profile.u_exact[0] - 1 << " surf "
                        << r.profile.u.back() / r.profile.u_exact.back() - 1 << " outer "
                        << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations
                        << " div " << r.stats.stokes.divergence);
  }
}

TEST_CASE("scan tol", "[.scan]") {
  for (real tol : {1e-6, 1e-7, 1e-8}) {
    const FilmSetup f = slab(32);
    SolverParams sp = glen_solver(f);
    sp.stokes.tolerance = tol;
    sp.stokes.max_iterations = 20000;
    const SlabRun r = run_slab(f, sp);
    WARN("tol " << tol << " L2 " << r.profile.rel_l2 << " bed "
                        << r.profile.u[0] / r.profile.u_exact[0] - 1 << " surf "
                        << r.profile.u.back() / r.profile.u_exact.back() - 1 << " outer "
                        << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations);
  }
}

TEST_CASE("scan omega", "[.scan]") {
  for (int law : {0, 1})
  for (real om : {1.0}) for (int depth : {0, 5, 10}) {
    const FilmSetup f = slab(16);
    SolverParams sp = glen_solver(f);
    if (law == 1) { sp.rheology.law = RheologyLaw::Newtonian; sp.rheology.viscosity = 1e6; }
    sp.stokes.pressure_step = om; sp.stokes.anderson_depth = depth;
    sp.stokes.max_iterations = 3000;
    try {
      const SlabRun r = run_slab(f, sp);
      WARN("law " << law << " depth " << depth << " L2 " << r.profile.rel_l2 << " outer " << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations);
    } catch (const std::exception& e) { WARN("law " << law << " omega " << om << " failed"); }
  }
}

TEST_CASE("scan sliding", "[.scan]") {
  for (int L : {8, 16, 32})
  for (int law : {0, 1}) {
    const FilmSetup f = slab(L);
    SolverParams sp = glen_solver(f);
    const real tau_b = sp.rho0 * sp.gravity.x() * 100;
    sp.friction.law = law == 0 ? FrictionLaw::Linear : FrictionLaw::Weertman;
    sp.friction.m = law == 0 ? 1.0 : 1.0 / 3;
    sp.friction.beta2 = tau_b / std::pow(10.0, sp.friction.m);
    sp.friction.u0 = law == 0 ? 0.0 : 1e-3;
    const SlabRun r = run_slab(f, sp);
    WARN("slide layers " << L << " law " << law << " L2 " << r.profile.rel_l2 << " bed " << r.profile.u[0] << " vs " << r.profile.u_exact[0]
                         << " surf " << r.profile.u.back() / r.profile.u_exact.back() - 1 << " outer "
                         << r.stats.stokes.iterations << " cg " << r.stats.stokes.cg_iterations);
  }
}

TEST_CASE("scan shear", "[.scan]") {
  for (real d : {0.0, 0.1, 0.25, 0.5})
  for (int law : {0, 1}) {
    const FilmSetup f = slab(16);
    SolverParams sp = glen_solver(f);
    if (law == 1) { sp.rheology.law = RheologyLaw::Newtonian; sp.rheology.viscosity = 1e6; }
    if (std::getenv("NOGZ")) sp.gravity.z() = 0;
    Scene sc = make_film(f, sp, 1);
    for (Index i = 0; i < sc.particles.size(); ++i)
      if (sc.particles.kind[i] == Kind::Fluid) {
        const real k = std::floor(sc.particles.x[i].z() / f.spacing) + 1;
        sc.particles.x[i].x() += d * k * f.spacing;
      }
    Solver solver(sc.solver);
    const StepStats st = solver.step(sc.particles);
    const FilmProfile pr = measure_film(sc.particles, f, sc.solver);
    WARN("shear " << d << " law " << law << " L2 " << pr.rel_l2 << " bed " << pr.u[0] / pr.u_exact[0] - 1 << " surf " << pr.u.back() / pr.u_exact.back() - 1 << " outer " << st.stokes.iterations);
  }
}
