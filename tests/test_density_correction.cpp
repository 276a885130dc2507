// Density uniformization: convergence from a disordered lattice, no motion at
// rest density, the iteration cap.
#include <catch2/catch.hpp>
#include <random>

#include "glacier/density_correction.hpp"
#include "glacier/lattice.hpp"

using namespace glacier;

namespace {
// An n^3 fluid lattice filling a closed box of boundary particles, walls three
// layers thick (the support is two spacings), spacing 1, h = 1.
struct BoxFixture {
  Particles p;
  NeighborGrid grid{[] {
    GridSpec g;
    g.radius = 2.2;
    return g;
  }()};
  NeighborList nl;
  CubicSpline kernel{1.0};

  explicit BoxFixture(real perturbation, int n = 8, int w = 3) {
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
  SECTION("gradient shift, kernel weight") {
    prm.method = CorrectionMethod::GradientShift;
    BoxFixture f(0.1);
    DensityCorrector dc;
    const CorrectionStats st = dc.apply(f.p, f.nl, f.grid, f.kernel, 1.0, prm, Exec::Parallel);
    INFO("iterations " << st.iterations << ", max " << st.max_error);
    CHECK(st.converged);
    CHECK(st.iterations >= 185);  // measured 208 (alpha = 1)
    CHECK(st.iterations <= 230);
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
    CHECK(st.mean_error < 0.8 * st0.mean_error);  // it does reduce the error ...
    CHECK(st.max_error > 1e-2);                   // ... but stalls far above tolerance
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
  CHECK(cheb.iterations * 3 < jacobi.iterations);
}
