// One parallel driver for per-particle work. Every stage is written as "what
// happens to particle i" and run through parallel_for, which can also run
// serially (deterministic, and what single-threaded tests use).
#pragma once

#include <cstddef>

#include "glacier/types.hpp"

namespace glacier {

enum class Exec { Serial, Parallel };

template <class F>
void parallel_for(Exec exec, Index n, F&& f) {
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(static)
    for (Index i = 0; i < n; ++i) f(i);
  } else {
    for (Index i = 0; i < n; ++i) f(i);
  }
}

/// Sum of f(i) over i in [0, n). The parallel path is an OpenMP reduction, so
/// its rounding depends on the thread count; the serial path is in index order.
template <class F>
real parallel_sum(Exec exec, Index n, F&& f) {
  real s = 0;
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(static) reduction(+ : s)
    for (Index i = 0; i < n; ++i) s += f(i);
  } else {
    for (Index i = 0; i < n; ++i) s += f(i);
  }
  return s;
}

/// Maximum of f(i) over i in [0, n), or `init` when n == 0.
template <class F>
real parallel_max(Exec exec, Index n, real init, F&& f) {
  real m = init;
  if (exec == Exec::Parallel) {
#pragma omp parallel for schedule(static) reduction(max : m)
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
