// Neighbour lists (docs/model.md §1.3): each particle's neighbours within
// the search radius (the kernel support plus a skin), stored as the search
// wrote them; the split of a list for the passes that evaluate each fluid
// pair once; and the exact check that a list built earlier still holds every
// pair within a reach. NeighborGrid (neighbor_grid.hpp) builds them.
#pragma once

#include <algorithm>
#include <array>
#include <cassert>
#include <vector>

#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"
#include "glacier/neighbors/cell_grid.hpp"

namespace glacier {

/// The split of a list that lets a pass visit each fluid–fluid pair once and
/// add its term to both particles (build_list with `split`). Space is cut
/// into slabs one cell thick across `axis`; a fluid neighbour j of fluid i is
/// *forward* of i when it lies in the next slab (wrapping on a periodic axis)
/// or in i's own slab and after i in the grid's sorted order
/// (NeighborGrid::slot), so each fluid pair is forward of exactly one of its
/// two particles. A fluid particle's entries are ordered: its forward fluid
/// neighbours, then its boundary neighbours, then the rest (each group in
/// search order); a boundary particle's (its fluid neighbours) ascend.
///
/// A *half* list (`half`) leaves the rest out: a fluid particle lists only
/// its forward and boundary neighbours, and its search visits only the cells
/// where those can lie (the boundary particles of the 27 cells, the fluid of
/// the half of them that is forward). Every pass over a fluid pair must then
/// be a split pass; a loop over a fluid particle's whole list would miss the
/// neighbours it is forward of.
///
/// A pass over i's forward pairs writes to particles of i's slab and the next
/// one only. Slabs are therefore visited in phases (even slabs, then odd; on a
/// periodic axis with an odd number of slabs the last one has a phase of its
/// own): within a phase no two slabs write to the same particle, so they run
/// in parallel, and each slab's particles are visited in ascending order by
/// one thread. Every particle's sums then receive their terms in an order
/// fixed by the list alone, whatever the number of threads.
struct ListSplit {
  bool on = false;
  bool half = false;              ///< the fluid lists hold no backward entries
  int axis = -1;                  ///< the axis across which slabs are cut (-1: one slab)
  std::vector<Index> forward;     ///< per particle: its leading forward fluid entries
  std::vector<Index> walls;       ///< per particle: the boundary entries right after them
  std::vector<Index> order;       ///< the fluid particles by slab, ascending within one
  std::vector<Index> slab_start;  ///< slab s holds order[slab_start[s] .. slab_start[s + 1])
  std::array<std::vector<Index>, 3> phases;  ///< each phase's slabs, most fluid first

  std::size_t bytes() const {
    std::size_t b =
        (forward.capacity() + walls.capacity() + order.capacity() + slab_start.capacity()) *
        sizeof(Index);
    for (const auto& ph : phases) b += ph.capacity() * sizeof(Index);
    return b;
  }
};

/// Neighbour lists, self excluded, all at distance < radius when built. They
/// are stored by blocks of kBlock particles, as the search wrote them: block
/// b holds the neighbours of particles [b kBlock, (b + 1) kBlock), those of i
/// at first[i] .. first[i] + counts[i] in it. Each pair is held once.
struct NeighborList {
  std::vector<std::vector<Index>> blocks;
  std::vector<Index> first;   ///< offset of i's neighbours in its block
  std::vector<Index> counts;  ///< number of i's neighbours
  real radius = 0;
  ListSplit split;  ///< in use where split.on (build_list with `split`)
  /// Where the list was built with particle kinds (boundary lists of fluid
  /// neighbours only): the boundary particles with a fluid neighbour, in
  /// ascending order. A pass over the boundary's fluid neighbours visits
  /// these; every other boundary particle is in no fluid particle's list.
  std::vector<Index> wet;
  bool has_wet = false;  ///< whether `wet` is set (built with kinds)

  Index size() const { return static_cast<Index>(counts.size()); }
  Index count(Index i) const { return counts[i]; }
  const Index* neighbors(Index i) const { return blocks[i / kBlock].data() + first[i]; }
  /// Listed (i, j) entries in all.
  std::size_t pairs() const {
    std::size_t n = 0;
    for (Index c : counts) n += static_cast<std::size_t>(c);
    return n;
  }
  std::size_t bytes() const {
    std::size_t b =
        (first.capacity() + counts.capacity() + wet.capacity()) * sizeof(Index) + split.bytes();
    for (const auto& blk : blocks) b += blk.capacity() * sizeof(Index);
    return b;
  }
};

/// Calls f(j, r_ij, r2) for each listed neighbour j of i, with r_ij the current
/// minimum-image displacement. Listed pairs may lie beyond the kernel support
/// (the list carries a skin); kernels return zero there.
///
/// Not for a fluid particle of a half list (ListSplit::half), whose list
/// holds only some of its neighbours.
template <class F>
inline void for_each_listed_neighbor(const NeighborList& nl, const CellGrid& grid,
                                     const std::vector<Vec3>& x, Index i, F&& f) {
  assert(!nl.split.half || nl.split.forward[i] + nl.split.walls[i] == 0);
  const Vec3& xi = x[i];
  const Index* js = nl.neighbors(i);
  const Index count = nl.counts[i];
  for (Index k = 0; k < count; ++k) {
    const Index j = js[k];
    const Vec3 d = grid.displacement(xi, x[j]);
    f(j, d, d.squaredNorm());
  }
}

/// Whether list nl, built by `grid` from earlier positions, still holds
/// every pair closer than `reach` at positions x, where the particles in
/// `moved` are the only ones to have moved more than (radius - reach) / 2
/// since the build. A pair of two others is then closer than the radius
/// at the build, so listed; this checks the pairs with a moved particle i,
/// its neighbours j found around x_i among the particles as binned (a j that
/// did not move lies within reach + (radius - reach) / 2 of x_i there) and
/// the other moved particles. A pair is held as the list holds its pairs:
/// both lists name each other, or, for two fluid particles of a half list
/// (ListSplit::half), one names the other among its forward neighbours.
/// With `kind` (the list built with kinds), pairs of two boundary particles
/// are not listed and are not checked. Exact, whatever the thread count.
inline bool list_holds_pairs(const CellGrid& grid, const NeighborList& nl,
                             const std::vector<Vec3>& x, const std::vector<Kind>* kind,
                             const std::vector<Index>& moved, real reach, Exec exec) {
  const real r2max = reach * reach;
  const ListSplit& sp = nl.split;
  auto names = [&](Index a, Index b, Index count) {
    const Index* e = nl.neighbors(a);
    return std::find(e, e + count, b) != e + count;
  };
  auto held = [&](Index i, Index j) {
    const bool fi = !kind || (*kind)[i] == Kind::Fluid;
    const bool fj = !kind || (*kind)[j] == Kind::Fluid;
    if (!fi && !fj) return true;
    if (sp.half && fi && fj) return names(i, j, sp.forward[i]) || names(j, i, sp.forward[j]);
    return names(i, j, nl.counts[i]) && names(j, i, nl.counts[j]);
  };
  const Index count = static_cast<Index>(moved.size());
  const real missing = parallel_max(exec, count, 0, [&](Index t) {
    const Index i = moved[t];
    const Vec3& xi = x[i];
    bool ok = true;
    auto check = [&](Index j) {
      if (j != i && grid.displacement(xi, x[j]).squaredNorm() < r2max) ok = ok && held(i, j);
    };
    grid.for_each_binned_near(xi, check);
    for (Index u = t + 1; u < count; ++u) check(moved[u]);
    return ok ? real(0) : real(1);
  });
  return missing == 0;
}

}  // namespace glacier
