// Density uniformization: convergence from a disordered lattice, no motion at
// rest density, the iteration cap.
#include <Eigen/SVD>
#include <algorithm>
#include <catch2/catch.hpp>
#include <random>
#include <vector>

#include "glacier/correction/corrector.hpp"
#include "glacier/scene/lattice.hpp"

using namespace glacier;

namespace {
// An n^3 fluid lattice filling a closed box of boundary particles, walls w
// layers thick (three: the support is two spacings), spacing 1, h = 1 unless
// given (the list's radius is 2.2 h).
GridSpec box_grid(real h) {
  GridSpec g;
  g.radius = 2.2 * h;
  return g;
}

struct BoxFixture {
  Particles p;
  NeighborGrid grid;
  NeighborList nl;
  CubicSpline kernel;

  explicit BoxFixture(real perturbation, int n = 8, int w = 3, real h = 1)
      : grid(box_grid(h)), kernel(h) {
    std::uint64_t id = 0;
    add_lattice(p, Kind::Fluid, Vec3(0.5, 0.5, 0.5), n, n, n, 1, 1, id);
    for (int iz = -w; iz < n + w; ++iz)
      for (int iy = -w; iy < n + w; ++iy)
        for (int ix = -w; ix < n + w; ++ix) {
          const bool in = ix >= 0 && ix < n && iy >= 0 && iy < n && iz >= 0 && iz < n;
          if (!in) p.add(Kind::Boundary, Vec3(ix + 0.5, iy + 0.5, iz + 0.5), 1, 1, id++);
        }
    std::mt19937 rng(1);
    std::uniform_real_distribution<real> U(-perturbation, perturbation);
    for (Index i = 0; i < p.size(); ++i)
      if (p.kind[i] == Kind::Fluid) {
        // One draw per statement: the order of a call's arguments is
        // unspecified, and compilers differ (z, y, x is GCC's, which the
        // pinned iteration counts were measured with).
        const real dz = U(rng), dy = U(rng), dx = U(rng);
        p.x[i] += Vec3(dx, dy, dz);
      }
    grid.build(p.x, Exec::Serial);
    grid.build_list(p.x, nl, Exec::Serial);
  }
};
}  // namespace

TEST_CASE("a lattice perturbed by 10% converges below 0.1%", "[correction]") {
  CorrectionParams prm;
  prm.clamp = false;  // the box is full: correct expansion too
  prm.tolerance = 1e-3;
  prm.max_iterations = 1000;
  SECTION("position-based") {
    BoxFixture f(0.1);
    DensityCorrector dc;
    const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
    INFO("iterations " << st.iterations << ", max " << st.max_error);
    CHECK(st.converged);
    CHECK(st.max_error < 1e-3);
    CHECK(st.iterations >= 145);  // measured 161 (omega = 0.6)
    CHECK(st.iterations <= 180);
  }
  SECTION("position-based, the denominator kept from the first evaluation") {
    prm.denominator = Denominator::First;
    BoxFixture f(0.1);
    DensityCorrector dc;
    const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
    INFO("iterations " << st.iterations << ", max " << st.max_error);
    CHECK(st.converged);
    CHECK(st.max_error < 1e-3);
    CHECK(st.iterations >= 165);  // measured 184, against 161 with the fresh denominator
    CHECK(st.iterations <= 205);
  }
  SECTION("gradient shift, kernel weight") {
    prm.method = CorrectionMethod::GradientShift;
    // On the full list, on a split one (fluid pairs evaluated once) and on a
    // half one (the split's pairs alone).
    for (const int split : {0, 1, 2}) {
      BoxFixture f(0.1);
      if (split == 2) f.grid.build(f.p.x, Exec::Serial, &f.p.kind);
      if (split > 0) f.grid.build_list(f.p.x, f.nl, Exec::Serial, &f.p.kind, true, split == 2);
      DensityCorrector dc;
      const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
      INFO("split " << split << ": iterations " << st.iterations << ", max " << st.max_error);
      CHECK(st.converged);
      CHECK(st.iterations >= 185);  // measured 208 (alpha = 1)
      CHECK(st.iterations <= 230);
    }
  }
  SECTION("gradient shift, the paper's literal weight stalls") {
    prm.method = CorrectionMethod::GradientShift;
    prm.shift_weight = ShiftWeight::Paper;
    prm.shift_step = 0.02;
    prm.max_iterations = 300;
    BoxFixture f(0.1);
    DensityCorrector dc;
    CorrectionParams first = prm;
    first.max_iterations = 0;
    const CorrectionStats st0 = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, first, Exec::Serial);
    const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Serial);
    INFO("mean " << st0.mean_error << " -> " << st.mean_error << ", max " << st.max_error);
    CHECK_FALSE(st.converged);
    // Measured: the mean error to 0.57 of its start, the max error 7.4e-2
    // (2026-12-24); the max bound about half that.
    CHECK(st.mean_error < 0.8 * st0.mean_error);  // it does reduce the error ...
    CHECK(st.max_error > 4e-2);                   // ... but stalls far above tolerance
  }
}

TEST_CASE("a lattice at rest density needs no iteration and moves nothing", "[correction]") {
  for (CorrectionMethod m : {CorrectionMethod::PositionBased, CorrectionMethod::GradientShift}) {
    for (bool clamp : {true, false}) {
      BoxFixture f(0.0);
      const auto x0 = f.p.x;
      CorrectionParams prm;
      prm.method = m;
      prm.clamp = clamp;
      prm.tolerance = 1e-3;  // the lattice sum at h = s is 0.999972: 2.8e-5 below rest
      DensityCorrector dc;
      const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
      CHECK(st.iterations == 0);
      CHECK(st.converged);
      CHECK(f.p.x == x0);
      CHECK(st.max_error < 3e-5);
    }
  }
}

TEST_CASE("with tolerance 0 the iteration cap ends the correction", "[correction]") {
  BoxFixture f(0.05);
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.clamp = false;
  prm.max_iterations = 7;
  DensityCorrector dc;
  const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Serial);
  CHECK(st.iterations == 7);
  CHECK_FALSE(st.converged);
  CHECK(st.max_error > 0);
}

TEST_CASE("boundary particles never move and compression only is corrected", "[correction]") {
  BoxFixture f(0.1);
  std::vector<Vec3> wall;
  for (Index i = 0; i < f.p.size(); ++i)
    if (f.p.kind[i] == Kind::Boundary) wall.push_back(f.p.x[i]);
  CorrectionParams prm;  // clamp on by default
  prm.max_iterations = 500;
  DensityCorrector dc;
  const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
  CHECK(st.converged);
  std::size_t k = 0;
  for (Index i = 0; i < f.p.size(); ++i)
    if (f.p.kind[i] == Kind::Boundary) CHECK(f.p.x[i] == wall[k++]);
  // Compression below tolerance everywhere; expansion may remain.
  for (Index i = 0; i < f.p.size(); ++i)
    if (f.p.kind[i] == Kind::Fluid) CHECK(f.p.rho[i] < 1.0 + 1e-3);
}

TEST_CASE("Chebyshev acceleration reaches the tolerance in far fewer iterations", "[correction]") {
  CorrectionParams prm;
  prm.clamp = false;
  prm.tolerance = 1e-3;
  prm.max_iterations = 1000;
  BoxFixture plain(0.1);
  DensityCorrector dc;
  const CorrectionStats jacobi =
      dc.apply(plain.p, plain.nl, plain.grid, plain.kernel, 1.0, prm, Exec::Serial);
  prm.chebyshev_rho = 0.95;
  BoxFixture fast(0.1);
  const CorrectionStats cheb =
      dc.apply(fast.p, fast.nl, fast.grid, fast.kernel, 1.0, prm, Exec::Serial);
  INFO("Jacobi " << jacobi.iterations << ", Chebyshev " << cheb.iterations << " iterations");
  CHECK(jacobi.converged);
  CHECK(cheb.converged);
  CHECK(cheb.max_error < 1e-3);
  CHECK(cheb.iterations * 3 < jacobi.iterations);  // measured 48 against 162
}

// One position-based update, written out here pair by pair over all particles
// (no list, no kept kernel values): the density and lambda of every fluid
// particle, the walls' Shepard average of lambda, and the displacement,
// lambda_j dropped for a wall neighbour of an uncompressed particle.
namespace {
// The clamped constraint C_i and the denominator sum_k |grad_k C_i|^2 + eps_r
// of every fluid particle, pair by pair.
void reference_constraint(const Particles& p, const CubicSpline& k, real rho0,
                          const CorrectionParams& prm, std::vector<real>& c,
                          std::vector<real>& denom) {
  const Index n = p.size();
  c.assign(static_cast<std::size_t>(n), 0);
  denom.assign(static_cast<std::size_t>(n), 0);
  for (Index i = 0; i < n; ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    real rho = 0, grad2 = 0;
    Vec3 g = Vec3::Zero();
    for (Index j = 0; j < n; ++j) {
      const Vec3 d = p.x[i] - p.x[j];
      const real r = d.norm();
      if (r >= k.support()) continue;
      rho += p.mass[j] * k.W(r);
      if (j == i) continue;
      const Vec3 gw = p.mass[j] * k.gradW(d, r);
      g += gw;
      if (p.kind[j] == Kind::Fluid) grad2 += gw.squaredNorm();
    }
    c[i] = std::max(rho / rho0 - 1, real(0));
    denom[i] = (grad2 + g.squaredNorm()) / (rho0 * rho0) + prm.relaxation / (k.h * k.h);
  }
}

// The fluid neighbours of boundary particle b, and their kernel weights.
void fluid_around(const Particles& p, const CubicSpline& k, Index b, std::vector<Index>& fluid,
                  std::vector<real>& w) {
  fluid.clear();
  w.clear();
  for (Index j = 0; j < p.size(); ++j) {
    const real r = (p.x[b] - p.x[j]).norm();
    if (p.kind[j] != Kind::Fluid || r >= k.support()) continue;
    fluid.push_back(j);
    w.push_back(k.W(r));
  }
}

// WallLambda::Linear's pseudo-inverse of the fluid's position covariance
// around boundary particle b, by another route than the code's: the singular
// value decomposition of the weighted, centred offsets (rows
// sqrt(W_bj / sum W) (r_j - r_mean)), whose squared singular values are the
// spread's variances; directions that spread by less than 0.05 h^2 are left
// out, as documented. Zero with no fluid neighbour.
Eigen::Matrix3d reference_inverse(const Particles& p, const CubicSpline& k, Index b) {
  std::vector<Index> fluid;
  std::vector<real> w;
  fluid_around(p, k, b, fluid, w);
  Eigen::Matrix3d pinv = Eigen::Matrix3d::Zero();
  if (fluid.empty()) return pinv;
  const auto m = static_cast<Eigen::Index>(fluid.size());
  real ws = 0;
  Vec3 rm = Vec3::Zero();
  for (std::size_t q = 0; q < fluid.size(); ++q) {
    ws += w[q];
    rm += w[q] * (p.x[fluid[q]] - p.x[b]);
  }
  rm /= ws;
  Eigen::MatrixXd a(m, 3);
  for (Eigen::Index r = 0; r < m; ++r) {
    const auto q = static_cast<std::size_t>(r);
    a.row(r) = std::sqrt(w[q] / ws) * (p.x[fluid[q]] - p.x[b] - rm).transpose();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeThinV);
  for (int q = 0; q < static_cast<int>(svd.singularValues().size()); ++q) {
    const real sv = svd.singularValues()(q);
    if (sv * sv > 0.05 * k.h * k.h)
      pinv += svd.matrixV().col(q) * svd.matrixV().col(q).transpose() / (sv * sv);
  }
  return pinv;
}

// The fit's value at b from the sums at p's positions and a given inverse:
// the weighted mean of lambda minus the fitted slope times the fluid's
// weighted centre.
real reference_fit(const Particles& p, const CubicSpline& k, const std::vector<real>& lambda,
                   Index b, const Eigen::Matrix3d& pinv) {
  std::vector<Index> fluid;
  std::vector<real> w;
  fluid_around(p, k, b, fluid, w);
  real ws = 0, lm = 0;
  Vec3 rm = Vec3::Zero();
  for (std::size_t q = 0; q < fluid.size(); ++q) {
    ws += w[q];
    lm += w[q] * lambda[fluid[q]];
    rm += w[q] * (p.x[fluid[q]] - p.x[b]);
  }
  lm /= ws;
  rm /= ws;
  Vec3 c = Vec3::Zero();
  for (std::size_t q = 0; q < fluid.size(); ++q)
    c += w[q] / ws * (p.x[fluid[q]] - p.x[b] - rm) * (lambda[fluid[q]] - lm);
  return lm - (pinv * c).dot(rm);
}

// Checks that `moved` is `start` after one update with lambda_i = -omega C_i /
// denom_i, pair by pair; returns the largest displacement.
// `rel` is the rounding allowed per unit of the terms' summed magnitude.
// Linear walls take their fit's inverse from `fit_at` (the correction's
// first positions), `start` where none is given.
real check_reference_update(const Particles& start, const Particles& moved, const CubicSpline& k,
                            real rho0, const CorrectionParams& prm, const std::vector<real>& c,
                            const std::vector<real>& denom, real rel = 1e-13,
                            const Particles* fit_at = nullptr) {
  const Particles& p = start;
  const Index n = p.size();
  const real support = k.support();
  std::vector<real> lambda(static_cast<std::size_t>(n), 0);
  Index compressed = 0, free_of_compression = 0;
  for (Index i = 0; i < n; ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    lambda[i] = -prm.omega * c[i] / denom[i];
    (c[i] > 0 ? compressed : free_of_compression) += 1;
  }
  REQUIRE(compressed > 10);
  REQUIRE(free_of_compression > 10);
  const bool linear = prm.wall_lambda == WallLambda::Linear;
  for (Index i = 0; i < n; ++i) {
    if (p.kind[i] != Kind::Boundary) continue;
    real s = 0, ws = 0;
    for (Index j = 0; j < n; ++j) {
      const real r = (p.x[i] - p.x[j]).norm();
      if (p.kind[j] != Kind::Fluid || r >= support) continue;
      s += k.W(r) * lambda[j];
      ws += k.W(r);
    }
    lambda[i] = ws > 0 ? s / ws : 0;
    if (linear && ws > 0) {
      const Eigen::Matrix3d pinv = reference_inverse(fit_at ? *fit_at : p, k, i);
      lambda[i] = std::min(reference_fit(p, k, lambda, i, pinv), real(0));
    }
  }
  real worst = 0;
  for (Index i = 0; i < n; ++i) {
    if (p.kind[i] != Kind::Fluid) {
      CHECK(moved.x[i] == p.x[i]);
      continue;
    }
    Vec3 d = Vec3::Zero();
    real magnitude = 0;  // sum of |term|: what the rounding of each term scales with
    for (Index j = 0; j < n; ++j) {
      const Vec3 rij = p.x[i] - p.x[j];
      const real r = rij.norm();
      if (j == i || r >= support) continue;
      const real lj = (p.kind[j] == Kind::Fluid || lambda[i] != 0 || linear) ? lambda[j] : real(0);
      const Vec3 term = p.mass[j] * (lambda[i] + lj) * k.gradW(rij, r) / rho0;
      d += term;
      magnitude += term.norm();
    }
    // The same terms summed in another order, in double: a rounding of a few
    // ulps of the terms' magnitude, and one of x (about 5) when it is added.
    const real err = (moved.x[i] - (p.x[i] + d)).norm();
    CHECK(err <= rel * magnitude + 4e-15);
    worst = std::max(worst, d.norm());
  }
  return worst;
}

// The box's list by kind: 0 walls listing every neighbour (the fixture's);
// 1 fluid only; 2 that list split, each fluid pair evaluated once and added to
// both (ListSplit); 3 a half list.
void list_box(BoxFixture& f, int list) {
  if (list == 3) f.grid.build(f.p.x, Exec::Serial, &f.p.kind);
  if (list > 0) f.grid.build_list(f.p.x, f.nl, Exec::Serial, &f.p.kind, list >= 2, list == 3);
}
}  // namespace

TEST_CASE("one position-based update matches the pair-by-pair sums", "[correction]") {
  const int list = GENERATE(0, 1, 2, 3);  // list_box's kinds
  INFO("list " << list);
  BoxFixture f(0.15, 5, 3);
  list_box(f, list);
  REQUIRE(f.nl.split.on == (list >= 2));
  REQUIRE(f.nl.split.half == (list == 3));
  const Particles start = f.p;
  CorrectionParams prm;  // clamped: compressed and uncompressed particles both occur
  prm.tolerance = 0;
  prm.max_iterations = 1;
  // The walls' lambda: Shepard, or the linear fit, which every fluid
  // particle feels.
  prm.wall_lambda = GENERATE(WallLambda::Shepard, WallLambda::Linear);
  INFO("linear walls " << (prm.wall_lambda == WallLambda::Linear));
  const real rho0 = 1;
  DensityCorrector dc;
  const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  REQUIRE(st.iterations == 1);
  std::vector<real> c, denom;
  reference_constraint(start, f.kernel, rho0, prm, c, denom);
  // The update moved particles by far more than the tolerance.
  CHECK(check_reference_update(start, f.p, f.kernel, rho0, prm, c, denom) > 1e-3);
}

// With the denominator kept (Denominator::First), the second update's lambda
// is the constraint at the once-moved positions over the denominator at the
// starting ones.
TEST_CASE("a kept denominator is the first evaluation's, pair by pair", "[correction]") {
  const int list = GENERATE(0, 1, 2, 3);  // as in the test above
  INFO("list " << list);
  BoxFixture f(0.15, 5, 3);
  list_box(f, list);
  const Particles start = f.p;
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.max_iterations = 1;
  const real rho0 = 1;
  DensityCorrector dc;
  // The first update is the same whatever the denominator's policy.
  Particles once = start;
  dc.apply(once, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  prm.denominator = Denominator::First;
  Particles once_kept = start;
  dc.apply(once_kept, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  CHECK(once_kept.x == once.x);

  prm.max_iterations = 2;
  Particles twice = start;
  const CorrectionStats st = dc.apply(twice, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  REQUIRE(st.iterations == 2);
  std::vector<real> c0, denom0, c1, denom1;
  reference_constraint(start, f.kernel, rho0, prm, c0, denom0);
  reference_constraint(once, f.kernel, rho0, prm, c1, denom1);
  CHECK(check_reference_update(once, twice, f.kernel, rho0, prm, c1, denom0) > 1e-4);
  // The denominators moved enough between the two that a wrong one shows:
  // the update with the fresh one lies far from the kept one's.
  real changed = 0;
  for (Index i = 0; i < start.size(); ++i)
    if (start.kind[i] == Kind::Fluid)
      changed = std::max(changed, std::abs(denom1[i] / denom0[i] - 1));
  CHECK(changed > 1e-2);
}

// Linear walls: the second update fits the walls' lambda with the sums at the
// once-moved positions and the covariance's inverse formed at the first.
TEST_CASE("linear walls keep the fit's inverse from the correction's first update",
          "[correction]") {
  const int list = GENERATE(0, 2, 3);  // whole lists, a split list, a half list
  INFO("list " << list);
  BoxFixture f(0.15, 5, 3);
  list_box(f, list);
  const Particles start = f.p;
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.max_iterations = 1;
  prm.wall_lambda = WallLambda::Linear;
  const real rho0 = 1;
  DensityCorrector dc;
  Particles once = start;
  dc.apply(once, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  prm.max_iterations = 2;
  Particles twice = start;
  REQUIRE(dc.apply(twice, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel).iterations == 2);
  std::vector<real> c1, denom1;
  reference_constraint(once, f.kernel, rho0, prm, c1, denom1);
  CHECK(check_reference_update(once, twice, f.kernel, rho0, prm, c1, denom1, 1e-13, &start) > 1e-4);
  // A new correction forms the inverse again: one update from `once` is the
  // reference with the inverse at `once`.
  prm.max_iterations = 1;
  Particles again = once;
  dc.apply(again, f.nl, f.grid, f.kernel, rho0, prm, Exec::Parallel);
  CHECK(check_reference_update(once, again, f.kernel, rho0, prm, c1, denom1) > 1e-4);
}

namespace {
// The box's lattice on a split list (half or not), as the solver builds it for
// the position-based method.
void split_list(BoxFixture& f, bool half) {
  if (half) f.grid.build(f.p.x, Exec::Serial, &f.p.kind);
  f.grid.build_list(f.p.x, f.nl, Exec::Serial, &f.p.kind, true, half);
}

real max_distance(const Particles& a, const Particles& b) {
  real d = 0;
  for (Index i = 0; i < a.size(); ++i) d = std::max(d, (a.x[i] - b.x[i]).norm());
  return d;
}

// The density of the unit lattice (mass 1) under the kernel: a box's rest
// state, the walls continuing the lattice.
real lattice_density(const CubicSpline& k) {
  const int reach = static_cast<int>(std::ceil(k.support()));
  real rho = 0;
  for (int a = -reach; a <= reach; ++a)
    for (int b = -reach; b <= reach; ++b)
      for (int c = -reach; c <= reach; ++c) rho += k.W(Vec3(a, b, c).norm());
  return rho;
}

// The largest count of entries in a fluid particle's forward and wall groups.
Index most_entries(const BoxFixture& f) {
  Index most = 0;
  for (Index i = 0; i < f.p.size(); ++i)
    if (f.p.kind[i] == Kind::Fluid)
      most = std::max(most, f.nl.split.forward[i] + f.nl.split.walls[i]);
  return most;
}
}  // namespace

// The update passes visit the entries a round's kernel pass found within the
// support, as bits of a 64-bit mask, and every entry from the 65th on.
TEST_CASE("a masked entry loop visits the set bits below 64 and every entry above",
          "[correction]") {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    const std::uint64_t mask = trial == 0 ? ~std::uint64_t{0} : trial == 1 ? 0 : rng();
    for (const Index lo : {0, 1, 31, 62, 63, 64, 65}) {
      for (const Index hi : {0, 1, 32, 63, 64, 65, 100}) {
        std::vector<Index> want, got;
        for (Index k = lo; k < hi; ++k)
          if (k >= 64 || ((mask >> k) & 1) != 0) want.push_back(k);
        for_each_masked_entry(mask, lo, hi, [&](Index k) { got.push_back(k); });
        INFO("mask " << mask << ", [" << lo << ", " << hi << ")");
        REQUIRE(got == want);
      }
    }
  }
}

// The linearized correction's first update is the nonlinear one: the same
// lambda, the displacement summed over gradients rebuilt from the stored
// (dW/dr)/r, in float, times x_i - x_j. Each term is the exact one scaled by
// the float's rounding, at most 2^-24 (6.0e-8) of itself, so a particle's
// displacement differs by at most that fraction of the terms' summed
// magnitude (and the double sums' few ulps).
TEST_CASE("the linearized correction's first update matches the pair-by-pair sums",
          "[correction]") {
  const bool half = GENERATE(false, true);
  // h = 1.6 spacings: over 64 entries in a particle's groups, past the
  // mask's bits (the update passes' other loop).
  const real h = GENERATE(1.0, 1.6);
  INFO("half list " << half << ", h " << h);
  BoxFixture f(0.15, 5, h > 1 ? 4 : 3, h);
  split_list(f, half);
  if (h > 1) REQUIRE(most_entries(f) > 64);
  const Particles start = f.p;
  CorrectionParams prm;  // clamped: compressed and uncompressed particles both occur
  prm.tolerance = 0;
  prm.max_iterations = 1;
  prm.linearize = true;
  DensityCorrector dc;
  const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1, prm, Exec::Parallel);
  REQUIRE(st.iterations == 1);
  CHECK(st.rounds == 2);  // the update's round, and the measurement at the moved positions
  std::vector<real> c, denom;
  reference_constraint(start, f.kernel, 1, prm, c, denom);
  CHECK(check_reference_update(start, f.p, f.kernel, 1, prm, c, denom, 6.0e-8) > 1e-3);
}

// The later updates of a round take lambda from the density predicted to first
// order in the displacement, and the gradients at the round's start: the
// nonlinear iteration evaluates both at the moved positions. So two updates of
// each differ at second order in the disorder: halving it quarters the
// difference. A prediction wrong at first order (a sign, a missing neighbour's
// term) would only halve it.
TEST_CASE("linearized and nonlinear updates differ at second order in the disorder",
          "[correction]") {
  const bool half = GENERATE(false, true);
  // h = 1.6 spacings: over 64 entries in a particle's groups (as above).
  const real h = GENERATE(1.0, 1.6);
  INFO("half list " << half << ", h " << h);
  const int w = h > 1 ? 4 : 3;
  std::vector<real> diff, moved;
  for (const real disorder : {0.04, 0.02, 0.01}) {
    BoxFixture lin(disorder, 6, w, h), full(disorder, 6, w, h);
    split_list(lin, half);
    split_list(full, half);
    if (h > 1) REQUIRE(most_entries(lin) > 64);
    const Particles start = lin.p;
    // The lattice's own density, so that the error is the disorder's alone
    // (at h = 1 it is 0.3 % below 1, at 1.6 above).
    const real rho0 = h > 1 ? lattice_density(lin.kernel) : 1;
    CorrectionParams prm;
    prm.clamp = false;  // smooth in the positions: the clamp's kink is no expansion
    prm.tolerance = 0;
    prm.max_iterations = 2;
    DensityCorrector dc;
    REQUIRE(dc.apply(full.p, full.nl, full.grid, full.kernel, rho0, prm, Exec::Serial).iterations ==
            2);
    prm.linearize = true;
    prm.linear_target = 1;
    REQUIRE(dc.apply(lin.p, lin.nl, lin.grid, lin.kernel, rho0, prm, Exec::Serial).iterations == 2);
    diff.push_back(max_distance(lin.p, full.p));
    moved.push_back(max_distance(full.p, start));
  }
  INFO("moved " << moved[0] << " " << moved[1] << " " << moved[2] << ", difference " << diff[0]
                << " " << diff[1] << " " << diff[2]);
  // At h = 1.6 the moves are larger (the flatter kernel's denominator is
  // smaller) and the difference at 4 % disorder is 11 % of the move (8.0 %
  // at h = 1). Measured on 2026-12-24: the moves' ratios 1.972 to 1.999, the
  // differences' 3.916 to 4.040; the bounds about twice those departures
  // from 2 and 4.
  const real most = h > 1 ? 0.15 : 0.1;
  for (int k = 0; k < 2; ++k) {
    CHECK(moved[k] / moved[k + 1] > 1.95);  // the move itself is first order
    CHECK(diff[k] / diff[k + 1] > 3.8);
    CHECK(diff[k] / diff[k + 1] < 4.1);
    CHECK(diff[k] < most * moved[k]);
  }
}

TEST_CASE("the linearized correction meets the tolerance in the density it reaches",
          "[correction]") {
  CorrectionParams prm;
  prm.clamp = false;
  prm.tolerance = 1e-3;
  prm.max_iterations = 1000;
  prm.linearize = true;
  // Jacobi plain and Chebyshev-accelerated, and Orthomin (rho -1).
  for (const real rho : {0.0, 0.95, -1.0}) {
    prm.chebyshev_rho = std::max(rho, real(0));
    prm.linear_update = rho < 0 ? LinearUpdate::Orthomin : LinearUpdate::Jacobi;
    BoxFixture f(0.1);
    split_list(f, true);
    DensityCorrector dc;
    const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1, prm, Exec::Parallel);
    INFO("chebyshev " << rho << ": iterations " << st.iterations << ", rounds " << st.rounds
                      << ", max " << st.max_error);
    CHECK(st.converged);
    CHECK(st.rounds >= 2);
    // The density summed afresh, pair by pair, at the final positions.
    real worst = 0;
    for (Index i = 0; i < f.p.size(); ++i) {
      if (f.p.kind[i] != Kind::Fluid) continue;
      real d = 0;
      for (Index j = 0; j < f.p.size(); ++j)
        d += f.p.mass[j] * f.kernel.W((f.p.x[i] - f.p.x[j]).norm());
      worst = std::max(worst, std::abs(d - 1));
    }
    CHECK(worst < 1e-3);
    CHECK(worst == Approx(st.max_error).epsilon(1e-9));
    // Measured: 209 and 76 updates in 5 rounds, and 52 with Orthomin (in 6 rounds). From
    // this strongly disordered start (an error of 12 %) the first-order model
    // is poor, and the nonlinear iteration needs fewer updates (161 plain).
    const int expected = rho == 0 ? 209 : rho > 0 ? 76 : 52;
    CHECK(st.iterations >= expected * 9 / 10);
    CHECK(st.iterations <= expected * 11 / 10);
  }
}

TEST_CASE("the linearized correction gives the same bits on any number of threads",
          "[correction][threads]") {
  const bool orthomin = GENERATE(false, true);
  INFO("orthomin " << orthomin);
  CorrectionParams prm;
  prm.tolerance = 1e-4;
  prm.max_iterations = 40;
  prm.chebyshev_rho = 0.9;
  prm.linearize = true;
  if (orthomin) prm.linear_update = LinearUpdate::Orthomin;
  BoxFixture serial(0.1, 10), parallel(0.1, 10);
  split_list(serial, true);
  split_list(parallel, true);
  DensityCorrector a, b;
  const CorrectionStats sa =
      a.apply(serial.p, serial.nl, serial.grid, serial.kernel, 1, prm, Exec::Serial);
  const CorrectionStats sb =
      b.apply(parallel.p, parallel.nl, parallel.grid, parallel.kernel, 1, prm, Exec::Parallel);
  CHECK(sa.iterations == sb.iterations);
  CHECK(sa.rounds == sb.rounds);
  CHECK(serial.p.x == parallel.p.x);
  CHECK(serial.p.rho == parallel.p.rho);
}

namespace {
// Sum over the fluid of (rho_i - rho0)^2, the density summed pair by pair.
real density_error_squares(const Particles& p, const CubicSpline& k, real rho0) {
  real e = 0;
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    real d = 0;
    for (Index j = 0; j < p.size(); ++j) d += p.mass[j] * k.W((p.x[i] - p.x[j]).norm());
    e += (d - rho0) * (d - rho0);
  }
  return e;
}
}  // namespace

// An Orthomin update's first step is along the Jacobi direction (the same
// move up to one factor), to the length that minimises the sum of squared
// density errors to first order. From a slightly disordered lattice (2 %),
// where the first-order model's error is second order in the disorder, the
// measured sum along the step is a parabola with its least value there.
TEST_CASE("an Orthomin update steps along the Jacobi direction to the least squared error",
          "[correction]") {
  const bool half = GENERATE(false, true);
  INFO("half list " << half);
  BoxFixture jac(0.02, 6), om(0.02, 6);
  split_list(jac, half);
  split_list(om, half);
  const Particles start = jac.p;
  const real rho0 = 1;
  CorrectionParams prm;
  prm.clamp = false;  // a smooth error: every particle's counts
  prm.tolerance = 0;
  prm.max_iterations = 1;
  prm.linearize = true;
  DensityCorrector dc;
  REQUIRE(dc.apply(jac.p, jac.nl, jac.grid, jac.kernel, rho0, prm, Exec::Serial).iterations == 1);
  prm.linear_update = LinearUpdate::Orthomin;
  REQUIRE(dc.apply(om.p, om.nl, om.grid, om.kernel, rho0, prm, Exec::Serial).iterations == 1);
  // The factor between the two moves, fitted, and the largest departure from it.
  real dot = 0, norm2 = 0, most = 0;
  for (Index i = 0; i < start.size(); ++i) {
    const Vec3 dj = jac.p.x[i] - start.x[i], dm = om.p.x[i] - start.x[i];
    dot += dm.dot(dj);
    norm2 += dj.squaredNorm();
    most = std::max(most, dj.norm());
  }
  REQUIRE(most > 1e-3);
  const real factor = dot / norm2;
  real off = 0;
  for (Index i = 0; i < start.size(); ++i)
    off = std::max(off, ((om.p.x[i] - start.x[i]) - factor * (jac.p.x[i] - start.x[i])).norm());
  INFO("factor " << factor << ", largest Jacobi move " << most << ", off by " << off);
  CHECK(factor > 0);
  // The positions' rounding (about 1e-15 of coordinates below 10).
  CHECK(off < 1e-12);
  // The measured error along the step.
  auto error_at = [&](real s) {
    Particles q = start;
    for (Index i = 0; i < q.size(); ++i) q.x[i] += s * (om.p.x[i] - start.x[i]);
    return density_error_squares(q, om.kernel, rho0);
  };
  const real e0 = error_at(0), e1 = error_at(1), e_short = error_at(0.7), e_long = error_at(1.3);
  INFO("squared error: start " << e0 << ", step " << e1 << ", 0.7 step " << e_short << ", 1.3 step "
                               << e_long);
  CHECK(e1 < 0.25 * e0);  // measured 0.134 of e0 on 2026-12-24; bound about twice that
  // Were the error the quadratic e1 + (s - 1)^2 (e0 - e1) it is to first
  // order, the parabola through the three points would have its vertex at 1
  // and its second difference at 2 * 0.09 (e0 - e1). A step of the wrong
  // length (0.9 or 1.1 times) moves the vertex by 0.1.
  const real second = e_short - 2 * e1 + e_long;
  const real vertex = 1 + 0.3 * (e_short - e_long) / (2 * second);
  INFO("vertex " << vertex << ", second difference " << second / (0.18 * (e0 - e1))
                 << " of the quadratic's");
  // Measured on 2026-12-24: the vertex 3.9e-4 off 1, the second difference
  // 7.2e-4 below the quadratic's; each bound about twice that.
  CHECK(std::abs(vertex - 1) < 8e-4);
  CHECK(second / (0.18 * (e0 - e1)) == Approx(1).epsilon(1.5e-3));
}

// Across a periodic seam x_i - x_j is the minimum image: the linearized
// updates take that difference again for every pair, and must take the image
// the kernel pass took. One update of each method from the same disordered,
// fully periodic fluid: the same move to the float rounding of the stored
// factor (a pair across the seam taken at the wrong image would be off by
// the whole term).
TEST_CASE("the linearized correction's first update takes the minimum image across a seam",
          "[correction]") {
  const int n = 8;  // 8 cells of 2.2 a period: the half list's own search
  GridSpec spec;
  spec.radius = 2.2;
  spec.periodic = {true, true, true};
  spec.lo = Vec3::Zero();
  spec.hi = Vec3::Constant(n);
  Particles start;
  std::uint64_t id = 0;
  add_lattice(start, Kind::Fluid, Vec3(0.5, 0.5, 0.5), n, n, n, 1, 1, id);
  std::mt19937 rng(3);
  std::uniform_real_distribution<real> U(-0.15, 0.15);
  for (Index i = 0; i < start.size(); ++i) {
    const real dz = U(rng), dy = U(rng), dx = U(rng);
    NeighborGrid wrap(spec);
    start.x[i] = wrap.wrap(start.x[i] + Vec3(dx, dy, dz));
  }
  CubicSpline kernel{1.0};
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.max_iterations = 1;
  Particles moved[2] = {start, start};
  std::size_t seam_pairs = 0;
  for (int lin = 0; lin < 2; ++lin) {
    NeighborGrid grid(spec);
    NeighborList nl;
    grid.build(start.x, Exec::Serial, &start.kind);
    grid.build_list(start.x, nl, Exec::Serial, &start.kind, true, true);
    REQUIRE(nl.split.half);
    if (lin == 0)
      for (Index i = 0; i < start.size(); ++i)
        for (Index k = 0; k < nl.count(i); ++k) {
          const Vec3 d = start.x[i] - start.x[nl.neighbors(i)[k]];
          seam_pairs += d.cwiseAbs().maxCoeff() > n / 2;
        }
    prm.linearize = lin == 1;
    DensityCorrector dc;
    REQUIRE(dc.apply(moved[lin], nl, grid, kernel, 1, prm, Exec::Serial).iterations == 1);
  }
  REQUIRE(seam_pairs > 1000);
  const real step = max_distance(moved[0], start);
  const real diff = max_distance(moved[1], moved[0]);
  INFO("largest move " << step << ", largest difference " << diff << ", " << seam_pairs
                       << " listed pairs across a seam");
  CHECK(step > 1e-3);
  CHECK(diff < 1e-6 * step);
}

TEST_CASE("the linearized correction needs a split list", "[correction]") {
  BoxFixture f(0.1, 4);
  CorrectionParams prm;
  prm.linearize = true;
  DensityCorrector dc;
  CHECK_THROWS_AS(dc.apply(f.p, f.nl, f.grid, f.kernel, 1, prm, Exec::Serial),
                  std::invalid_argument);
}

namespace {
// The settings of the worst-particle tests: the mean norm, unclamped, loose
// enough that a disordered box stops with its worst particle well off.
CorrectionParams mean_norm_params(bool linearize) {
  CorrectionParams prm;
  prm.clamp = false;
  prm.norm = ErrorNorm::Mean;
  prm.tolerance = 2e-3;
  prm.max_iterations = 1000;
  prm.linearize = linearize;
  return prm;
}
}  // namespace

// The mean error can end a correction whose worst particle the first-order
// model left far off; linear_rounds = 2 makes a second round of updates, at
// gradients taken where the first one moved the particles. At rest nothing is
// needed, and no round is forced.
TEST_CASE("a second linearized round lowers the worst particle's error", "[correction]") {
  CorrectionParams prm = mean_norm_params(true);
  BoxFixture one(0.02), two(0.02);
  split_list(one, true);
  split_list(two, true);
  DensityCorrector dc;
  const CorrectionStats s1 = dc.apply(one.p, one.nl, one.grid, one.kernel, 1, prm, Exec::Serial);
  prm.linear_rounds = 2;
  const CorrectionStats s2 = dc.apply(two.p, two.nl, two.grid, two.kernel, 1, prm, Exec::Serial);
  INFO("one round: " << s1.iterations << " updates, " << s1.rounds << " passes, max "
                     << s1.max_error << ", mean " << s1.mean_error << "; two: " << s2.iterations
                     << ", " << s2.rounds << ", " << s2.max_error << ", " << s2.mean_error);
  CHECK(s1.converged);
  CHECK(s1.rounds == 2);
  CHECK(s2.rounds == 3);
  // Measured: max 0.55 % -> 0.41 %, mean 0.117 % -> 0.093 %, one update more.
  CHECK(s2.iterations > s1.iterations);
  CHECK(s2.max_error < 0.85 * s1.max_error);
  CHECK(s2.mean_error < s1.mean_error);

  BoxFixture rest(0.0);
  split_list(rest, true);
  const auto x0 = rest.p.x;
  prm.linear_rounds = 3;
  prm.tolerance = 1e-3;
  const CorrectionStats s0 =
      dc.apply(rest.p, rest.nl, rest.grid, rest.kernel, 1, prm, Exec::Serial);
  CHECK(s0.iterations == 0);
  CHECK(s0.rounds == 1);
  CHECK(rest.p.x == x0);
}

// correction.max_tolerance: with the mean norm, the worst particle's error is
// bounded too. From the same box, each method stops on the mean with a worst
// particle above the bound; with the bound it goes on until both hold. The
// linearized rounds take the bound into their stopping test as well (a
// round's prediction must meet a fraction of it), so they end below it too.
TEST_CASE("a max tolerance bounds the worst particle under the mean norm", "[correction]") {
  const bool linearize = GENERATE(false, true);
  INFO("linearized " << linearize);
  CorrectionParams prm = mean_norm_params(linearize);
  BoxFixture mean_only(0.02), bounded(0.02);
  split_list(mean_only, true);
  split_list(bounded, true);
  DensityCorrector dc;
  const CorrectionStats s1 =
      dc.apply(mean_only.p, mean_only.nl, mean_only.grid, mean_only.kernel, 1, prm, Exec::Serial);
  const real bound = 3e-3;
  prm.max_tolerance = bound;
  const CorrectionStats s2 =
      dc.apply(bounded.p, bounded.nl, bounded.grid, bounded.kernel, 1, prm, Exec::Serial);
  INFO("mean only: " << s1.iterations << " updates, max " << s1.max_error << ", mean "
                     << s1.mean_error << "; bounded: " << s2.iterations << ", " << s2.max_error
                     << ", " << s2.mean_error);
  REQUIRE(s1.converged);
  REQUIRE(s1.max_error > bound);  // else the bound would have nothing to do
  CHECK(s2.converged);
  CHECK(s2.max_error < bound);
  CHECK(s2.mean_error < prm.tolerance);
  CHECK(s2.iterations > s1.iterations);
  // A bound that always holds changes nothing: the same updates, to the bit.
  BoxFixture loose(0.02);
  split_list(loose, true);
  prm.max_tolerance = 0.5;
  const CorrectionStats s3 =
      dc.apply(loose.p, loose.nl, loose.grid, loose.kernel, 1, prm, Exec::Serial);
  CHECK(s3.iterations == s1.iterations);
  CHECK(loose.p.x == mean_only.p.x);
}

namespace {
// The box's fluid in three groups by height (the lowest layers -1, then 0,
// then 1 from the middle up), for frozen pairs.
std::vector<std::int32_t> height_groups(const Particles& p, int n) {
  std::vector<std::int32_t> g(static_cast<std::size_t>(p.size()), -1);
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    const real z = p.x[i].z();
    g[i] = z < 2 ? -1 : z < n / 2 ? 0 : 1;
  }
  return g;
}
}  // namespace

// The pairs of one group (frozen_pairs.hpp) summed once and left out of the
// list, in a correction whose groups move rigidly (each by its members'
// mass-weighted mean move, as the solver's bodies do) or are held still: the
// same moves as over the whole list with the same projection, the members'
// pushes on each other cancelling in their group's mean.
TEST_CASE("frozen pairs give the whole list's moves of rigid and held groups", "[correction]") {
  const std::int32_t held = GENERATE(-1, 1);
  INFO("held group " << held);
  const int n = 8;
  BoxFixture whole(0.15, n, 3), cut(0.15, n, 3);
  split_list(whole, false);
  split_list(cut, false);
  const std::vector<std::int32_t> group = height_groups(cut.p, n);
  FrozenPairs fz;
  fz.build(cut.p, cut.nl, cut.grid, cut.kernel, FrozenGroups{group.data(), held},
           Exec::Parallel);
  // Every pair within a group has left the list.
  CHECK(fz.pairs() < cut.nl.pairs() * 3 / 4);
  const Particles start = whole.p;
  // Each group moves by its members' mean move; the held one not at all.
  auto projector = [&](Particles& p, std::vector<Vec3>& prev) {
    return [&p, &prev, &group, held] {
      Vec3 sum[2] = {Vec3::Zero(), Vec3::Zero()};
      real mass[2] = {0, 0};
      for (Index i = 0; i < p.size(); ++i) {
        if (p.kind[i] != Kind::Fluid || group[i] < 0) continue;
        sum[group[i]] += p.mass[i] * (p.x[i] - prev[i]);
        mass[group[i]] += p.mass[i];
      }
      for (Index i = 0; i < p.size(); ++i) {
        if (p.kind[i] != Kind::Fluid) continue;
        const std::int32_t g = group[i];
        if (g == held) p.x[i] = prev[i];
        else if (g >= 0) p.x[i] = prev[i] + sum[g] / mass[g];
      }
      prev = p.x;
    };
  };
  std::vector<Vec3> prev_whole = whole.p.x, prev_cut = cut.p.x;
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.max_iterations = 4;
  DensityCorrector a, b;
  const CorrectionStats sa = a.apply(whole.p, whole.nl, whole.grid, whole.kernel, 1, prm,
                                     Exec::Parallel, {}, projector(whole.p, prev_whole));
  const CorrectionStats sb = b.apply(cut.p, cut.nl, cut.grid, cut.kernel, 1, prm,
                                     Exec::Parallel, {}, projector(cut.p, prev_cut), &fz);
  REQUIRE(sa.iterations == 4);
  REQUIRE(sb.iterations == 4);
  CHECK(sb.max_error == Approx(sa.max_error).epsilon(1e-10));
  CHECK(sb.mean_error == Approx(sa.mean_error).epsilon(1e-10));
  real largest = 0, worst = 0;
  Vec3 group_move[2] = {Vec3::Zero(), Vec3::Zero()};
  for (Index i = 0; i < start.size(); ++i) {
    if (start.kind[i] != Kind::Fluid) continue;
    largest = std::max(largest, (whole.p.x[i] - start.x[i]).norm());
    worst = std::max(worst, (cut.p.x[i] - whole.p.x[i]).norm());
    if (group[i] == held) CHECK(cut.p.x[i] == start.x[i]);
    if (group[i] >= 0) group_move[group[i]] = whole.p.x[i] - start.x[i];
  }
  CHECK(largest > 1e-2);  // the correction moved particles far
  CHECK(worst < 1e-12);
  // The groups that move moved.
  for (int g = 0; g < 2; ++g)
    if (g != held) CHECK(group_move[g].norm() > 1e-4);
}

TEST_CASE("frozen pairs' density at the start matches the whole list's", "[correction]") {
  const int n = 8;
  BoxFixture whole(0.15, n, 3), cut(0.15, n, 3);
  split_list(whole, false);
  split_list(cut, false);
  const std::vector<std::int32_t> group = height_groups(cut.p, n);
  FrozenPairs fz;
  fz.build(cut.p, cut.nl, cut.grid, cut.kernel, FrozenGroups{group.data(), 0}, Exec::Serial);
  CorrectionParams prm;
  prm.tolerance = 0;
  prm.max_iterations = 0;  // evaluate only
  DensityCorrector a, b;
  a.apply(whole.p, whole.nl, whole.grid, whole.kernel, 1, prm, Exec::Serial);
  b.apply(cut.p, cut.nl, cut.grid, cut.kernel, 1, prm, Exec::Serial, {}, {}, &fz);
  for (Index i = 0; i < cut.p.size(); ++i)
    if (cut.p.kind[i] == Kind::Fluid) CHECK(cut.p.rho[i] == Approx(whole.p.rho[i]).epsilon(1e-13));
  CHECK(cut.p.x == whole.p.x);
}

TEST_CASE("frozen pairs need the nonlinear iteration over a split list", "[correction]") {
  BoxFixture f(0.1, 5, 3);
  std::vector<std::int32_t> group(static_cast<std::size_t>(f.p.size()), 0);
  split_list(f, false);
  FrozenPairs fz;
  fz.build(f.p, f.nl, f.grid, f.kernel, FrozenGroups{group.data(), -1}, Exec::Serial);
  CorrectionParams prm;
  prm.linearize = true;
  DensityCorrector dc;
  CHECK_THROWS_WITH(dc.apply(f.p, f.nl, f.grid, f.kernel, 1, prm, Exec::Serial, {}, {}, &fz),
                    Catch::Contains("frozen pairs"));
}

// Freeing held particles (FrozenPairs::release) updates the sums and the
// list where they change; a build with the new groups gives the same.
TEST_CASE("releasing held particles gives a fresh build's frozen pairs", "[correction]") {
  const int n = 8;
  BoxFixture f(0.15, n, 3);
  f.grid.build_list(f.p.x, f.nl, Exec::Serial, &f.p.kind, true, false);
  std::vector<std::int32_t> group = height_groups(f.p, n);
  const std::int32_t held = 0;
  FrozenPairs released;
  released.build(f.p, f.nl, f.grid, f.kernel, FrozenGroups{group.data(), held}, Exec::Parallel);
  // Free every held particle in one column of the lattice, and a scattered few.
  std::vector<Index> freed;
  for (Index i = 0; i < f.p.size(); ++i) {
    if (f.p.kind[i] != Kind::Fluid || group[i] != held) continue;
    const Vec3& x = f.p.x[i];
    if ((x.x() < 3 && x.y() < 3) || i % 17 == 0) {
      group[i] = -1;
      freed.push_back(i);
    }
  }
  REQUIRE(freed.size() > 10);
  released.release(f.p, f.nl, f.grid, f.kernel, freed, Exec::Parallel);
  FrozenPairs fresh;
  fresh.build(f.p, f.nl, f.grid, f.kernel, FrozenGroups{group.data(), held}, Exec::Parallel);
  CHECK(released.pairs() == fresh.pairs());
  const NeighborList &a = released.list(), &b = fresh.list();
  for (Index i = 0; i < f.p.size(); ++i) {
    CHECK(released.rho(i) == Approx(fresh.rho(i)).margin(1e-13));
    CHECK((released.grad(i) - fresh.grad(i)).norm() < 1e-13);
    CHECK(released.sq(i) == Approx(fresh.sq(i)).margin(1e-13));
    REQUIRE(a.counts[i] == b.counts[i]);
    CHECK(a.split.forward[i] == b.split.forward[i]);
    CHECK(a.split.walls[i] == b.split.walls[i]);
    CHECK(std::equal(a.neighbors(i), a.neighbors(i) + a.counts[i], b.neighbors(i)));
  }
}
