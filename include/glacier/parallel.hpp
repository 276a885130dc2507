// One parallel driver for per-particle work. Every stage is written as "what
// happens to particle i" and run through parallel_for, which can also run
// serially (deterministic, and what single-threaded tests use).
//
// Work is handed out in blocks of kBlock particles on demand (OpenMP dynamic
// schedule): the cost per particle is uneven -- a boundary particle far from
// the fluid costs nothing, and in cell order such particles sit together -- so
// equal static shares would leave one thread idle.
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

#include "glacier/types.hpp"

namespace glacier {

enum class Exec { Serial, Parallel };

inline constexpr int kBlock = 256;

template <class F>
void parallel_for(Exec exec, Index n, F&& f) {
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic, kBlock)
    for (Index i = 0; i < n; ++i) f(i);
  } else {
    for (Index i = 0; i < n; ++i) f(i);
  }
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

/// Sum of f(i) over i in [0, n): partial sums over fixed blocks of kBlock
/// indices, added in block order. The rounding is therefore the same serially
/// and with any number of threads.
template <class F>
real parallel_sum(Exec exec, Index n, F&& f) {
  const Index nblocks = (n + kBlock - 1) / kBlock;
  std::vector<real> partial(static_cast<std::size_t>(nblocks), 0);
  auto block = [&](Index b) {
    const Index end = std::min<Index>(n, (b + 1) * kBlock);
    real s = 0;
    for (Index i = b * kBlock; i < end; ++i) s += f(i);
    partial[b] = s;
  };
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic)
    for (Index b = 0; b < nblocks; ++b) block(b);
  } else {
    for (Index b = 0; b < nblocks; ++b) block(b);
  }
  real s = 0;
  for (real q : partial) s += q;
  return s;
}

/// Maximum of f(i) over i in [0, n), or `init` when n == 0.
template <class F>
real parallel_max(Exec exec, Index n, real init, F&& f) {
  real m = init;
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(dynamic, kBlock) reduction(max : m)
    for (Index i = 0; i < n; ++i) {
      const real v = f(i);
      if (v > m) m = v;
    }
  } else {
    for (Index i = 0; i < n; ++i) {
      const real v = f(i);
      if (v > m) m = v;
    }
  }
  return m;
}

}  // namespace glacier
