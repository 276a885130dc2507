// Open boundaries of a scene: ice fed in at the top of a slope (inflow) and
// ice removed where it leaves (outflow). Both act between time steps, before
// the grid is built, so every stage of the step that follows sees consistent
// arrays and the clusters it forms hold only particles that exist.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include "glacier/core/particles.hpp"
#include "glacier/core/types.hpp"

namespace glacier {

/// Removes every particle for which pred(i) is true, keeping the order of the
/// rest; every field shrinks together. Returns the number removed.
template <class Pred>
Index remove_particles_if(Particles& p, Pred pred) {
  const Index n = p.size();
  std::vector<std::uint8_t> drop(static_cast<std::size_t>(n), 0);
  Index removed = 0;
  for (Index i = 0; i < n; ++i) {
    drop[i] = pred(i) ? 1 : 0;
    removed += drop[i];
  }
  if (removed == 0) return 0;
  p.for_each_field([&](auto& field) {
    std::size_t w = 0;
    for (std::size_t r = 0; r < field.size(); ++r)
      if (!drop[r]) field[w++] = field[r];
    field.resize(w);
  });
  ++p.layout;
  return removed;
}

/// Ice fed in at the top of a slope. A layer of ny x nz particles is inserted
/// each time the last inserted layer has advanced one spacing past x_insert
/// (the x of a new layer's particle centres): on the lattice sites one spacing
/// behind that layer's mean position, each particle with the velocity of its
/// partner in the last layer (the particle inserted at the same site, while it
/// is still at the inlet; else the mean of the partners at its height), so the
/// new ice joins the flow at the speed of the ice it joins. A site where the
/// new particle would come closer than 0.8 spacings to a particle already
/// there is left empty this time (the density correction would undo such an
/// overlap in one step, as a velocity kick). With join_bodies (clusters moved
/// as bodies by the correction) a new particle also joins its partner's
/// cluster at once: as fluid for its first step, a layer of ice under the
/// glacier regime's gravity would slump before it could join.
struct InflowSpec {
  real x_insert = 0.5;  ///< x of the particle centres of a new layer
  real y0 = 0.5;        ///< y of the first lattice site
  real z0 = 0.5;        ///< z of the lowest lattice site
  int ny = 1, nz = 1;
  real spacing = 1;
  real mass = 1;  ///< per particle
  real rho0 = 1;
  bool periodic_y = false;  ///< y periodic over the layer's width ny x spacing
  bool join_bodies = false;  ///< a new particle joins its partner's cluster
};

class Inflow {
 public:
  explicit Inflow(const InflowSpec& spec) : spec_(spec) {}

  const InflowSpec& spec() const { return spec_; }
  Index layer_size() const { return static_cast<Index>(spec_.ny) * spec_.nz; }
  long inserted() const { return inserted_; }  ///< particles inserted so far
  long layers() const { return layers_; }      ///< layers inserted so far
  long skipped() const { return skipped_; }    ///< sites left empty (a particle was in the way)

  /// The state a restart needs (the rest is found again by the next scan).
  bool tracking() const { return tracking_; }
  std::uint64_t last_first() const { return last_first_; }
  void restore(bool tracking, std::uint64_t last_first, long inserted, long layers, long skipped) {
    tracking_ = tracking;
    last_first_ = last_first;
    inserted_ = inserted;
    layers_ = layers;
    skipped_ = skipped;
  }

  /// Declares the particles with ids [first_id, first_id + layer_size()), laid
  /// out z-major (y fastest) like an inserted layer, as the last inserted layer.
  void track_layer(std::uint64_t first_id) {
    last_first_ = first_id;
    tracking_ = true;
  }

  /// Inserts the layer when it is due. Returns the number of particles inserted.
  Index apply(Particles& p, std::uint64_t& next_id) {
    const Index m = layer_size();
    const long before = inserted_;
    if (!tracking_) {
      partner_.assign(static_cast<std::size_t>(m), -1);
      insert(p, spec_.x_insert, next_id);
      return static_cast<Index>(inserted_ - before);
    }
    if (!scan(p)) return 0;  // the tracked layer has left
    if (mean_x_ < spec_.x_insert + spec_.spacing) return 0;
    insert(p, mean_x_ - spec_.spacing, next_id);
    return static_cast<Index>(inserted_ - before);
  }

 private:
  // Finds the tracked layer's particles still at the inlet (within three
  // spacings of x_insert; one thrown elsewhere by the flow is no template for
  // a new particle): partner_[k] is the index of site k's particle (or -1),
  // mean_x_ their mean x.
  bool scan(const Particles& p) {
    const Index m = layer_size();
    partner_.assign(static_cast<std::size_t>(m), -1);
    real xsum = 0;
    Index found = 0;
    const std::uint64_t first = last_first_, end = last_first_ + static_cast<std::uint64_t>(m);
    for (Index i = 0; i < p.size(); ++i) {
      const std::uint64_t id = p.id[i];
      if (id < first || id >= end) continue;
      if (p.x[i].x() >= spec_.x_insert + 3 * spec_.spacing) continue;
      partner_[id - first] = i;
      xsum += p.x[i].x();
      ++found;
    }
    if (found == 0) return false;
    mean_x_ = xsum / found;
    return true;
  }

  // A new layer on the lattice sites at x_lattice, with the velocities of the
  // partners found by the last scan. Site k always gets id first + k, so the
  // ids of a layer with empty sites have gaps.
  void insert(Particles& p, real x_lattice, std::uint64_t& next_id) {
    const Index m = layer_size();
    std::vector<Vec3> row_v(spec_.nz, Vec3::Zero());
    std::vector<int> row_n(spec_.nz, 0);
    for (Index k = 0; k < m; ++k) {
      const Index i = partner_[k];
      if (i < 0) continue;
      row_v[k / spec_.ny] += p.v[i];
      row_n[k / spec_.ny] += 1;
    }
    // Everything near the inlet that a new particle could overlap.
    const real reach = x_lattice + 2 * spec_.spacing;
    near_.clear();
    for (Index i = 0; i < p.size(); ++i)
      if (p.x[i].x() < reach) near_.push_back(p.x[i]);
    const real min_d2 = 0.64 * spec_.spacing * spec_.spacing;
    const real period = spec_.ny * spec_.spacing;
    const std::uint64_t first = next_id;
    p.reserve(p.size() + m);
    for (Index k = 0; k < m; ++k) {
      const int iy = k % spec_.ny, iz = k / spec_.ny;
      const Index i = partner_[k];
      Vec3 x(x_lattice, spec_.y0 + iy * spec_.spacing, spec_.z0 + iz * spec_.spacing);
      Vec3 v = row_n[iz] > 0 ? Vec3(row_v[iz] / row_n[iz]) : Vec3::Zero();
      if (i >= 0) v = p.v[i];
      bool clear = true;
      for (const Vec3& q : near_) {
        Vec3 d = x - q;
        if (spec_.periodic_y) d.y() -= period * std::round(d.y() / period);
        if (d.squaredNorm() < min_d2) {
          clear = false;
          break;
        }
      }
      const std::uint64_t id = first + static_cast<std::uint64_t>(k);
      if (!clear) {
        ++skipped_;
        continue;
      }
      p.add(Kind::Fluid, x, spec_.mass, spec_.rho0, id);
      p.v.back() = v;
      if (spec_.join_bodies && i >= 0 && p.cluster[i] != kNoCluster) {
        p.cluster.back() = p.cluster[i];
        p.cluster_size.back() = p.cluster_size[i];
      }
      if (p.kept_v_prev)
        p.v_prev.back() = v;  // a new particle has no velocity change to fluidize on
      near_.push_back(x);
      ++inserted_;
    }
    next_id = first + static_cast<std::uint64_t>(m);
    track_layer(first);
    ++layers_;
  }

  InflowSpec spec_;
  std::vector<Index> partner_;
  std::vector<Vec3> near_;
  real mean_x_ = 0;
  std::uint64_t last_first_ = 0;
  bool tracking_ = false;
  long inserted_ = 0;
  long layers_ = 0;
  long skipped_ = 0;
};

/// Ice particles past x_end (the end of the slope) or below z_floor leave the
/// simulation. A removal renumbers the particles, so the solver reorders them
/// and builds its neighbour list afresh at the next step; with_inflow
/// (outflow.timing = inflow) removes them only at the steps that do so anyway,
/// those where the inflow adds a layer, and at every kMaxWait-th step
/// (due()), so that the list built after one step's provisional move serves
/// the next step's start (docs/model.md §4.4).
struct Outflow {
  real x_end = 0;
  real z_floor = 0;
  bool with_inflow = false;
  long removed = 0;  ///< particles removed so far
  static constexpr long kMaxWait = 50;

  /// Whether the removal is made before step `step`, where the inflow has
  /// just inserted `inserted` particles.
  bool due(long step, Index inserted) const {
    return !with_inflow || inserted > 0 || step % kMaxWait == 0;
  }

  Index apply(Particles& p) {
    const Index r = remove_particles_if(p, [&](Index i) {
      return p.kind[i] == Kind::Fluid && (p.x[i].x() > x_end || p.x[i].z() < z_floor);
    });
    removed += r;
    return r;
  }
};

/// The region a run may use: the scene's initial bounding box grown by its
/// largest extent on every side (open axes only; periodic axes wrap). A fluid
/// particle outside it has escaped -- thrown by a blow-up, or falling with
/// nothing below -- and is removed, so one stray particle can neither stretch
/// the neighbour grid nor end the run; the count is reported.
struct EscapeBound {
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();
  std::array<bool, 3> periodic{false, false, false};
  long removed = 0;  ///< particles that left so far

  /// The bound around the particles' bounding box (an empty set: none).
  static EscapeBound around(const Particles& p, const std::array<bool, 3>& periodic) {
    EscapeBound b;
    b.periodic = periodic;
    if (p.size() == 0) {
      b.lo = Vec3::Constant(-std::numeric_limits<real>::infinity());
      b.hi = -b.lo;
      return b;
    }
    Vec3 lo = p.x[0], hi = p.x[0];
    for (const Vec3& x : p.x) lo = lo.cwiseMin(x), hi = hi.cwiseMax(x);
    const real margin = std::max<real>((hi - lo).maxCoeff(), 1e-12);
    b.lo = lo - Vec3::Constant(margin);
    b.hi = hi + Vec3::Constant(margin);
    return b;
  }

  bool outside(const Vec3& x) const {
    for (int k = 0; k < 3; ++k)
      if (!periodic[k] && (x[k] < lo[k] || x[k] > hi[k])) return true;
    return false;
  }

  Index apply(Particles& p) {
    const Index r = remove_particles_if(
        p, [&](Index i) { return p.kind[i] == Kind::Fluid && outside(p.x[i]); });
    removed += r;
    return r;
  }
};

}  // namespace glacier
