// Union-find clusters against a BFS reference; fluidization rules.
#include <catch2/catch.hpp>
#include <map>
#include <queue>
#include <random>

#include "glacier/physics/clusters.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/solver/cluster_stage.hpp"

using namespace glacier;

namespace {
struct RandomScene {
  Particles p;
  NeighborGrid grid{[] {
    GridSpec g;
    g.radius = 1.0;
    return g;
  }()};
  NeighborList nl;
  std::vector<std::uint8_t> eligible;

  RandomScene(int n, unsigned seed, real vspread) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<real> X(0, 6), V(-vspread, vspread), M(0.5, 2);
    for (int i = 0; i < n; ++i) {
      // One draw per statement: argument order is unspecified.
      const real m = M(rng), z = X(rng), y = X(rng), x = X(rng);
      p.add(i % 7 == 0 ? Kind::Boundary : Kind::Fluid, Vec3(x, y, z), m, 1, i);
      const real vz = V(rng), vy = V(rng), vx = V(rng);
      p.v.back() = Vec3(vx, vy, vz);
    }
    grid.build(p.x, Exec::Serial);
    grid.build_list(p.x, nl, Exec::Serial);
    eligible.resize(n);
    for (int i = 0; i < n; ++i) eligible[i] = p.kind[i] == Kind::Fluid;
  }

  // Components of the relation by breadth-first search; -1 for singletons.
  std::vector<int> bfs(real reach, real eps) const {
    const Index n = p.size();
    std::vector<int> comp(n, -2);
    int next = 0;
    for (Index s = 0; s < n; ++s) {
      if (!eligible[s] || comp[s] != -2) continue;
      std::vector<Index> members{s};
      comp[s] = next;
      std::queue<Index> q;
      q.push(s);
      while (!q.empty()) {
        const Index i = q.front();
        q.pop();
        for (Index j = 0; j < n; ++j) {
          if (!eligible[j] || comp[j] != -2) continue;
          if ((p.x[i] - p.x[j]).norm() < reach && velocities_match(p.v[i], p.v[j], eps)) {
            comp[j] = next;
            members.push_back(j);
            q.push(j);
          }
        }
      }
      if (members.size() == 1)
        comp[s] = -1;
      else
        ++next;
    }
    return comp;
  }
};

// Two labelings describe the same partition.
bool same_partition(const std::vector<std::int32_t>& a, const std::vector<int>& b) {
  std::map<int, int> ab, ba;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if ((a[i] < 0) != (b[i] < 0)) return false;
    if (a[i] < 0) continue;
    if (ab.emplace(a[i], b[i]).first->second != b[i]) return false;
    if (ba.emplace(b[i], a[i]).first->second != a[i]) return false;
  }
  return true;
}
// The particles' grid and whole (or split) lists, reaching 2.2 (the support 2
// and a skin).
struct Listed {
  NeighborGrid grid;
  NeighborList nl;
  Listed(const Particles& p, bool split) : grid(spec()) {
    grid.build(p.x, Exec::Serial);
    grid.build_list(p.x, nl, Exec::Serial, &p.kind, split);
  }
  static GridSpec spec() {
    GridSpec gs;
    gs.radius = 2.2;
    return gs;
  }
};
}  // namespace

TEST_CASE("clusters equal BFS components on random graphs", "[clusters]") {
  for (unsigned seed : {1u, 2u, 3u}) {
    for (real eps : {0.2, 0.5, 1.0}) {
      RandomScene sc(400, seed, 1.0);
      UnionFind uf;
      ClusterSet cs;
      build_clusters(sc.p, sc.p.v, sc.eligible, sc.nl, sc.grid, 0.8, eps, uf, cs);
      const auto ref = sc.bfs(0.8, eps);
      INFO("seed " << seed << " eps " << eps << " clusters " << cs.count());
      CHECK(same_partition(cs.id, ref));
      CHECK(cs.count() > 0);
      // Sizes add up and ids are compact.
      Index members = 0;
      for (std::size_t i = 0; i < cs.id.size(); ++i)
        if (cs.id[i] >= 0) {
          CHECK(cs.id[i] < cs.count());
          ++members;
        }
      CHECK(members == cs.members());
      // The link tests in parallel, the unions after them: the same clusters
      // to the bit, with the marks' scratch reused.
      ClusterLinks links;
      for (int again = 0; again < 2; ++again) {
        ClusterSet par;
        build_clusters(sc.p, sc.p.v, sc.eligible, sc.nl, sc.grid, 0.8, eps, uf, par,
                       Exec::Parallel, &links);
        CHECK(par.id == cs.id);
        CHECK(par.size == cs.size);
        CHECK(par.mean_velocity == cs.mean_velocity);
      }
    }
  }
}

TEST_CASE("epsilon 0 forms no cluster, a huge epsilon one per neighbour component", "[clusters]") {
  RandomScene sc(300, 9, 5.0);
  UnionFind uf;
  ClusterSet cs;
  build_clusters(sc.p, sc.p.v, sc.eligible, sc.nl, sc.grid, 1.0, 0.0, uf, cs);
  CHECK(cs.count() == 0);
  for (auto id : cs.id) CHECK(id == kNoCluster);
  build_clusters(sc.p, sc.p.v, sc.eligible, sc.nl, sc.grid, 1.0, 1e30, uf, cs);
  CHECK(same_partition(cs.id, sc.bfs(1.0, 1e30)));
  // With every velocity matching, the clusters are the connected components of
  // the neighbour graph among eligible particles; there are several here.
  CHECK(cs.count() > 1);
}

TEST_CASE("cluster mean velocity is the exact mass-weighted mean", "[clusters]") {
  RandomScene sc(300, 4, 0.3);
  UnionFind uf;
  ClusterSet cs;
  build_clusters(sc.p, sc.p.v, sc.eligible, sc.nl, sc.grid, 1.0, 0.25, uf, cs);
  REQUIRE(cs.count() > 0);
  std::vector<Vec3> mv(cs.count(), Vec3::Zero());
  std::vector<real> m(cs.count(), 0);
  for (Index i = 0; i < sc.p.size(); ++i) {
    if (cs.id[i] < 0) continue;
    mv[cs.id[i]] += sc.p.mass[i] * sc.p.v[i];
    m[cs.id[i]] += sc.p.mass[i];
  }
  for (Index c = 0; c < cs.count(); ++c) {
    CHECK((cs.mean_velocity[c] - mv[c] / m[c]).norm() < 1e-14);
    CHECK(cs.mass[c] == Approx(m[c]));
  }
  CHECK(cs.largest() >= 2);
}

TEST_CASE("union-find joins by size with path halving", "[clusters]") {
  UnionFind uf;
  uf.reset(10);
  CHECK(uf.unite(0, 1));
  CHECK(uf.unite(2, 3));
  CHECK(uf.unite(1, 3));
  CHECK_FALSE(uf.unite(0, 2));
  CHECK(uf.set_size(3) == 4);
  CHECK(uf.find(0) == uf.find(2));
  CHECK(uf.set_size(9) == 1);
  // A long chain stays shallow enough for linear work.
  uf.reset(100000);
  for (Index i = 1; i < 100000; ++i) uf.unite(i - 1, i);
  CHECK(uf.set_size(0) == 100000);
}

TEST_CASE("velocity matching and both fluidization rules", "[clusters]") {
  const real eps = 0.1;
  CHECK(velocities_match(Vec3(0, 0, 0), Vec3(0.09, -0.09, 0.05), eps));
  CHECK_FALSE(velocities_match(Vec3(0, 0, 0), Vec3(0.1, 0, 0), eps));  // strict <
  const Vec3 prev(1, 1, 1);
  // One component changed by eps: Any fluidizes, All does not.
  CHECK(fluidizes(Vec3(1.1, 1, 1), prev, eps, FluidizationRule::Any));
  CHECK_FALSE(fluidizes(Vec3(1.1, 1, 1), prev, eps, FluidizationRule::All));
  // All three changed: both fluidize.
  CHECK(fluidizes(Vec3(0.8, 1.2, 0.85), prev, eps, FluidizationRule::All));
  CHECK(fluidizes(Vec3(0.8, 1.2, 0.85), prev, eps, FluidizationRule::Any));
  // Below eps on every component: neither.
  CHECK_FALSE(fluidizes(Vec3(1.05, 0.95, 1.0), prev, eps, FluidizationRule::Any));
  CHECK_FALSE(fluidizes(Vec3(1.05, 0.95, 1.0), prev, eps, FluidizationRule::All));
}

TEST_CASE("group formation links only the pairs closer than its reach", "[clusters]") {
  // A row of four particles 1.5 apart and a pair 1 apart, at one velocity
  // (the lists reach 2.2): within the support (2) the row is one cluster; a
  // reach of 1.1 (clusters.link_distance: the nearest lattice neighbours)
  // leaves the row apart and keeps the pair.
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0.5, 0.5, 0.5), 4, 1, 1, 1.5, 1, id);
  add_lattice(p, Kind::Fluid, Vec3(0.5, 10.5, 0.5), 2, 1, 1, 1, 1, id);
  const Listed lists(p, false);
  const NeighborGrid& grid = lists.grid;
  const NeighborList& nl = lists.nl;
  const std::vector<Vec3> vel(p.size(), Vec3(1, 0, 0));
  const std::vector<std::uint8_t> eligible(p.size(), 1);
  UnionFind uf;
  ClusterSet cs;
  build_clusters(p, vel, eligible, nl, grid, 2.0, 0.01, uf, cs);
  REQUIRE(cs.count() == 2);
  CHECK(cs.size[0] == 4);
  CHECK(cs.size[1] == 2);
  build_clusters(p, vel, eligible, nl, grid, 1.1, 0.01, uf, cs);
  REQUIRE(cs.count() == 1);
  CHECK(cs.size[0] == 2);
  for (Index i = 0; i < 4; ++i) CHECK(cs.id[i] == kNoCluster);
}

TEST_CASE("clusters.fluidize_on = provisional tests a member's own velocity before the mean",
          "[clusters]") {
  // A body of 3 x 3 x 3 members moving at (1, 0, 0) last step. The forces
  // give one member 2 epsilon more along x; the body's mean changes by
  // 2 epsilon / 27. Tested after the step (the body's velocity) no member
  // fluidizes; tested on its own provisional velocity, that member does, and
  // the rest stay one cluster. p.v stands for the velocities after the forces
  // and the correction (no correction moves here).
  const real eps = 0.01, dt = 0.1;
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0.5, 0.5, 0.5), 3, 3, 3, 1, 1, id);
  p.keep_v_prev(true);
  for (Index i = 0; i < p.size(); ++i) {
    p.cluster[i] = 0;
    p.cluster_size[i] = 27;
    p.v_prev[i] = Vec3(1, 0, 0);
    p.v[i] = Vec3(i == 13 ? 1 + 2 * eps : 1, 0, 0);
  }
  const Listed lists(p, false);
  const std::vector<Vec3> x_old = p.x;
  for (const bool own : {false, true}) {
    INFO("provisional " << own);
    Particles q = p;
    ClusterStage stage;
    stage.rigid_velocities(q, own);
    CHECK(q.v[13].x() == Approx(1 + 2 * eps / 27));
    if (own) stage.test_own_velocities(q, eps, FluidizationRule::Any);
    StepStats st;
    stage.form(q, lists.nl, lists.grid, 2, eps, FluidizationRule::Any, x_old, dt, st,
               Exec::Serial);
    CHECK(st.fluidized == (own ? 1 : 0));
    CHECK((q.cluster[13] == kNoCluster) == own);
    CHECK(st.clusters == 1);
    CHECK(st.largest_cluster == (own ? 26 : 27));
  }
}

TEST_CASE("clusters.yield_body_size keeps a body whole against a small cluster", "[clusters]") {
  // A body of 3 x 3 x 3 members and, one spacing past its face x = 2.5, a
  // cluster of two at (3.5, 0.5, 0.5) and (3.5, 1.5, 0.5) (s = h = 1, the
  // support 2). Six of the body's face members have one of the two within
  // the support. Every member is pushed by twice the yield limit across:
  // with any cluster's contact counting, those six and the two yield; with
  // clusters of fewer than 3 not counting, only the two do, as the body
  // still counts against them.
  Particles p;
  std::uint64_t id = 0;
  add_lattice(p, Kind::Fluid, Vec3(0.5, 0.5, 0.5), 3, 3, 3, 1, 1, id);
  add_lattice(p, Kind::Fluid, Vec3(3.5, 0.5, 0.5), 1, 2, 1, 1, 1, id);
  for (Index i = 0; i < p.size(); ++i) {
    p.cluster[i] = i < 27 ? 0 : 1;
    p.cluster_size[i] = i < 27 ? 27 : 2;
  }
  const Listed lists(p, false);
  const NeighborGrid& grid = lists.grid;
  const NeighborList& nl = lists.nl;
  const real dt = 0.1, limit = 0.01;
  const std::vector<Vec3> x_old = p.x;
  for (const std::int32_t min_size : {1, 3}) {
    INFO("clusters.yield_body_size " << min_size);
    Particles q = p;
    ClusterStage stage;
    stage.rigid_velocities(q);
    stage.support_bodies(q, [](Index) { return BedContact{Vec3::Zero(), false}; }, 1);
    stage.mark_body_contacts(q, nl, grid, 2, min_size);
    stage.start_rigid_correction(q, limit, FluidizationRule::Any);
    for (Index i = 0; i < q.size(); ++i) q.x[i] = x_old[i] + Vec3(0, 2 * limit, 0);
    stage.rigid_move(q, x_old, dt, Exec::Serial);
    Index from_body = 0;
    for (Index i = 0; i < 27; ++i)
      if (q.cluster[i] == kNoCluster) {
        CHECK(x_old[i].x() == 2.5);
        CHECK(x_old[i].z() < 2);
        ++from_body;
      }
    CHECK(from_body == (min_size == 1 ? 6 : 0));
    CHECK(q.cluster[27] == kNoCluster);
    CHECK(q.cluster[28] == kNoCluster);
    CHECK(stage.yielded() == from_body + 2);
  }
}

TEST_CASE("clusters.yield_bodies frees the members touching another body or compressed in theirs",
          "[clusters]") {
  // Two rigid bodies of 3 x 3 x 3 members side by side, their facing layers
  // one spacing apart (s = h = 1, the support 2): the members with a member
  // of the other body within the support are the two facing layers, 9 each
  // (the next layer lies exactly 2 away). One correction move pushes every member by twice the yield
  // limit across (no bed here): marked, the 18 facing members yield; left
  // unmarked (clusters.yield_bodies off), none does, as no obstacle is near.
  // The same over a whole list and a split one (each pair visited once).
  for (bool split : {false, true}) {
    Particles p;
    std::uint64_t id = 0;
    add_lattice(p, Kind::Fluid, Vec3(0.5, 0.5, 0.5), 3, 3, 3, 1, 1, id);
    add_lattice(p, Kind::Fluid, Vec3(3.5, 0.5, 0.5), 3, 3, 3, 1, 1, id);
    for (Index i = 0; i < p.size(); ++i) {
      p.cluster[i] = i < 27 ? 0 : 1;
      p.cluster_size[i] = 27;
    }
    const Listed lists(p, split);
    const NeighborGrid& grid = lists.grid;
    const NeighborList& nl = lists.nl;
    const real dt = 0.1, limit = 0.01;
    const std::vector<Vec3> x_old = p.x;  // at rest: x* = x_old
    for (bool marked : {false, true}) {
      INFO((split ? "split list, " : "whole list, ") << (marked ? "marked" : "not marked"));
      Particles q = p;
      ClusterStage stage;
      stage.rigid_velocities(q);
      stage.support_bodies(q, [](Index) { return BedContact{Vec3::Zero(), false}; }, 1);
      if (marked) stage.mark_body_contacts(q, nl, grid, 2);
      stage.start_rigid_correction(q, limit, FluidizationRule::Any);
      for (Index i = 0; i < q.size(); ++i) q.x[i] = x_old[i] + Vec3(0, 2 * limit, 0);
      stage.rigid_move(q, x_old, dt, Exec::Serial);
      Index facing = 0;
      for (Index i = 0; i < q.size(); ++i)
        if (q.cluster[i] == kNoCluster) {
          CHECK((x_old[i].x() == 2.5 || x_old[i].x() == 3.5));
          ++facing;
        }
      CHECK(stage.yielded() == (marked ? 18 : 0));
      CHECK(facing == stage.yielded());
    }
    // A member left compressed inside its body (density above the given
    // bound at the step's start) leaves it before the first move; the rest
    // stay, the body's mass without it.
    Particles q = p;
    q.rho[13] = 1.002;  // body 0's centre
    ClusterStage stage;
    stage.rigid_velocities(q);
    stage.support_bodies(q, [](Index) { return BedContact{Vec3::Zero(), false}; }, 1);
    stage.start_rigid_correction(q, limit, FluidizationRule::Any, 1.001);
    CHECK(stage.yielded() == 1);
    CHECK(q.cluster[13] == kNoCluster);
    stage.start_rigid_correction(q, limit, FluidizationRule::Any, 0);  // off: none
    CHECK(stage.yielded() == 0);
  }
}
