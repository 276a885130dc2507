// The cell grid (docs/model.md §1.3): uniform cells at least one search
// radius wide, particles binned by a stable counting sort into flat
// cell-start / cell-count arrays, optional periodic wrap on any axis with
// minimum-image displacements. The neighbour lists are built from it
// (neighbor_grid.hpp).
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

/// Bins particles into cells (build), and answers which particles lie near
/// a position, and the minimum-image displacement between two positions.
class CellGrid {
 public:
  explicit CellGrid(const GridSpec& spec)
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
    std::size_t b =
        (cell_start_.capacity() + cell_count_.capacity() + sorted_.capacity() +
         cell_of_.capacity() + hist_.capacity() + share_.capacity() + slot_of_.capacity()) *
            sizeof(Index) +
        (px_.capacity() + py_.capacity() + pz_.capacity()) * sizeof(real);
    return b;
  }

  /// Minimum-image displacement x_i - x_j. Forced inline: the pair loops call
  /// it for every listed pair, and GCC otherwise made it a call (5 % of a
  /// glacier run's samples; docs/history/2026-12-25-glacier-speed.md).
  [[gnu::always_inline]] Vec3 displacement(const Vec3& xi, const Vec3& xj) const {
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
  [[gnu::always_inline]] real nearest_image(real d, int k) const {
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

 protected:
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
};

}  // namespace glacier
