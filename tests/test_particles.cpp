// Particle storage: every field follows a permutation.
#include <algorithm>
#include <catch2/catch.hpp>
#include <numeric>
#include <random>

#include "glacier/core/particles.hpp"

using namespace glacier;

TEST_CASE("permute reorders every per-particle field alike", "[particles]") {
  Particles p;
  const Index n = 50;
  for (Index i = 0; i < n; ++i) {
    p.add(i % 3 ? Kind::Fluid : Kind::Boundary, Vec3(i, 2 * i, 3 * i), 1 + i, 10 + i, 1000 + i);
    p.v[i] = Vec3(-i, 0, i);
    p.v_prev[i] = Vec3(0, i, 0);
    p.cluster[i] = i % 5;
    p.cluster_size[i] = 7 * i;
  }
  int fields = 0;
  p.for_each_field([&](auto&) { ++fields; });
  // A new field must be added to the checks below before this count is raised.
  REQUIRE(fields == 9);

  std::vector<Index> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(3));
  p.permute(order);
  for (Index m = 0; m < n; ++m) {
    const Index i = order[m];
    CHECK(p.x[m] == Vec3(i, 2 * i, 3 * i));
    CHECK(p.v[m] == Vec3(-i, 0, i));
    CHECK(p.v_prev[m] == Vec3(0, i, 0));
    CHECK(p.mass[m] == 1 + i);
    CHECK(p.rho[m] == 10 + i);
    CHECK(p.kind[m] == (i % 3 ? Kind::Fluid : Kind::Boundary));
    CHECK(p.cluster[m] == i % 5);
    CHECK(p.cluster_size[m] == 7 * i);
    CHECK(p.id[m] == static_cast<std::uint64_t>(1000 + i));
  }
  CHECK(p.count(Kind::Boundary) == 17);
}

TEST_CASE("without clusters v_prev is not kept, and every other field still follows",
          "[particles]") {
  Particles p;
  p.keep_v_prev(false);
  for (Index i = 0; i < 20; ++i) {
    p.add(Kind::Fluid, Vec3(i, 0, 0), 1, 1, static_cast<std::uint64_t>(i));
    p.v[i] = Vec3(i, -i, 0);
  }
  int fields = 0;
  p.for_each_field([&](auto&) { ++fields; });
  CHECK(fields == 8);
  std::vector<Index> order(20);
  std::iota(order.rbegin(), order.rend(), 0);  // reversed
  p.permute(order);
  CHECK(p.v_prev.empty());
  CHECK(p.v.size() == 20);
  CHECK(p.x[0] == Vec3(19, 0, 0));
  CHECK(p.v[0] == Vec3(19, -19, 0));
  // Kept again, it starts as v: no velocity change yet to fluidize on.
  p.keep_v_prev(true);
  REQUIRE(p.v_prev.size() == 20);
  CHECK(p.v_prev == p.v);
  p.add(Kind::Fluid, Vec3(30, 0, 0), 1, 1, 30);
  CHECK(p.v_prev.size() == 21);
}

TEST_CASE("span holds every particle of a kind and no more than it must", "[particles]") {
  Particles p;
  CHECK(p.span(Kind::Fluid).size() == 0);
  const Kind B = Kind::Boundary, F = Kind::Fluid;
  // Sorted by kind, boundary first (as the grid bins for half lists), then
  // mixed, then each kind alone, at either end.
  const std::vector<std::vector<Kind>> layouts = {
      {B, B, B, F, F}, {F, B, F, B, B, F, B}, {F, F, F}, {B}, {F, B, B, B}, {B, B, F}};
  for (const auto& kinds : layouts) {
    Particles q;
    for (std::size_t i = 0; i < kinds.size(); ++i)
      q.add(kinds[i], Vec3::Zero(), 1, 1, static_cast<std::uint64_t>(i));
    for (const Kind k : {F, B}) {
      const IndexRange r = q.span(k);
      const Index n = q.count(k);
      INFO("layout of " << kinds.size() << ", kind " << static_cast<int>(k));
      if (n == 0) {
        CHECK(r.size() == 0);
        continue;
      }
      // It starts and ends at one of the kind, so no smaller range holds them all.
      REQUIRE(r.size() >= n);
      CHECK(q.kind[r.begin] == k);
      CHECK(q.kind[r.end - 1] == k);
      for (Index i = 0; i < q.size(); ++i)
        if (q.kind[i] == k) CHECK((i >= r.begin && i < r.end));
    }
  }
  Particles sorted;
  for (int i = 0; i < 4; ++i) sorted.add(B, Vec3::Zero(), 1, 1, i);
  for (int i = 0; i < 3; ++i) sorted.add(F, Vec3::Zero(), 1, 1, 4 + i);
  CHECK(sorted.span(F).begin == 4);
  CHECK(sorted.span(F).end == 7);
  CHECK(sorted.span(B).begin == 0);
  CHECK(sorted.span(B).end == 4);
}
