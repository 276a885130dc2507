// Basal friction (docs/model.md §1.14, §2.3): the backward-Euler sliding
// speed, the bed's area shares, and a periodic sliding slab that reaches the
// analytic steady sliding speed under the linear and the Weertman law.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "glacier/app/run.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/scenes.hpp"
#include "glacier/solver/solver.hpp"
#include "support/film.hpp"

using namespace glacier;

namespace {
FrictionParams law(FrictionLaw l, real beta2, real m, real u0 = 0) {
  FrictionParams f;
  f.law = l;
  f.beta2 = beta2;
  f.m = m;
  f.u0 = u0;
  return f;
}

// The film of test_solver (tests/support/film.hpp) on a sliding bed.
FilmSetup film() {
  return test::film_setup();
}
SolverParams film_solver(const FrictionParams& fr) {
  SolverParams sp = test::film_solver(test::film_setup());
  sp.friction = fr;
  return sp;
}
}  // namespace

TEST_CASE("the backward-Euler sliding speed solves its equation", "[friction]") {
  // u + dt c phi(u) u = V: the linear law in closed form, Weertman's by Newton.
  const FrictionParams lin = law(FrictionLaw::Linear, 2, 1);
  CHECK(sliding_speed_after(lin, 3, 0.5) == Approx(2.0));
  const FrictionParams weert = law(FrictionLaw::Weertman, 2, 1.0 / 3, 1e-3);
  for (real V : {1e-6, 1e-3, 0.1, 1.0, 7.0})
    for (real dtc : {1e-4, 0.02, 1.0, 50.0}) {
      const real u = sliding_speed_after(weert, V, dtc);
      const real phi = std::pow(u * u + 1e-6, (1.0 / 3 - 1) / 2);
      INFO("V " << V << " dt c " << dtc << " u " << u);
      CHECK(u >= 0);
      CHECK(u <= V);
      CHECK(u + dtc * phi * u == Approx(V).epsilon(1e-10));
    }
  CHECK(sliding_speed_after(weert, 0, 1) == 0);
}

TEST_CASE("the steady sliding speed and beta2 invert each other", "[friction]") {
  // rho g_t H = beta2 u^m; e.g. rho = 917, g_t = 9.81 sin 10 deg, H = 100,
  // m = 1/3, u = 1e-6.
  const real g = 9.81 * std::sin(10 * 3.14159265358979323846 / 180);
  const real b2 = beta2_for_speed(1.0 / 3, 917, g, 100, 1e-6);
  const FrictionParams f = law(FrictionLaw::Weertman, b2, 1.0 / 3);
  CHECK(steady_sliding_speed(f, 917, g, 100) == Approx(1e-6).epsilon(1e-12));
  CHECK(b2 == Approx(917 * g * 100 / std::cbrt(1e-6)));
}

TEST_CASE("a column of the ice lattice holds the bed area of one site", "[friction]") {
  // The film's fluid and bed lattices are aligned: summed over the column of
  // fluid particles above one bed site, gamma / Gamma is 1 (to rounding), so
  // the traction on a column is tau_b s^2 exactly.
  const FilmSetup f = film();
  const FrictionParams fr = law(FrictionLaw::Linear, 1, 1);
  Scene sc = make_film(f, film_solver(fr), 1);
  const Particles& p = sc.particles;
  const CubicSpline k(sc.solver.h);
  const real L = f.width * f.spacing;
  real sum = 0;
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    for (Index j = 0; j < p.size(); ++j) {
      if (p.kind[j] != Kind::Boundary || !sc.solver.friction.is_bed(p.id[j])) continue;
      Vec3 d = p.x[i] - p.x[j];
      for (int a = 0; a < 2; ++a) d[a] -= L * std::round(d[a] / L);
      sum += p.mass[j] / p.rho[j] * k.W(d.norm());
    }
  }
  const real columns = f.width * f.width;
  CHECK(sum / columns == Approx(bed_column_weight(k, f.spacing)).epsilon(1e-12));
  // The bed is the boundary lattice the builder made: 6 x 6 x 3 sites.
  CHECK(sc.solver.friction.bed_id_end - sc.solver.friction.bed_id_begin == 108u);
}

TEST_CASE("a sliding slab reaches the analytic sliding speed: linear law",
          "[friction][physics][slow]") {
  // beta2 = rho g_t delta / u_b for u_b = 0.5 (docs/model.md §2.3). The
  // basal layer slides at u_b; above it the film's deformation profile. The
  // slowest mode decays with a time constant of about 0.75 (measured), so
  // t = 8 leaves e^-10 of the start. Measured (2026-12-24): the basal layer
  // 1.06 % slow, L2 0.48 %; the bounds are twice that.
  const FilmSetup f = film();
  const real ub = 0.5;
  const FrictionParams fr = law(FrictionLaw::Linear, beta2_for_speed(1, 1, 2, f.depth(), ub), 1);
  Scene sc = make_film(f, film_solver(fr), 8);
  REQUIRE(film_sliding_speed(f, sc.solver) == Approx(ub));
  run_scene(sc, nullptr);
  const FilmProfile prof = measure_film(sc.particles, f, sc.solver);
  INFO("basal layer " << prof.u.front() << ", surface " << prof.u.back() << ", L2 " << prof.rel_l2);
  CHECK(prof.u.front() == Approx(ub).epsilon(0.02));
  CHECK(prof.rel_l2 < 0.01);
  // Without the friction law the same bed is no-slip: the basal layer moves
  // at the no-slip profile's 0.0975, not 0.5.
  CHECK(prof.u.front() > 4 * film_velocity(f, film_solver(FrictionParams{}), prof.z.front()));
}

TEST_CASE("with the column grip every particle of a film slides as the law's slab",
          "[friction][physics]") {
  // friction.grip = column (docs/model.md §1.14): each particle carries
  // m / (rho0 delta) of its column's bed area, so each feels g_x minus the
  // law's drag beta2 u / (rho0 delta), whatever its height. From rest the
  // film then slides as one: the viscous term sees a uniform field (the bed
  // is free-slip in it under a friction law) and the correction a rigid
  // translation, but for the bed lattice's bumps that the basal layer slides
  // over. The backward-Euler step gives every particle
  // u_{n+1} = (u_n + g_x dt) / (1 + dt beta2 / (rho0 delta)), which tends to
  // the law's speed U = 0.5 here. Measured (2026-12-24) at t = 1 (u = 0.4908,
  // four time constants): every particle within 0.56 % of it, the basal layer
  // fastest (0.493; at t = 0.2 it was the slowest, 3.5 % behind, the bumps'
  // push changing sign as the film crosses them); the bound is twice that.
  // With the basal grip the same film shears instead (contrast: its surface
  // at 1.13, its base at 0.42).
  const FilmSetup f = film();
  const real U = 0.5, gx = 2, end = 1.0;
  FrictionParams fr = law(FrictionLaw::Linear, beta2_for_speed(1, 1, gx, f.depth(), U), 1);
  fr.column_thickness = f.depth();
  Scene sc = make_film(f, film_solver(fr), end);
  const RunSummary sum = run_scene(sc, nullptr);
  const real dt = sc.solver.dt, c = dt * fr.beta2 / (sc.solver.rho0 * f.depth());
  real u = 0;
  for (long n = 0; n < sum.steps; ++n) u = (u + gx * dt) / (1 + c);
  real worst = 0, cross = 0;  // cross: the correction's bounce on the bed, not the grip's
  for (Index i = 0; i < sc.particles.size(); ++i) {
    if (sc.particles.kind[i] != Kind::Fluid) continue;
    const Vec3& v = sc.particles.v[i];
    worst = std::max(worst, std::abs(v.x() - u));
    cross = std::max({cross, std::abs(v.y()), std::abs(v.z())});
  }
  INFO("after " << sum.steps << " steps: the recursion's u " << u << ", worst departure " << worst
                << ", largest cross-flow speed " << cross << ", iterations " << sum.total_iterations);
  CHECK(u > 0.3 * U);  // well on its way to U
  CHECK(worst < 0.011 * u);
  FrictionParams basal = fr;
  basal.column_thickness = 0;
  Scene sb = make_film(f, film_solver(basal), end);
  run_scene(sb, nullptr);
  const FilmProfile prof = measure_film(sb.particles, f, sb.solver);
  INFO("basal grip: base " << prof.u.front() << ", surface " << prof.u.back());
  CHECK(prof.u.back() > prof.u.front() + 0.1 * u);
}

TEST_CASE("a sliding slab reaches the analytic sliding speed: Weertman",
          "[friction][physics][slow]") {
  // m = 1/3, beta2 for u_b = 0.5: an error of 1 % in the basal traction
  // would move u_b by 3 %, so this checks the area shares and the implicit
  // update together. Measured (2026-12-24): the basal layer 0.48 % slow,
  // L2 0.80 %; the bounds are twice that.
  const FilmSetup f = film();
  const real ub = 0.5, m = 1.0 / 3;
  const FrictionParams fr =
      law(FrictionLaw::Weertman, beta2_for_speed(m, 1, 2, f.depth(), ub), m, 1e-3);
  Scene sc = make_film(f, film_solver(fr), 8);
  run_scene(sc, nullptr);
  const FilmProfile prof = measure_film(sc.particles, f, sc.solver);
  INFO("basal layer " << prof.u.front() << ", surface " << prof.u.back() << ", L2 " << prof.rel_l2);
  CHECK(prof.u.front() == Approx(ub).epsilon(0.01));
  CHECK(prof.rel_l2 < 0.016);
}

TEST_CASE("the friction pass gives the same velocities over whole, split and half lists",
          "[friction]") {
  // A disordered lattice on a bed, random velocities: the bed contact sums
  // over each layout of the list agree to rounding; ice out of the bed's
  // reach is untouched; the law never speeds a particle up.
  const real s = 0.1;
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0, 0, 0.5 * s), 8, 7, 5, s, 1, id);
  const std::uint64_t bed_first = id;
  add_lattice(p, Kind::Boundary, Vec3(0, 0, -2.5 * s), 8, 7, 3, s, 1, id);
  std::mt19937 rng(5);
  std::uniform_real_distribution<real> U(-1, 1);
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) {
      p.x[i] += 0.15 * s * Vec3(U(rng), U(rng), U(rng));
      p.v[i] = Vec3(U(rng), U(rng), U(rng));
    }
  GridSpec gs;
  gs.radius = 2.2 * s;
  NeighborGrid grid(gs), by_kind(gs);
  grid.build(p.x, Exec::Serial);
  by_kind.build(p.x, Exec::Serial, &p.kind);
  const CubicSpline kernel(s);
  NeighborList full, split, half;
  grid.build_list(p.x, full, Exec::Serial, &p.kind, false);
  grid.build_list(p.x, split, Exec::Serial, &p.kind, true);
  by_kind.build_list(p.x, half, Exec::Serial, &p.kind, true, true);
  REQUIRE(split.split.on);
  REQUIRE(half.split.half);
  for (FrictionLaw l : {FrictionLaw::Linear, FrictionLaw::Weertman}) {
    FrictionParams f = law(l, 3, l == FrictionLaw::Linear ? 1.0 : 1.0 / 3, 1e-3);
    f.bed_id_begin = bed_first;
    f.bed_id_end = id;
    f.spacing = s;
    const real gamma = bed_column_weight(kernel, s);
    Particles a = p, b = p, c = p;
    apply_basal_friction(a, full, grid, kernel, f, gamma, 0.01, Exec::Parallel);
    apply_basal_friction(b, split, grid, kernel, f, gamma, 0.01, Exec::Parallel);
    apply_basal_friction(c, half, by_kind, kernel, f, gamma, 0.01, Exec::Parallel);
    int touched = 0;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      INFO("particle " << i << " at z = " << p.x[i].z());
      CHECK((b.v[i] - a.v[i]).norm() <= 1e-13);
      CHECK((c.v[i] - a.v[i]).norm() <= 1e-13);
      CHECK(a.v[i].norm() <= p.v[i].norm() + 1e-15);
      if (p.x[i].z() > 0.5 * s + 2.2 * s) CHECK(a.v[i] == p.v[i]);
      touched += a.v[i] != p.v[i];
    }
    CHECK(touched >= 8 * 7);  // at least the basal layer
  }
}

TEST_CASE("a cluster is slowed as one body by its members' drag on the bed", "[friction]") {
  // The film's fluid, all one cluster moving at V down the slope: every
  // member ends at V / (1 + dt beta2 A / M), A the bed area under the
  // cluster (36 sites of s^2, exact on the aligned lattice) and M its mass.
  // Slid one by one and then averaged, the drag would be diluted by the
  // basal layer's 1 / (1 + dt c).
  const FilmSetup f = film();
  const FrictionParams fr = law(FrictionLaw::Linear, 2, 1);
  Scene sc = make_film(f, film_solver(fr), 1);
  Particles& p = sc.particles;
  const SolverParams& sp = sc.solver;
  GridSpec gs;
  gs.radius = 2.2 * f.spacing;
  gs.periodic = sp.periodic;
  gs.lo = sp.domain_lo;
  gs.hi = sp.domain_hi;
  NeighborGrid grid(gs);
  grid.build(p.x, Exec::Serial);
  NeighborList list;
  grid.build_list(p.x, list, Exec::Serial, &p.kind, false);
  const CubicSpline kernel(sp.h);
  const Vec3 V(0.8, 0, 0);
  real mass = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) {
      p.cluster[i] = 0;
      p.v[i] = V;
      mass += p.mass[i];
    }
  std::vector<real> masses{mass}, area, member_area;
  std::vector<Vec3> normal, member_normal;
  const FrictionBodies bodies{p.cluster.data(), &masses,      &area,
                              &normal,          &member_area, &member_normal};
  const real dt = 0.01, s = f.spacing;
  const real gamma = bed_column_weight(kernel, s);
  Particles one_by_one = p;
  apply_basal_friction(p, list, grid, kernel, sp.friction, gamma, dt, Exec::Parallel, &bodies);
  const real expected = V.x() / (1 + dt * 2 * (36 * s * s) / mass);
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    CHECK(p.v[i].x() == Approx(expected).epsilon(1e-12));
    CHECK(std::abs(p.v[i].y()) < 1e-15);
  }
  CHECK(area[0] == Approx(36 * s * s).epsilon(1e-12));
  // Slid one by one, the cluster's mean would lose less momentum.
  apply_basal_friction(one_by_one, list, grid, kernel, sp.friction, gamma, dt, Exec::Parallel);
  real momentum = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) momentum += one_by_one.mass[i] * one_by_one.v[i].x();
  CHECK(momentum / mass > expected + 0.1 * (V.x() - expected));  // 0.7867 against 0.7843
}

TEST_CASE("a rigid cluster slides at the law's speed where the fluid would not",
          "[friction][clusters][physics]") {
  // The film's slab at nu = 1/1585 (a Reynolds number of 1585 at u = 1 over
  // one metre): its viscosity carries almost no stress, so only a rigid body
  // can bring the bed's grip to the ice above the basal layer. Formed into
  // one cluster, the slab slides as one body at the law's speed u_b = 1
  // (time constant rho0 delta / beta2 = 0.5; t = 4). Moved as a body by the
  // correction (docs/model.md §1.15) it is held up by its bed and needs no
  // iteration at all (since 2026-12-24; 841 in 400 steps when it sank by
  // g_n dt^2 each step for the correction to lift it, at 0.9936 of the
  // law's speed); members moved alone need the iterations to lift the body
  // layer by layer.
  const FilmSetup f = film();
  struct Out {
    real mean, spread;
    RunSummary sum;
  };
  auto slab = [&](bool rigid) {
    SolverParams sp =
        film_solver(law(FrictionLaw::Linear, beta2_for_speed(1, 1, 2, f.depth(), 1), 1));
    sp.nu = 1.0 / 1585;
    sp.dt = 0.01;
    sp.clusters = true;
    sp.cluster_epsilon = 0.05;
    sp.rigid_correction = rigid;
    Scene sc = make_film(f, sp, 4);
    sc.particles.keep_v_prev(true);
    const RunSummary sum = run_scene(sc, nullptr);
    real u = 0, n = 0, umin = 1e30, umax = -1e30;
    for (Index i = 0; i < sc.particles.size(); ++i)
      if (sc.particles.kind[i] == Kind::Fluid) {
        u += sc.particles.v[i].x();
        umin = std::min(umin, sc.particles.v[i].x());
        umax = std::max(umax, sc.particles.v[i].x());
        n += 1;
      }
    return Out{u / n, umax - umin, sum};
  };
  const Out rigid = slab(true);
  INFO("rigid: mean u " << rigid.mean << ", spread " << rigid.spread << ", worst density error "
                        << rigid.sum.worst_density_error << ", iterations "
                        << rigid.sum.total_iterations);
  CHECK(rigid.mean == Approx(1).epsilon(0.002));  // measured 1.00095 (2026-12-24)
  CHECK(rigid.spread < 1e-9);                    // one body
  CHECK(rigid.sum.worst_density_error <= 1e-3);
  const Out alone = slab(false);
  INFO("members alone: mean u " << alone.mean << ", iterations " << alone.sum.total_iterations);
  CHECK(alone.mean == Approx(1).epsilon(0.006));  // measured 0.9971
  CHECK(rigid.sum.total_iterations < 40);  // measured 0: nothing to correct on a lattice at rest
  CHECK(alone.sum.total_iterations > 5 * rigid.sum.total_iterations);  // 13 595 against 0
}

TEST_CASE("a sliding slab reaches the analytic sliding speed with the implicit viscosity",
          "[friction][physics]") {
  // The slab of above with the implicit viscous step at 10 x the explicit
  // limit (dt 0.01125, dt c = 0.45 on the basal layer): the law is inside
  // the implicit system (its bed terms dropped, dt c (I - n n^T) on the
  // basal rows), so the profile above the basal layer sees the layer's true
  // speed. Applied after the solve instead, the surface ran 16 % fast.
  // Measured (2026-12-24): linear 0.38 % slow, L2 0.62 %; Weertman 0.91 %
  // slow, L2 0.70 %. The bounds, 2 % and 1.4 %, are about twice the larger.
  const FilmSetup f = film();
  const real ub = 0.5, m = 1.0 / 3;
  for (const FrictionParams& fr :
       {law(FrictionLaw::Linear, beta2_for_speed(1, 1, 2, f.depth(), ub), 1),
        law(FrictionLaw::Weertman, beta2_for_speed(m, 1, 2, f.depth(), ub), m, 1e-3)}) {
    SolverParams sp = film_solver(fr);
    sp.viscosity = ViscosityMethod::Implicit;
    sp.dt = 0.01125;
    Scene sc = make_film(f, sp, 8);
    const RunSummary sum = run_scene(sc, nullptr);
    const FilmProfile prof = measure_film(sc.particles, f, sc.solver);
    INFO("m " << fr.m << ": basal layer " << prof.u.front() << ", surface " << prof.u.back()
              << ", L2 " << prof.rel_l2 << ", steps " << sum.steps);
    CHECK(prof.u.front() == Approx(ub).epsilon(0.02));
    CHECK(prof.rel_l2 < 0.014);
  }
}
