// Group formation and fluidization (docs/model.md §1.12-1.13; paper §3.1-3.2).
//
// Two neighbouring ice particles belong to one cluster when every component of
// their velocity difference is below epsilon; clusters are the connected
// components of that relation, found with a flat-array union-find (path halving,
// union by size). The union-find root is the paper's "parent". A cluster moves
// with the mass-weighted mean velocity of its particles. A cluster particle
// whose velocity changed by epsilon or more since the previous step returns to
// fluid (on any component, or only on all three: the paper does not say which).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

class UnionFind {
 public:
  void reset(Index n) {
    parent_.resize(static_cast<std::size_t>(n));
    size_.assign(static_cast<std::size_t>(n), 1);
    for (Index i = 0; i < n; ++i) parent_[i] = i;
  }
  Index find(Index a) {
    while (parent_[a] != a) {
      parent_[a] = parent_[parent_[a]];  // path halving
      a = parent_[a];
    }
    return a;
  }
  /// Joins the sets of a and b; returns false when they were already one.
  bool unite(Index a, Index b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    if (size_[a] < size_[b] || (size_[a] == size_[b] && b < a)) std::swap(a, b);
    parent_[b] = a;
    size_[a] += size_[b];
    return true;
  }
  Index set_size(Index a) { return size_[find(a)]; }
  std::size_t bytes() const { return (parent_.capacity() + size_.capacity()) * sizeof(Index); }

 private:
  std::vector<Index> parent_;
  std::vector<Index> size_;
};

enum class FluidizationRule { Any, All };

/// Paper §3.1: all three velocity components differ by less than eps.
inline bool velocities_match(const Vec3& a, const Vec3& b, real eps) {
  return std::abs(a.x() - b.x()) < eps && std::abs(a.y() - b.y()) < eps &&
         std::abs(a.z() - b.z()) < eps;
}

/// Paper §3.2: the velocity changed by eps or more between consecutive steps, on
/// any component (Any) or on all three (All).
inline bool fluidizes(const Vec3& v_now, const Vec3& v_prev, real eps, FluidizationRule rule) {
  const Vec3 d = (v_now - v_prev).cwiseAbs();
  if (rule == FluidizationRule::Any) return d.x() >= eps || d.y() >= eps || d.z() >= eps;
  return d.x() >= eps && d.y() >= eps && d.z() >= eps;
}

/// Clusters of two or more particles, with compact ids in order of their
/// lowest particle index. A particle in no cluster has id kNoCluster.
struct ClusterSet {
  std::vector<std::int32_t> id;     ///< per particle
  std::vector<Index> size;          ///< per cluster
  std::vector<Vec3> mean_velocity;  ///< per cluster, mass-weighted
  std::vector<real> mass;           ///< per cluster
  Index count() const { return static_cast<Index>(size.size()); }
  Index largest() const {
    Index m = 0;
    for (Index s : size) m = std::max(m, s);
    return m;
  }
  std::size_t bytes() const {
    return id.capacity() * sizeof(std::int32_t) + size.capacity() * sizeof(Index) +
           mean_velocity.capacity() * sizeof(Vec3) + mass.capacity() * sizeof(real);
  }
  Index members() const {
    Index m = 0;
    for (Index s : size) m += s;
    return m;
  }
};

/// The group-formation link as a pair term (docs/model.md §1.12): i and j,
/// both eligible, closer than `reach` and with velocities matching within
/// eps, are linked (j > i: each pair once). The term marks each of i's
/// entries, linked or not, in `flags` (laid out as the list's blocks); the
/// unions are made afterwards.
struct ClusterLinkTerm {
  static constexpr KernelTerms kTerms = KernelTerms::None;
  const std::uint8_t* eligible;
  const Vec3* vel;
  real reach2, eps;
  const NeighborList* nl;
  std::vector<std::vector<std::uint8_t>>* flags;

  struct Self {
    Index i;
    Vec3 v;
    std::uint8_t* f;  ///< i's entries' marks
  };
  struct Sum {};
  Self self(Index i) const {
    return {i, vel[i],
            (*flags)[static_cast<std::size_t>(i / kBlock)].data() + nl->first[i]};
  }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum&, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "clusters read whole fluid lists");
    const Index j = q.j;
    me.f[q.e] = j > me.i && eligible[j] && q.r2 < reach2 && velocities_match(me.v, vel[j], eps);
  }
};

/// Scratch of build_clusters: a mark per list entry, kept between calls.
struct ClusterLinks {
  std::vector<std::vector<std::uint8_t>> flags;
  std::size_t bytes() const {
    std::size_t b = 0;
    for (const auto& f : flags) b += f.capacity();
    return b;
  }
};

/// Builds clusters among the particles i with eligible[i] != 0, joining listed
/// neighbour pairs closer than `reach` (at most the list's radius) whose
/// velocities match within eps.
inline void build_clusters(const Particles& p, const std::vector<Vec3>& vel,
                           const std::vector<std::uint8_t>& eligible, const NeighborList& nl,
                           const NeighborGrid& grid, real reach, real eps, UnionFind& uf,
                           ClusterSet& out, Exec exec = Exec::Serial,
                           ClusterLinks* scratch = nullptr) {
  const Index n = p.size();
  uf.reset(n);
  if (eps > 0) {
    // Every entry is tested (the term tests the reach) in parallel, and the
    // unions run afterwards in index and list order on one thread: the sets'
    // roots, and so everything built from them, are the same with any number
    // of threads.
    ClusterLinks local;
    ClusterLinks& links = scratch ? *scratch : local;
    links.flags.resize(nl.blocks.size());
    for (std::size_t b = 0; b < nl.blocks.size(); ++b) links.flags[b].resize(nl.blocks[b].size());
    const ClusterLinkTerm term{eligible.data(), vel.data(), reach * reach, eps, &nl, &links.flags};
    whole_list_pass<Entries::Every>(
        PairContext{nl, grid, p.x}, p, exec, ParticleSet::flagged(p, eligible.data()), term,
        [](Index) { return ClusterLinkTerm::Sum{}; }, [](Index, const ClusterLinkTerm::Sum&) {});
    for (Index i = 0; i < n; ++i) {
      if (!eligible[i]) continue;
      const Index* js = nl.neighbors(i);
      const std::uint8_t* f =
          links.flags[static_cast<std::size_t>(i / kBlock)].data() + nl.first[i];
      for (Index k = 0; k < nl.counts[i]; ++k)
        if (f[k]) uf.unite(i, js[k]);
    }
  }
  out.id.assign(static_cast<std::size_t>(n), kNoCluster);
  out.size.clear();
  out.mean_velocity.clear();
  out.mass.clear();
  std::vector<std::int32_t> root_id(static_cast<std::size_t>(n), kNoCluster);
  for (Index i = 0; i < n; ++i) {
    if (!eligible[i]) continue;
    const Index r = uf.find(i);
    if (uf.set_size(r) < 2) continue;
    if (root_id[r] == kNoCluster) {
      root_id[r] = static_cast<std::int32_t>(out.size.size());
      out.size.push_back(0);
      out.mean_velocity.push_back(Vec3::Zero());
      out.mass.push_back(0);
    }
    const std::int32_t c = root_id[r];
    out.id[i] = c;
    out.size[c] += 1;
    out.mass[c] += p.mass[i];
    out.mean_velocity[c] += p.mass[i] * vel[i];
  }
  for (std::size_t c = 0; c < out.size.size(); ++c) out.mean_velocity[c] /= out.mass[c];
}

}  // namespace glacier
