// Frozen pairs (docs/model.md §1.15): the pairs whose terms a correction's
// iterations cannot change, summed once and left out of its list. Two
// particles that move together by the same translation (two members of one
// body in the rigid iterations) keep their distance; a particle held still
// keeps its distance to the walls and to every other one held still. Their
// share of each density sum and of lambda's gradient sums is constant, and
// their share of a displacement is either cancelled (the members' pushes on
// each other, in the sum that moves their body) or not used (the move of a
// particle held still). The correction then visits only the pairs that
// change: over a split list (ListSplit) the frozen pairs leave the fluid's
// forward entries and, for a particle held still, its wall entries; the
// slabs, their order and the boundary lists stay as they are.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/pair_traversal.hpp"

namespace glacier {

/// Which pairs are frozen: fluid i and j with group[i] == group[j] >= 0;
/// where held >= 0, the fluid particles of group `held` do not move in the
/// correction, and their pairs with the walls are frozen too.
struct FrozenGroups {
  const std::int32_t* group = nullptr;  ///< per particle (boundary entries unread)
  std::int32_t held = -1;
};

/// The frozen pairs' sums (for the position-based lambda: the density, sum_j
/// m_j grad W_ij, and sum over fluid j of |m_j grad W_ij|^2) and the list
/// without them. A forward pair adds to both particles, a wall pair to the
/// fluid one, as LambdaSumsTerm does.
struct FrozenPairsTerm {
  static constexpr KernelTerms kTerms = KernelTerms::Both;
  const real* mass;
  const std::int32_t* group;
  std::int32_t held;
  real* rho;
  Vec3* grad;
  real* sq;

  struct Self {
    real m;
    std::int32_t g;
  };
  struct Sum {
    real rho, gx, gy, gz, sq;
  };
  Self self(Index i) const { return {mass[i], group[i]}; }
  bool walls(const Self& me) const { return me.g >= 0 && me.g == held; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G != Group::Whole, "frozen pairs are summed over a split list");
    const Index j = q.j;
    if constexpr (G == Group::Forward)
      if (me.g < 0 || group[j] != me.g) return;
    const real mj = mass[j];
    const real t = mj * q.f;
    s.rho += mj * q.w;
    s.gx += t * q.dx;
    s.gy += t * q.dy;
    s.gz += t * q.dz;
    if constexpr (G == Group::Forward) {
      s.sq += t * t * q.r2;
      const real u = me.m * q.f;
      rho[j] += me.m * q.w;
      Vec3& gj = grad[j];
      gj.x() -= u * q.dx;
      gj.y() -= u * q.dy;
      gj.z() -= u * q.dz;
      sq[j] += u * u * q.r2;
    }
  }
};

class FrozenPairs {
 public:
  /// Sums the frozen pairs of split list nl at positions x and writes the
  /// list without them (list()).
  void build(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
             const CubicSpline& kernel, const FrozenGroups& fg, Exec exec) {
    const Index n = p.size();
    const std::size_t un = static_cast<std::size_t>(n);
    groups_ = fg;
    rho_.assign(un, 0);
    grad_.assign(un, Vec3::Zero());
    sq_.assign(un, 0);
    const PairContext c{nl, grid, p.x, &kernel};
    const FrozenPairsTerm term{p.mass.data(), fg.group, fg.held, rho_.data(), grad_.data(),
                               sq_.data()};
    split_pass(c, exec, term, [&](Index i, const FrozenPairsTerm::Sum& s) {
      rho_[i] += s.rho;
      grad_[i] += Vec3(s.gx, s.gy, s.gz);
      sq_[i] += s.sq;
    });
    filter_list(p, nl, fg, exec);
  }

  /// The particles `freed`, held still until now, move from here on (the
  /// caller has already taken them out of the held group, and nothing held
  /// has moved since build): their pairs with the walls and with what was
  /// held leave the sums and come back into the list. nl must be the list
  /// built from, and a fluid particle's list in it whole (not a half list).
  /// The blocks of the list that hold a changed entry are filtered again.
  void release(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
               const CubicSpline& kernel, const std::vector<Index>& freed, Exec exec) {
    const std::size_t n = static_cast<std::size_t>(p.size());
    mark_.assign(n, 0);
    for (const Index i : freed) mark_[i] = 1;
    const real s2 = kernel.support() * kernel.support();
    std::vector<std::uint8_t>& dirty = dirty_;
    dirty.assign(nl.blocks.size(), 0);
    const FrozenGroups& fg = groups_;
    for (const Index i : freed) {
      dirty[static_cast<std::size_t>(i / kBlock)] = 1;
      const Index* js = nl.neighbors(i);
      for (Index k = 0; k < nl.counts[i]; ++k) {
        const Index j = js[k];
        const bool wall = p.kind[j] != Kind::Fluid;
        // Frozen before: a wall, or a particle held until now (two freed
        // particles' pair is taken from the lower index's side).
        if (!wall && !(fg.group[j] == fg.held || (mark_[j] && i < j))) continue;
        const Vec3 d = grid.displacement(p.x[i], p.x[j]);
        real r2 = d.squaredNorm();
        if (!(r2 < s2)) continue;
        real w, f;
        kernel.W_dWdr_over_r_batch(&r2, &w, &f, 1);
        const real mj = p.mass[j], mi = p.mass[i];
        rho_[i] -= mj * w;
        grad_[i] -= mj * f * d;
        if (wall) continue;
        dirty[static_cast<std::size_t>(j / kBlock)] = 1;
        sq_[i] -= (mj * f) * (mj * f) * r2;
        rho_[j] -= mi * w;
        grad_[j] += mi * f * d;
        sq_[j] -= (mi * f) * (mi * f) * r2;
      }
    }
    blocks_.clear();
    for (std::size_t b = 0; b < dirty.size(); ++b)
      if (dirty[b]) blocks_.push_back(static_cast<Index>(b));
    parallel_tasks(exec, static_cast<Index>(blocks_.size()),
                   [&](Index t) { filter_block(p, nl, fg, blocks_[static_cast<std::size_t>(t)]); });
  }

  const NeighborList& list() const { return list_; }
  /// Particle i's frozen share of the density, of sum_j m_j grad W_ij and of
  /// the fluid's |m_j grad W_ij|^2 (zero for a boundary particle).
  real rho(Index i) const { return rho_[i]; }
  const Vec3& grad(Index i) const { return grad_[i]; }
  real sq(Index i) const { return sq_[i]; }
  /// Whether fluid particle i is held still.
  bool held(Index i) const { return groups_.held >= 0 && groups_.group[i] == groups_.held; }
  bool holds_any() const { return groups_.held >= 0; }

  /// Listed pairs of the list without the frozen ones.
  std::size_t pairs() const { return list_.pairs(); }
  std::size_t bytes() const {
    return list_.bytes() + (rho_.capacity() + sq_.capacity()) * sizeof(real) +
           grad_.capacity() * sizeof(Vec3);
  }

 private:
  // The list without the frozen pairs: a fluid particle keeps its forward
  // entries that are not frozen and, unless it is held still, its wall
  // entries (its other entries, which no split pass reads, go); a boundary
  // particle keeps its list.
  void filter_list(const Particles& p, const NeighborList& nl, const FrozenGroups& fg,
                   Exec exec) {
    const ListSplit& sp = nl.split;
    const Index n = nl.size();
    list_.radius = nl.radius;
    list_.first.resize(static_cast<std::size_t>(n));
    list_.counts.resize(static_cast<std::size_t>(n));
    list_.blocks.resize(nl.blocks.size());
    list_.wet = nl.wet;
    list_.has_wet = nl.has_wet;
    ListSplit& out_split = list_.split;
    out_split.on = sp.on;
    out_split.half = sp.half;
    out_split.axis = sp.axis;
    out_split.order = sp.order;
    out_split.slab_start = sp.slab_start;
    out_split.phases = sp.phases;
    out_split.forward.resize(static_cast<std::size_t>(n));
    out_split.walls.resize(static_cast<std::size_t>(n));
    const Index nblocks = static_cast<Index>(nl.blocks.size());
    parallel_tasks(exec, nblocks, [&](Index b) { filter_block(p, nl, fg, b); });
  }

  // Block b of the list without the frozen pairs.
  void filter_block(const Particles& p, const NeighborList& nl, const FrozenGroups& fg, Index b) {
    const ListSplit& sp = nl.split;
    ListSplit& out_split = list_.split;
    const Index n = nl.size();
    const std::vector<Index>& src = nl.blocks[static_cast<std::size_t>(b)];
    std::vector<Index>& blk = list_.blocks[static_cast<std::size_t>(b)];
    blk.resize(src.size());  // at most the entries it had
    Index* const out = blk.data();
    Index w = 0;
    const Index lo = b * kBlock, hi = std::min<Index>(n, lo + kBlock);
    for (Index i = lo; i < hi; ++i) {
      const Index* js = nl.neighbors(i);
      list_.first[i] = w;
      if (p.kind[i] != Kind::Fluid) {
        std::copy(js, js + nl.counts[i], out + w);
        w += nl.counts[i];
        out_split.forward[i] = sp.forward[i];
        out_split.walls[i] = sp.walls[i];
        list_.counts[i] = nl.counts[i];
        continue;
      }
      const std::int32_t g = fg.group[i];
      const Index start = w;
      for (Index k = 0; k < sp.forward[i]; ++k) {
        const Index j = js[k];
        out[w] = j;
        w += g < 0 || fg.group[j] != g ? 1 : 0;
      }
      const Index kept = w - start;
      const Index walls = g >= 0 && g == fg.held ? 0 : sp.walls[i];
      std::copy(js + sp.forward[i], js + sp.forward[i] + walls, out + w);
      w += walls;
      out_split.forward[i] = kept;
      out_split.walls[i] = walls;
      list_.counts[i] = kept + walls;
    }
    blk.resize(static_cast<std::size_t>(w));
  }

  FrozenGroups groups_;
  NeighborList list_;
  std::vector<std::uint8_t> mark_, dirty_;  // release(): the freed particles, the blocks to filter
  std::vector<Index> blocks_;
  std::vector<real> rho_, sq_;
  std::vector<Vec3> grad_;
};

}  // namespace glacier
