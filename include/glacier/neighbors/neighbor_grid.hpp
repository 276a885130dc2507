// Cell-list neighbour search: uniform cells at least one search radius wide,
// particles binned by a stable counting sort into flat cell-start / cell-count
// arrays, optional periodic wrap on any axis with minimum-image displacements.
#pragma once

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <limits>
#include <sstream>
#include <utility>
#include <vector>

#include "glacier/core/error.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"

namespace glacier {

struct GridSpec {
  real radius = 1;  ///< neighbour search radius
  std::array<bool, 3> periodic{false, false, false};
  Vec3 lo = Vec3::Zero();  ///< periodic box, used on periodic axes
  Vec3 hi = Vec3::Zero();
};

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

class NeighborGrid {
 public:
  explicit NeighborGrid(const GridSpec& spec)
      : spec_(spec), any_periodic_(spec.periodic[0] || spec.periodic[1] || spec.periodic[2]) {
    if (!(spec_.radius > 0) || !std::isfinite(spec_.radius))
      throw ConfigError("neighbour grid: search radius must be positive and finite, got " +
                        std::to_string(spec_.radius));
    for (int k = 0; k < 3; ++k) {
      if (!spec_.periodic[k]) continue;
      const real len = spec_.hi[k] - spec_.lo[k];
      period_[k] = len;
      half_period_[k] = len / 2;
      if (!(len >= 2 * spec_.radius)) {
        std::ostringstream os;
        os << "neighbour grid: the periodic length on axis "
           << "xyz"[k] << " is " << len << ", it must be at least twice the search radius ("
           << 2 * spec_.radius << ")";
        throw ConfigError(os.str());
      }
    }
  }

  const GridSpec& spec() const { return spec_; }
  real radius() const { return spec_.radius; }
  /// Whether any axis wraps (displacement() is then more than a difference).
  bool any_periodic() const { return any_periodic_; }
  const std::array<int, 3>& dims() const { return dims_; }
  Index cell_count() const { return ncell_; }
  /// Where each run of the sorted order starts, and its length. Binned
  /// without kinds there is one run per cell (index c); binned by kind
  /// (build with `kind`) the boundary particles of cell c are run c and its
  /// fluid particles run cell_count() + c.
  const std::vector<Index>& cell_start() const { return cell_start_; }
  const std::vector<Index>& cell_counts() const { return cell_count_; }
  /// Whether the last build sorted the boundary particles apart from the fluid.
  bool binned_by_kind() const { return by_kind_; }
  /// Particle i's place in the sorted order (cell_order()[slot(i)] == i).
  Index slot(Index i) const { return slot_of_[i]; }
  std::size_t bytes() const {
    std::size_t b = (cell_start_.capacity() + cell_count_.capacity() + sorted_.capacity() +
                     cell_of_.capacity() + hist_.capacity() + share_.capacity() +
                     slab_count_.capacity() + slab_of_.capacity() + slot_of_.capacity()) *
                        sizeof(Index) +
                    (px_.capacity() + py_.capacity() + pz_.capacity()) * sizeof(real);
    return b;
  }

  /// Minimum-image displacement x_i - x_j.
  Vec3 displacement(const Vec3& xi, const Vec3& xj) const {
    const Vec3 d = xi - xj;
    if (!any_periodic_) return d;
    return Vec3(nearest_image(d.x(), 0), nearest_image(d.y(), 1), nearest_image(d.z(), 2));
  }

  /// The image of a difference d along axis k nearest zero: d - len round(d / len)
  /// on a periodic axis of length len, d on one that does not wrap. Positions
  /// binned into the box and moved less than the list's skin since lie less
  /// than 1.5 len apart, where one period added or taken by a select gives
  /// exactly that (the pair loops call this for every listed pair: no
  /// division and no rounding there); anything farther (the one branch, taken
  /// only for positions far outside the box) is rounded.
  real nearest_image(real d, int k) const {
    const real len = period_[k], half = half_period_[k];
    real e = d > half ? d - len : d;
    e = e < -half ? e + len : e;
    if (std::abs(e) > half) e = d - len * std::round(d / len);
    return e;
  }

  /// Maps a position into the periodic box on periodic axes; other axes untouched.
  Vec3 wrap(Vec3 p) const {
    for (int k = 0; k < 3; ++k) {
      if (spec_.periodic[k]) {
        const real len = spec_.hi[k] - spec_.lo[k];
        p[k] -= len * std::floor((p[k] - spec_.lo[k]) / len);
        if (p[k] >= spec_.hi[k]) p[k] = spec_.lo[k];  // rounding at the seam
      }
    }
    return p;
  }

  /// Bins the positions. With `kind`, every boundary particle is sorted
  /// before every fluid one (each kind in cell order), which a half list's
  /// search needs (build_list). Throws NumericalError naming the first
  /// particle whose position is not finite.
  void build(const std::vector<Vec3>& x, Exec exec, const std::vector<Kind>* kind = nullptr) {
    const Index n = static_cast<Index>(x.size());
    check_finite(x, exec);
    layout(x, exec);
    cell_of_.resize(static_cast<std::size_t>(n));
    parallel_for(exec, n, [&](Index i) { cell_of_[i] = cell_index(wrap(x[i])); });
    by_kind_ = kind != nullptr;
    counting_sort(n, kind, exec);
    // Positions in sorted order, wrapped into the periodic box: the list
    // search reads each cell row as one contiguous run (one per kind).
    px_.resize(static_cast<std::size_t>(n));
    py_.resize(static_cast<std::size_t>(n));
    pz_.resize(static_cast<std::size_t>(n));
    slot_of_.resize(static_cast<std::size_t>(n));
    parallel_for(exec, n, [&](Index s) {
      const Vec3 q = wrap(x[sorted_[s]]);
      px_[s] = q.x();
      py_[s] = q.y();
      pz_[s] = q.z();
      slot_of_[sorted_[s]] = s;
    });
  }

  /// Particle indices in cell order (stable within a cell; binned by kind,
  /// the boundary particles first): the permutation that Particles::permute
  /// applies for locality.
  const std::vector<Index>& cell_order() const { return sorted_; }

  /// Call after the particles were permuted by cell_order(): the grid then
  /// refers to the new indices without binning again.
  void renumber_to_cell_order() {
    std::vector<Index> cell(cell_of_.size());
    for (std::size_t m = 0; m < sorted_.size(); ++m) {
      cell[m] = cell_of_[static_cast<std::size_t>(sorted_[m])];
      sorted_[m] = static_cast<Index>(m);
      slot_of_[m] = static_cast<Index>(m);
    }
    cell_of_.swap(cell);
  }

  /// Calls f(j, r_ij, r2) for every particle j != i with |r_ij| < radius, where
  /// r_ij = x_i - x_j is the minimum-image displacement.
  template <class F>
  void for_each_neighbor(const std::vector<Vec3>& x, Index i, F&& f) const {
    const real r2max = spec_.radius * spec_.radius;
    const Vec3& xi = x[i];
    for_each_stencil_cell(cell_of_[i], [&](Index c) {
      for (Index run = c; run < static_cast<Index>(cell_count_.size()); run += ncell_) {
        const Index end = cell_start_[run] + cell_count_[run];
        for (Index s = cell_start_[run]; s < end; ++s) {
          const Index j = sorted_[s];
          if (j == i) continue;
          const Vec3 d = displacement(xi, x[j]);
          const real r2 = d.squaredNorm();
          if (r2 < r2max) f(j, d, r2);
        }
      }
    });
  }

  /// Calls f(j) for every particle binned in the 3 x 3 x 3 cells around the
  /// cell of position `pos` (wrapped into the box; clamped to the grid on an
  /// open axis), at the positions of the last build: cells are at least the
  /// radius wide, so every particle binned within the radius of pos is among
  /// them, with others beyond it.
  template <class F>
  void for_each_binned_near(const Vec3& pos, F&& f) const {
    if (ncell_ == 0) return;
    const Index runs = static_cast<Index>(cell_count_.size());
    for_each_stencil_cell(cell_index(wrap(pos)), [&](Index c) {
      for (Index run = c; run < runs; run += ncell_) {
        const Index end = cell_start_[run] + cell_count_[run];
        for (Index s = cell_start_[run]; s < end; ++s) f(sorted_[s]);
      }
    });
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

  void check_finite(const std::vector<Vec3>& x, Exec exec) const {
    const Index n = static_cast<Index>(x.size());
    const Index bad = parallel_first(exec, n, [&](Index i) { return !x[i].allFinite(); });
    if (bad < n) {
      std::ostringstream os;
      os << "particle " << bad << " has a non-finite position (" << x[bad].x() << ", " << x[bad].y()
         << ", " << x[bad].z() << ")";
      throw NumericalError(os.str());
    }
  }

  // Chooses origin, cell size and dimensions. Periodic axes tile their box
  // exactly with cells >= radius; other axes span the bounding box. The total
  // cell count is kept O(N) by widening cells on open axes: a wider cell keeps
  // every neighbour inside the 27-cell stencil.
  void layout(const std::vector<Vec3>& x, Exec exec) {
    const Index n = static_cast<Index>(x.size());
    Vec3 lo, hi;
    for (int k = 0; k < 3; ++k) {
      if (spec_.periodic[k]) {
        lo[k] = spec_.lo[k];
        hi[k] = spec_.hi[k];
        continue;
      }
      auto [mn, mx] = parallel_min_max(exec, n, [&](Index i) { return x[i][k]; });
      if (n == 0) mn = mx = 0;
      lo[k] = mn;
      hi[k] = mx;
    }
    const double max_cells = 4.0 * static_cast<double>(n) + 4096.0;
    real widen = 1;
    for (int attempt = 0; attempt < 64; ++attempt) {
      double total = 1;
      for (int k = 0; k < 3; ++k) {
        if (spec_.periodic[k]) {
          const real len = hi[k] - lo[k];
          dims_[k] = std::max(1, static_cast<int>(std::floor(len / spec_.radius)));
          cell_size_[k] = len / dims_[k];
        } else {
          cell_size_[k] = spec_.radius * widen;
          const double cells = std::floor((hi[k] - lo[k]) / cell_size_[k]) + 1;
          dims_[k] = static_cast<int>(std::min(cells, 1e9));
        }
        total *= dims_[k];
      }
      if (total <= max_cells) break;
      widen *= 2;
    }
    origin_ = lo;
    for (int k = 0; k < 3; ++k) inv_cell_[k] = 1 / cell_size_[k];
    small_periodic_ = false;
    for (int k = 0; k < 3; ++k)
      small_periodic_ = small_periodic_ || (spec_.periodic[k] && dims_[k] < 3);
    // Cells are numbered with the axis of most cells slowest (ties: z, then
    // y), so that a slab of cells across it, which the split list's passes
    // visit one at a time (ListSplit), is one contiguous run of cells, and
    // of particles once they are sorted by cell.
    int slow = 2;
    for (int k = 1; k >= 0; --k)
      if (dims_[k] > dims_[slow]) slow = k;
    ax_[2] = slow;
    ax_[0] = slow == 0 ? 1 : 0;
    ax_[1] = slow == 2 ? 1 : 2;
  }

  // The number of a cell from its coordinates by axis, and back: ax_[0]
  // runs fastest, ax_[2] slowest.
  Index cell_number(const std::array<int, 3>& c) const {
    return static_cast<Index>(
        (static_cast<Index>(c[ax_[2]]) * dims_[ax_[1]] + c[ax_[1]]) * dims_[ax_[0]] + c[ax_[0]]);
  }
  std::array<int, 3> cell_coords(Index cell) const {
    std::array<int, 3> c{};
    c[ax_[0]] = static_cast<int>(cell % dims_[ax_[0]]);
    c[ax_[1]] = static_cast<int>((cell / dims_[ax_[0]]) % dims_[ax_[1]]);
    c[ax_[2]] = static_cast<int>(cell / (static_cast<Index>(dims_[ax_[0]]) * dims_[ax_[1]]));
    return c;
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

  // The cell of a position (wrapped into the box on periodic axes).
  Index cell_index(const Vec3& p) const {
    std::array<int, 3> c{};
    for (int k = 0; k < 3; ++k) {
      // p is wrapped into the box on periodic axes, so clamping only absorbs
      // rounding at the far face, on every axis.
      long ck = static_cast<long>(std::floor((p[k] - origin_[k]) * inv_cell_[k]));
      ck = std::clamp(ck, 0L, static_cast<long>(dims_[k] - 1));
      c[k] = static_cast<int>(ck);
    }
    return cell_number(c);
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

  // Maps a neighbour cell coordinate q on axis k into the grid. Returns false
  // when it lies outside an open axis; on a periodic axis wraps it and sets
  // `shift` to the image offset of that cell's particles.
  bool wrap_axis(int k, int& q, real& shift) const {
    shift = 0;
    if (q >= 0 && q < dims_[k]) return true;
    if (!spec_.periodic[k]) return false;
    const real len = spec_.hi[k] - spec_.lo[k];
    if (q < 0) {
      q += dims_[k];
      shift = -len;
    } else {
      q -= dims_[k];
      shift = len;
    }
    return true;
  }

  template <class F>
  void for_each_stencil_cell(Index cell, F&& f) const {
    std::array<std::array<int, 3>, 3> idx{};
    std::array<int, 3> cnt{};
    const std::array<int, 3> cc = cell_coords(cell);
    for (int k = 0; k < 3; ++k) {
      cnt[k] = 0;
      for (int o = -1; o <= 1; ++o) {
        int q = cc[k] + o;
        if (spec_.periodic[k]) {
          q = (q + dims_[k]) % dims_[k];
        } else if (q < 0 || q >= dims_[k]) {
          continue;
        }
        bool seen = false;
        for (int s = 0; s < cnt[k]; ++s) seen |= (idx[k][s] == q);
        if (!seen) idx[k][cnt[k]++] = q;
      }
    }
    const int a0 = ax_[0], a1 = ax_[1], a2 = ax_[2];
    std::array<int, 3> q{};
    for (int a = 0; a < cnt[a2]; ++a)
      for (int b = 0; b < cnt[a1]; ++b)
        for (int e = 0; e < cnt[a0]; ++e) {
          q[a2] = idx[a2][a];
          q[a1] = idx[a1][b];
          q[a0] = idx[a0][e];
          f(cell_number(q));
        }
  }

  // Stable counting sort of particle indices by cell (by kind, boundary
  // first, then by cell, with `kind`). With several threads each thread
  // counts and scatters its own contiguous chunk, so the order is the same as
  // the serial sort whatever the thread count.
  void counting_sort(Index n, const std::vector<Kind>* kind, Exec exec) {
    const std::size_t ncell = static_cast<std::size_t>(dims_[0]) * dims_[1] * dims_[2];
    ncell_ = static_cast<Index>(ncell);
    const std::size_t nrun = kind ? 2 * ncell : ncell;
    // The run of particle i: its cell, after every boundary run if it is fluid.
    auto run_of = [&](Index i) {
      return kind && (*kind)[i] == Kind::Fluid ? ncell_ + cell_of_[i] : cell_of_[i];
    };
    sorted_.resize(static_cast<std::size_t>(n));
    const int nt = thread_count(exec);
    if (nt == 1 || n < 4096) {
      cell_count_.assign(nrun, 0);
      cell_start_.assign(nrun + 1, 0);
      for (Index i = 0; i < n; ++i) ++cell_count_[run_of(i)];
      for (std::size_t c = 0; c < nrun; ++c) cell_start_[c + 1] = cell_start_[c] + cell_count_[c];
      std::vector<Index> fill(cell_start_.begin(), cell_start_.end() - 1);
      for (Index i = 0; i < n; ++i) sorted_[fill[run_of(i)]++] = i;
      return;
    }
    // Each thread counts its own chunk of particles into its own histogram,
    // then lays out its own share of the runs (their totals over the threads
    // first, so that each share knows where it starts), then scatters its
    // chunk. Every pass is divided among the threads: the runs outnumber the
    // particles where the fluid fills a small part of the box (the dam
    // break's tank: 288 000 runs, 168 000 particles), so a serial pass over
    // them would cost as much as the sort.
    cell_count_.resize(nrun);
    cell_start_.resize(nrun + 1);
    hist_.resize(static_cast<std::size_t>(nt) * nrun);
    share_.assign(static_cast<std::size_t>(nt) + 1, 0);
    parallel_team(nt, [&](const Team& team) {
      const int t = team.t, T = team.T;
      auto part = [&](long long total, int k) { return static_cast<std::size_t>(total * k / T); };
      Index* h = hist_.data() + static_cast<std::size_t>(t) * nrun;
      std::fill(h, h + nrun, 0);
      for (std::size_t i = part(n, t); i < part(n, t + 1); ++i) ++h[run_of(static_cast<Index>(i))];
      team.barrier();
      const std::size_t c0 = part(static_cast<long long>(nrun), t);
      const std::size_t c1 = part(static_cast<long long>(nrun), t + 1);
      Index sum = 0;
      for (int u = 0; u < T; ++u) {
        const Index* hu = hist_.data() + static_cast<std::size_t>(u) * nrun;
        for (std::size_t c = c0; c < c1; ++c) sum += hu[c];
      }
      share_[static_cast<std::size_t>(t) + 1] = sum;
      team.barrier();
      Index run = 0;
      for (int u = 0; u < t; ++u) run += share_[static_cast<std::size_t>(u) + 1];
      for (std::size_t c = c0; c < c1; ++c) {
        cell_start_[c] = run;
        for (int u = 0; u < T; ++u) {
          Index& hu = hist_[static_cast<std::size_t>(u) * nrun + c];
          const Index cnt = hu;
          hu = run;  // becomes thread u's write offset in run c
          run += cnt;
        }
        cell_count_[c] = run - cell_start_[c];
      }
      if (t == T - 1) cell_start_[nrun] = run;
      team.barrier();
      for (std::size_t i = part(n, t); i < part(n, t + 1); ++i) {
        const Index j = static_cast<Index>(i);
        sorted_[h[run_of(j)]++] = j;
      }
    });
  }

  GridSpec spec_;
  bool any_periodic_ = false;
  /// Per axis: the periodic length and half of it; 0 and infinity on an axis
  /// that does not wrap (nearest_image() then returns d untouched).
  std::array<real, 3> period_{0, 0, 0};
  std::array<real, 3> half_period_{std::numeric_limits<real>::infinity(),
                                   std::numeric_limits<real>::infinity(),
                                   std::numeric_limits<real>::infinity()};
  bool small_periodic_ = false;  ///< a periodic axis with fewer than three cells
  std::array<int, 3> dims_{1, 1, 1};
  std::array<int, 3> ax_{0, 1, 2};  ///< axes from fastest to slowest in the cell numbering
  Vec3 origin_ = Vec3::Zero();
  Vec3 cell_size_ = Vec3::Ones();
  Vec3 inv_cell_ = Vec3::Ones();
  Index ncell_ = 0;                ///< cells in the grid
  bool by_kind_ = false;           ///< the last build sorted boundary before fluid
  std::vector<Index> cell_start_;  ///< per run (cell_start()), and one past the last
  std::vector<Index> cell_count_;
  std::vector<Index> sorted_;
  std::vector<Index> slot_of_;  ///< each particle's place in sorted_
  std::vector<Index> cell_of_;
  std::vector<Index> hist_;
  std::vector<Index> share_;        // counting_sort: each thread's share of the runs, counted
  std::vector<real> px_, py_, pz_;  ///< wrapped positions in sorted order
  std::vector<Index> slab_of_;      ///< each particle's slab (build_list with split)
  std::vector<Index> slab_count_;   // choose_slabs: each thread's count, then offset, per slab
  Index slabs_ = 1;                 ///< the split's number of slabs
  bool slab_wraps_ = false;         ///< whether the split's axis is periodic
};

}  // namespace glacier

namespace glacier {

/// Calls f(j, r_ij, r2) for each listed neighbour j of i, with r_ij the current
/// minimum-image displacement. Listed pairs may lie beyond the kernel support
/// (the list carries a skin); kernels return zero there.
///
/// Not for a fluid particle of a half list (ListSplit::half), whose list
/// holds only some of its neighbours.
template <class F>
inline void for_each_listed_neighbor(const NeighborList& nl, const NeighborGrid& grid,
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
inline bool list_holds_pairs(const NeighborGrid& grid, const NeighborList& nl,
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
