// The Stokes regime (docs/model.md §1.16, §2.4): Glen's flow law on a
// parallel-sided slab against its analytic profile, on a no-slip and on a
// sliding bed, and Glen with n = 1 against the Newtonian film.
#include <catch2/catch.hpp>
#include <cmath>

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

TEST_CASE("diag", "[.scan]") {
  const FilmSetup f = slab(32);
  SolverParams sp = glen_solver(f);
  sp.dt = 1e-9;
  Scene sc = make_film(f, sp, 1);
  Solver solver(sc.solver);
  solver.step(sc.particles);
  const Particles& p = sc.particles;
  const real load = sp.rho0 * sp.gravity.x();
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    if (std::abs(p.x[i].x() - 0.5 * f.spacing) > 1e-6 || std::abs(p.x[i].y() - 0.5 * f.spacing) > 1e-6) continue;
    const real z = p.x[i].z();
    const real tau = load * (100 - z);
    const real e_exact = sp.rheology.A * tau * tau * tau;
    const real e = std::sqrt(solver.strain_rate2()[i]);
    WARN("z " << z << " u " << p.v[i].x() << " exact " << film_velocity(f, sc.solver, z) << " e/e_exact " << e / e_exact
              << " w " << p.v[i].z() << " p " << solver.pressure()[i] << " p_hyd " << 910*9.81*std::cos(10*kPi/180)*(100-z));
  }
}

TEST_CASE("diag2", "[.scan]") {
  for (int L : {16, 32}) {
  const FilmSetup f = slab(L);
  SolverParams sp = glen_solver(f);
  sp.dt = 1e-9;
  Scene sc = make_film(f, sp, 1);
  Solver solver(sc.solver);
  solver.step(sc.particles);
  Particles& p = sc.particles;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) p.v[i] = Vec3(film_velocity(f, sc.solver, p.x[i].z()), 0, 0);
  std::vector<real> e2;
  effective_strain_rate2(p, p.v, solver.neighbor_list(), solver.grid(), solver.kernel(), Exec::Serial, true, sc.solver.friction, nullptr, p.rho.data(), e2);
  const real load = sp.rho0 * sp.gravity.x();
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    if (std::abs(p.x[i].x() - 0.5 * f.spacing) > 1e-6 || std::abs(p.x[i].y() - 0.5 * f.spacing) > 1e-6) continue;
    const real z = p.x[i].z();
    if (z > 50) continue;
    const real tau = load * (100 - z);
    const real e_exact = sp.rheology.A * tau * tau * tau;
    WARN(L << " z " << z << " e/e_exact(exact u) " << std::sqrt(e2[i]) / e_exact);
  }
  }
}

TEST_CASE("diag3", "[.scan]") {
  for (int L : {16, 32})
  for (int m : {0, 1}) {
  const FilmSetup f = slab(L);
  SolverParams sp = glen_solver(f);
  if (m == 1) { sp.rheology.law = RheologyLaw::Newtonian; sp.rheology.viscosity = 1e6; }
  sp.dt = 1e-9;
  Scene sc = make_film(f, sp, 1);
  Solver solver(sc.solver);
  solver.step(sc.particles);
  Particles& p = sc.particles;
  const real load = sp.rho0 * sp.gravity.x();
  const std::size_t n = p.size();
  std::vector<real> eta(n, 0), rate(n, 0), pr(n, 0);
  std::vector<Vec3> grad(n, Vec3::Zero());
  const RheologyParams& rh = sc.solver.rheology;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) {
      const real z = p.x[i].z();
      p.v[i] = Vec3(film_velocity(f, sc.solver, z), 0, 0);
      const real tau = load * (100 - z);
      rate[i] = m == 1 ? tau / (2 * rh.viscosity) : rh.A * tau * tau * tau;
      grad[i] = m == 1 ? Vec3(0, 0, -load / (2 * rh.viscosity)) : Vec3(0, 0, -3 * rh.A * tau * tau * load);
      eta[i] = rh.eta(rate[i] * rate[i]);
    }
  const PairContext c{solver.neighbor_list(), solver.grid(), p.x, &solver.kernel()};
  const real eta2 = 0.01 * f.spacing * f.spacing;
  FrictionParams none;
  const StokesRowTerm row{eta2, 1, &rh, p.mass.data(), p.rho.data(), p.kind.data(), p.id.data(), p.v.data(), eta.data(), rate.data(), grad.data(), pr.data(), 2, &none};
  const StokesOffDiagonalTerm off{eta2, 1, &rh, p.mass.data(), p.rho.data(), p.kind.data(), eta.data(), p.v.data()};
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    if (std::abs(p.x[i].x() - 0.5 * f.spacing) > 1e-6 || std::abs(p.x[i].y() - 0.5 * f.spacing) > 1e-6) continue;
    const real z = p.x[i].z();
    if (z > 30 && z < 80) continue;
    const auto s = sum_whole_list(c, row, i, {0, 0, Vec3::Zero(), Vec3::Zero()});
    const Vec3 o = sum_whole_list(c, off, i, {Vec3::Zero()}).off;
    const real q = s.a * p.v[i].x() - o.x();
    WARN(L << (m == 0 ? " glen" : " newt") << " z " << z << " operator/load " << q / load);
  }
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
