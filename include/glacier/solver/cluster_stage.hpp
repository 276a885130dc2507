// The group-formation stage of a step (docs/model.md §1.12-1.13): before
// the correction, each cluster's particles take its mean provisional
// velocity; after it, cluster particles whose velocity changed by epsilon or
// more return to fluid, the rest join clusters (physics/clusters.hpp), and
// each cluster moves rigidly over the step. Its buffers are its own.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "glacier/core/particles.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/physics/clusters.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/solver/stats.hpp"

namespace glacier {

/// A fluid particle's contact with the solids (Solver::bed_contact): the
/// bed's normal (from the bed into the ice; zero without bed neighbours),
/// and whether the scene's obstacle (the pillar) is within its support.
struct BedContact {
  Vec3 normal;
  bool obstacle;
};

class ClusterStage {
 public:
  // The clusters of the previous step (compact ids in p.cluster; particles
  // removed since only leave gaps) each get their members' mean velocity.
  // With keep_own, each member's departure from that mean is kept for
  // test_own_velocities.
  void rigid_velocities(Particles& p, bool keep_own = false) {
    const Index n = p.size();
    std::int32_t count = 0;
    for (Index i = 0; i < n; ++i) count = std::max(count, p.cluster[i] + 1);
    own_departure_.clear();
    own_fluidized_.clear();
    if (count == 0) {
      rigid_mass_.clear();  // no clusters: bodies() names none
      return;
    }
    rigid_momentum_.assign(static_cast<std::size_t>(count), Vec3::Zero());
    rigid_mass_.assign(static_cast<std::size_t>(count), 0);
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      rigid_momentum_[c] += p.mass[i] * p.v[i];
      rigid_mass_[c] += p.mass[i];
    }
    if (keep_own) own_departure_.assign(static_cast<std::size_t>(n), Vec3::Zero());
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      const Vec3 mean = rigid_momentum_[c] / rigid_mass_[c];
      if (keep_own) own_departure_[i] = p.v[i] - mean;
      p.v[i] = mean;
    }
  }

  // clusters.fluidize_on = provisional (docs/model.md §1.13): after the
  // forces, each member's own provisional velocity is its body's (p.v) plus
  // its departure from the body's mean before the mean replaced it; a member
  // whose own velocity changed by epsilon or more since the last step is
  // marked, and form() fluidizes the marked members instead of testing the
  // velocity after the correction. Needs rigid_velocities(p, true) first.
  void test_own_velocities(const Particles& p, real eps, FluidizationRule rule) {
    own_fluidized_.assign(static_cast<std::size_t>(p.size()), 0);
    if (own_departure_.empty()) return;  // no clusters
    for (Index i = 0; i < p.size(); ++i)
      if (p.cluster[i] != kNoCluster && p.kind[i] == Kind::Fluid &&
          fluidizes(p.v[i] + own_departure_[i], p.v_prev[i], eps, rule))
        own_fluidized_[i] = 1;
  }

  // Group formation on the state a run starts from: every fluid particle
  // eligible, clusters joined by matching velocities, nothing moved. The
  // rigid correction starts from it (ice at rest is one body before the
  // first step's forces and correction tell its particles apart).
  void seed(Particles& p, const NeighborList& list, const NeighborGrid& grid, real reach,
            real eps, Exec exec) {
    const Index n = p.size();
    eligible_.assign(static_cast<std::size_t>(n), 0);
    for (Index i = 0; i < n; ++i) eligible_[i] = p.kind[i] == Kind::Fluid ? 1 : 0;
    build_clusters(p, p.v, eligible_, list, grid, reach, eps, uf_, clusters_, exec, &links_);
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = clusters_.id[i];
      p.cluster[i] = c;
      p.cluster_size[i] = c == kNoCluster ? 1 : clusters_.size[c];
    }
  }

  // The rigid correction (clusters.rigid_correction, docs/model.md §1.15),
  // in the viscosity stage after the clusters' mean velocities and the
  // friction law, at the step's starting positions: each cluster's support
  // by the bed, the mass of its members with a bed neighbour and the
  // mass-weighted mean of their bed normals (contact(i), a BedContact), and
  // which members touch the obstacle (for clusters.yield). A body whose
  // supporting members are, on mass-weighted average, at or above `rest`
  // (rho0 within the correction's tolerance; p.rho, where the last step
  // left them) rests on the bed and is held up by it within the step: the
  // part of its velocity into the bed goes (it would only sink it by
  // g_n dt^2, for the correction to push it out again). A body above its
  // rest (lifted over the bed lattice's bumps) is not held, and settles.
  template <class Contact>
  void support_bodies(Particles& p, Contact&& contact, real rest) {
    const std::size_t count = rigid_mass_.size();
    support_mass_.assign(count, 0);
    support_normal_.assign(count, Vec3::Zero());
    support_density_.assign(count, 0);
    member_support_.assign(static_cast<std::size_t>(p.size()), 0);
    if (count == 0) return;
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      const BedContact k = contact(i);
      if (k.obstacle) member_support_[i] |= kTouchesObstacle;
      const Vec3& n = k.normal;
      if (n.squaredNorm() == 0) continue;
      member_support_[i] |= kOnBed;
      support_mass_[c] += p.mass[i];
      support_normal_[c] += p.mass[i] * n;
      support_density_[c] += p.mass[i] * p.rho[i];
    }
    for (std::size_t c = 0; c < count; ++c)
      if (support_mass_[c] > 0) support_normal_[c].normalize();
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid || !(support_mass_[c] > 0)) continue;
      if (support_density_[c] < rest * support_mass_[c]) continue;  // lifted: it settles
      const real vn = p.v[i].dot(support_normal_[c]);
      if (vn < 0) p.v[i] -= vn * support_normal_[c];
    }
  }

  // Before the correction's first iteration (after support_bodies): no
  // translation yet. With yield_limit > 0 (clusters.yield), a member in the
  // obstacle's (the pillar's) yield zone, or touching another cluster where
  // mark_body_contacts marked it, whose own move in one
  // iteration reaches the limit, across its body's bed normal (the bed's
  // push holds a body up and breaks nothing) and on the fluidization rule's
  // components, leaves its body for the rest of the step.
  //
  // With `compressed` > 0 (clusters.yield_bodies), a member whose density
  // at the step's start is above it (rho0 (1 + tolerance)) leaves its body at
  // once: its body's moves cannot undo a compression inside it (left where
  // bodies merged while the correction had not converged) or against
  // another body.
  void start_rigid_correction(Particles& p, real yield_limit, FluidizationRule rule,
                              real compressed = 0) {
    const std::size_t count = rigid_mass_.size();
    shift_.assign(count, Vec3::Zero());
    yield_limit_ = yield_limit;
    yield_rule_ = rule;
    const bool yields = yield_limit > 0 && count > 0;
    yielded_.assign(yields ? static_cast<std::size_t>(p.size()) : 0, 0);
    if (!yields || !(compressed > 0)) return;
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid || !(p.rho[i] > compressed)) continue;
      leave(p, i, c);
    }
  }

  // After each move of the correction: the members of a cluster moved from
  // x* + shift (x* = x_old + dt v, v the cluster's provisional velocity); the
  // mass-weighted sum of their moves becomes the cluster's translation. Along
  // the bed normal it is divided by the mass of the members the bed holds
  // up: the bed does not yield, so the body moves as far as its contacts
  // need (divided by the whole mass, a body resting on its basal layer would
  // need as many iterations as it has layers). Across the normal, and for a
  // cluster off the bed, by the cluster's mass: momentum is shared with the
  // ice it meets. Members' pushes on each other cancel in the sum. A member
  // that yields (start_rigid_correction) keeps its own move and leaves the
  // body: its mass and its support no longer count.
  void rigid_move(Particles& p, const std::vector<Vec3>& x_old, real dt, Exec exec) {
    const std::size_t count = rigid_mass_.size();
    if (count == 0) return;
    sum_.assign(count, Vec3::Zero());
    const bool yields = !yielded_.empty();
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      const Vec3 d = p.x[i] - (x_old[i] + dt * p.v[i] + shift_[c]);
      if (yields && (member_support_[i] & (kTouchesObstacle | kTouchesBody))) {
        const Vec3& n = support_normal_[c];  // a unit vector, or zero off the bed
        const Vec3 across = d - d.dot(n) * n;
        if (fluidizes(across, Vec3::Zero(), yield_limit_, yield_rule_)) {
          leave(p, i, c);
          continue;
        }
      }
      sum_[c] += p.mass[i] * d;
    }
    for (std::size_t c = 0; c < count; ++c) {
      if (!(rigid_mass_[c] > 0)) continue;  // every member yielded
      const Vec3& n = support_normal_[c];
      // Yielded members leave a rounding residue in the support's mass.
      const bool supported = support_mass_[c] > real(1e-9) * rigid_mass_[c];
      const real sn = supported ? sum_[c].dot(n) : real(0);
      shift_[c] += (sum_[c] - sn * n) / rigid_mass_[c];
      if (supported) shift_[c] += sn / support_mass_[c] * n;
    }
    parallel_for(exec, p.span(Kind::Fluid), [&](Index i) {
      const std::int32_t c = p.cluster[i];
      if (c != kNoCluster && p.kind[i] == Kind::Fluid) p.x[i] = x_old[i] + dt * p.v[i] + shift_[c];
    });
  }

  // clusters.member_shift (docs/model.md §1.15), after the correction's
  // moves of members alone that followed its rigid ones (x_rigid: where those
  // left every particle): each member's move since x_rigid is kept as a shift
  // of its position, and the member goes back to x_rigid, so that the
  // velocity stage gives it its body's velocity. A member yielded in the
  // correction is fluid, and its moves are velocity. shift_members() adds
  // the shifts back once form() has placed the clusters.
  void hold_member_shifts(Particles& p, const std::vector<Vec3>& x_rigid) {
    member_shift_.assign(static_cast<std::size_t>(p.size()), Vec3::Zero());
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid || p.cluster[i] == kNoCluster) continue;
      member_shift_[i] = p.x[i] - x_rigid[i];
      p.x[i] = x_rigid[i];
    }
  }

  // After form(): the held shifts (none where the step made none) move the
  // particles that were members, whether they stayed in a cluster or
  // fluidized, by what the correction found they needed beyond the rigid
  // moves. Particle order is the same as at hold_member_shifts.
  void shift_members(Particles& p) {
    if (member_shift_.empty()) return;
    for (Index i = 0; i < p.size(); ++i) p.x[i] += member_shift_[i];
    member_shift_.clear();
  }

  // The rigid iterations' frozen pairs (correction/frozen_pairs.hpp), after
  // start_rigid_correction: each member's body where no move can make it
  // leave (it is in no yield zone, or nothing yields), else -1. Two members
  // of one body keep their distance while it moves rigidly.
  void rigid_groups(const Particles& p, std::vector<std::int32_t>& group) const {
    group.assign(static_cast<std::size_t>(p.size()), -1);
    const bool yields = !yielded_.empty();
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid || p.cluster[i] == kNoCluster) continue;
      if (yields && (member_support_[i] & (kTouchesObstacle | kTouchesBody))) continue;
      group[i] = p.cluster[i];
    }
  }

  /// Members that yielded in this step's correction so far.
  Index yielded() const {
    Index k = 0;
    for (std::uint8_t y : yielded_) k += y;
    return k;
  }

  // Fluidization of cluster particles whose velocity (after the correction)
  // changed by epsilon or more, and of those that yielded in it, then group
  // formation among the rest; every
  // cluster particle takes its cluster's mean velocity and moves rigidly with
  // it over the step (the correction's small moves of cluster particles are
  // discarded: they are what the cluster's rigidity resists).
  void form(Particles& p, const NeighborList& list, const NeighborGrid& grid, real reach, real eps,
            FluidizationRule rule, const std::vector<Vec3>& x_old, real dt, StepStats& st,
            Exec exec) {
    const Index n = p.size();
    eligible_.assign(static_cast<std::size_t>(n), 0);
    Index fluidized = 0;
    const Index yielded = this->yielded();
    for (Index i = 0; i < n; ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      if (!yielded_.empty() && yielded_[i]) continue;  // counted in `yielded`
      const bool was_in_cluster = p.cluster[i] != kNoCluster;
      const bool changed = own_fluidized_.empty() ? fluidizes(p.v[i], p.v_prev[i], eps, rule)
                                                  : own_fluidized_[i] != 0;
      if (was_in_cluster && changed) {
        ++fluidized;
        continue;
      }
      eligible_[i] = 1;
    }
    build_clusters(p, p.v, eligible_, list, grid, reach, eps, uf_, clusters_, exec, &links_);
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = clusters_.id[i];
      p.cluster[i] = c;
      p.cluster_size[i] = c == kNoCluster ? 1 : clusters_.size[c];
      if (c == kNoCluster) continue;
      p.v[i] = clusters_.mean_velocity[c];
      p.x[i] = x_old[i] + dt * p.v[i];
    }
    st.clusters = clusters_.count();
    st.largest_cluster = clusters_.largest();
    st.cluster_particles = clusters_.members();
    st.fluidized = fluidized + yielded;
    st.yielded = yielded;
    yielded_.clear();
    own_fluidized_.clear();
    own_departure_.clear();
  }

  /// The clusters as bodies for the friction law (after rigid_velocities):
  /// their ids, masses and the law's scratch.
  FrictionBodies bodies(const Particles& p) {
    return {p.cluster.data(), &rigid_mass_,  &body_area_,
            &body_normal_,    &member_area_, &member_normal_};
  }

  std::size_t bytes() const {
    return uf_.bytes() + links_.bytes() + clusters_.bytes() + eligible_.capacity() +
           (rigid_momentum_.capacity() + body_normal_.capacity() + member_normal_.capacity() +
            shift_.capacity() + sum_.capacity() + support_normal_.capacity()) *
               sizeof(Vec3) +
           (rigid_mass_.capacity() + body_area_.capacity() + member_area_.capacity() +
            support_mass_.capacity() + support_density_.capacity()) *
               sizeof(real) +
           yielded_.capacity() + member_support_.capacity() + own_fluidized_.capacity() +
           (member_shift_.capacity() + own_departure_.capacity()) * sizeof(Vec3);
  }

  // After support_bodies, for clusters.yield_bodies: the members with a
  // member of another cluster within `reach` (the kernel support) may yield
  // as the pillar's do (rigid_move). With min_size > 1
  // (clusters.yield_body_size), only a member of a cluster of at least that
  // many particles (their size at the step's start) makes the other yield: a
  // smaller cluster is moved by its own pushes over its small mass, as fluid
  // is. Each fluid pair is visited once: over the forward entries of a split
  // list, else over whole lists.
  void mark_body_contacts(const Particles& p, const NeighborList& nl, const NeighborGrid& grid,
                          real reach, std::int32_t min_size = 1) {
    const real r2 = reach * reach;
    auto mark = [&](Index i, Index j) {
      if (p.kind[j] != Kind::Fluid) return;
      const std::int32_t a = p.cluster[i], b = p.cluster[j];
      if (a == kNoCluster || b == kNoCluster || a == b) return;
      if (grid.displacement(p.x[i], p.x[j]).squaredNorm() >= r2) return;
      if (p.cluster_size[j] >= min_size) member_support_[i] |= kTouchesBody;
      if (p.cluster_size[i] >= min_size) member_support_[j] |= kTouchesBody;
    };
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid || p.cluster[i] == kNoCluster) continue;
      const Index* js = nl.neighbors(i);
      const Index count = nl.split.on ? nl.split.forward[i] : nl.counts[i];
      for (Index k = 0; k < count; ++k) mark(i, js[k]);
    }
  }

 private:
  // Member i yields: it leaves cluster c for the rest of the step.
  void leave(Particles& p, Index i, std::int32_t c) {
    yielded_[i] = 1;
    p.cluster[i] = kNoCluster;
    rigid_mass_[c] -= p.mass[i];
    if (member_support_[i] & kOnBed) support_mass_[c] -= p.mass[i];
  }

  UnionFind uf_;
  ClusterLinks links_;  ///< build_clusters' marks, kept between steps
  ClusterSet clusters_;
  std::vector<std::uint8_t> eligible_;
  std::vector<Vec3> rigid_momentum_;
  std::vector<real> rigid_mass_;
  // The friction law's scratch (bodies()): per cluster, per member.
  std::vector<real> body_area_, member_area_;
  std::vector<Vec3> body_normal_, member_normal_;
  // The rigid correction's: per cluster.
  std::vector<Vec3> shift_, sum_, support_normal_;
  std::vector<real> support_mass_, support_density_;
  // Per particle: a member with a bed neighbour (kOnBed), in the obstacle's
  // yield zone (kTouchesObstacle), touching another cluster (kTouchesBody).
  static constexpr std::uint8_t kOnBed = 1, kTouchesObstacle = 2, kTouchesBody = 4;
  std::vector<std::uint8_t> member_support_;
  // clusters.yield: the limit (0: off), the rule, per particle whether it
  // yielded this step.
  real yield_limit_ = 0;
  FluidizationRule yield_rule_ = FluidizationRule::Any;
  std::vector<std::uint8_t> yielded_;
  std::vector<Vec3> own_departure_;        // clusters.fluidize_on = provisional
  std::vector<std::uint8_t> own_fluidized_;
  // clusters.member_shift: per particle, the shift held over form() (empty
  // where none is held).
  std::vector<Vec3> member_shift_;
};

}  // namespace glacier
