// The pair host: the one piece of code that walks a neighbour list. Every
// pair term of the solver (a small value type in physics/ or correction/) is
// run through it, over whichever layout of the list the stage has: a
// particle's whole list, a split list's forward and wall groups (each fluid
// pair evaluated once, for both particles), or a linearized round's stored
// kernel factors and masks. docs/ARCHITECTURE.md, "Adding a pair term",
// walks one term through it.
//
// A pair term T provides
//   static constexpr KernelTerms kTerms;   the kernel values it reads (W, f)
//   struct Self;   Self self(Index i);    i's own values, read once per i
//   struct Sum;                           i's sums (value-initialized: zero)
//   template <Group G> void pair(Sum&, const Self&, const Pair&) const;
//                                         one pair's term: to i's Sum, and,
//                                         for G == Group::Forward, to j as well
//   bool walls(const Self&) const;        whether i's wall group is visited
// The host evaluates the kernel over each batch of pairs in one vectorized
// loop, keeps i's Sum in a local of the batch loop (the caller's variable,
// reached through a pointer, would be stored on every pair: the compiler must
// assume m_j and x_j loads may alias it), and runs the particles through the
// parallel layer (core/parallel.hpp): no term knows how the list is stored or
// threaded.
#pragma once

#include <cassert>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"

namespace glacier {

/// The kernel terms a pass evaluates over each batch of pairs.
enum class KernelTerms {
  None,  ///< neither (a term that reads only the geometry)
  W,     ///< W(r) into Pair::w
  Grad,  ///< (dW/dr)/r into Pair::f
  Both,  ///< both, sharing the square root
};

/// Which group of i's list a pair comes from, and so where its term goes.
enum class Group {
  Whole,    ///< a whole list (fluid and boundary neighbours mixed): to i alone
  Forward,  ///< a split list's forward fluid entries: to i and to j
  Wall,     ///< a split list's boundary entries: to i alone
};

/// One pair (i, j) as a term sees it. r_ij = x_i - x_j (minimum image).
struct Pair {
  Index j;
  Index e;          ///< j's entry in i's list (passes over every entry; else -1)
  real dx, dy, dz;  ///< r_ij
  real r2;          ///< |r_ij|^2 (not in stored-factor passes)
  real w;           ///< W(r_ij) (kTerms W or Both)
  real f;           ///< (dW/dr)/r at r_ij, so grad_i W_ij = f r_ij (Grad or Both; a stored factor)
};

/// What a pass runs over: the list, the grid that built it (minimum image),
/// the positions, and the kernel (its support bounds the pairs visited, and
/// it is evaluated for the terms that read W or f; a pass over every entry
/// of a term that reads neither needs none).
struct PairContext {
  const NeighborList& nl;
  const NeighborGrid& grid;
  const std::vector<Vec3>& x;
  const CubicSpline* kernel = nullptr;
};

/// The particles a whole-list pass visits: those of `kind` in `range` (any
/// kind where any_kind), or the particles named in `list` (each checked for
/// `kind` too); where `flags` is set, only those i with flags[i] != 0.
struct ParticleSet {
  IndexRange range;
  const std::vector<Index>* list = nullptr;
  bool any_kind = false;
  Kind kind = Kind::Fluid;
  const std::uint8_t* flags = nullptr;

  static ParticleSet fluid(const Particles& p) { return {p.span(Kind::Fluid), nullptr, false}; }
  static ParticleSet all(const Particles& p) { return {IndexRange{0, p.size()}, nullptr, true}; }
  static ParticleSet flagged(const Particles& p, const std::uint8_t* flags) {
    return {IndexRange{0, p.size()}, nullptr, true, Kind::Fluid, flags};
  }
  /// The boundary particles with a fluid neighbour where the list names them
  /// (NeighborList::wet), else every boundary particle: the others are in no
  /// fluid particle's list, so an average of the fluid around them is empty.
  static ParticleSet wet_boundary(const Particles& p, const NeighborList& nl) {
    return {p.span(Kind::Boundary), nl.has_wet ? &nl.wet : nullptr, false, Kind::Boundary};
  }
};

/// A run of listed neighbours of one particle, laid out as plain arrays
/// (index, displacement r_ij by component, squared distance, kernel terms)
/// so that the kernel can be evaluated over the run in one vectorized loop.
struct PairBatch {
  static constexpr int kMax = 64;
  int n = 0;
  Index j[kMax];
  real dx[kMax], dy[kMax], dz[kMax], r2[kMax];
  real w[kMax], f[kMax];
};

/// Calls f(batch) for i's entries [begin, end) with r_ij^2 < r2max, in list
/// order, up to kMax at a time. The list carries a skin, so about a quarter
/// of its pairs lie beyond the kernel support: they are dropped here, before
/// any kernel is evaluated. Each listed pair is written and the batch's end
/// advanced by whether it is kept, so the drop costs no branch. With
/// r2max = infinity every entry is kept.
template <class F>
inline void for_each_listed_batch(const NeighborList& nl, const NeighborGrid& grid,
                                  const std::vector<Vec3>& x, Index i, Index begin, Index end,
                                  real r2max, PairBatch& batch, F&& f) {
  const Vec3& xi = x[i];
  const Index* js = nl.neighbors(i) + begin;
  const Index count = end - begin;
  // The periodic test is taken once, out of the pair loop.
  auto run = [&](auto&& displacement) {
    for (Index k0 = 0; k0 < count; k0 += PairBatch::kMax) {
      const int n = static_cast<int>(std::min<Index>(PairBatch::kMax, count - k0));
      int m = 0;
      for (int k = 0; k < n; ++k) {
        const Index j = js[k0 + k];
        const Vec3 d = displacement(x[j]);
        const real r2 = d.squaredNorm();
        batch.j[m] = j;
        batch.dx[m] = d.x();
        batch.dy[m] = d.y();
        batch.dz[m] = d.z();
        batch.r2[m] = r2;
        m += r2 < r2max ? 1 : 0;
      }
      batch.n = m;
      if (m > 0) f(static_cast<const PairBatch&>(batch), begin + k0);
    }
  };
  if (grid.any_periodic())
    run([&](const Vec3& xj) { return grid.displacement(xi, xj); });
  else
    run([&](const Vec3& xj) -> Vec3 { return xi - xj; });
}

/// Calls f(k), in ascending k, for each k in [lo, hi) that is 64 or more or
/// whose bit is set in `mask`: the entries of a fluid particle's forward and
/// wall groups that a linearized round's kernel pass found within the
/// support, the mask covering the first 64.
template <class F>
inline void for_each_masked_entry(std::uint64_t mask, Index lo, Index hi, F&& f) {
  constexpr Index kBits = 64;
  const Index top = std::min(hi, kBits);
  if (lo < top) {
    std::uint64_t m = mask >> lo;
    if (top - lo < kBits) m &= (std::uint64_t{1} << (top - lo)) - 1;
    for (; m != 0; m &= m - 1) f(lo + static_cast<Index>(__builtin_ctzll(m)));
  }
  for (Index k = std::max(lo, kBits); k < hi; ++k) f(k);
}

/// Which of i's entries a pass visits.
enum class Entries {
  Support,  ///< those within the kernel support (the rest add nothing to a kernel sum)
  Every,    ///< every entry, its index in Pair::e (a pass that stores a value per entry)
};

namespace detail {

template <KernelTerms T>
inline void evaluate_kernel(const CubicSpline* kernel, PairBatch& b) {
  if constexpr (T == KernelTerms::W) {
    kernel->W_batch(b.r2, b.w, b.n);
  } else if constexpr (T == KernelTerms::Grad) {
    kernel->dWdr_over_r_batch(b.r2, b.f, b.n);
  } else if constexpr (T == KernelTerms::Both) {
    kernel->W_dWdr_over_r_batch(b.r2, b.w, b.f, b.n);
  }
}

// i's entries [begin, end) as group G into s.
template <Group G, Entries E, class Term>
inline void add_group(const PairContext& c, const Term& term, Index i, Index begin, Index end,
                      typename Term::Sum& s, const typename Term::Self& me) {
  if (begin >= end) return;
  constexpr KernelTerms T = Term::kTerms;
  PairBatch b;
  assert(c.kernel || (E == Entries::Every && T == KernelTerms::None));
  real r2max = std::numeric_limits<real>::infinity();
  if constexpr (E == Entries::Support) {
    const real support = c.kernel->support();
    r2max = support * support;
  }
  for_each_listed_batch(
      c.nl, c.grid, c.x, i, begin, end, r2max, b, [&](const PairBatch&, Index first) {
        evaluate_kernel<T>(c.kernel, b);
        typename Term::Sum local = s;  // in the batch loop and back
        for (int k = 0; k < b.n; ++k) {
          const Pair q{b.j[k],
                       E == Entries::Every ? first + k : Index(-1),
                       b.dx[k],
                       b.dy[k],
                       b.dz[k],
                       b.r2[k],
                       T == KernelTerms::W || T == KernelTerms::Both ? b.w[k] : 0,
                       T == KernelTerms::Grad || T == KernelTerms::Both ? b.f[k] : 0};
          term.template pair<G>(local, me, q);
        }
        s = local;
      });
}

// i's entries [begin, end) as group G, over factors stored per entry (f[k]
// for entry k) and the mask of those within the support.
template <Group G, bool kPeriodic, class Term>
inline void add_masked_group(const PairContext& c, const Term& term, Index i, Index begin,
                             Index end, const float* f, std::uint64_t mask, typename Term::Sum& s,
                             const typename Term::Self& me) {
  const Vec3 xi = c.x[i];
  const Index* js = c.nl.neighbors(i);
  for_each_masked_entry(mask, begin, end, [&](Index k) {
    const Index j = js[k];
    const Vec3 d = kPeriodic ? c.grid.displacement(xi, c.x[j]) : Vec3(xi - c.x[j]);
    const Pair q{j, k, d.x(), d.y(), d.z(), 0, 0, static_cast<real>(f[k])};
    term.template pair<G>(s, me, q);
  });
}

template <class F>
inline void for_each_in(Exec exec, const ParticleSet& set, const std::vector<Kind>& kind, F&& f) {
  if (set.list) {
    const std::vector<Index>& l = *set.list;
    parallel_for(exec, static_cast<Index>(l.size()), [&](Index t) {
      const Index i = l[t];
      if (set.any_kind || kind[i] == set.kind) f(i);
    });
    return;
  }
  parallel_for(exec, set.range, [&](Index i) {
    if ((set.any_kind || kind[i] == set.kind) && (!set.flags || set.flags[i])) f(i);
  });
}

}  // namespace detail

/// i's whole list into s (fluid and boundary neighbours mixed, Group::Whole),
/// from the s given; returns it.
template <class Term, Entries E = Entries::Support>
inline typename Term::Sum sum_whole_list(const PairContext& c, const Term& term, Index i,
                                         typename Term::Sum s) {
  // A fluid particle's list in a half list holds only some of its neighbours.
  assert(!c.nl.split.half || c.nl.split.forward[i] + c.nl.split.walls[i] == 0);
  const typename Term::Self me = term.self(i);
  detail::add_group<Group::Whole, E>(c, term, i, 0, c.nl.counts[i], s, me);
  return s;
}

/// Over every particle i of `set`: s = start(i), then i's whole list into s,
/// then finish(i, s). Each i writes only its own results.
template <Entries E = Entries::Support, class Term, class Start, class Finish>
inline void whole_list_pass(const PairContext& c, const Particles& p, Exec exec,
                            const ParticleSet& set, const Term& term, Start&& start,
                            Finish&& finish) {
  detail::for_each_in(exec, set, p.kind,
                      [&](Index i) { finish(i, sum_whole_list<Term, E>(c, term, i, start(i))); });
}

/// Runs f(i) for every fluid particle i of a split list (ListSplit), slab by
/// slab in the split's phases: f may add terms to any particle of i's slab and
/// of the next one, and each particle receives them in an order fixed by the
/// list, whatever the number of threads.
template <class F>
inline void for_each_split_particle(const NeighborList& nl, Exec exec, F&& f) {
  const ListSplit& sp = nl.split;
  for (const std::vector<Index>& phase : sp.phases) {
    parallel_tasks(exec, static_cast<Index>(phase.size()), [&](Index t) {
      const Index s = phase[t];
      for (Index k = sp.slab_start[s]; k < sp.slab_start[s + 1]; ++k) f(sp.order[k]);
    });
  }
}

/// Over a split list: each fluid particle i's forward pairs (Group::Forward,
/// the term added to i and j) and, where term.walls(self) holds, its wall
/// pairs (Group::Wall, to i alone), into a Sum from zero; then finish(i, s).
/// What the j terms add to must hold its starting value before the pass.
template <Entries E = Entries::Support, class Term, class Finish>
inline void split_pass(const PairContext& c, Exec exec, const Term& term, Finish&& finish) {
  const ListSplit& sp = c.nl.split;
  assert(sp.on);
  for_each_split_particle(c.nl, exec, [&](Index i) {
    const typename Term::Self me = term.self(i);
    typename Term::Sum s{};
    const Index nf = sp.forward[i];
    detail::add_group<Group::Forward, E>(c, term, i, 0, nf, s, me);
    if (term.walls(me)) detail::add_group<Group::Wall, E>(c, term, i, nf, nf + sp.walls[i], s, me);
    finish(i, s);
  });
}

/// Over every fluid particle i: its boundary neighbours into a Sum from zero
/// (Group::Wall over a split list's wall group; Group::Whole over a whole
/// list, where the term itself passes over fluid neighbours), then
/// finish(i, s). Each i writes only its own results.
template <class Term, class Finish>
inline void boundary_pass(const PairContext& c, const Particles& p, Exec exec, const Term& term,
                          Finish&& finish) {
  if (!c.nl.split.on) {
    whole_list_pass(
        c, p, exec, ParticleSet::fluid(p), term, [](Index) { return typename Term::Sum{}; },
        finish);
    return;
  }
  const ListSplit& sp = c.nl.split;
  parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
    if (p.kind[i] != Kind::Fluid) return;
    const typename Term::Self me = term.self(i);
    typename Term::Sum s{};
    const Index nf = sp.forward[i];
    detail::add_group<Group::Wall, Entries::Support>(c, term, i, nf, nf + sp.walls[i], s, me);
    finish(i, s);
  });
}

/// Where a linearized round keeps each fluid particle's kernel factors: entry
/// k of fluid particle i's forward and wall groups at
/// factor[offset[i - first] + k], and the bit mask of the entries within the
/// support at mask[i - first] (CorrectionState).
struct StoredFactors {
  const float* factor;
  const Index* offset;
  const std::uint64_t* mask;
  Index first;  ///< the fluid span's start
};

/// split_pass over stored factors: the pairs are those the mask names, f the
/// stored factor, r2 and w not set (the positions are the ones the factors
/// were taken at).
template <class Term, class Finish>
inline void split_pass_stored(const PairContext& c, Exec exec, const StoredFactors& st,
                              const Term& term, Finish&& finish) {
  const ListSplit& sp = c.nl.split;
  assert(sp.on);
  auto run = [&](auto periodic) {
    constexpr bool kPeriodic = decltype(periodic)::value;
    for_each_split_particle(c.nl, exec, [&](Index i) {
      const typename Term::Self me = term.self(i);
      typename Term::Sum s{};
      const float* f = st.factor + static_cast<std::size_t>(st.offset[i - st.first]);
      const std::uint64_t mask = st.mask[i - st.first];
      const Index nf = sp.forward[i];
      detail::add_masked_group<Group::Forward, kPeriodic>(c, term, i, 0, nf, f, mask, s, me);
      if (term.walls(me))
        detail::add_masked_group<Group::Wall, kPeriodic>(c, term, i, nf, nf + sp.walls[i], f, mask,
                                                         s, me);
      finish(i, s);
    });
  };
  if (c.grid.any_periodic())
    run(std::true_type{});
  else
    run(std::false_type{});
}

}  // namespace glacier
