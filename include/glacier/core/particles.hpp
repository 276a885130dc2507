// Flat structure-of-arrays particle storage. Every per-particle field is listed
// once in for_each_field, so resizing, permuting (the cell sort) and output can
// never forget one.
#pragma once

#include <cassert>
#include <cstdint>
#include <cstring>
#include <vector>

#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"

namespace glacier {

/// Cluster id of a particle that belongs to no cluster (a fluid particle).
inline constexpr std::int32_t kNoCluster = -1;

struct Particles {
  std::vector<Vec3> x;                ///< position [length]
  std::vector<Vec3> v;                ///< velocity [length/time]
  std::vector<Vec3> v_prev;           ///< velocity at the end of the previous step (kept_v_prev)
  std::vector<real> mass;             ///< mass [mass]
  std::vector<real> rho;              ///< density [mass/length^3]
  std::vector<Kind> kind;             ///< fluid (ice) or boundary (solid)
  std::vector<std::int32_t> cluster;  ///< compact cluster id, kNoCluster for fluid
  std::vector<std::int32_t> cluster_size;  ///< size of the particle's cluster (1 for fluid)
  std::vector<std::uint64_t> id;           ///< persistent identity, follows the particle
  /// Changes whenever particles are added, removed or reordered: a neighbour
  /// list built for another layout refers to the wrong particles.
  std::uint64_t layout = 0;
  /// Whether v_prev is kept. Only the group-formation model reads it (a
  /// cluster particle fluidizes on its velocity change), so a scene without
  /// clusters holds it empty: 24 bytes a particle less. Set with keep_v_prev().
  bool kept_v_prev = true;

  template <class F>
  void for_each_field(F&& f) {
    f(x);
    f(v);
    if (kept_v_prev) f(v_prev);
    f(mass);
    f(rho);
    f(kind);
    f(cluster);
    f(cluster_size);
    f(id);
  }

  Index size() const { return static_cast<Index>(x.size()); }

  /// Reserves room for n particles in every field.
  void reserve(Index n) {
    for_each_field([&](auto& field) { field.reserve(static_cast<std::size_t>(n)); });
  }

  /// Appends one particle at rest.
  void add(Kind k, const Vec3& pos, real m, real density, std::uint64_t pid) {
    x.push_back(pos);
    v.push_back(Vec3::Zero());
    if (kept_v_prev) v_prev.push_back(Vec3::Zero());
    mass.push_back(m);
    rho.push_back(density);
    kind.push_back(k);
    cluster.push_back(kNoCluster);
    cluster_size.push_back(1);
    id.push_back(pid);
    ++layout;
  }

  /// Starts keeping v_prev (as v: no change yet to fluidize on) or drops it.
  void keep_v_prev(bool keep) {
    if (keep == kept_v_prev) return;
    kept_v_prev = keep;
    if (keep) {
      v_prev = v;
    } else {
      v_prev.clear();
      v_prev.shrink_to_fit();
    }
  }

  /// The smallest index range that holds every particle of kind k (empty
  /// where there is none). Where the particles are sorted by kind (the grid's
  /// binning for half lists; NeighborGrid::build), it holds that kind alone,
  /// so a loop over one kind's particles skips the rest; elsewhere it may hold
  /// the other kind too, and such a loop still tests each particle's kind.
  IndexRange span(Kind k) const {
    const std::size_t n = kind.size();
    static_assert(sizeof(Kind) == 1, "span() finds a kind with memchr");
    const void* first = n > 0 ? std::memchr(kind.data(), static_cast<int>(k), n) : nullptr;
    if (first == nullptr) return {};
    const std::size_t lo = static_cast<std::size_t>(static_cast<const Kind*>(first) - kind.data());
    std::size_t hi = n;
    while (kind[hi - 1] != k) --hi;
    return {static_cast<Index>(lo), static_cast<Index>(hi)};
  }

  Index count(Kind k) const {
    Index n = 0;
    for (Kind q : kind) n += (q == k);
    return n;
  }

  /// Reorders every field so that new index n holds what old index order[n] held.
  void permute(const std::vector<Index>& order, Exec exec = Exec::Serial) {
    assert(static_cast<Index>(order.size()) == size());
    for_each_field([&](auto& field) { permute_field(field, order, exec); });
    ++layout;
  }

  template <class T>
  static void permute_field(std::vector<T>& field, const std::vector<Index>& order,
                            Exec exec = Exec::Serial) {
    std::vector<T> tmp(field.size());
    parallel_for(exec, static_cast<Index>(order.size()), [&](Index n) {
      tmp[static_cast<std::size_t>(n)] = field[static_cast<std::size_t>(order[n])];
    });
    field.swap(tmp);
  }
};

}  // namespace glacier
