// The obstacle-slope scene: inflow, outflow, the pillar, and the shipped config.

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/run.hpp"
#include "glacier/core/error.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/scene/flow_boundaries.hpp"
#include "glacier/scene/slope.hpp"
#include "support/run_app.hpp"

using namespace glacier;

namespace {

InflowSpec small_inflow() {
  InflowSpec in;
  in.x_insert = 0.5;
  in.y0 = 0.5;
  in.z0 = 0.5;
  in.ny = 3;
  in.nz = 2;
  in.spacing = 1;
  in.mass = 1;
  in.rho0 = 1;
  return in;
}

// Every field has one entry per particle and ids are unique.
void require_consistent(const Particles& p) {
  const std::size_t n = p.x.size();
  REQUIRE(p.v.size() == n);
  REQUIRE(p.v_prev.size() == n);
  REQUIRE(p.mass.size() == n);
  REQUIRE(p.rho.size() == n);
  REQUIRE(p.kind.size() == n);
  REQUIRE(p.cluster.size() == n);
  REQUIRE(p.cluster_size.size() == n);
  REQUIRE(p.id.size() == n);
  REQUIRE(std::set<std::uint64_t>(p.id.begin(), p.id.end()).size() == n);
}

// A small slope whose ice reaches a pillar within a few hundred steps.
SlopeSetup small_slope() {
  SlopeSetup s;
  s.length = 40;
  s.width = 20;
  s.layers = 3;
  s.spacing = 1;
  s.angle_deg = 10;
  s.periodic_y = true;
  s.headwall = true;
  s.side_walls = false;
  s.wall_layers = 3;
  s.wall_height = 8;
  s.pillar = true;
  s.pillar_shape = PillarShape::Cylinder;
  s.pillar_x = 15;
  s.pillar_y = 10;
  s.pillar_size = 3;
  s.pillar_height = 10;
  s.ice_layers = 4;
  s.ice_length = 10;
  s.inflow = true;
  s.outflow = true;
  s.outflow_depth = 5;
  return s;
}

// The small slope built with h = the spacing 1, nu = 0.05, gravity
// (0.002, 0, -0.01) in the slope frame, dt = 0.5, to t = 80.
Scene make_small_slope(const SlopeSetup& s) {
  SolverParams sp;
  sp.h = s.spacing;
  sp.nu = 0.05;
  sp.gravity = Vec3(0.002, 0, -0.01);
  sp.dt = 0.5;
  return make_obstacle_slope(s, sp, 80);
}

}  // namespace

TEST_CASE("inflow inserts one layer per spacing the last layer advances", "[slope][inflow]") {
  Inflow inflow(small_inflow());
  Particles p;
  std::uint64_t next_id = 0;
  REQUIRE(inflow.apply(p, next_id) == 6);  // nothing tracked yet: the first layer at once
  REQUIRE(p.size() == 6);
  // Move every particle by a quarter spacing per call, the upper row faster in
  // velocity: the new layers must take the velocity of their row.
  const real d = 0.25;
  const int moves = 50;  // 12.5 spacings
  for (int k = 0; k < moves; ++k) {
    for (Index i = 0; i < p.size(); ++i) {
      p.x[i].x() += d;
      p.v[i] = Vec3(p.x[i].z() < 1 ? 1.0 : 2.0, 0.1, 0);
    }
    const Index before = p.size();
    if (inflow.apply(p, next_id) == 0) continue;
    // The new particles (appended) take their row's velocity, with no change to fluidize on.
    for (Index i = before; i < p.size(); ++i) {
      CHECK(p.v[i].x() == Approx(p.x[i].z() < 1 ? 1.0 : 2.0));
      CHECK(p.v[i].y() == Approx(0.1));
      CHECK(p.v_prev[i] == p.v[i]);
      CHECK(p.cluster[i] == kNoCluster);
    }
  }
  // floor(12.5) = 12 layers after the first, each of ny x nz particles.
  CHECK(inflow.layers() == 13);
  CHECK(inflow.inserted() == 13 * 6);
  CHECK(p.size() == 13 * 6);
  require_consistent(p);
  // The layers sit exactly one spacing apart (the ice moved rigidly), none
  // upstream of the inflow position.
  std::set<long> columns;
  for (Index i = 0; i < p.size(); ++i) {
    const real x = p.x[i].x();
    columns.insert(std::lround((x - 0.5) * 1000));
    CHECK(x >= 0.5 - 1e-12);
  }
  REQUIRE(columns.size() == 13);
  long prev = -1;
  for (long c : columns) {
    if (prev >= 0) CHECK(c - prev == 1000);
    prev = c;
  }
}

TEST_CASE("no layer is inserted while the last one has not advanced a spacing", "[slope][inflow]") {
  Inflow inflow(small_inflow());
  Particles p;
  std::uint64_t next_id = 0;
  inflow.apply(p, next_id);
  for (int k = 0; k < 9; ++k) {
    for (Index i = 0; i < p.size(); ++i) p.x[i].x() += 0.1;
    CHECK(inflow.apply(p, next_id) == 0);
  }
  for (Index i = 0; i < p.size(); ++i) p.x[i].x() += 0.1 + 1e-9;
  CHECK(inflow.apply(p, next_id) == 6);
  // A tracked layer that has left entirely stops the inflow instead of crashing.
  p = Particles();
  CHECK(inflow.apply(p, next_id) == 0);
}

TEST_CASE("outflow removes ice past the end or below the floor, never solids", "[slope][outflow]") {
  Particles p;
  std::uint64_t id = 0;
  p.add(Kind::Fluid, Vec3(5, 0, 1), 1, 1, id++);      // stays
  p.add(Kind::Fluid, Vec3(10.5, 0, 1), 1, 1, id++);   // past the end
  p.add(Kind::Boundary, Vec3(11, 0, 0), 1, 1, id++);  // a solid past the end stays
  p.add(Kind::Fluid, Vec3(3, 0, -7), 1, 1, id++);     // below the floor
  p.add(Kind::Fluid, Vec3(9.9, 0, -4), 1, 1, id++);   // stays
  p.cluster[4] = 0;
  p.cluster_size[4] = 3;
  Outflow out;
  out.x_end = 10;
  out.z_floor = -5;
  CHECK(out.apply(p) == 2);
  CHECK(out.removed == 2);
  require_consistent(p);
  REQUIRE(p.size() == 3);
  CHECK(p.id == std::vector<std::uint64_t>{0, 2, 4});
  CHECK(p.cluster[2] == 0);  // the fields moved together
  CHECK(p.cluster_size[2] == 3);
  CHECK(out.apply(p) == 0);
}

TEST_CASE("outflow.timing = inflow removes the ice past the end only before the inflow's steps",
          "[slope][outflow]") {
  SlopeSetup s = small_slope();
  s.outflow_with_inflow = true;
  Scene sc = make_small_slope(s);
  REQUIRE(sc.inflow);
  REQUIRE(sc.outflow);
  REQUIRE(sc.outflow->with_inflow);
  Particles& p = sc.particles;
  const Index n0 = p.size();
  // Two ice particles past the end of the bed (x = 40).
  p.add(Kind::Fluid, Vec3(40.5, 3.5, 1.5), 1, 1, sc.next_id++);
  p.add(Kind::Fluid, Vec3(41.5, 7.5, 1.5), 1, 1, sc.next_id++);
  require_consistent(p);
  StepStats st;
  // No layer is due (the last one is still at the inlet): they stay.
  apply_flow_boundaries(sc, 7, st);
  CHECK(st.inserted == 0);
  CHECK(st.removed == 0);
  CHECK(p.size() == n0 + 2);
  // The last layer advances one spacing: its layer is inserted, and both go.
  const std::uint64_t first = sc.inflow->last_first();
  const std::uint64_t end = first + static_cast<std::uint64_t>(sc.inflow->layer_size());
  for (Index i = 0; i < p.size(); ++i)
    if (p.id[i] >= first && p.id[i] < end) p.x[i].x() += 1;
  apply_flow_boundaries(sc, 8, st);
  CHECK(st.inserted == sc.inflow->layer_size());
  CHECK(st.removed == 2);
  CHECK(p.size() == n0 + sc.inflow->layer_size());
  // Without a layer, before a step that is a multiple of Outflow::kMaxWait.
  p.add(Kind::Fluid, Vec3(40.5, 3.5, 1.5), 1, 1, sc.next_id++);
  apply_flow_boundaries(sc, Outflow::kMaxWait + 1, st);
  CHECK(st.removed == 0);
  apply_flow_boundaries(sc, 2 * Outflow::kMaxWait, st);
  CHECK(st.inserted == 0);
  CHECK(st.removed == 1);
  require_consistent(p);
  // outflow.timing = step removes before every step.
  s.outflow_with_inflow = false;
  Scene every = make_small_slope(s);
  every.particles.add(Kind::Fluid, Vec3(40.5, 3.5, 1.5), 1, 1, every.next_id++);
  apply_flow_boundaries(every, 7, st);
  CHECK(st.inserted == 0);
  CHECK(st.removed == 1);
}

TEST_CASE("ice overlapping a solid at the start is refused, naming the solid and the place",
          "[slope][config]") {
  SlopeSetup s = small_slope();
  s.pillar_x = 4;  // inside the initial ice block (x from 0.5 to 9.5)
  CHECK_THROWS_AS(make_small_slope(s), ConfigError);
  CHECK_THROWS_WITH(make_small_slope(s), Catch::Contains("overlap") &&
                                             Catch::Contains("pillar particle at (") &&
                                             Catch::Contains("pillar.x"));
  s = small_slope();
  s.pillar_x = 39;  // pillar reaching past the end of the bed
  CHECK_THROWS_WITH(make_small_slope(s), Catch::Contains("off the bed"));
  s = small_slope();
  s.layers = 1;  // a bed thinner than the kernel support
  CHECK_THROWS_WITH(make_small_slope(s), Catch::Contains("slope.layers"));
}

TEST_CASE("the slope scene's geometry", "[slope]") {
  const SlopeSetup s = small_slope();
  const Scene sc = make_small_slope(s);
  const Particles& p = sc.particles;
  Index bed = 0, pillar = 0;
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Boundary) continue;
    const Vec3& x = p.x[i];
    if (x.z() < 0 && x.x() > 0) ++bed;
    const real r = std::hypot(x.x() - s.pillar_x, x.y() - s.pillar_y);
    if (x.z() > 0 && x.x() > 0) {
      ++pillar;
      CHECK(r <= 0.5 * s.pillar_size + 1e-9);
    }
  }
  CHECK(bed == s.length * s.width * s.layers);
  // Lattice sites (i + 1/2, j + 1/2) within radius 1.5 of (15, 10): the four
  // at distance 0.71; the next ring is at 1.58. Ten layers up to height 10.
  CHECK(pillar == 4 * 10);
  CHECK(p.count(Kind::Fluid) == s.ice_length * s.width * s.ice_layers);
  CHECK(sc.solver.periodic == std::array<bool, 3>{false, true, false});
  REQUIRE(sc.inflow);
  REQUIRE(sc.outflow);
  CHECK(sc.outflow->x_end == Approx(40));
}

TEST_CASE("ice.jitter moves each block particle by at most its amplitude and a seed repeats it",
          "[slope]") {
  SlopeSetup s = small_slope();
  const Scene lattice = make_small_slope(s);
  s.ice_jitter = 0.1;
  s.jitter_seed = 7;
  const Scene a = make_small_slope(s), again = make_small_slope(s);
  s.jitter_seed = 8;
  const Scene other = make_small_slope(s);
  const Particles &p0 = lattice.particles, &p = a.particles;
  REQUIRE(p.size() == p0.size());
  // Built in the same order: the same ids at the same indices.
  Vec3 sum = Vec3::Zero(), sq = Vec3::Zero(), biggest = Vec3::Zero();
  Index ice = 0, moved_apart = 0;
  for (Index i = 0; i < p.size(); ++i) {
    REQUIRE(p.id[i] == p0.id[i]);
    CHECK(again.particles.x[i] == p.x[i]);
    if (p.kind[i] == Kind::Boundary) {
      CHECK(p.x[i] == p0.x[i]);
      continue;
    }
    const Vec3 e = p.x[i] - p0.x[i];
    sum += e;
    sq += e.cwiseProduct(e);
    biggest = biggest.cwiseMax(e.cwiseAbs());
    ++ice;
    moved_apart += other.particles.x[i] != p.x[i] ? 1 : 0;
  }
  REQUIRE(ice == s.ice_length * s.width * s.ice_layers);  // 800
  CHECK(moved_apart == ice);
  for (int k = 0; k < 3; ++k) {
    CHECK(biggest[k] <= 0.1);
    CHECK(biggest[k] > 0.099);  // 800 uniform draws leave a gap of 1e-3 with chance 2e-4
    // Uniform on [-0.1, 0.1]: mean 0 (standard error 0.1 / sqrt(3 x 800) = 2e-3) and
    // r.m.s. 0.1 / sqrt(3) = 0.0577 (standard error 1.6 %).
    CHECK(std::abs(sum[k] / ice) < 0.01);
    CHECK(std::sqrt(sq[k] / ice) == Approx(0.1 / std::sqrt(3.0)).epsilon(0.08));
  }
}

TEST_CASE("inflow.phase starts the block down the slope and brings the first fed layer forward",
          "[slope][inflow]") {
  SlopeSetup s = small_slope();
  s.inflow_phase = 0.3;
  Scene sc = make_small_slope(s);
  Particles& p = sc.particles;
  real lo = 1e9;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) lo = std::min(lo, p.x[i].x());
  CHECK(lo == Approx(0.8));  // the inlet's sites are at x = 0.5
  REQUIRE(sc.inflow);
  std::uint64_t next_id = sc.next_id;
  auto advance = [&](real by) {
    for (Index i = 0; i < p.size(); ++i)
      if (p.kind[i] == Kind::Fluid) p.x[i].x() += by;
  };
  advance(0.7 - 1e-6);
  CHECK(sc.inflow->apply(p, next_id) == 0);
  advance(2e-6);  // 1 - phase spacings in all
  CHECK(sc.inflow->apply(p, next_id) == s.width * s.ice_layers);
}

TEST_CASE("balance gravity drives a laminar film of the ice thickness at mean speed 1", "[slope]") {
  SlopeSetup s;
  const real nu = 1.0 / 1585;
  s.spacing = 1;
  s.ice_layers = 6;
  s.angle_deg = 10;
  const Vec3 g = slope_balance_gravity(s, nu);
  const real H = 6;
  CHECK(g.x() * H * H / (3 * nu) == Approx(1).epsilon(1e-12));  // mean film speed
  CHECK(std::atan2(g.x(), -g.z()) * 180 / 3.14159265358979323846 == Approx(10).epsilon(1e-12));
}

namespace {
// The closest a converged density correction lets a lone ice particle come to
// a solid particle facing it: at distance d its density is W(0) plus the sum of
// W over the solids, and it reaches rho0 (= 1, unit masses) at d_min; any closer
// and the solids alone over-compress it. Bisection along the direction `dir`
// from the solid particle `at`.
real closest_converged_approach(const Particles& p, const Vec3& at, const Vec3& dir) {
  const CubicSpline W(1);
  auto density = [&](real d) {
    const Vec3 x = at + d * dir;
    real rho = W.W(0);
    for (Index i = 0; i < p.size(); ++i)
      if (p.kind[i] == Kind::Boundary) rho += p.mass[i] * W.W((p.x[i] - x).norm());
    return rho;
  };
  real lo = 0, hi = 1;
  for (int k = 0; k < 50; ++k) (density(0.5 * (lo + hi)) > 1 ? lo : hi) = 0.5 * (lo + hi);
  return hi;
}
}  // namespace

TEST_CASE("the pillar deflects the ice around it and no ice enters it", "[slope][pillar]") {
  SlopeSetup s = small_slope();
  s.outflow = false;
  Scene sc = make_small_slope(s);
  sc.solver.exec = Exec::Parallel;
  // The approach bound in front of the pillar's upstream face and off its
  // corner (a corner offers the fewest solid neighbours, so the least), at
  // mid-height: the pillar is the 2 x 2 block of columns at x, y = 14.5, 15.5
  // and 9.5, 10.5 (see the geometry test).
  const real d_face =
      closest_converged_approach(sc.particles, Vec3(14.5, 10.5, 2.5), Vec3(-1, 0, 0));
  const real d_corner =
      closest_converged_approach(sc.particles, Vec3(14.5, 9.5, 2.5), Vec3(-1, -1, 0).normalized());
  const real d_min = std::min(d_face, d_corner);
  INFO("closest converged approach to the pillar: face " << d_face << ", corner " << d_corner);
  REQUIRE(d_min > 0.01);
  REQUIRE(d_min < 0.5);

  std::vector<Vec3> pillar;  // solids above the bed and downstream of the headwall
  for (Index i = 0; i < sc.particles.size(); ++i)
    if (sc.particles.kind[i] == Kind::Boundary && sc.particles.x[i].z() > 0 &&
        sc.particles.x[i].x() > 0)
      pillar.push_back(sc.particles.x[i]);
  REQUIRE(!pillar.empty());
  real closest = 1e9;
  const RunSummary sum =
      run_scene(sc, nullptr, 0, [&](const Solver&, const Particles& p, const StepStats&) {
        for (Index i = 0; i < p.size(); ++i) {
          if (p.kind[i] != Kind::Fluid) continue;
          for (const Vec3& q : pillar) closest = std::min(closest, (p.x[i] - q).norm());
        }
      });
  REQUIRE(sum.steps == 160);
  const Particles& p = sc.particles;
  // Lateral velocity beside the pillar: ice within 3 spacings of its surface
  // and upstream of its far edge moves sideways, away from the axis, at a
  // fraction of the downslope speed; ice halfway to the pillar's periodic
  // image (|dy| > 7) barely moves sideways.
  real near_vy = 0, near_vx = 0, far_vy = 0, far_vx = 0;
  int near_n = 0, far_n = 0;
  const real r = 0.5 * s.pillar_size;
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    const real dx = p.x[i].x() - s.pillar_x, dy = p.x[i].y() - s.pillar_y;
    if (dx > -r - 3 && dx < r && std::abs(dy) < r + 3 && std::abs(dy) > 0.5) {
      near_vy += (dy > 0 ? 1 : -1) * p.v[i].y();  // positive: away from the axis
      near_vx += p.v[i].x();
      ++near_n;
    } else if (std::abs(dy) > 7 && dx > -r - 3 && dx < r) {
      far_vy += std::abs(p.v[i].y());
      far_vx += p.v[i].x();
      ++far_n;
    }
  }
  REQUIRE(near_n > 10);
  REQUIRE(far_n > 10);
  near_vy /= near_n, near_vx /= near_n, far_vy /= far_n, far_vx /= far_n;
  INFO("beside the pillar: v_y away " << near_vy << ", v_x " << near_vx << "; far: |v_y| " << far_vy
                                      << ", v_x " << far_vx << "; closest ice " << closest);
  CHECK(near_vy > 0);           // deflected sideways, away from the pillar,
  CHECK(near_vy > 5 * far_vy);  // well above the lateral motion far from it
  CHECK(closest > d_min);       // no centre came closer than a converged correction allows,
  CHECK(closest > 0.5);         // nor ever overlapped a pillar particle by half a diameter
}

TEST_CASE("a short run of the shipped obstacle_slope config forms clusters and fluid",
          "[slope][app][slow]") {
  // The shipped config (the glacier regime), shortened: the pillar moved up
  // to the initial ice so that the ice meets it within a short run, and a
  // shorter bed. [slow]: over a minute under the sanitizers, where the seed
  // scene's stages are run by test_restart's restarts of it and the
  // executable's by the film's.
  namespace fs = std::filesystem;
  const fs::path out = fs::temp_directory_path() / "glacier_obstacle_slope_short";
  fs::remove_all(out);
  const test::AppRun r = test::run_app(std::string(GLACIER_SOURCE_DIR) +
                                       "/configs/obstacle_slope.ini --quiet --overwrite --set "
                                       "time.end=45 --set slope.length=30 --set pillar.x=14 "
                                       "--set output.interval=0 --set \"output.dir=" +
                                       out.string() + "\"");
  INFO(r.out << r.err);
  REQUIRE(r.exit_code >= 0);
  REQUIRE(r.exit_code == 0);
  const SnapshotData last = read_snapshot((out / "snapshot_000001.h5").string());
  CHECK(last.meta.time == Approx(45));
  const Particles& p = last.particles;
  Index fluid = 0, in_clusters = 0, largest = 0;
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    if (p.cluster[i] == kNoCluster) {
      ++fluid;
    } else {
      ++in_clusters;
      largest = std::max<Index>(largest, p.cluster_size[i]);
    }
  }
  INFO("fluid " << fluid << ", in clusters " << in_clusters << ", largest " << largest);
  CHECK(fluid > 0);
  CHECK(largest > 1);
  CHECK(in_clusters > fluid);  // most ice is still in clusters this early
}

TEST_CASE("the density error is reported where the clusters' rigid moves leave the ice",
          "[slope][clusters]") {
  // The correction measures the density error at its last iterate; with
  // clusters, their rigid moves come after it. final_max_density_error must
  // be the error at the step's final positions: here against a brute-force
  // density sum over every pair (y periodic), at every tenth step.
  Scene sc = make_scene(
      load_config(std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini",
                  {"slope.length=30", "pillar.x=14"}));
  Solver solver(sc.solver);
  Particles& p = sc.particles;
  const CubicSpline& kernel = solver.kernel();
  const real width = sc.solver.domain_hi.y() - sc.solver.domain_lo.y();
  const bool clamp = sc.solver.correction_params.clamp;
  const real rho0 = sc.solver.rho0;
  int moved = 0, checked = 0;
  for (int step = 1; step <= 60; ++step) {
    const StepStats st = solver.step(p);
    if (st.final_max_density_error != st.max_density_error) ++moved;
    if (step % 10 != 0) continue;
    real worst = 0;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      real rho = 0;
      for (Index j = 0; j < p.size(); ++j) {
        Vec3 d = p.x[i] - p.x[j];
        d.y() -= width * std::round(d.y() / width);
        rho += p.mass[j] * kernel.W(d.norm());
      }
      const real c = rho / rho0 - 1;
      worst = std::max(worst, std::abs(clamp ? std::max(c, real(0)) : c));
    }
    INFO("step " << step << ": brute force " << worst << ", reported "
                 << st.final_max_density_error << ", the correction's " << st.max_density_error);
    CHECK(st.final_max_density_error == Approx(worst).margin(1e-12));
    ++checked;
  }
  CHECK(checked == 6);
  CHECK(moved > 0);  // the clusters did move particles after the correction
}

TEST_CASE("the shipped config derives Re = 1585 from its scales", "[slope][config]") {
  const Config cfg =
      load_config(std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope.ini", {});
  const RunUnits u = run_units(cfg);
  REQUIRE(u.scaled());
  // Re = U L / nu = 3.17e-6 m/s x 1 m / 2.0e-9 m^2/s.
  CHECK(u.reynolds() == Approx(3.17e-6 / 2.0e-9).epsilon(1e-12));
  CHECK(std::lround(u.reynolds()) == 1585);
  const Scene sc = make_scene(cfg);
  CHECK(sc.solver.nu == Approx(2.0e-9 / 3.17e-6).epsilon(1e-12));
  CHECK(sc.solver.periodic == std::array<bool, 3>{false, true, false});
  CHECK(sc.solver.clusters);
  CHECK(sc.particles.count(Kind::Fluid) == 26 * 6 * 10);  // the initial block
  // The glacier regime's group formation (docs/seed_scene.md).
  CHECK(sc.solver.cluster_epsilon == Approx(0.06));
  CHECK(sc.solver.rigid_correction);
  CHECK(sc.solver.cluster_yield);
  CHECK(sc.solver.cluster_member_shift == 20);
  CHECK(sc.solver.cluster_shift_pressed_only);
  CHECK(sc.solver.cluster_shift_chebyshev == Approx(0.9));
}

TEST_CASE("a key the scene does not use is an error naming it", "[slope][config]") {
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  const std::string film = std::string(GLACIER_SOURCE_DIR) + "/configs/film.ini";
  CHECK_THROWS_WITH(make_scene(load_config(film, {"pillar.x=3"})),
                    Catch::Contains("pillar.x = 3 is not used by scene.type = film"));
  CHECK_THROWS_WITH(make_scene(load_config(slope, {"scene.layers=4"})),
                    Catch::Contains("scene.layers = 4 is not used"));
  CHECK_THROWS_WITH(make_scene(load_config(slope, {"physics.gravity=0 0 -1"})),
                    Catch::Contains("slope.gravity = balance"));
  CHECK_NOTHROW(make_scene(load_config(slope, {"slope.gravity=vector", "physics.gravity=0 0 -1"})));
}

TEST_CASE("inflow leaves a site empty where a particle is in the way", "[slope][inflow]") {
  Inflow inflow(small_inflow());
  Particles p;
  std::uint64_t next_id = 0;
  inflow.apply(p, next_id);  // the first layer, at x = 0.5
  for (Index i = 0; i < p.size(); ++i) p.x[i].x() += 1.0;
  // A stray particle sitting on the next layer's site (iy = 1, iz = 0) and a
  // solid 0.9 spacings from site (iy = 2, iz = 1): only the first is in the way.
  p.add(Kind::Fluid, Vec3(0.55, 1.5, 0.5), 1, 1, 1000);
  p.add(Kind::Boundary, Vec3(-0.4, 2.5, 1.5), 1, 1, 1001);
  const Index n0 = p.size();
  CHECK(inflow.apply(p, next_id) == 5);
  CHECK(inflow.skipped() == 1);
  CHECK(inflow.inserted() == 6 + 5);
  CHECK(p.size() == n0 + 5);
  require_consistent(p);
  for (Index i = n0; i < p.size(); ++i) {
    CHECK(p.x[i].x() == Approx(0.5));
    CHECK((p.x[i] - Vec3(0.55, 1.5, 0.5)).norm() >= 0.8);
  }
  // The layer's ids keep their sites: site k has id 6 + k, so id 7 is missing.
  std::set<std::uint64_t> ids(p.id.begin() + n0, p.id.end());
  CHECK(ids == std::set<std::uint64_t>{6, 8, 9, 10, 11});
  CHECK(next_id == 12);
}

TEST_CASE("froude gravity and a steady-speed friction law set the glacier regime",
          "[slope][friction]") {
  // The shipped config. slope.gravity = froude: 1 / sqrt(g cos a H) = 0.3 at
  // U = 1, H = 6; friction.speed = 1: beta2 = rho0 g sin a H (docs/model.md
  // §4.2).
  const std::string slope = std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope.ini";
  const Scene sc = make_scene(load_config(slope, {}));
  CHECK(sc.solver.friction.law == FrictionLaw::Linear);
  const Vec3 g = sc.solver.gravity;
  const real H = 6;
  CHECK(froude_number(1, g, H) == Approx(0.3).epsilon(1e-12));
  CHECK(std::atan2(g.x(), -g.z()) * 180 / 3.14159265358979323846 == Approx(10).epsilon(1e-12));
  CHECK(sc.solver.friction.beta2 == Approx(g.x() * H).epsilon(1e-12));
  CHECK(steady_sliding_speed(sc.solver.friction, 1, g.x(), H) == Approx(1).epsilon(1e-12));
  // The bed is the first 100 x 26 x 4 particles; the pillar is not in it.
  CHECK(sc.solver.friction.bed_id_end == 100u * 26u * 4u);
  CHECK(sc.thickness == H);
  // The dry run prints the regime.
  const test::AppRun r =
      test::run_app(slope +
                    " --dry-run --set slope.gravity=froude --set friction.law=weertman "
                    "--set friction.speed=1 --set time.dt=0.15");
  CHECK(r.exit_code == 0);
  CHECK_THAT(r.out, Catch::Contains("Froude number    0.3 = U / sqrt(g_n H) at U = 1, H = 6 "
                                    "(subcritical)"));
  CHECK_THAT(r.out, Catch::Contains("sliding speed    1 steady"));
  CHECK_THAT(r.out, Catch::Contains("friction         weertman"));
  // The paper's literal regime, for contrast, is supercritical at the speed
  // it reaches.
  CHECK_THAT(test::run_app(std::string(GLACIER_SOURCE_DIR) +
                           "/configs/obstacle_slope_balance.ini --dry-run")
                 .out,
             Catch::Contains("(supercritical)"));
}

TEST_CASE("friction keys are checked against the law and the scene", "[slope][friction][config]") {
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  const std::string dam = std::string(GLACIER_SOURCE_DIR) + "/configs/dam_break_coarse.ini";
  auto fails = [&](const std::string& cfg, std::vector<std::string> sets) {
    try {
      make_scene(load_config(cfg, sets));
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(fails(slope, {"friction.law=linear"}),
             Catch::Contains("needs exactly one of friction.beta2") &&
                 Catch::Contains("friction.speed = 0"));
  CHECK_THAT(fails(slope, {"friction.law=linear", "friction.beta2=2", "friction.speed=1"}),
             Catch::Contains("needs exactly one"));
  CHECK_THAT(fails(slope, {"friction.law=linear", "friction.speed=1", "friction.m=0.5"}),
             Catch::Contains("friction.m = 0.5 is not used with friction.law = linear"));
  CHECK_THAT(fails(slope, {"friction.beta2=2"}),
             Catch::Contains("friction.beta2 = 2 is not used with friction.law = off"));
  CHECK(fails(slope, {"friction.law=linear", "friction.speed=1", "viscosity.method=implicit"}) ==
        "no error");
  CHECK_THAT(fails(dam, {"friction.law=linear", "friction.beta2=1"}),
             Catch::Contains("friction.law = linear is not used by scene.type = dam_break") &&
                 Catch::Contains("allowed there: off"));
  CHECK_THAT(fails(slope, {"clusters.yield=true"}),
             Catch::Contains("clusters.yield = true needs clusters.enabled = true and "
                             "clusters.rigid_correction = true"));
  CHECK(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true"}) == "no error");
  CHECK_THAT(fails(dam, {"clusters.enabled=true", "clusters.rigid_correction=true",
                         "correction.linearize=false", "clusters.yield=true"}),
             Catch::Contains("clusters.yield = true is not used by scene.type = dam_break"));
  CHECK_THAT(fails(slope, {"clusters.yield_distance=4"}),
             Catch::Contains("command line: clusters.yield_distance = 4 is used only with "
                             "clusters.yield = true"));
  CHECK(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                      "clusters.yield_distance=4"}) == "no error");
  CHECK_THAT(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                           "clusters.yield_distance=-1"}),
             Catch::Contains("clusters.yield_distance"));
  CHECK_THAT(fails(slope, {"clusters.yield_bodies=true"}),
             Catch::Contains("command line: clusters.yield_bodies = true is used only with "
                             "clusters.yield = true"));
  CHECK(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                      "clusters.yield_bodies=true"}) == "no error");
  CHECK_THAT(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                           "clusters.yield_compressed=false"}),
             Catch::Contains("command line: clusters.yield_compressed = false is used only with "
                             "clusters.yield_bodies = true; allowed without it: true"));
  CHECK(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                      "clusters.yield_bodies=true", "clusters.yield_compressed=false"}) ==
        "no error");
  CHECK_THAT(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                           "clusters.yield_body_size=50"}),
             Catch::Contains("command line: clusters.yield_body_size = 50 is used only with "
                             "clusters.yield_bodies = true; allowed without it: 1"));
  CHECK(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                      "clusters.yield_bodies=true", "clusters.yield_body_size=50"}) == "no error");
  CHECK_THAT(fails(slope, {"clusters.yield=true", "clusters.rigid_correction=true",
                           "clusters.yield_bodies=true", "clusters.yield_body_size=0"}),
             Catch::Contains("clusters.yield_body_size"));
  CHECK_THAT(fails(slope, {"clusters.member_shift=30"}),
             Catch::Contains("command line: clusters.member_shift = 30 is used only with "
                             "clusters.enabled = true and clusters.rigid_correction = true"));
  CHECK(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=30"}) ==
        "no error");
  CHECK_THAT(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=-1"}),
             Catch::Contains("clusters.member_shift"));
  CHECK_THAT(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift_zone=pressed"}),
             Catch::Contains("command line: clusters.member_shift_zone = pressed is used only with "
                             "clusters.member_shift > 0; allowed without it: all"));
  CHECK(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=10",
                      "clusters.member_shift_zone=pressed"}) == "no error");
  CHECK_THAT(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=10",
                           "clusters.member_shift_zone=pressed", "clusters.frozen_pairs=false"}),
             Catch::Contains("clusters.frozen_pairs is false; allowed with it: all"));
  CHECK_THAT(fails(slope,
                   {"clusters.rigid_correction=true", "clusters.member_shift_chebyshev=0.9"}),
             Catch::Contains("command line: clusters.member_shift_chebyshev = 0.9 is used only "
                             "with clusters.member_shift > 0; allowed without it: 0"));
  CHECK(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=10",
                      "clusters.member_shift_chebyshev=0.9"}) == "no error");
  CHECK_THAT(fails(slope, {"clusters.rigid_correction=true", "clusters.member_shift=10",
                           "clusters.member_shift_chebyshev=1"}),
             Catch::Contains("clusters.member_shift_chebyshev"));
  CHECK_THAT(fails(slope, {"clusters.member_shift_zone=some"}),
             Catch::Contains("clusters.member_shift_zone"));
  CHECK(fails(slope, {"outflow.timing=inflow"}) == "no error");
  CHECK_THAT(fails(slope, {"outflow.timing=inflow", "inflow.enabled=false"}),
             Catch::Contains("command line: outflow.timing = inflow is used only with "
                             "outflow.enabled = true and inflow.enabled = true; allowed without "
                             "them: step"));
  CHECK_THAT(fails(slope, {"outflow.timing=inflow", "outflow.enabled=false"}),
             Catch::Contains("outflow.timing = inflow is used only with"));
  CHECK_THAT(fails(slope, {"outflow.timing=sometimes"}), Catch::Contains("outflow.timing"));
  CHECK_THAT(fails(slope, {"clusters.frozen_pairs=false"}),
             Catch::Contains("command line: clusters.frozen_pairs = false is used only with "
                             "clusters.enabled = true and clusters.rigid_correction = true"));
  CHECK(fails(slope, {"clusters.rigid_correction=true", "clusters.frozen_pairs=false"}) ==
        "no error");
  CHECK_THAT(fails(slope, {"friction.law=linear", "friction.beta2=1 + x / L",
                           "friction.grip=column"}),
             Catch::Contains("friction.grip = column is not supported with an expression for "
                             "friction.beta2"));
  CHECK_THAT(fails(dam, {"friction.grip=column"}),
             Catch::Contains("friction.grip = column is not used with friction.law = off"));
  CHECK(fails(slope, {"friction.law=linear", "friction.speed=1", "friction.grip=column"}) ==
        "no error");
  CHECK_THAT(fails(slope, {"slope.froude=0.2"}),
             Catch::Contains("slope.froude = 0.2 is not used without slope.gravity = froude"));
  CHECK_THAT(fails(slope, {"slope.gravity=froude", "physics.gravity=0 0 -1"}),
             Catch::Contains("slope.gravity = froude"));
}

namespace {

// The ice's mean down-slope speed, its highest centre and its count.
struct IceStats {
  real mean_u, top, n;
};
IceStats ice_stats(const Particles& p) {
  real u = 0, n = 0, top = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid) {
      u += p.v[i].x();
      top = std::max(top, p.x[i].z());
      n += 1;
    }
  return {u / n, top, n};
}

}  // namespace

TEST_CASE("in the subcritical regime a block of ice slides as one body at the reference speed",
          "[slope][friction][clusters][physics]") {
  // The seed scene's slope without its pillar and inflow, in the glacier
  // regime (docs/model.md §4.7): Froude gravity 0.3, a linear friction law
  // for the steady speed U = 1 (time constant rho0 H / beta2 = 3), dt 0.15 at
  // the body-force limit, epsilon 0.06 U above g_x dt = 0.049 U. Moved as a
  // body by the correction (§1.15), the block of 10 layers slides as one
  // cluster at U by t = 20 (measured 0.996, peak 0.996, Froude 0.30, top
  // 5.50 on 2026-12-24, the peak 1.019 before the bed held the body; the
  // mean's and the peak's bounds about twice their departures from U), on its bed and subcritical (docs/seed_scene.md,
  // "The glacier regime"); its members moved alone, it sprays (peak 5.0: a
  // contrast, left loose). The Froude number is 0.3 times the mean, so its
  // loose bound leaves the mean's check to catch a change.
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  auto run = [&](bool rigid) {
    Scene sc = make_scene(load_config(
        slope, {"slope.gravity=froude", "friction.law=linear", "friction.speed=1", "time.dt=0.15",
                "time.end=20", "clusters.epsilon=0.06", "inflow.enabled=false",
                "pillar.enabled=false", "slope.length=60",
                std::string("clusters.rigid_correction=") + (rigid ? "true" : "false")}));
    const RunSummary sum = run_scene(sc, nullptr);
    const IceStats ice = ice_stats(sc.particles);
    const real n = ice.n, top = ice.top, mean = ice.mean_u;
    struct Out {
      real mean, top, froude, peak, iterations;
      Index clusters, largest, ice;
    };
    return Out{mean,
               top,
               froude_number(mean, sc.solver.gravity, 6),
               sum.peak_speed,
               static_cast<real>(sum.total_iterations) / static_cast<real>(sum.steps),
               sum.last.clusters,
               sum.last.largest_cluster,
               static_cast<Index>(n)};
  };
  const auto body = run(true);
  INFO("as a body: mean u " << body.mean << ", highest " << body.top << ", Froude " << body.froude
                            << ", peak " << body.peak << ", clusters " << body.clusters
                            << ", largest " << body.largest << " of " << body.ice);
  CHECK(body.mean == Approx(1).epsilon(0.008));
  CHECK(body.froude < 0.5);
  CHECK(body.top < 6);  // the block's own thickness: nothing thrown up
  CHECK(body.peak < 1.04);
  CHECK(body.clusters == 1);
  CHECK(body.largest == body.ice);
  // The bed holds the body up within the step (§1.15), so the correction has
  // less to do: 3.41 iterations a step (2026-12-24), against 6.37 when the
  // body sank by g_n dt^2 each step for the correction to lift it again. The
  // bound lies between the two.
  CHECK(body.iterations < 4.5);
  const auto alone = run(false);
  INFO("members alone: mean u " << alone.mean << ", peak " << alone.peak << ", clusters "
                                << alone.clusters);
  CHECK(alone.peak > 2);
}

TEST_CASE("with clusters.yield only members in the pillar's yield zone leave their body",
          "[slope][clusters][slow]") {
  // The glacier regime's block (above) of 15 layers sliding into the pillar,
  // moved as a body (docs/model.md §1.15). With clusters.yield a member that
  // the correction pushes by epsilon dt or more across the bed normal leaves
  // its body, but only in the pillar's yield zone: where a pillar particle is
  // within its support (clusters.yield_distance = 0) or within the distance
  // given. Each step's yielded count is at most the number of ice particles
  // that near the pillar. A wider zone frees more. Without the key no member
  // yields.
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  auto run = [&](bool yield, real distance) {
    std::vector<std::string> keys{
        "slope.gravity=froude", "friction.law=linear", "friction.speed=1", "time.dt=0.15",
        "time.end=11", "clusters.epsilon=0.06", "inflow.enabled=false", "ice.length=15",
        "slope.length=60", "pillar.x=24", "clusters.rigid_correction=true",
        std::string("clusters.yield=") + (yield ? "true" : "false")};
    if (distance > 0) keys.push_back("clusters.yield_distance=" + std::to_string(distance));
    Scene sc = make_scene(load_config(slope, keys));
    const Vec3 axis(24, 13, 0);
    // The pillar's particles stand within its radius 2 of the axis; the zone
    // reaches the support (2) or the distance beyond them.
    const real reach = 2 + std::max<real>(2, distance);
    Index yielded = 0, worst_excess = 0, last_near = 0;
    run_scene(sc, nullptr, 0, [&](const Solver&, const Particles& p, const StepStats& st) {
      yielded += st.yielded;
      CHECK(st.yielded <= st.fluidized);
      // Ice near the pillar now; a member moves under 0.2 a step, so the
      // step's start is within the margin.
      Index near = 0;
      for (Index i = 0; i < p.size(); ++i) {
        if (p.kind[i] != Kind::Fluid) continue;
        const Vec3 d = p.x[i] - axis;
        if (std::hypot(d.x(), d.y()) < reach + real(0.2)) ++near;
      }
      worst_excess = std::max(worst_excess, st.yielded - near);
      last_near = near;
    });
    struct Out {
      Index yielded, worst_excess, near;
    };
    return Out{yielded, worst_excess, last_near};
  };
  const auto on = run(true, 0);
  INFO("yielded " << on.yielded << ", near the pillar at the end " << on.near);
  CHECK(on.yielded > 0);
  CHECK(on.worst_excess <= 0);
  CHECK(on.near > 0);
  const auto wide = run(true, 5);
  INFO("with clusters.yield_distance = 5: yielded " << wide.yielded);
  CHECK(wide.worst_excess <= 0);
  CHECK(wide.yielded > on.yielded);
  const auto off = run(false, 0);
  CHECK(off.yielded == 0);
}

namespace {
// The glacier regime's block of ice, 15 long, sliding into the pillar from
// t = 0 (no inflow) on a bed 60 long, to t = 14 unless `extra` says otherwise.
Scene pillar_block(std::vector<std::string> extra) {
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  std::vector<std::string> keys = {
      "slope.gravity=froude",   "friction.law=linear", "friction.speed=1",
      "time.dt=0.15",           "time.end=14",         "clusters.epsilon=0.06",
      "inflow.enabled=false",   "ice.length=15",       "slope.length=60",
      "pillar.x=24",            "clusters.rigid_correction=true", "clusters.yield=true"};
  keys.insert(keys.end(), extra.begin(), extra.end());
  return make_scene(load_config(slope, keys));
}
}  // namespace

TEST_CASE("clusters.member_shift converges the rigid correction at the pillar without kicks",
          "[slope][clusters][physics]") {
  // The yield test's block (above) into the pillar to t = 14, 94 steps. With
  // the bodies' moves alone the correction stops at its cap of 100 in 28 of
  // them (2026-12-24: worst density error 4.6e-3, against the tolerance
  // 1e-3): a body moves by its members' pushes over its whole mass, and the
  // fluid pressed between it and the pillar has nowhere to go. With
  // clusters.member_shift = 30 (docs/model.md §1.15) the members move alone
  // after 30 rigid iterations in 30 of the steps, and every step meets the
  // tolerance (12.6 iterations a step on average). Their moves are a shift
  // of position, not velocity: each member moves by dt v, v its body's
  // velocity, plus its shift; the largest shift measured was 0.0085
  // spacings (the bound, 0.05, is a twentieth of a spacing, far beyond the
  // density's needs; the shifts must also be there, above 1e-6).
  auto run = [&](int shift_after) {
    Scene sc = pillar_block({"clusters.member_shift=" + std::to_string(shift_after)});
    const real dt = sc.solver.dt, width = sc.solver.domain_hi.y() - sc.solver.domain_lo.y();
    std::unordered_map<std::uint64_t, Vec3> before;
    for (Index i = 0; i < sc.particles.size(); ++i) before[sc.particles.id[i]] = sc.particles.x[i];
    struct Out {
      long capped = 0, shifted = 0;
      real worst_error = 0, largest_shift = 0;
    } out;
    run_scene(sc, nullptr, 0, [&](const Solver&, const Particles& p, const StepStats& st) {
      if (!st.converged) ++out.capped;
      if (st.shift_iterations > 0) ++out.shifted;
      out.worst_error = std::max(out.worst_error, st.max_density_error);
      for (Index i = 0; i < p.size(); ++i) {
        Vec3& x0 = before[p.id[i]];
        if (p.kind[i] == Kind::Fluid && p.cluster[i] != kNoCluster) {
          Vec3 d = p.x[i] - x0 - dt * p.v[i];
          d.y() -= width * std::round(d.y() / width);  // periodic across the slope
          out.largest_shift = std::max(out.largest_shift, d.norm());
        }
        x0 = p.x[i];
      }
    });
    return out;
  };
  const auto rigid = run(0);
  INFO("bodies' moves alone: " << rigid.capped << " steps at the cap, worst error "
                               << rigid.worst_error);
  CHECK(rigid.capped > 10);
  CHECK(rigid.shifted == 0);
  const auto shifted = run(30);
  INFO("member_shift = 30: " << shifted.capped << " steps at the cap, " << shifted.shifted
                             << " with shifts, worst error " << shifted.worst_error
                             << ", largest shift " << shifted.largest_shift);
  CHECK(shifted.capped == 0);
  CHECK(shifted.worst_error <= 1e-3);
  CHECK(shifted.shifted > 10);
  CHECK(shifted.largest_shift > 1e-6);
  CHECK(shifted.largest_shift < 0.05);
}

// Frozen pairs (docs/model.md §1.15) are a way of computing the rigid
// correction: the pairs inside a body summed once a correction. Over the
// pillar block's 94 steps (the body meets the pillar, members yield, and the
// member shift runs in 30 of them) every step takes the same iterations with
// them as without, and the positions differ by rounding (2026-12-25: at most
// 3.4e-12 at the end; the runs would part later as the flow amplifies it).
TEST_CASE("clusters.frozen_pairs gives the rigid correction's result to rounding",
          "[slope][clusters]") {
  auto run = [&](bool frozen) {
    Scene sc = pillar_block({"clusters.member_shift=10",
                             "clusters.yield_bodies=true", "clusters.yield_compressed=false",
                             std::string("clusters.frozen_pairs=") + (frozen ? "true" : "false")});
    std::vector<int> iterations, shifted;
    run_scene(sc, nullptr, 0, [&](const Solver&, const Particles&, const StepStats& st) {
      iterations.push_back(st.iterations);
      shifted.push_back(st.shift_iterations);
    });
    return std::make_tuple(iterations, shifted, sc.particles);
  };
  const auto [it_with, shift_with, a] = run(true);
  const auto [it_without, shift_without, b] = run(false);
  REQUIRE(it_with.size() == 94);
  CHECK(it_with == it_without);
  CHECK(shift_with == shift_without);
  // The member shift ran: the pairs of held and of rigid members both left out.
  CHECK(std::count_if(shift_with.begin(), shift_with.end(), [](int k) { return k > 0; }) > 5);
  REQUIRE(a.size() == b.size());
  real worst = 0;
  for (Index i = 0; i < a.size(); ++i) worst = std::max(worst, (a.x[i] - b.x[i]).norm());
  INFO("largest difference " << worst);
  CHECK(worst < 1e-9);
}

// clusters.member_shift_zone = pressed (docs/model.md §1.15): after the rigid
// iterations only the members near the compression move alone. On the pillar
// block to t = 14 the correction still meets the tolerance at every step, and
// far fewer members shift than with every member moving alone.
TEST_CASE("clusters.member_shift_zone = pressed shifts only the members near the compression",
          "[slope][clusters][physics]") {
  auto run = [&](const std::string& zone) {
    Scene sc = pillar_block({"clusters.member_shift=10", "clusters.yield_bodies=true",
                             "clusters.yield_compressed=false",
                             "clusters.member_shift_zone=" + zone});
    const real dt = sc.solver.dt, width = sc.solver.domain_hi.y() - sc.solver.domain_lo.y();
    std::unordered_map<std::uint64_t, Vec3> before;
    for (Index i = 0; i < sc.particles.size(); ++i) before[sc.particles.id[i]] = sc.particles.x[i];
    struct Out {
      long capped = 0, shifted_steps = 0, shifted_members = 0, members = 0;
      real worst_error = 0;
    } out;
    run_scene(sc, nullptr, 0, [&](const Solver&, const Particles& p, const StepStats& st) {
      if (!st.converged) ++out.capped;
      out.worst_error = std::max(out.worst_error, st.max_density_error);
      const bool shifted = st.shift_iterations > 0;
      out.shifted_steps += shifted;
      for (Index i = 0; i < p.size(); ++i) {
        Vec3& x0 = before[p.id[i]];
        if (shifted && p.kind[i] == Kind::Fluid && p.cluster[i] != kNoCluster) {
          Vec3 d = p.x[i] - x0 - dt * p.v[i];
          d.y() -= width * std::round(d.y() / width);
          ++out.members;
          out.shifted_members += d.norm() > 1e-9;
        }
        x0 = p.x[i];
      }
    });
    return out;
  };
  const auto all = run("all"), pressed = run("pressed");
  INFO("all: " << all.shifted_members << " of " << all.members << " members shifted in "
               << all.shifted_steps << " steps; pressed: " << pressed.shifted_members << " of "
               << pressed.members << " in " << pressed.shifted_steps << ", worst error "
               << pressed.worst_error);
  CHECK(all.capped == 0);
  CHECK(pressed.capped == 0);
  CHECK(pressed.worst_error <= 1e-3);
  CHECK(pressed.shifted_steps > 10);
  CHECK(all.shifted_members > all.members * 3 / 4);
  CHECK(pressed.shifted_members < all.shifted_members / 2);
}

// clusters.member_shift_chebyshev (docs/model.md §1.15): the iterations in
// which members move alone, accelerated, meet the same tolerance in fewer of
// them. On the pillar block with the zone (the test above) no step reaches
// the cap either way, every step ends below the tolerance, and the shift
// iterations fall (2026-12-25: 273 plain, 134 at rho = 0.9).
TEST_CASE("clusters.member_shift_chebyshev meets the tolerance in fewer iterations",
          "[slope][clusters]") {
  auto run = [&](const std::string& rho) {
    Scene sc = pillar_block({"clusters.member_shift=10", "clusters.yield_bodies=true",
                             "clusters.yield_compressed=false",
                             "clusters.member_shift_zone=pressed",
                             "clusters.member_shift_chebyshev=" + rho});
    struct Out {
      long capped = 0, shift_iterations = 0, shifted_steps = 0;
      real worst_error = 0;
    } out;
    run_scene(sc, nullptr, 0, [&](const Solver&, const Particles&, const StepStats& st) {
      if (!st.converged) ++out.capped;
      out.worst_error = std::max(out.worst_error, st.max_density_error);
      out.shift_iterations += st.shift_iterations;
      out.shifted_steps += st.shift_iterations > 0;
    });
    return out;
  };
  const auto plain = run("0"), fast = run("0.9");
  INFO("plain: " << plain.shift_iterations << " shift iterations in " << plain.shifted_steps
                 << " steps; rho 0.9: " << fast.shift_iterations << " in " << fast.shifted_steps
                 << ", worst error " << fast.worst_error);
  CHECK(plain.capped == 0);
  CHECK(fast.capped == 0);
  CHECK(fast.worst_error <= 1e-3);
  CHECK(fast.shifted_steps > 10);
  CHECK(fast.shift_iterations < plain.shift_iterations * 3 / 4);
}

TEST_CASE("in the subcritical regime the fed ice joins the body and slides at the reference speed",
          "[slope][friction][clusters][physics]") {
  // The block test above with the inflow on: each new layer joins its
  // partner's cluster at once (InflowSpec::join_bodies, docs/model.md §1.15),
  // so the ice fed in slides on as the same body. Measured 2026-12-24 to
  // t = 20: 4 056 ice particles (1 560 at the start), one cluster holding
  // all of them, mean u 0.9901, peak 0.9902, top 5.50, 2.8 correction
  // iterations a step. Fed in as fluid for its first step (before the
  // change), a layer slumped under this gravity (g_n = 1.85) before it could
  // join, and the ice broke into 45-55 pieces moving at 5-12 U by t = 10-15.
  // The mean's bound is 1 %, the rest as in the block test above.
  const std::string slope =
      std::string(GLACIER_SOURCE_DIR) + "/configs/obstacle_slope_balance.ini";
  Scene sc = make_scene(load_config(
      slope, {"slope.gravity=froude", "friction.law=linear", "friction.speed=1", "time.dt=0.15",
              "time.end=20", "clusters.epsilon=0.06", "pillar.enabled=false", "slope.length=60",
              "clusters.rigid_correction=true"}));
  const RunSummary sum = run_scene(sc, nullptr);
  const IceStats ice = ice_stats(sc.particles);
  const real u = ice.mean_u * ice.n, n = ice.n, top = ice.top;
  const real iterations = static_cast<real>(sum.total_iterations) / static_cast<real>(sum.steps);
  INFO("ice " << n << ", mean u " << u / n << ", peak " << sum.peak_speed << ", top " << top
              << ", clusters " << sum.last.clusters << ", largest " << sum.last.largest_cluster
              << ", iterations a step " << iterations);
  CHECK(n > 4000);  // the inflow fed it
  CHECK(sum.last.clusters == 1);
  CHECK(sum.last.largest_cluster == static_cast<Index>(n));
  CHECK(u / n == Approx(0.9901).epsilon(0.01));
  CHECK(sum.peak_speed < 1.04);
  CHECK(top < 6);
}
