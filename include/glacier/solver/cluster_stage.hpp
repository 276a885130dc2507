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

class ClusterStage {
 public:
  // The clusters of the previous step (compact ids in p.cluster; particles
  // removed since only leave gaps) each get their members' mean velocity.
  void rigid_velocities(Particles& p) {
    const Index n = p.size();
    std::int32_t count = 0;
    for (Index i = 0; i < n; ++i) count = std::max(count, p.cluster[i] + 1);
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
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = p.cluster[i];
      if (c != kNoCluster && p.kind[i] == Kind::Fluid) p.v[i] = rigid_momentum_[c] / rigid_mass_[c];
    }
  }

  // Group formation on the state a run starts from: every fluid particle
  // eligible, clusters joined by matching velocities, nothing moved. The
  // rigid correction starts from it (ice at rest is one body before the
  // first step's forces and correction tell its particles apart).
  void seed(Particles& p, const NeighborList& list, const NeighborGrid& grid, real reach,
            real eps) {
    const Index n = p.size();
    eligible_.assign(static_cast<std::size_t>(n), 0);
    for (Index i = 0; i < n; ++i) eligible_[i] = p.kind[i] == Kind::Fluid ? 1 : 0;
    build_clusters(p, p.v, eligible_, list, grid, reach, eps, uf_, clusters_);
    for (Index i = 0; i < n; ++i) {
      const std::int32_t c = clusters_.id[i];
      p.cluster[i] = c;
      p.cluster_size[i] = c == kNoCluster ? 1 : clusters_.size[c];
    }
  }

  // The rigid correction (clusters.rigid_correction, docs/model.md §1.15),
  // before its first iteration (after rigid_velocities): each cluster's
  // support by the bed, the mass of its members with a bed neighbour and
  // the mass-weighted mean of their bed normals (bed_normal(i): zero where
  // i has none), and its translation so far (none).
  template <class BedNormal>
  void start_rigid_correction(const Particles& p, BedNormal&& bed_normal) {
    const std::size_t count = rigid_mass_.size();
    support_mass_.assign(count, 0);
    support_normal_.assign(count, Vec3::Zero());
    shift_.assign(count, Vec3::Zero());
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      const Vec3 n = bed_normal(i);
      if (n.squaredNorm() == 0) continue;
      support_mass_[c] += p.mass[i];
      support_normal_[c] += p.mass[i] * n;
    }
    for (std::size_t c = 0; c < count; ++c)
      if (support_mass_[c] > 0) support_normal_[c].normalize();
  }

  // After each move of the correction: the members of a cluster moved from
  // x* + shift (x* = x_old + dt v, v the cluster's provisional velocity); the
  // mass-weighted sum of their moves becomes the cluster's translation. Along
  // the bed normal it is divided by the mass of the members the bed holds
  // up: the bed does not yield, so the body moves as far as its contacts
  // need (divided by the whole mass, a body resting on its basal layer would
  // need as many iterations as it has layers). Across the normal, and for a
  // cluster off the bed, by the cluster's mass: momentum is shared with the
  // ice it meets. Members' pushes on each other cancel in the sum.
  void rigid_move(Particles& p, const std::vector<Vec3>& x_old, real dt) {
    const std::size_t count = rigid_mass_.size();
    if (count == 0) return;
    sum_.assign(count, Vec3::Zero());
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c == kNoCluster || p.kind[i] != Kind::Fluid) continue;
      sum_[c] += p.mass[i] * (p.x[i] - (x_old[i] + dt * p.v[i] + shift_[c]));
    }
    for (std::size_t c = 0; c < count; ++c) {
      const Vec3 along = support_mass_[c] > 0
                             ? Vec3(sum_[c].dot(support_normal_[c]) * support_normal_[c])
                             : Vec3::Zero();
      const Vec3 across = sum_[c] - along;
      shift_[c] += across / rigid_mass_[c] +
                   (support_mass_[c] > 0 ? Vec3(along / support_mass_[c]) : Vec3::Zero());
    }
    for (Index i = 0; i < p.size(); ++i) {
      const std::int32_t c = p.cluster[i];
      if (c != kNoCluster && p.kind[i] == Kind::Fluid) p.x[i] = x_old[i] + dt * p.v[i] + shift_[c];
    }
  }

  // Fluidization of cluster particles whose velocity (after the correction)
  // changed by epsilon or more, then group formation among the rest; every
  // cluster particle takes its cluster's mean velocity and moves rigidly with
  // it over the step (the correction's small moves of cluster particles are
  // discarded: they are what the cluster's rigidity resists).
  void form(Particles& p, const NeighborList& list, const NeighborGrid& grid, real reach, real eps,
            FluidizationRule rule, const std::vector<Vec3>& x_old, real dt, StepStats& st) {
    const Index n = p.size();
    eligible_.assign(static_cast<std::size_t>(n), 0);
    Index fluidized = 0;
    for (Index i = 0; i < n; ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      const bool was_in_cluster = p.cluster[i] != kNoCluster;
      if (was_in_cluster && fluidizes(p.v[i], p.v_prev[i], eps, rule)) {
        ++fluidized;
        continue;
      }
      eligible_[i] = 1;
    }
    build_clusters(p, p.v, eligible_, list, grid, reach, eps, uf_, clusters_);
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
    st.fluidized = fluidized;
  }

  /// The clusters as bodies for the friction law (after rigid_velocities):
  /// their ids, masses and the law's scratch.
  FrictionBodies bodies(const Particles& p) {
    return {p.cluster.data(), &rigid_mass_,  &body_area_,
            &body_normal_,    &member_area_, &member_normal_};
  }

  std::size_t bytes() const {
    return uf_.bytes() + clusters_.bytes() + eligible_.capacity() +
           (rigid_momentum_.capacity() + body_normal_.capacity() + member_normal_.capacity() +
            shift_.capacity() + sum_.capacity() + support_normal_.capacity()) *
               sizeof(Vec3) +
           (rigid_mass_.capacity() + body_area_.capacity() + member_area_.capacity() +
            support_mass_.capacity()) *
               sizeof(real);
  }

 private:
  UnionFind uf_;
  ClusterSet clusters_;
  std::vector<std::uint8_t> eligible_;
  std::vector<Vec3> rigid_momentum_;
  std::vector<real> rigid_mass_;
  // The friction law's scratch (bodies()): per cluster, per member.
  std::vector<real> body_area_, member_area_;
  std::vector<Vec3> body_normal_, member_normal_;
  // The rigid correction's: per cluster.
  std::vector<Vec3> shift_, sum_, support_normal_;
  std::vector<real> support_mass_;
};

}  // namespace glacier
