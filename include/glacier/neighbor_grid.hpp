// Cell-list neighbour search: uniform cells at least one search radius wide,
// particles binned by a stable counting sort into flat cell-start / cell-count
// arrays, optional periodic wrap on any axis with minimum-image displacements.
#pragma once

#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>
#include <vector>

#include "glacier/error.hpp"
#include "glacier/parallel.hpp"
#include "glacier/types.hpp"

namespace glacier {

struct GridSpec {
  real radius = 1;  ///< neighbour search radius
  std::array<bool, 3> periodic{false, false, false};
  Vec3 lo = Vec3::Zero();  ///< periodic box, used on periodic axes
  Vec3 hi = Vec3::Zero();
};

/// Compressed neighbour lists: the neighbours of i are j[start[i] .. start[i+1]),
/// self excluded, all at distance < radius when the list was built.
struct NeighborList {
  std::vector<Index> start;
  std::vector<Index> j;
  real radius = 0;

  Index size() const { return start.empty() ? 0 : static_cast<Index>(start.size()) - 1; }
  Index count(Index i) const { return start[i + 1] - start[i]; }
  std::size_t bytes() const { return (start.capacity() + j.capacity()) * sizeof(Index); }
};

class NeighborGrid {
 public:
  explicit NeighborGrid(const GridSpec& spec) : spec_(spec) {
    if (!(spec_.radius > 0) || !std::isfinite(spec_.radius))
      throw ConfigError("neighbour grid: search radius must be positive and finite, got " +
                        std::to_string(spec_.radius));
    for (int k = 0; k < 3; ++k) {
      if (!spec_.periodic[k]) continue;
      const real len = spec_.hi[k] - spec_.lo[k];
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
  const std::array<int, 3>& dims() const { return dims_; }
  Index cell_count() const { return static_cast<Index>(cell_count_.size()); }
  const std::vector<Index>& cell_start() const { return cell_start_; }
  const std::vector<Index>& cell_counts() const { return cell_count_; }
  std::size_t bytes() const {
    return (cell_start_.capacity() + cell_count_.capacity() + sorted_.capacity() +
            cell_of_.capacity() + hist_.capacity()) *
           sizeof(Index);
  }

  /// Minimum-image displacement x_i - x_j.
  Vec3 displacement(const Vec3& xi, const Vec3& xj) const {
    Vec3 d = xi - xj;
    for (int k = 0; k < 3; ++k) {
      if (spec_.periodic[k]) {
        const real len = spec_.hi[k] - spec_.lo[k];
        d[k] -= len * std::round(d[k] / len);
      }
    }
    return d;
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

  /// Bins the positions. Throws NumericalError naming the first particle whose
  /// position is not finite.
  void build(const std::vector<Vec3>& x, Exec exec) {
    const Index n = static_cast<Index>(x.size());
    check_finite(x, exec);
    layout(x, exec);
    cell_of_.resize(static_cast<std::size_t>(n));
    parallel_for(exec, n, [&](Index i) { cell_of_[i] = cell_index(x[i]); });
    counting_sort(n, exec);
  }

  /// Particle indices in cell order (stable within a cell): the permutation that
  /// Particles::permute applies for locality.
  const std::vector<Index>& cell_order() const { return sorted_; }

  /// Call after the particles were permuted by cell_order(): the grid then
  /// refers to the new indices without binning again.
  void renumber_to_cell_order() {
    std::vector<Index> cell(cell_of_.size());
    for (std::size_t m = 0; m < sorted_.size(); ++m) {
      cell[m] = cell_of_[static_cast<std::size_t>(sorted_[m])];
      sorted_[m] = static_cast<Index>(m);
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
      const Index end = cell_start_[c] + cell_count_[c];
      for (Index s = cell_start_[c]; s < end; ++s) {
        const Index j = sorted_[s];
        if (j == i) continue;
        const Vec3 d = displacement(xi, x[j]);
        const real r2 = d.squaredNorm();
        if (r2 < r2max) f(j, d, r2);
      }
    });
  }

  /// Builds compressed neighbour lists of every particle from the binned state.
  void build_list(const std::vector<Vec3>& x, NeighborList& out, Exec exec) const {
    const Index n = static_cast<Index>(x.size());
    out.radius = spec_.radius;
    out.start.assign(static_cast<std::size_t>(n) + 1, 0);
    parallel_for(exec, n, [&](Index i) {
      Index c = 0;
      for_each_neighbor(x, i, [&](Index, const Vec3&, real) { ++c; });
      out.start[i + 1] = c;
    });
    for (Index i = 0; i < n; ++i) out.start[i + 1] += out.start[i];
    out.j.resize(static_cast<std::size_t>(out.start[n]));
    parallel_for(exec, n, [&](Index i) {
      Index w = out.start[i];
      for_each_neighbor(x, i, [&](Index j, const Vec3&, real) { out.j[w++] = j; });
    });
  }

 private:
  void check_finite(const std::vector<Vec3>& x, Exec exec) const {
    const Index n = static_cast<Index>(x.size());
    Index bad = n;
    if (exec == Exec::Parallel) {
#pragma omp parallel for reduction(min : bad)
      for (Index i = 0; i < n; ++i)
        if (!x[i].allFinite() && i < bad) bad = i;
    } else {
      for (Index i = 0; i < n && bad == n; ++i)
        if (!x[i].allFinite()) bad = i;
    }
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
      real mn = std::numeric_limits<real>::max(), mx = std::numeric_limits<real>::lowest();
      if (exec == Exec::Parallel) {
#pragma omp parallel for reduction(min : mn) reduction(max : mx)
        for (Index i = 0; i < n; ++i) {
          mn = std::min(mn, x[i][k]);
          mx = std::max(mx, x[i][k]);
        }
      } else {
        for (Index i = 0; i < n; ++i) {
          mn = std::min(mn, x[i][k]);
          mx = std::max(mx, x[i][k]);
        }
      }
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
  }

  Index cell_index(const Vec3& p) const {
    std::array<long, 3> c{};
    for (int k = 0; k < 3; ++k) {
      long ck = static_cast<long>(std::floor((p[k] - origin_[k]) * inv_cell_[k]));
      if (spec_.periodic[k]) {
        ck %= dims_[k];
        if (ck < 0) ck += dims_[k];
      } else {
        ck = std::clamp(ck, 0L, static_cast<long>(dims_[k] - 1));
      }
      c[k] = ck;
    }
    return static_cast<Index>((c[2] * dims_[1] + c[1]) * dims_[0] + c[0]);
  }

  template <class F>
  void for_each_stencil_cell(Index cell, F&& f) const {
    const int cx = cell % dims_[0];
    const int cy = (cell / dims_[0]) % dims_[1];
    const int cz = cell / (dims_[0] * dims_[1]);
    std::array<std::array<int, 3>, 3> idx{};
    std::array<int, 3> cnt{};
    const std::array<int, 3> cc{cx, cy, cz};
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
    for (int a = 0; a < cnt[2]; ++a)
      for (int b = 0; b < cnt[1]; ++b)
        for (int e = 0; e < cnt[0]; ++e)
          f(static_cast<Index>((idx[2][a] * dims_[1] + idx[1][b]) * dims_[0] + idx[0][e]));
  }

  // Stable counting sort of particle indices by cell. With several threads each
  // thread counts and scatters its own contiguous chunk, so the order is the
  // same as the serial sort whatever the thread count.
  void counting_sort(Index n, Exec exec) {
    const std::size_t ncell = static_cast<std::size_t>(dims_[0]) * dims_[1] * dims_[2];
    cell_count_.assign(ncell, 0);
    cell_start_.assign(ncell + 1, 0);
    sorted_.resize(static_cast<std::size_t>(n));
    const int nt = (exec == Exec::Parallel) ? std::max(1, omp_get_max_threads()) : 1;
    if (nt == 1 || n < 4096) {
      for (Index i = 0; i < n; ++i) ++cell_count_[cell_of_[i]];
      for (std::size_t c = 0; c < ncell; ++c) cell_start_[c + 1] = cell_start_[c] + cell_count_[c];
      std::vector<Index> fill(cell_start_.begin(), cell_start_.end() - 1);
      for (Index i = 0; i < n; ++i) sorted_[fill[cell_of_[i]]++] = i;
      return;
    }
    hist_.assign(static_cast<std::size_t>(nt) * ncell, 0);
    auto chunk = [&](int t) { return static_cast<Index>((static_cast<long long>(n) * t) / nt); };
#pragma omp parallel num_threads(nt)
    {
      const int t = omp_get_thread_num();
      Index* h = hist_.data() + static_cast<std::size_t>(t) * ncell;
      for (Index i = chunk(t); i < chunk(t + 1); ++i) ++h[cell_of_[i]];
    }
    for (std::size_t c = 0; c < ncell; ++c) {
      Index run = cell_start_[c];
      for (int t = 0; t < nt; ++t) {
        Index& h = hist_[static_cast<std::size_t>(t) * ncell + c];
        const Index cnt = h;
        h = run;  // becomes this thread's write offset in cell c
        run += cnt;
      }
      cell_count_[c] = run - cell_start_[c];
      cell_start_[c + 1] = run;
    }
#pragma omp parallel num_threads(nt)
    {
      const int t = omp_get_thread_num();
      Index* h = hist_.data() + static_cast<std::size_t>(t) * ncell;
      for (Index i = chunk(t); i < chunk(t + 1); ++i) sorted_[h[cell_of_[i]]++] = i;
    }
  }

  GridSpec spec_;
  std::array<int, 3> dims_{1, 1, 1};
  Vec3 origin_ = Vec3::Zero();
  Vec3 cell_size_ = Vec3::Ones();
  Vec3 inv_cell_ = Vec3::Ones();
  std::vector<Index> cell_start_;
  std::vector<Index> cell_count_;
  std::vector<Index> sorted_;
  std::vector<Index> cell_of_;
  std::vector<Index> hist_;
};

}  // namespace glacier

namespace glacier {

/// Calls f(j, r_ij, r2) for each listed neighbour j of i, with r_ij the current
/// minimum-image displacement. Listed pairs may lie beyond the kernel support
/// (the list carries a skin); kernels return zero there.
template <class F>
inline void for_each_listed_neighbor(const NeighborList& nl, const NeighborGrid& grid,
                                     const std::vector<Vec3>& x, Index i, F&& f) {
  const Vec3& xi = x[i];
  const Index end = nl.start[i + 1];
  for (Index s = nl.start[i]; s < end; ++s) {
    const Index j = nl.j[s];
    const Vec3 d = grid.displacement(xi, x[j]);
    f(j, d, d.squaredNorm());
  }
}

}  // namespace glacier
