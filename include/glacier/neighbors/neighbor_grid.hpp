// The neighbour-list builder (docs/model.md §1.3): the cell grid
// (cell_grid.hpp) searched once per particle over the 3 x 3 rows of cells as
// contiguous runs of sorted, wrapped positions, into the lists of
// neighbor_list.hpp; with particle kinds, the boundary's lists are the
// transpose of the fluid's; with a split, the entries ordered and the slabs
// scheduled for the passes that evaluate each fluid pair once.
#pragma once

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

#include "glacier/core/error.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"
#include "glacier/neighbors/cell_grid.hpp"
#include "glacier/neighbors/neighbor_list.hpp"

namespace glacier {

/// A cell grid that builds neighbour lists from its binned state.
class NeighborGrid : public CellGrid {
 public:
  using CellGrid::CellGrid;

  std::size_t bytes() const {
    return CellGrid::bytes() + (slab_count_.capacity() + slab_of_.capacity()) * sizeof(Index);
  }

  /// Builds the neighbour lists of every particle from the binned state.
  /// Fluid particles list every neighbour (a half list: only their forward
  /// and boundary ones; see below). With `kind`, a boundary
  /// particle lists only its fluid neighbours (every stage that reads a
  /// boundary particle's list averages fluid around it), in ascending order:
  /// its list is the transpose of the fluid lists' boundary entries, so only
  /// the fluid particles' neighbourhoods are searched. Without `kind` every
  /// particle is searched. The searches run in blocks handed out on demand,
  /// each block writing to its own buffer, which the list keeps (no join, no
  /// copy); the transpose is appended to those buffers afterwards.
  ///
  /// With `split` (and `kind`), fluid particles' entries are also ordered and
  /// scheduled for the passes that visit each fluid pair once (ListSplit);
  /// with `half` as well, the fluid lists leave out the pairs a fluid
  /// particle is not forward of, and the search does not look for them. A
  /// half list needs the grid binned by kind (build with `kind`).
  void build_list(const std::vector<Vec3>& x, NeighborList& out, Exec exec,
                  const std::vector<Kind>* kind = nullptr, bool split = false, bool half = false) {
    const Index n = static_cast<Index>(x.size());
    out.radius = spec_.radius;
    out.first.resize(static_cast<std::size_t>(n));
    out.counts.resize(static_cast<std::size_t>(n));
    ListSplit& sp = out.split;
    sp.on = split && kind != nullptr;
    sp.half = sp.on && half;
    if (sp.half && !by_kind_)
      throw std::logic_error("neighbour grid: a half list needs the grid binned by kind");
    if (sp.on) {
      choose_slabs(sp, *kind, n, exec);
      sp.forward.resize(static_cast<std::size_t>(n));
      sp.walls.resize(static_cast<std::size_t>(n));
    } else {
      sp = ListSplit();
    }
    const Index nblocks = (n + kBlock - 1) / kBlock;
    out.blocks.resize(static_cast<std::size_t>(nblocks));
    auto search = [&](Index b) {
      std::vector<Index>& buf = out.blocks[b];
      buf.clear();
      std::vector<Index> tmp;          // one particle's candidates, kept ones first
      std::vector<Index> walls, back;  // the split: a fluid particle's other entries
      const Index end = std::min<Index>(n, (b + 1) * kBlock);
      for (Index i = b * kBlock; i < end; ++i) {
        const std::size_t before = buf.size();
        if (kind && (*kind)[i] != Kind::Fluid) {
          if (sp.on) sp.forward[i] = sp.walls[i] = 0;  // its list: transpose_boundary_lists
        } else if (sp.half && !small_periodic_) {
          append_half_rows(x, sp, i, buf, tmp, walls);
        } else {
          append_rows(x, i, buf, tmp, [](Index) { return true; });
          if (sp.on)
            order_entries(sp, *kind, i, buf.data() + before, buf.size() - before, walls, back);
          if (sp.half) buf.resize(before + static_cast<std::size_t>(sp.forward[i] + sp.walls[i]));
        }
        out.first[i] = static_cast<Index>(before);
        out.counts[i] = static_cast<Index>(buf.size() - before);
      }
      if (!kind) trim(buf);
    };
    parallel_tasks(exec, nblocks, search);
    out.wet.clear();
    out.has_wet = kind != nullptr;
    if (!kind) return;
    transpose_boundary_lists(out, *kind, exec);
    for (Index i = 0; i < n; ++i)
      if ((*kind)[i] != Kind::Fluid && out.counts[i] > 0) out.wet.push_back(i);
  }

 private:
  // Particles change blocks when they are reordered, so a block's buffer
  // would keep the largest size it ever had; the list's memory would creep
  // towards the sum of those high-water marks.
  static void trim(std::vector<Index>& buf) {
    if (buf.capacity() > buf.size() + buf.size() / 4 + kBlock) buf.shrink_to_fit();
  }

  // Gives each boundary particle the fluid particles that list it, in
  // ascending order, appended to its block's buffer after the fluid lists
  // there. A fluid list holds every boundary neighbour within the radius
  // (a half list too), so this is
  // the set a search from the boundary particle finds (up to the rounding of
  // the distance at the radius itself, which the list's skin makes
  // immaterial), and no search is run from the boundary, most of whose
  // particles see no fluid at all. A counting sort of the fluid lists'
  // boundary entries (with a split list, one run per fluid particle): each
  // thread walks its own contiguous share of the fluid particles and counts
  // the entries per boundary particle in its own histogram (hist_, free
  // once the particles are binned); the layout turns the counts into each
  // thread's write offsets, thread after thread, so every list ascends and
  // is the same whatever the number of threads; each thread then fills its
  // share's entries. No atomics, and each entry is read by one thread.
  void transpose_boundary_lists(NeighborList& out, const std::vector<Kind>& kind, Exec exec) {
    const Index n = out.size();
    const ListSplit& sp = out.split;
    const Index nblocks = static_cast<Index>(out.blocks.size());
    // Calls f(j) for each boundary entry j of fluid particle i, in list order.
    auto for_each_wall = [&](Index i, auto&& f) {
      const Index* e = out.neighbors(i);
      if (sp.on) {
        for (Index k = sp.forward[i], end = sp.forward[i] + sp.walls[i]; k < end; ++k) f(e[k]);
      } else {
        for (Index k = 0; k < out.counts[i]; ++k)
          if (kind[e[k]] != Kind::Fluid) f(e[k]);
      }
    };
    // The index ranges the fluid and the boundary particles span (binned by
    // kind, two runs; where the kinds interleave, the shares are unequal).
    // (Plain names, not structured bindings: the lambdas below capture them.)
    const std::pair<Index, Index> fluid_span = kind_span(kind, true);
    const std::pair<Index, Index> wall_span = kind_span(kind, false);
    const Index f_lo = fluid_span.first, f_hi = fluid_span.second - 1;
    const Index b_lo = wall_span.first, b_hi = wall_span.second - 1;
    const std::size_t nb = b_hi >= b_lo ? static_cast<std::size_t>(b_hi - b_lo + 1) : 0;
    // Four phases for thread t of T: count its share's entries; lay out its
    // share of the blocks (each boundary list after its block's fluid lists);
    // fill its share's entries; trim its share of the blocks. A barrier separates them:
    // the layout may move a block's buffer, and so its fluid lists, which
    // every thread's fill reads.
    auto phase = [&](int k, int t, int T) {
      Index* count = hist_.data() + static_cast<std::size_t>(t) * nb;
      const Index i0 = f_lo + static_cast<Index>(static_cast<long long>(f_hi + 1 - f_lo) * t / T);
      const Index i1 =
          f_lo + static_cast<Index>(static_cast<long long>(f_hi + 1 - f_lo) * (t + 1) / T);
      // The layout's blocks: those that hold boundary particles, shared out
      // evenly (binned by kind, the fluid's blocks hold none); the trim's:
      // every block.
      const Index lay0 = nb > 0 ? b_lo / kBlock : 0, lay_n = nb > 0 ? b_hi / kBlock + 1 - lay0 : 0;
      const Index blocks_k = k == 1 ? lay_n : nblocks, first_k = k == 1 ? lay0 : 0;
      const Index b0 = first_k + static_cast<Index>(static_cast<long long>(blocks_k) * t / T);
      const Index b1 = first_k + static_cast<Index>(static_cast<long long>(blocks_k) * (t + 1) / T);
      if (k == 0) {
        std::fill(count, count + nb, 0);
        for (Index i = i0; i < i1; ++i)
          if (kind[i] == Kind::Fluid) for_each_wall(i, [&](Index j) { ++count[j - b_lo]; });
      } else if (k == 1) {
        for (Index b = b0; b < b1; ++b) {
          std::vector<Index>& buf = out.blocks[b];
          std::size_t size = buf.size();
          for (Index j = b * kBlock, end = std::min<Index>(n, (b + 1) * kBlock); j < end; ++j) {
            if (kind[j] == Kind::Fluid) continue;
            out.first[j] = static_cast<Index>(size);
            Index offset = static_cast<Index>(size);
            for (int u = 0; u < T; ++u) {
              Index& c =
                  hist_[static_cast<std::size_t>(u) * nb + static_cast<std::size_t>(j - b_lo)];
              const Index cnt = c;
              c = offset;  // becomes thread u's write offset in j's list
              offset += cnt;
            }
            out.counts[j] = offset - out.first[j];
            size = static_cast<std::size_t>(offset);
          }
          if (size > buf.capacity()) buf.reserve(size + size / 8 + 64);
          buf.resize(size);
        }
      } else if (k == 2) {
        for (Index i = i0; i < i1; ++i)
          if (kind[i] == Kind::Fluid)
            for_each_wall(i, [&](Index j) { out.blocks[j / kBlock][count[j - b_lo]++] = i; });
      } else {
        for (Index b = b0; b < b1; ++b) trim(out.blocks[b]);
      }
    };
    const int nt = thread_count(exec);
    if (hist_.size() < static_cast<std::size_t>(nt) * nb)
      hist_.resize(static_cast<std::size_t>(nt) * nb);
    parallel_team(nblocks < 2 ? 1 : nt, [&](const Team& team) {
      for (int k = 0; k < 4; ++k) {
        phase(k, team.t, team.T);
        team.barrier();
      }
    });
  }

  // [first, last + 1) of the particles that are fluid (or not), from the
  // first and the last of them; {n, n} where there is none.
  static std::pair<Index, Index> kind_span(const std::vector<Kind>& kind, bool fluid) {
    const Index n = static_cast<Index>(kind.size());
    auto is = [&](Index i) { return (kind[i] == Kind::Fluid) == fluid; };
    Index lo = 0;
    while (lo < n && !is(lo)) ++lo;
    if (lo == n) return {n, n};
    Index hi = n - 1;
    while (!is(hi)) --hi;
    return {lo, hi + 1};
  }

  // The split's slabs: cut across the slowest axis of the cell numbering,
  // the one with the most cells (one slab where that is a periodic axis of
  // fewer than three cells, whose next slab and the one before would be the
  // same); slab_of_ holds each particle's slab, the fluid particles are
  // counted into slabs, and the slabs into phases.
  void choose_slabs(ListSplit& sp, const std::vector<Kind>& kind, Index n, Exec exec) {
    const int slow = ax_[2];
    sp.axis = (spec_.periodic[slow] && dims_[slow] < 3) ? -1 : slow;
    const int d = sp.axis < 0 ? 1 : dims_[sp.axis];
    slabs_ = d;
    slab_wraps_ = sp.axis >= 0 && spec_.periodic[sp.axis];
    slab_of_.resize(static_cast<std::size_t>(n));
    // The slowest axis's coordinate is the cell's number over a slab's cells.
    const Index per_slab = static_cast<Index>(dims_[ax_[0]]) * dims_[ax_[1]];
    const bool one = sp.axis < 0;
    parallel_for(exec, n, [&](Index i) { slab_of_[i] = one ? 0 : cell_of_[i] / per_slab; });
    // The fluid particles by slab: a stable counting sort. Each thread counts,
    // then fills, its own contiguous share of the fluid's index range, after
    // the shares before it, so the order is the serial one whatever the
    // number of threads.
    const std::pair<Index, Index> fluid_span = kind_span(kind, true);
    const Index f_lo = fluid_span.first, f_end = fluid_span.second;
    const int nt = f_end - f_lo >= 4096 ? thread_count(exec) : 1;
    std::vector<Index>& count = slab_count_;
    count.assign(static_cast<std::size_t>(std::max(nt, 1)) * static_cast<std::size_t>(d), 0);
    sp.slab_start.assign(static_cast<std::size_t>(d) + 1, 0);
    auto part = [&](int t, int T, bool fill) {
      Index* c = count.data() + static_cast<std::size_t>(t) * static_cast<std::size_t>(d);
      const long long len = f_end - f_lo;
      const Index i0 = f_lo + static_cast<Index>(len * t / T);
      const Index i1 = f_lo + static_cast<Index>(len * (t + 1) / T);
      for (Index i = i0; i < i1; ++i) {
        if (kind[i] != Kind::Fluid) continue;
        if (fill)
          sp.order[c[slab_of_[i]]++] = i;
        else
          ++c[slab_of_[i]];
      }
    };
    // The counts become each share's write offsets, share after share.
    auto layout = [&](int T) {
      Index offset = 0;
      for (int s = 0; s < d; ++s) {
        sp.slab_start[s] = offset;
        for (int t = 0; t < T; ++t) {
          Index& c = count[static_cast<std::size_t>(t) * static_cast<std::size_t>(d) + s];
          const Index cnt = c;
          c = offset;
          offset += cnt;
        }
      }
      sp.slab_start[d] = offset;
      sp.order.resize(static_cast<std::size_t>(offset));
    };
    parallel_team(nt, [&](const Team& team) {
      part(team.t, team.T, false);
      team.barrier();
      team.single([&] { layout(team.T); });
      part(team.t, team.T, true);
    });
    for (auto& ph : sp.phases) ph.clear();
    for (int s = 0; s < d; ++s) {
      if (sp.slab_start[s + 1] == sp.slab_start[s]) continue;
      const int phase = (slab_wraps_ && d % 2 == 1 && s == d - 1) ? 2 : s % 2;
      sp.phases[phase].push_back(s);
    }
    // Most fluid first, so that the largest slabs do not come last (the
    // order of slabs within a phase changes no result).
    for (auto& ph : sp.phases)
      std::stable_sort(ph.begin(), ph.end(), [&](Index a, Index b) {
        return sp.slab_start[a + 1] - sp.slab_start[a] > sp.slab_start[b + 1] - sp.slab_start[b];
      });
  }

  // Orders fluid particle i's entries e[0 .. count) as the split wants them:
  // forward fluid, boundary, the other fluid (each group in search order).
  void order_entries(ListSplit& sp, const std::vector<Kind>& kind, Index i, Index* e,
                     std::size_t count, std::vector<Index>& walls, std::vector<Index>& back) const {
    const Index si = slab_of_[i];
    const Index next = si + 1 < slabs_ ? si + 1 : (slab_wraps_ ? 0 : -1);
    if (walls.size() < count) walls.resize(2 * count);
    if (back.size() < count) back.resize(2 * count);
    // Each entry is written to all three groups and each group's end advanced
    // by whether it belongs there (no branch); the forward group is written
    // in place, never ahead of the entry being read.
    std::size_t nf = 0, nw = 0, nb = 0;
    for (std::size_t k = 0; k < count; ++k) {
      const Index j = e[k];
      const Index sj = slab_of_[j];
      const bool fluid = kind[j] == Kind::Fluid;
      const bool fwd = fluid & ((sj == next) | ((sj == si) & (slot_of_[j] > slot_of_[i])));
      e[nf] = j;
      walls[nw] = j;
      back[nb] = j;
      nf += fwd;
      nw += !fluid;
      nb += fluid & !fwd;
    }
    std::copy(walls.begin(), walls.begin() + static_cast<std::ptrdiff_t>(nw), e + nf);
    std::copy(back.begin(), back.begin() + static_cast<std::ptrdiff_t>(nb), e + nf + nw);
    sp.forward[i] = static_cast<Index>(nf);
    sp.walls[i] = static_cast<Index>(nw);
  }

  // Calls f(o2, first_cell, last_cell, shift) for each row of i's 3 x 3 x 3
  // stencil that can hold a neighbour: the cells [first_cell, last_cell] of
  // one row along ax_[0], o2 the row's offset along ax_[2] (the split's slab
  // axis), `shift` the image offset of its particles. The 3 x 3 rows of cells
  // around i's cell are contiguous runs of the sorted positions (cells are
  // numbered along ax_[0] fastest, one run per kind when binned by kind); a
  // run that crosses a periodic seam is split, and each part carries the
  // image shift of its cells, so the distance is a plain difference. Rows,
  // and the end cells of a row, that lie wholly beyond the radius are skipped
  // (a margin keeps rounding in the bound from dropping a neighbour; the
  // distance test itself is exact). Not for an axis with fewer than three
  // periodic cells (small_periodic_).
  template <class F>
  void for_each_row(Index i, const Vec3& xi, F&& f) const {
    const real r2max = spec_.radius * spec_.radius;
    const std::array<int, 3> c = cell_coords(cell_of_[i]);
    const int a0 = ax_[0], a1 = ax_[1], a2 = ax_[2];
    const int n0 = dims_[a0];
    // The least distance on axis k from x_i to the cells at offset o: the
    // face of i's own cell on that side. A cell clamped at the edge of an open
    // axis only extends outwards, away from x_i, so the bound holds there too.
    auto least = [&](int k, int o) {
      if (o == 0) return real(0);
      const real face = origin_[k] + (c[k] + (o > 0 ? 1 : 0)) * cell_size_[k];
      return std::max(real(0), o > 0 ? face - xi[k] : xi[k] - face);
    };
    const real reach = r2max * (1 + 1e-9);
    const real left = least(a0, -1), right = least(a0, 1);
    Vec3 shift = Vec3::Zero();
    for (int o2 = -1; o2 <= 1; ++o2) {
      int q2 = c[a2] + o2;
      if (!wrap_axis(a2, q2, shift[a2])) continue;
      const real e2 = least(a2, o2);
      for (int o1 = -1; o1 <= 1; ++o1) {
        int q1 = c[a1] + o1;
        if (!wrap_axis(a1, q1, shift[a1])) continue;
        const real e1 = least(a1, o1), d2 = e1 * e1 + e2 * e2;
        if (d2 >= reach) continue;
        const Index row = (static_cast<Index>(q2) * dims_[a1] + q1) * n0;
        const int x0 = c[a0] - (d2 + left * left < reach ? 1 : 0);
        const int x1 = c[a0] + (d2 + right * right < reach ? 1 : 0);
        shift[a0] = 0;
        if (!spec_.periodic[a0]) {
          f(o2, row + std::max(x0, 0), row + std::min(x1, n0 - 1), shift);
        } else {
          const real len = spec_.hi[a0] - spec_.lo[a0];
          const int lo = std::max(x0, 0), hi = std::min(x1, n0 - 1);
          f(o2, row + lo, row + hi, shift);
          shift[a0] = -len;
          if (x0 < 0) f(o2, row + n0 - 1, row + n0 - 1, shift);
          shift[a0] = len;
          if (x1 >= n0) f(o2, row, row, shift);
        }
      }
    }
  }

  // Writes to tmp[found ..] the j in sorted slots [begin, end) within the
  // radius of xi (x_i already wrapped; `shift` the image offset of the run)
  // with j != i and keep(j), and returns the new end. Each candidate is
  // written and the end advanced by whether it is kept: about one candidate
  // in six is a neighbour, in no predictable pattern, so a branch there would
  // be mispredicted once per neighbour.
  template <class Keep>
  std::size_t scan_run(const Vec3& xi, Index i, Index begin, Index end, const Vec3& shift,
                       std::vector<Index>& tmp, std::size_t found, Keep keep) const {
    if (end <= begin) return found;
    const real r2max = spec_.radius * spec_.radius;
    const std::size_t need = found + static_cast<std::size_t>(end - begin);
    if (tmp.size() < need) tmp.resize(2 * need);
    Index* out = tmp.data();
    std::size_t k = found;
    const real ax = xi.x() - shift.x(), ay = xi.y() - shift.y(), az = xi.z() - shift.z();
    for (Index s = begin; s < end; ++s) {
      const real dx = ax - px_[s], dy = ay - py_[s], dz = az - pz_[s];
      const Index j = sorted_[s];
      out[k] = j;
      k += static_cast<std::size_t>((dx * dx + dy * dy + dz * dz < r2max) & (j != i) & keep(j));
    }
    return k;
  }

  // A block's buffer grows by an eighth, not by doubling: half the list's
  // memory was spare room before (docs/performance.md).
  static void append_found(std::vector<Index>& buf, const std::vector<Index>& tmp,
                           std::size_t found) {
    const std::size_t need = buf.size() + found;
    if (need > buf.capacity()) buf.reserve(need + need / 8 + 64);
    buf.insert(buf.end(), tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(found));
  }

  // Appends to buf every j != i within the radius of x_i for which keep(j)
  // holds, row by row of the stencil (for_each_row), each kind's run of a
  // row in turn. An axis with fewer than three periodic cells falls back to
  // the minimum-image search.
  template <class Keep>
  void append_rows(const std::vector<Vec3>& x, Index i, std::vector<Index>& buf,
                   std::vector<Index>& tmp, Keep keep) const {
    if (small_periodic_) {
      for_each_neighbor(x, i, [&](Index j, const Vec3&, real) {
        if (keep(j)) buf.push_back(j);
      });
      return;
    }
    const Vec3 xi = wrap(x[i]);
    const Index runs = static_cast<Index>(cell_count_.size());
    std::size_t found = 0;  // kept so far, at the front of tmp
    for_each_row(i, xi, [&](int, Index first_cell, Index last_cell, const Vec3& shift) {
      for (Index base = 0; base < runs; base += ncell_)
        found = scan_run(xi, i, cell_start_[base + first_cell], cell_start_[base + last_cell + 1],
                         shift, tmp, found, keep);
    });
    append_found(buf, tmp, found);
  }

  // A half list's entries of fluid particle i (ListSplit), searched in the
  // grid binned by kind: its forward fluid neighbours, from the fluid runs of
  // the rows in the next slab (o2 = 1) and of those in its own slab (o2 = 0)
  // from the slot after i's on, then its boundary neighbours, from the
  // boundary runs of every row (gathered in `wtmp` as the rows are visited).
  // Sets the split's counts of i.
  void append_half_rows(const std::vector<Vec3>& x, ListSplit& sp, Index i, std::vector<Index>& buf,
                        std::vector<Index>& tmp, std::vector<Index>& wtmp) const {
    const Vec3 xi = wrap(x[i]);
    const Index after = slot_of_[i] + 1;
    auto all = [](Index) { return true; };
    std::size_t nf = 0, nw = 0;
    for_each_row(i, xi, [&](int o2, Index first_cell, Index last_cell, const Vec3& shift) {
      nw = scan_run(xi, i, cell_start_[first_cell], cell_start_[last_cell + 1], shift, wtmp, nw,
                    all);
      if (o2 < 0) return;
      const Index begin = cell_start_[ncell_ + first_cell];
      const Index end = cell_start_[ncell_ + last_cell + 1];
      nf = scan_run(xi, i, o2 == 0 ? std::max(begin, after) : begin, end, shift, tmp, nf, all);
    });
    sp.forward[i] = static_cast<Index>(nf);
    sp.walls[i] = static_cast<Index>(nw);
    const std::size_t need = buf.size() + nf + nw;  // grown by an eighth, as in append_found
    if (need > buf.capacity()) buf.reserve(need + need / 8 + 64);
    buf.insert(buf.end(), tmp.begin(), tmp.begin() + static_cast<std::ptrdiff_t>(nf));
    buf.insert(buf.end(), wtmp.begin(), wtmp.begin() + static_cast<std::ptrdiff_t>(nw));
  }

  std::vector<Index> slab_of_;     ///< each particle's slab (build_list with split)
  std::vector<Index> slab_count_;  // choose_slabs: each thread's count, then offset, per slab
  Index slabs_ = 1;                ///< the split's number of slabs
  bool slab_wraps_ = false;        ///< whether the split's axis is periodic
};

}  // namespace glacier
