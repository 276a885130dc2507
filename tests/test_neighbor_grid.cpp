// Cell-list neighbour grid against an O(N^2) brute-force search.
#include <omp.h>
#include <algorithm>
#include <catch2/catch.hpp>
#include <random>
#include <set>
#include <utility>

#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

using namespace glacier;

namespace {
using PairSet = std::set<std::pair<Index, Index>>;

PairSet brute_force(const std::vector<Vec3>& x, const NeighborGrid& g) {
  PairSet s;
  const real r2 = g.radius() * g.radius();
  for (Index i = 0; i < static_cast<Index>(x.size()); ++i)
    for (Index j = 0; j < static_cast<Index>(x.size()); ++j)
      if (i != j && g.displacement(x[i], x[j]).squaredNorm() < r2) s.insert({i, j});
  return s;
}

PairSet from_query(const std::vector<Vec3>& x, const NeighborGrid& g) {
  PairSet s;
  for (Index i = 0; i < static_cast<Index>(x.size()); ++i)
    g.for_each_neighbor(x, i, [&](Index j, const Vec3& d, real r2) {
      CHECK(r2 == Approx(d.squaredNorm()));
      CHECK(s.insert({i, j}).second);  // each neighbour reported once
    });
  return s;
}

PairSet from_list(const NeighborList& nl) {
  PairSet s;
  for (Index i = 0; i < nl.size(); ++i)
    for (Index k = 0; k < nl.count(i); ++k) CHECK(s.insert({i, nl.neighbors(i)[k]}).second);
  return s;
}

void check_against_brute_force(const std::vector<Vec3>& x, const GridSpec& spec) {
  for (Exec exec : {Exec::Serial, Exec::Parallel}) {
    NeighborGrid g(spec);
    g.build(x, exec);
    const PairSet expect = brute_force(x, g);
    CHECK(from_query(x, g) == expect);
    NeighborList nl;
    g.build_list(x, nl, exec);
    CHECK(from_list(nl) == expect);
    CHECK_FALSE(nl.has_wet);  // no kinds: no wet boundary to name
  }
}

std::vector<Vec3> random_points(int n, const Vec3& lo, const Vec3& hi, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<Vec3> x(n);
  for (auto& p : x)
    for (int k = 0; k < 3; ++k) p[k] = std::uniform_real_distribution<real>(lo[k], hi[k])(rng);
  return x;
}
}  // namespace

TEST_CASE("random sets match brute force, negative coordinates included", "[grid]") {
  GridSpec spec;
  spec.radius = 0.7;
  check_against_brute_force(random_points(600, Vec3(-3, -2, -5), Vec3(2, 1, -1), 1), spec);
  check_against_brute_force(random_points(300, Vec3(-0.2, -0.2, -0.2), Vec3(0.2, 0.2, 0.2), 2),
                            spec);  // everything in one cell
}

TEST_CASE("pairs exactly at the radius and points on cell faces", "[grid]") {
  // Integer lattice with radius 1: the face neighbours sit exactly at the
  // radius and are excluded (neighbours are strictly closer than the radius);
  // every point lies on a cell face.
  std::vector<Vec3> x;
  for (int a = -2; a <= 2; ++a)
    for (int b = -2; b <= 2; ++b)
      for (int c = -2; c <= 2; ++c) x.emplace_back(a, b, c);
  GridSpec spec;
  spec.radius = 1;
  NeighborGrid g(spec);
  g.build(x, Exec::Serial);
  CHECK(brute_force(x, g).empty());
  check_against_brute_force(x, spec);
  spec.radius = 1.0000001;  // now the six face neighbours are in
  NeighborGrid g2(spec);
  g2.build(x, Exec::Serial);
  const Index centre = 62;  // (0, 0, 0)
  REQUIRE(x[centre] == Vec3(0, 0, 0));
  int count = 0;
  g2.for_each_neighbor(x, centre, [&](Index, const Vec3&, real) { ++count; });
  CHECK(count == 6);
  check_against_brute_force(x, spec);
}

TEST_CASE("periodic axes wrap with minimum-image displacements", "[grid]") {
  GridSpec spec;
  spec.radius = 0.9;
  spec.periodic = {true, false, true};
  spec.lo = Vec3(-1, 0, 0);
  spec.hi = Vec3(4, 0, 3);
  // Random points, some outside the periodic box (they wrap).
  check_against_brute_force(random_points(500, Vec3(-1.5, -2, -0.5), Vec3(4.5, 2, 3.5), 3), spec);
  // A pair across the seam of x: distance 0.2 through the seam.
  std::vector<Vec3> x{Vec3(-0.9, 0, 1), Vec3(3.9, 0, 1)};
  NeighborGrid g(spec);
  g.build(x, Exec::Serial);
  int seen = 0;
  g.for_each_neighbor(x, 0, [&](Index j, const Vec3& d, real) {
    CHECK(j == 1);
    CHECK(d.x() == Approx(0.2));
    ++seen;
  });
  CHECK(seen == 1);
  // Only 2 cells on x (length 5, radius 2.4): the stencil must not visit a cell twice.
  spec.radius = 2.4;
  spec.periodic = {true, false, false};
  check_against_brute_force(random_points(200, Vec3(-1, -2, 0), Vec3(4, 2, 3), 4), spec);
}

TEST_CASE("the minimum image equals d - len round(d / len), near the box and far from it",
          "[grid]") {
  GridSpec spec;
  spec.radius = 0.9;
  spec.periodic = {true, false, true};
  spec.lo = Vec3(-1, 0, 0);
  spec.hi = Vec3(4, 0, 3);
  const NeighborGrid g(spec);
  const Vec3 len(5, 0, 3);
  auto rounded = [&](const Vec3& d) {
    Vec3 e = d;
    for (int k : {0, 2}) e[k] = d[k] - len[k] * std::round(d[k] / len[k]);
    return e;
  };
  std::mt19937 rng(11);
  int checked = 0;
  // Differences up to 1.5 periods (the select's range) and up to 40 (rounded).
  for (real span : {1.49, 40.0}) {
    std::uniform_real_distribution<real> u(-span, span);
    for (int n = 0; n < 20000; ++n) {
      const Vec3 xi(u(rng) * len.x(), u(rng) * 7, u(rng) * len.z());
      const Vec3 xj(u(rng) * 0.1, u(rng), u(rng) * 0.1);
      const Vec3 d = xi - xj, got = g.displacement(xi, xj), want = rounded(d);
      REQUIRE(got.y() == d.y());  // an axis that does not wrap is untouched, bit for bit
      for (int k : {0, 2}) {
        // Bit for bit, but where d lies within rounding of half a period from
        // an image: both images are then half a period away, beyond any
        // search radius (the box is at least two radii long).
        const real frac = std::abs(d[k] / len[k] - std::round(d[k] / len[k]));
        if (std::abs(frac - 0.5) < 1e-12) continue;
        REQUIRE(got[k] == want[k]);
        REQUIRE(std::abs(got[k]) <= len[k] / 2);
        ++checked;
      }
    }
  }
  CHECK(checked > 79000);
  // Exactly one period apart, and the seam pair of the test above.
  CHECK(g.displacement(Vec3(4, 0, 0), Vec3(-1, 0, 0)) == Vec3::Zero());
  CHECK(g.displacement(Vec3(-0.9, 0, 1), Vec3(3.9, 0, 1)).x() == Approx(0.2));
  // A non-finite difference stays non-finite.
  CHECK(std::isnan(g.displacement(Vec3(std::nan(""), 0, 0), Vec3::Zero()).x()));
}

TEST_CASE("empty set and single particle", "[grid]") {
  GridSpec spec;
  spec.radius = 1;
  NeighborGrid g(spec);
  std::vector<Vec3> none;
  g.build(none, Exec::Parallel);
  NeighborList nl;
  g.build_list(none, nl, Exec::Parallel);
  CHECK(nl.size() == 0);
  CHECK(nl.pairs() == 0);
  std::vector<Vec3> one{Vec3(5, -5, 0.5)};
  g.build(one, Exec::Parallel);
  g.build_list(one, nl, Exec::Parallel);
  CHECK(nl.size() == 1);
  CHECK(nl.count(0) == 0);
}

TEST_CASE("cell order is a stable permutation, the same serial and parallel", "[grid]") {
  GridSpec spec;
  spec.radius = 0.5;
  const auto x = random_points(20000, Vec3(0, 0, 0), Vec3(6, 5, 4), 5);  // parallel path
  NeighborGrid gs(spec), gp(spec);
  gs.build(x, Exec::Serial);
  gp.build(x, Exec::Parallel);
  CHECK(gs.cell_order() == gp.cell_order());
  std::vector<Index> sorted = gs.cell_order();
  std::sort(sorted.begin(), sorted.end());
  for (Index i = 0; i < static_cast<Index>(sorted.size()); ++i) REQUIRE(sorted[i] == i);
  // Counts add up, starts are their prefix sums.
  Index total = 0;
  for (Index c = 0; c < gs.cell_count(); ++c) {
    CHECK(gs.cell_start()[c] == total);
    total += gs.cell_counts()[c];
  }
  CHECK(total == 20000);
  // After permuting the positions by cell order the grid answers for the new indices.
  std::vector<Vec3> y(x.size());
  for (std::size_t m = 0; m < x.size(); ++m) y[m] = x[gs.cell_order()[m]];
  gs.renumber_to_cell_order();
  NeighborList a, b;
  gs.build_list(y, a, Exec::Parallel);
  NeighborGrid fresh(spec);
  fresh.build(y, Exec::Serial);
  fresh.build_list(y, b, Exec::Serial);
  CHECK(from_list(a) == from_list(b));
}

TEST_CASE("the parallel sort lays out every run as the serial one, any thread count", "[grid]") {
  // A dense box (fewer runs than particles) and a sparse one (a small cloud
  // in a large box, as the dam break's fluid in its tank: more runs than
  // particles); with kinds, every fluid particle's run comes after every
  // boundary one. Three threads split the runs and particles unevenly.
  GridSpec spec;
  spec.radius = 0.5;
  auto dense = random_points(20000, Vec3(0, 0, 0), Vec3(6, 5, 4), 11);
  auto sparse = random_points(12000, Vec3(1, 1, 1), Vec3(3, 3, 2), 12);
  for (Vec3 corner : {Vec3(-20, -15, -8), Vec3(20, 15, 8)}) sparse.push_back(corner);
  const int threads_before = omp_get_max_threads();
  for (const auto* x : {&dense, &sparse}) {
    std::vector<Kind> kind(x->size(), Kind::Fluid);
    for (std::size_t i = 0; i < kind.size(); i += 3) kind[i] = Kind::Boundary;
    const std::vector<Kind>* none = nullptr;
    const std::vector<Kind>* by_kind = &kind;
    for (const std::vector<Kind>* k : {none, by_kind}) {
      NeighborGrid gs(spec);
      gs.build(*x, Exec::Serial, k);
      const std::size_t runs = gs.cell_start().size() - 1;
      CHECK(runs == static_cast<std::size_t>(gs.cell_count()) * (k ? 2 : 1));
      if (x == &sparse) CHECK(runs > x->size());
      for (int threads : {2, 3}) {
        omp_set_num_threads(threads);
        NeighborGrid gp(spec);
        gp.build(*x, Exec::Parallel, k);
        CHECK(gp.cell_order() == gs.cell_order());
        CHECK(gp.cell_start() == gs.cell_start());
        CHECK(gp.cell_counts() == gs.cell_counts());
      }
      omp_set_num_threads(threads_before);
      // The serial layout itself: starts are the prefix sums of the counts.
      Index total = 0;
      for (std::size_t c = 0; c < runs; ++c) {
        REQUIRE(gs.cell_start()[c] == total);
        total += gs.cell_counts()[c];
      }
      CHECK(gs.cell_start()[runs] == total);
      CHECK(total == static_cast<Index>(x->size()));
    }
  }
}

TEST_CASE("a non-finite position is an error naming the particle", "[grid]") {
  GridSpec spec;
  spec.radius = 1;
  NeighborGrid g(spec);
  std::vector<Vec3> x{Vec3(0, 0, 0), Vec3(1, 1, 1), Vec3(2, 2, 2), Vec3(0, std::nan(""), 0)};
  for (Exec exec : {Exec::Serial, Exec::Parallel})
    CHECK_THROWS_WITH(g.build(x, exec), Catch::Contains("particle 3 has a non-finite position"));
  x[3] = Vec3(0, 0, INFINITY);
  CHECK_THROWS_AS(g.build(x, Exec::Serial), NumericalError);
}

TEST_CASE("a periodic box shorter than two radii is refused", "[grid]") {
  GridSpec spec;
  spec.radius = 1;
  spec.periodic = {false, true, false};
  spec.hi = Vec3(0, 1.5, 0);
  CHECK_THROWS_WITH(NeighborGrid(spec),
                    Catch::Contains("axis y") && Catch::Contains("at least twice"));
  spec.radius = -1;
  CHECK_THROWS_AS(NeighborGrid(spec), ConfigError);
}

TEST_CASE("three periodic cells: both seam images of a row are searched", "[grid]") {
  GridSpec spec;
  spec.radius = 1;
  spec.periodic = {true, true, true};
  spec.lo = Vec3(0, 0, 0);
  spec.hi = Vec3(3, 3.2, 3.5);  // 3 cells on every axis
  check_against_brute_force(random_points(400, Vec3(-0.5, -0.5, -0.5), Vec3(3.5, 3.7, 4), 7), spec);
}

TEST_CASE("with kinds, boundary particles list only their fluid neighbours", "[grid]") {
  // Fluid in the lower half, boundary everywhere: boundary particles far from
  // the fluid get empty lists. A boundary particle's list is the transpose of
  // the fluid lists, so it ascends, and it is the same serial or parallel.
  std::vector<Vec3> x = random_points(700, Vec3(0, 0, 0), Vec3(4, 3, 6), 11);
  std::vector<Kind> kind(x.size());
  for (std::size_t i = 0; i < x.size(); ++i)
    kind[i] = (x[i].z() < 2 && i % 3 != 0) ? Kind::Fluid : Kind::Boundary;
  for (const bool periodic : {false, true}) {
    GridSpec spec;
    spec.radius = 0.6;
    if (periodic) {
      spec.periodic = {true, true, false};
      spec.hi = Vec3(4, 3, 0);
    }
    NeighborList serial;
    const int threads_before = omp_get_max_threads();
    // Serial, then two and three threads (each thread counts and fills the
    // transposed entries of its own share of the fluid particles).
    for (int threads : {1, 2, 3}) {
      const Exec exec = threads == 1 ? Exec::Serial : Exec::Parallel;
      omp_set_num_threads(threads);
      NeighborGrid g(spec);
      g.build(x, exec);
      PairSet expect;
      for (const auto& [i, j] : brute_force(x, g))
        if (kind[i] == Kind::Fluid || kind[j] == Kind::Fluid) expect.insert({i, j});
      NeighborList nl;
      g.build_list(x, nl, exec, &kind);
      CHECK(from_list(nl) == expect);
      Index empty_boundary = 0, listed_boundary = 0;
      for (Index i = 0; i < nl.size(); ++i) {
        if (kind[i] != Kind::Boundary) continue;
        empty_boundary += nl.count(i) == 0;
        listed_boundary += nl.count(i) > 1;
        const Index* e = nl.neighbors(i);
        for (Index k = 0; k < nl.count(i); ++k) {
          CHECK(kind[e[k]] == Kind::Fluid);
          if (k > 0) CHECK(e[k - 1] < e[k]);
        }
      }
      CHECK(empty_boundary > 100);  // the boundary above z = 2.6 sees no fluid
      CHECK(listed_boundary > 50);  // lists long enough to show their order
      // The wet boundary particles: those with a fluid neighbour, ascending.
      REQUIRE(nl.has_wet);
      std::vector<Index> wet;
      for (Index i = 0; i < nl.size(); ++i)
        if (kind[i] == Kind::Boundary && nl.count(i) > 0) wet.push_back(i);
      CHECK(nl.wet == wet);
      if (exec == Exec::Serial) {
        serial = nl;
      } else {
        for (Index i = 0; i < nl.size(); ++i)
          CHECK(std::equal(nl.neighbors(i), nl.neighbors(i) + nl.count(i), serial.neighbors(i),
                           serial.neighbors(i) + serial.count(i)));
      }
    }
    omp_set_num_threads(threads_before);
  }
}

TEST_CASE("a split list holds each fluid pair forward once, in phases that never share a slab",
          "[grid]") {
  // Fluid in the lower part, boundary everywhere. Boxes with the slab axis
  // open, periodic with an even and with an odd number of slabs, and one so
  // small that there is one slab.
  struct Case {
    Vec3 hi;
    std::array<bool, 3> periodic;
    real radius;
  };
  const Case cases[] = {{Vec3(6, 3, 2.5), {false, false, false}, 0.6},
                        {Vec3(6, 3, 2.5), {true, true, false}, 0.6},
                        {Vec3(6.3, 3, 2.5), {true, false, false}, 0.7},
                        {Vec3(1.2, 1.2, 1.2), {true, true, true}, 0.55}};
  for (const Case& c : cases) {
    std::vector<Vec3> x = random_points(900, Vec3(0, 0, 0), c.hi, 5);
    std::vector<Kind> kind(x.size());
    for (std::size_t i = 0; i < x.size(); ++i)
      kind[i] = (x[i].z() < 0.7 * c.hi.z() && i % 4 != 0) ? Kind::Fluid : Kind::Boundary;
    GridSpec spec;
    spec.radius = c.radius;
    spec.periodic = c.periodic;
    spec.hi = c.hi;
    NeighborList serial, serial_half;
    for (Exec exec : {Exec::Serial, Exec::Parallel}) {
      NeighborGrid g(spec);
      g.build(x, exec);
      NeighborList plain, nl;
      g.build_list(x, plain, exec, &kind);
      g.build_list(x, nl, exec, &kind, true);
      REQUIRE(nl.split.on);
      REQUIRE_FALSE(plain.split.on);
      // The same neighbours as the unsplit list.
      CHECK(from_list(nl) == from_list(plain));
      const ListSplit& sp = nl.split;
      const Index nslabs = static_cast<Index>(sp.slab_start.size()) - 1;
      INFO("axis " << sp.axis << ", " << nslabs << " slabs");
      if (c.hi.x() < 2) {
        CHECK(sp.axis == -1);
        CHECK(nslabs == 1);
      } else {
        CHECK(sp.axis == 0);  // the axis with the most cells
        CHECK(nslabs >= 8);
      }
      // Each fluid particle in `order` once, ascending within its slab.
      const Index n = static_cast<Index>(x.size());
      std::vector<Index> slab(static_cast<std::size_t>(n), -1);
      for (Index s = 0; s < nslabs; ++s)
        for (Index k = sp.slab_start[s]; k < sp.slab_start[s + 1]; ++k) {
          const Index i = sp.order[k];
          CHECK(slab[i] == -1);
          slab[i] = s;
          if (k > sp.slab_start[s]) CHECK(sp.order[k - 1] < i);
        }
      const bool wraps = sp.axis >= 0 && spec.periodic[sp.axis];
      auto next = [&](Index s) { return s + 1 < nslabs ? s + 1 : (wraps ? 0 : -1); };
      // Entries: forward fluid, then boundary, then the other fluid; each
      // fluid pair forward of exactly one of its two particles, which lies
      // in the other's slab or the one before.
      PairSet forward;
      for (Index i = 0; i < n; ++i) {
        CHECK((kind[i] == Kind::Fluid) == (slab[i] >= 0));
        const Index* e = nl.neighbors(i);
        if (kind[i] != Kind::Fluid) {
          CHECK(sp.forward[i] == 0);
          CHECK(sp.walls[i] == 0);
          continue;
        }
        for (Index k = 0; k < nl.count(i); ++k) {
          const Index j = e[k];
          if (k < sp.forward[i]) {
            REQUIRE(kind[j] == Kind::Fluid);
            CHECK((slab[j] == next(slab[i]) || (slab[j] == slab[i] && g.slot(j) > g.slot(i))));
            CHECK(forward.insert({std::min(i, j), std::max(i, j)}).second);
          } else if (k < sp.forward[i] + sp.walls[i]) {
            CHECK(kind[j] == Kind::Boundary);
          } else {
            CHECK(kind[j] == Kind::Fluid);
          }
        }
      }
      PairSet fluid_pairs;
      for (const auto& [i, j] : from_list(plain))
        if (kind[i] == Kind::Fluid && kind[j] == Kind::Fluid && i < j) fluid_pairs.insert({i, j});
      CHECK(forward == fluid_pairs);
      CHECK(forward.size() > 500);
      // Within a phase no two slabs write to the same one (a slab writes to
      // itself and to the next), and every slab with fluid is in one phase.
      std::vector<int> in_phase(static_cast<std::size_t>(nslabs), 0);
      for (const std::vector<Index>& phase : sp.phases) {
        std::vector<int> written(static_cast<std::size_t>(nslabs), 0);
        for (Index s : phase) {
          ++in_phase[s];
          CHECK(++written[s] == 1);
          if (next(s) >= 0) CHECK(++written[next(s)] == 1);
        }
      }
      for (Index s = 0; s < nslabs; ++s)
        CHECK(in_phase[s] == (sp.slab_start[s + 1] > sp.slab_start[s] ? 1 : 0));
      CHECK(sp.phases[2].empty() == !(wraps && nslabs % 2 == 1));
      if (c.hi.x() > 6.2) CHECK(nslabs % 2 == 1);  // the case of a phase of its own
      // The same list, serial or parallel.
      if (exec == Exec::Serial) {
        serial = nl;
      } else {
        for (Index i = 0; i < n; ++i)
          CHECK(std::equal(nl.neighbors(i), nl.neighbors(i) + nl.count(i), serial.neighbors(i),
                           serial.neighbors(i) + serial.count(i)));
        CHECK(sp.order == serial.split.order);
        CHECK(sp.phases == serial.split.phases);
      }

      // The half list, from the grid binned by kind: a fluid particle's
      // forward neighbours and its boundary ones, nothing else; every fluid
      // pair forward of one of its particles; the boundary lists as before.
      NeighborList refused;
      CHECK_THROWS_AS(g.build_list(x, refused, exec, &kind, true, true), std::logic_error);
      NeighborGrid gk(spec);
      gk.build(x, exec, &kind);
      REQUIRE(gk.binned_by_kind());
      for (Index k = 1; k < n; ++k)  // every boundary particle sorted before every fluid one
        CHECK(!(kind[gk.cell_order()[k - 1]] == Kind::Fluid &&
                kind[gk.cell_order()[k]] != Kind::Fluid));
      NeighborList half;
      gk.build_list(x, half, exec, &kind, true, true);
      REQUIRE(half.split.half);
      const ListSplit& hp = half.split;
      CHECK(hp.order == sp.order);
      PairSet half_forward;
      std::size_t entries = 0;
      for (Index i = 0; i < n; ++i) {
        const Index* e = half.neighbors(i);
        std::vector<Index> got(e, e + half.count(i)), want;
        entries += got.size();
        const Index* pe = plain.neighbors(i);
        if (kind[i] != Kind::Fluid) {
          CHECK(hp.forward[i] == 0);
          CHECK(hp.walls[i] == 0);
          CHECK(std::is_sorted(got.begin(), got.end()));
          want.assign(pe, pe + plain.count(i));
          std::sort(want.begin(), want.end());
          CHECK(got == want);
          continue;
        }
        REQUIRE(half.count(i) == hp.forward[i] + hp.walls[i]);
        for (Index k = 0; k < hp.forward[i]; ++k) {
          const Index j = e[k];
          REQUIRE(kind[j] == Kind::Fluid);
          CHECK((slab[j] == next(slab[i]) || (slab[j] == slab[i] && gk.slot(j) > gk.slot(i))));
          CHECK(half_forward.insert({std::min(i, j), std::max(i, j)}).second);
        }
        std::vector<Index> walls(e + hp.forward[i], e + half.count(i));
        for (Index k = 0; k < plain.count(i); ++k)
          if (kind[pe[k]] != Kind::Fluid) want.push_back(pe[k]);
        std::sort(walls.begin(), walls.end());
        std::sort(want.begin(), want.end());
        CHECK(walls == want);
      }
      CHECK(half_forward == fluid_pairs);
      CHECK(entries < plain.pairs());
      if (exec == Exec::Serial) {
        serial_half = half;
      } else {
        for (Index i = 0; i < n; ++i)
          CHECK(std::equal(half.neighbors(i), half.neighbors(i) + half.count(i),
                           serial_half.neighbors(i),
                           serial_half.neighbors(i) + serial_half.count(i)));
      }
    }
  }
}

TEST_CASE("a large split list is the same serial and on 2 or 3 threads", "[grid]") {
  // Enough fluid (over 4096) that the slab sort and the transpose run
  // threaded; the boundary first and interleaved with the fluid, in an open
  // box and one periodic across the slabs.
  const auto x = random_points(24000, Vec3(0, 0, 0), Vec3(9, 4, 3), 21);
  std::vector<Kind> kind(x.size(), Kind::Fluid);
  for (std::size_t i = 0; i < kind.size(); ++i)
    if (i < 6000 || i % 5 == 0) kind[i] = Kind::Boundary;
  const int threads_before = omp_get_max_threads();
  for (const bool periodic : {false, true}) {
    GridSpec spec;
    spec.radius = 0.3;
    if (periodic) {
      spec.periodic = {true, false, false};
      spec.hi = Vec3(9, 0, 0);
    }
    INFO((periodic ? "periodic" : "open"));
    NeighborGrid gs(spec);
    gs.build(x, Exec::Serial, &kind);
    NeighborList a;
    gs.build_list(x, a, Exec::Serial, &kind, true, true);
    REQUIRE(a.split.phases[0].size() > 1);
    for (int threads : {2, 3}) {
      omp_set_num_threads(threads);
      NeighborGrid gp(spec);
      gp.build(x, Exec::Parallel, &kind);
      NeighborList b;
      gp.build_list(x, b, Exec::Parallel, &kind, true, true);
      CHECK(b.split.order == a.split.order);
      CHECK(b.split.slab_start == a.split.slab_start);
      CHECK(b.split.phases == a.split.phases);
      CHECK(b.split.forward == a.split.forward);
      CHECK(b.split.walls == a.split.walls);
      CHECK(b.wet == a.wet);
      bool same = b.size() == a.size();
      for (Index i = 0; same && i < a.size(); ++i)
        same = std::equal(a.neighbors(i), a.neighbors(i) + a.count(i), b.neighbors(i),
                          b.neighbors(i) + b.count(i));
      CHECK(same);
    }
    omp_set_num_threads(threads_before);
  }
}

TEST_CASE("listed batches keep exactly the pairs inside r2max, in list order", "[grid]") {
  // Lists longer than one batch (about 110 neighbours at this density), so
  // both the cut inside a batch and the carry-over between batches are seen;
  // with and without a periodic axis (the two take different gather loops).
  const std::vector<Vec3> x = random_points(900, Vec3(0, 0, 0), Vec3(3, 3, 3), 21);
  const bool periodic = GENERATE(false, true);
  GridSpec spec;
  spec.radius = 0.9;
  if (periodic) {
    spec.periodic = {true, false, false};
    spec.hi = Vec3(3, 0, 0);
  }
  NeighborGrid g(spec);
  CHECK(g.any_periodic() == periodic);
  g.build(x, Exec::Serial);
  NeighborList nl;
  g.build_list(x, nl, Exec::Serial);
  for (const real cut : {0.0, 0.45, 0.7, 1e9}) {
    const real r2max = cut * cut;
    Index visited = 0, longer_than_batch = 0;
    for (Index i = 0; i < nl.size(); ++i) {
      std::vector<Index> expect;
      std::vector<real> expect_r2;
      for_each_listed_neighbor(nl, g, x, i, [&](Index j, const Vec3& d, real r2) {
        CHECK(r2 == d.squaredNorm());
        if (r2 < r2max) {
          expect.push_back(j);
          expect_r2.push_back(r2);
        }
      });
      longer_than_batch += nl.count(i) > PairBatch::kMax;
      std::vector<Index> got;
      std::vector<real> got_r2;
      PairBatch b;
      for_each_listed_batch(nl, g, x, i, 0, nl.count(i), r2max, b, [&](const PairBatch& pb, Index) {
        CHECK(pb.n > 0);  // an empty batch is never handed over
        CHECK(pb.n <= PairBatch::kMax);
        for (int k = 0; k < pb.n; ++k) {
          got.push_back(pb.j[k]);
          got_r2.push_back(pb.r2[k]);
          const Vec3 d = g.displacement(x[i], x[pb.j[k]]);
          CHECK(pb.dx[k] == d.x());
          CHECK(pb.dy[k] == d.y());
          CHECK(pb.dz[k] == d.z());
        }
      });
      CHECK(got == expect);
      CHECK(got_r2 == expect_r2);
      visited += static_cast<Index>(got.size());
    }
    CHECK(longer_than_batch > 0);
    if (cut == 0.0) CHECK(visited == 0);
    Index listed = 0;
    for (Index i = 0; i < nl.size(); ++i) listed += nl.count(i);
    if (cut > 1) CHECK(visited == listed);
  }
}

TEST_CASE("after moves, list_holds_pairs says whether every pair within reach is listed",
          "[grid]") {
  // A list built at x0 with radius 0.6; then every particle but a few moves
  // less than (radius - reach) / 2 = 0.05, and those few move up to 0.12 or
  // 0.4, or far: two of them meet where no other particle is. The answer must be
  // brute force's: every pair closer than reach at the new positions is
  // named by one of its two lists (with kinds, pairs with a fluid particle).
  // Lists without kinds, with kinds, split and half; open and periodic.
  struct Mode {
    bool kinds, split, half;
  };
  const Mode modes[] = {
      {false, false, false}, {true, false, false}, {true, true, false}, {true, true, true}};
  const real radius = 0.6, reach = 0.5, slow = 0.049;
  const std::vector<Vec3> x0 = random_points(900, Vec3(0, 0, 0), Vec3(4, 3, 2.5), 31);
  std::vector<Kind> kind(x0.size());
  for (std::size_t i = 0; i < x0.size(); ++i)
    kind[i] = (x0[i].z() < 1.8 && i % 4 != 0) ? Kind::Fluid : Kind::Boundary;
  for (const bool periodic : {false, true}) {
    GridSpec spec;
    spec.radius = radius;
    if (periodic) {
      spec.periodic = {true, true, false};
      spec.hi = Vec3(4, 3, 0);
    }
    for (const Mode& m : modes) {
      INFO((periodic ? "periodic" : "open")
           << ", kinds " << m.kinds << ", split " << m.split << ", half " << m.half);
      NeighborGrid g(spec);
      g.build(x0, Exec::Serial, m.kinds ? &kind : nullptr);
      NeighborList nl;
      g.build_list(x0, nl, Exec::Serial, m.kinds ? &kind : nullptr, m.split, m.half);
      const PairSet listed = from_list(nl);
      std::mt19937 rng(7);
      std::uniform_real_distribution<real> u(-1, 1);
      auto in_ball = [&](real r) {
        Vec3 d;
        do d = Vec3(u(rng), u(rng), u(rng));
        while (d.squaredNorm() > 1);
        return Vec3(r * d);
      };
      std::uniform_int_distribution<Index> pick(0, static_cast<Index>(x0.size()) - 1);
      auto pick_moving = [&] {
        Index i;
        do i = pick(rng);
        while (m.kinds && kind[i] != Kind::Fluid);
        return i;
      };
      int held = 0, missed = 0, met = 0;
      for (int trial = 0; trial < 60; ++trial) {
        std::vector<Vec3> x = x0;
        for (std::size_t i = 0; i < x.size(); ++i)
          if (!m.kinds || kind[i] == Kind::Fluid) x[i] += in_ball(slow);
        std::vector<Index> moved;
        const int few = 1 + trial % 4;
        for (int k = 0; k < few; ++k) {
          const Index i = pick_moving();
          if (std::find(moved.begin(), moved.end(), i) != moved.end()) continue;
          x[i] = x0[i] + in_ball(trial % 3 == 0 ? 0.4 : 0.12);
          moved.push_back(i);
        }
        if (trial % 5 == 4) {
          // Two particles far apart at the build meet above the cloud (which
          // ends at z = 2.5), where nothing else is within reach: only the
          // moved-against-moved check sees that pair.
          Index a, b;
          do {
            a = pick_moving();
            b = pick_moving();
          } while (a == b || g.displacement(x0[a], x0[b]).norm() < 1.3);
          const Vec3 above(x0[a].x(), x0[a].y(), 3.4);
          x[a] = above + in_ball(0.1);
          x[b] = above + in_ball(0.1);
          for (const Index i : {a, b})
            if (std::find(moved.begin(), moved.end(), i) == moved.end()) moved.push_back(i);
          ++met;
        }
        bool expect = true;
        for (Index i = 0; expect && i < static_cast<Index>(x.size()); ++i)
          for (Index j = i + 1; expect && j < static_cast<Index>(x.size()); ++j) {
            if (m.kinds && kind[i] != Kind::Fluid && kind[j] != Kind::Fluid) continue;
            if (g.displacement(x[i], x[j]).squaredNorm() >= reach * reach) continue;
            expect = listed.count({i, j}) > 0 || listed.count({j, i}) > 0;
          }
        INFO("trial " << trial << ", " << moved.size() << " moved");
        CHECK(list_holds_pairs(g, nl, x, m.kinds ? &kind : nullptr, moved, reach, Exec::Serial) ==
              expect);
        CHECK(list_holds_pairs(g, nl, x, m.kinds ? &kind : nullptr, moved, reach, Exec::Parallel) ==
              expect);
        (expect ? held : missed) += 1;
      }
      // Both answers are seen, so neither is returned blindly.
      CHECK(held >= 10);
      CHECK(missed >= 10);
      CHECK(met == 12);
    }
  }
}
