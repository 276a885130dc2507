// Particle storage: every field follows a permutation.
#include <algorithm>
#include <catch2/catch.hpp>
#include <numeric>
#include <random>

#include "glacier/particles.hpp"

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
