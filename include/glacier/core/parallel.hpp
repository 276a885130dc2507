// One parallel driver for per-particle work. Every stage is written as "what
// happens to particle i" and run through parallel_for, which can also run
// serially (deterministic, and what single-threaded tests use).
//
// Work is handed out in blocks of kBlock particles on demand (OpenMP dynamic
// schedule): the cost per particle is uneven -- a boundary particle far from
// the fluid costs nothing, and in cell order such particles sit together -- so
// equal static shares would leave one thread idle.
#pragma once

#include <omp.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "glacier/core/types.hpp"

namespace glacier {

enum class Exec { Serial, Parallel };

inline constexpr int kBlock = 256;

/// The indices [begin, end): a loop over the particles of one kind runs over
/// the range that holds them all (Particles::span), not over every particle.
struct IndexRange {
  Index begin = 0;
  Index end = 0;
  Index size() const { return end > begin ? end - begin : 0; }
};

template <class F>
void parallel_for(Exec exec, IndexRange r, F&& f) {
  const Index begin = r.begin, end = std::max(r.begin, r.end);
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic, kBlock)
    for (Index i = begin; i < end; ++i) f(i);
  } else {
    for (Index i = begin; i < end; ++i) f(i);
  }
}

template <class F>
void parallel_for(Exec exec, Index n, F&& f) {
  parallel_for(exec, IndexRange{0, n}, std::forward<F>(f));
}

/// f(t) for each task t in [0, n), one task at a time handed to whichever
/// thread is free (for a few large, uneven tasks, where parallel_for's blocks
/// of kBlock would give them all to one thread).
template <class F>
void parallel_tasks(Exec exec, Index n, F&& f) {
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic, 1)
    for (Index t = 0; t < n; ++t) f(t);
  } else {
    for (Index t = 0; t < n; ++t) f(t);
  }
}

/// The number of threads a parallel region of `exec` gets (1 serially).
inline int thread_count(Exec exec) {
  return exec == Exec::Parallel ? std::max(1, omp_get_max_threads()) : 1;
}

/// A team of threads running one function together (parallel_team): thread
/// t of T, with barriers between the phases of its work.
struct Team {
  int t = 0;
  int T = 1;
  /// Every thread of the team waits here until all have arrived.
  void barrier() const {
    if (T > 1) {
#pragma omp barrier
    }
  }
  /// f() on one thread of the team, the others waiting until it is done.
  template <class F>
  void single(F&& f) const {
    if (T == 1) {
      f();
      return;
    }
#pragma omp single
    f();
  }
};

/// f(team) on each of nt threads at once (nt <= 1: on the calling thread).
/// For work divided into shares by thread, with barriers between its phases
/// (the counting sorts of the grid and of the lists).
template <class F>
void parallel_team(int nt, F&& f) {
  if (nt <= 1) {
    f(Team{0, 1});
    return;
  }
#pragma omp parallel num_threads(nt)
  f(Team{omp_get_thread_num(), omp_get_num_threads()});
}

/// The sum of the integers f(i) over [0, n) (wrapping modulo 2^64): exact,
/// so the same with any order and number of threads.
template <class F>
std::uint64_t parallel_sum_exact(Exec exec, Index n, F&& f) {
  std::uint64_t sum = 0;
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(static) reduction(+ : sum)
    for (Index i = 0; i < n; ++i) sum += f(i);
  } else {
    for (Index i = 0; i < n; ++i) sum += f(i);
  }
  return sum;
}

/// The lowest i in [0, n) where pred(i) holds, or n where none does.
template <class F>
Index parallel_first(Exec exec, Index n, F&& pred) {
  Index first = n;
  if (exec == Exec::Parallel) {
#pragma omp parallel for reduction(min : first)
    for (Index i = 0; i < n; ++i)
      if (i < first && pred(i)) first = i;
  } else {
    for (Index i = 0; i < n && first == n; ++i)
      if (pred(i)) first = i;
  }
  return first;
}

/// The least and the greatest f(i) over [0, n) ({max, lowest} where n = 0).
template <class F>
std::pair<real, real> parallel_min_max(Exec exec, Index n, F&& f) {
  real mn = std::numeric_limits<real>::max(), mx = std::numeric_limits<real>::lowest();
  if (exec == Exec::Parallel) {
#pragma omp parallel for reduction(min : mn) reduction(max : mx)
    for (Index i = 0; i < n; ++i) {
      const real v = f(i);
      mn = std::min(mn, v);
      mx = std::max(mx, v);
    }
  } else {
    for (Index i = 0; i < n; ++i) {
      const real v = f(i);
      mn = std::min(mn, v);
      mx = std::max(mx, v);
    }
  }
  return {mn, mx};
}

/// Sum of f(i) over i in r: partial sums over fixed blocks of kBlock indices
/// from r.begin, added in block order. The rounding is therefore the same
/// serially and with any number of threads.
template <class F>
real parallel_sum(Exec exec, IndexRange r, F&& f) {
  const Index n = r.size();
  const Index nblocks = (n + kBlock - 1) / kBlock;
  std::vector<real> partial(static_cast<std::size_t>(nblocks), 0);
  auto block = [&](Index b) {
    const Index begin = r.begin + b * kBlock;
    const Index end = r.begin + std::min<Index>(n, (b + 1) * kBlock);
    real s = 0;
    for (Index i = begin; i < end; ++i) s += f(i);
    partial[b] = s;
  };
  parallel_tasks(exec, nblocks, block);
  real s = 0;
  for (real q : partial) s += q;
  return s;
}

template <class F>
real parallel_sum(Exec exec, Index n, F&& f) {
  return parallel_sum(exec, IndexRange{0, n}, std::forward<F>(f));
}

/// Maximum of f(i) over i in r, or `init` when r is empty.
template <class F>
real parallel_max(Exec exec, IndexRange r, real init, F&& f) {
  const Index begin = r.begin, end = std::max(r.begin, r.end);
  real m = init;
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic, kBlock) reduction(max : m)
    for (Index i = begin; i < end; ++i) {
      const real v = f(i);
      if (v > m) m = v;
    }
  } else {
    for (Index i = begin; i < end; ++i) {
      const real v = f(i);
      if (v > m) m = v;
    }
  }
  return m;
}

template <class F>
real parallel_max(Exec exec, Index n, real init, F&& f) {
  return parallel_max(exec, IndexRange{0, n}, init, std::forward<F>(f));
}

/// N sums at once: f(i, a) adds particle i's terms to a[0..N). Partial sums
/// over fixed blocks of kBlock indices from r.begin, added in block order, as
/// parallel_sum makes them: the same bits with any number of threads.
template <int N, class F>
std::array<real, N> parallel_sums(Exec exec, IndexRange r, F&& f) {
  const Index n = r.size();
  const Index nblocks = (n + kBlock - 1) / kBlock;
  std::vector<std::array<real, N>> partial(static_cast<std::size_t>(nblocks));
  auto block = [&](Index b) {
    const Index begin = r.begin + b * kBlock;
    const Index end = r.begin + std::min<Index>(n, (b + 1) * kBlock);
    std::array<real, N> a{};
    for (Index i = begin; i < end; ++i) f(i, a);
    partial[b] = a;
  };
  parallel_tasks(exec, nblocks, block);
  std::array<real, N> s{};
  for (const std::array<real, N>& a : partial)
    for (int c = 0; c < N; ++c) s[c] += a[c];
  return s;
}

/// The sum of f(i) over i in r and the maximum of `init` and every f(i), in
/// one pass (f called once for each i). The sum is made as
/// parallel_sum makes it, over the same blocks in the same order, so it has
/// the same bits.
template <class F>
std::pair<real, real> parallel_sum_max(Exec exec, IndexRange r, real init, F&& f) {
  const Index n = r.size();
  const Index nblocks = (n + kBlock - 1) / kBlock;
  std::vector<std::pair<real, real>> partial(static_cast<std::size_t>(nblocks), {0, init});
  auto block = [&](Index b) {
    const Index begin = r.begin + b * kBlock;
    const Index end = r.begin + std::min<Index>(n, (b + 1) * kBlock);
    real s = 0, m = init;
    for (Index i = begin; i < end; ++i) {
      const real v = f(i);
      s += v;
      if (v > m) m = v;
    }
    partial[b] = {s, m};
  };
  parallel_tasks(exec, nblocks, block);
  real s = 0, m = init;
  for (const auto& [ps, pm] : partial) {
    s += ps;
    if (pm > m) m = pm;
  }
  return {s, m};
}

/// The two largest values of f(i) over i in r (a value counted once for each
/// i it is taken at, so they are equal when the maximum is taken twice), each
/// `init` where r is too small. Partial results over fixed blocks of kBlock
/// indices, merged in block order: the same with any number of threads.
template <class F>
std::pair<real, real> parallel_top2(Exec exec, IndexRange r, real init, F&& f) {
  const Index n = r.size();
  const Index nblocks = (n + kBlock - 1) / kBlock;
  std::vector<std::pair<real, real>> partial(static_cast<std::size_t>(nblocks), {init, init});
  auto push = [](std::pair<real, real>& t, real v) {
    if (v > t.first) {
      t.second = t.first;
      t.first = v;
    } else if (v > t.second) {
      t.second = v;
    }
  };
  auto block = [&](Index b) {
    const Index begin = r.begin + b * kBlock;
    const Index end = r.begin + std::min<Index>(n, (b + 1) * kBlock);
    std::pair<real, real> t{init, init};
    for (Index i = begin; i < end; ++i) push(t, f(i));
    partial[b] = t;
  };
  parallel_tasks(exec, nblocks, block);
  std::pair<real, real> top{init, init};
  for (const auto& t : partial) {
    push(top, t.first);
    push(top, t.second);
  }
  return top;
}

template <class F>
std::pair<real, real> parallel_top2(Exec exec, Index n, real init, F&& f) {
  return parallel_top2(exec, IndexRange{0, n}, init, std::forward<F>(f));
}

}  // namespace glacier
