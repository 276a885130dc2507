// A 64-bit fingerprint of what the density depends on besides the list: the
// sum over particles of a hash of (i, x, rho, mass, kind), which any number
// of threads adds up to the same value. Each word enters as h = (h ^ w) K
// with K odd, a bijection of w, so a change to one particle always changes
// the sum; changes to several collide with odds of 2^-64. Never 0. The
// solver keeps the density a correction leaves while the fingerprint holds.
#pragma once

#include <cstdint>
#include <cstring>

#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"

namespace glacier {

inline std::uint64_t state_fingerprint(const Particles& p, Exec exec) {
  constexpr std::uint64_t K = 0x9e3779b97f4a7c15ULL;
  auto bits = [](real v) {
    std::uint64_t u;
    std::memcpy(&u, &v, sizeof u);
    return u;
  };
  auto one = [&](Index i) {
    std::uint64_t h = (static_cast<std::uint64_t>(i) + 1) * K;
    h = (h ^ bits(p.x[i].x())) * K;
    h = (h ^ bits(p.x[i].y())) * K;
    h = (h ^ bits(p.x[i].z())) * K;
    h = (h ^ bits(p.rho[i])) * K;
    h = (h ^ bits(p.mass[i]) ^ static_cast<std::uint64_t>(p.kind[i])) * K;
    h ^= h >> 31;  // splitmix64's finalizer, a bijection too
    h *= 0xbf58476d1ce4e5b9ULL;
    h ^= h >> 27;
    h *= 0x94d049bb133111ebULL;
    return h ^ (h >> 31);
  };
  const Index n = p.size();
  const std::uint64_t sum = static_cast<std::uint64_t>(n) + parallel_sum_exact(exec, n, one);
  return sum == 0 ? 1 : sum;
}

}  // namespace glacier
