// The paper's gradient shift (docs/model.md §1.10; paper §2.2), which moves
// each particle down the local density gradient with a fixed step. Two
// weights:
//  - Kernel (default): dx_i = -alpha h^2 sum_j V_j (C_i + C_j) grad W_ij, which
//    is exactly -alpha h^2 dE/dx_i for E = 1/2 sum C^2: gradient descent on the
//    density error, convergent for a small enough alpha. Its displacement is
//    the position-based pass (position_based.hpp) with lambda_i = -alpha h^2 C_i.
//  - Paper: the paper's literal term -(rho_j - rho_m)(x_j - x_m)/sqrt|x_j - x_m|,
//    normalised into a gradient estimate
//    G_m = 3 sum_j w (rho_j - rho_m)/rho0 (x_j - x_m) / sum_j w |x_j - x_m|^2 with
//    w = (h/r)^(1/2), and dx_m = -alpha h^2 G_m. Not a descent direction: a
//    density pattern alternating particle by particle has G = 0, so it stalls
//    on disordered particles (docs/validation.md gives the measurement).
#pragma once

#include <cmath>
#include <vector>

#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/params.hpp"
#include "glacier/correction/state.hpp"
#include "glacier/neighbors/pair_traversal.hpp"
#include "glacier/physics/density.hpp"

namespace glacier {

/// The paper's shift as a pair term: the weighted density differences and
/// the weights' second moment over the neighbours within the support.
struct PaperShiftTerm {
  static constexpr KernelTerms kTerms = KernelTerms::None;
  const real* compared;  ///< the densities compared (CorrectionState::compared)
  real h, support, rho0;

  struct Self {
    real rho;
  };
  struct Sum {
    Vec3 num;
    real den;
  };
  Self self(Index i) const { return {compared[i]}; }
  bool walls(const Self&) const { return true; }
  template <Group G>
  void pair(Sum& s, const Self& me, const Pair& q) const {
    static_assert(G == Group::Whole, "the paper's shift reads whole lists");
    const real r = std::sqrt(q.r2);
    if (r >= support || r <= 0) return;
    const real w = std::sqrt(h / r);
    const Vec3 rij(q.dx, q.dy, q.dz);
    s.num += (w * (compared[q.j] - me.rho) / rho0) * (-rij);  // (x_j - x_i)
    s.den += w * q.r2;
  }
};

/// Density of every particle, boundary included (the shift compares densities
/// of neighbours), into p.rho for the fluid and into cs.compared for all. A
/// boundary particle never counts as less than rest density, so fluid is not
/// drawn into thin walls.
inline void evaluate_density_all(Particles& p, const PairContext& c, real rho0,
                                 const CorrectionParams& prm, CorrectionState& cs, Exec exec) {
  cs.compared.resize(static_cast<std::size_t>(p.size()));
  parallel_for(exec, p.size(), [&](Index i) {
    const real rho = density_at(p, c.nl, c.grid, *c.kernel, i);
    if (p.kind[i] == Kind::Fluid) {
      p.rho[i] = rho;
      cs.compared[i] = prm.clamp ? std::max(rho, rho0) : rho;
    } else {
      cs.compared[i] = std::max(rho, rho0);
    }
  });
}

/// The paper's shift of every fluid particle, handed to emit(i, dx_i).
template <class Emit>
inline void displace_paper_shift(const Particles& p, const PairContext& c, real rho0,
                                 const CorrectionParams& prm, const CorrectionState& cs, Exec exec,
                                 Emit& emit) {
  const real h = c.kernel->h;
  const real step = prm.shift_step * h * h;
  // Every entry: the term applies its own test of the support (its weight
  // does not vanish there).
  const PaperShiftTerm term{cs.compared.data(), h, c.kernel->support(), rho0};
  whole_list_pass<Entries::Every>(
      c, p, exec, ParticleSet::fluid(p), term,
      [](Index) {
        return PaperShiftTerm::Sum{Vec3::Zero(), 0};
      },
      [&](Index i, const PaperShiftTerm::Sum& s) {
        emit(i, s.den > 0 ? Vec3((-step * 3 / s.den) * s.num) : Vec3(Vec3::Zero()));
      });
}

}  // namespace glacier
