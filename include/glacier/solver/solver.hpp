// One time step of the model, in the order of docs/model.md §1.1:
//   grid -> viscosity and gravity -> (cluster particles: the cluster's mean
//   provisional velocity) -> provisional positions -> density uniformization ->
//   velocity from displacement -> fluidization -> clusters.
// Every stage is switched by SolverParams and costs nothing when off.
#pragma once

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <vector>

#include "glacier/core/error.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/correction/corrector.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/physics/clusters.hpp"
#include "glacier/physics/density.hpp"
#include "glacier/physics/explicit_viscosity.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/physics/implicit_viscosity.hpp"
#include "glacier/physics/stokes.hpp"
#include "glacier/physics/wall_velocity.hpp"
#include "glacier/solver/cluster_stage.hpp"
#include "glacier/solver/fingerprint.hpp"
#include "glacier/solver/params.hpp"
#include "glacier/solver/state.hpp"
#include "glacier/solver/stats.hpp"
#include "glacier/solver/watchdog.hpp"

namespace glacier {

class Solver {
 public:
  explicit Solver(const SolverParams& prm)
      : prm_(prm),
        kernel_(prm.h),
        grid_(grid_spec(prm)),
        bed_column_weight_(prm.friction.on() ? bed_column_weight(kernel_, prm.friction.spacing)
                                             : real(0)) {}

  const SolverParams& params() const { return prm_; }
  const CubicSpline& kernel() const { return kernel_; }
  const NeighborGrid& grid() const { return grid_; }
  const NeighborList& neighbor_list() const { return list_; }
  real time() const { return time_; }
  /// The gravity of the step from time() to time() + dt: the full vector, or
  /// within SolverParams::gravity_ramp its share at the step's end.
  Vec3 step_gravity() const {
    const real ramp = prm_.gravity_ramp, t = time_ + prm_.dt;
    if (!(ramp > 0) || t >= ramp) return prm_.gravity;
    return prm_.gravity * (real(0.5) * (1 - std::cos(kPi * t / ramp)));
  }
  /// The dt of the following steps (an adaptive run sets it before each step).
  void set_dt(real dt) { prm_.dt = dt; }
  long step_count() const { return steps_; }
  /// Density passes the viscosity stage has taken so far (the others reused
  /// the density the correction left).
  long density_passes() const { return density_passes_; }

  SolverMemory memory() const {
    SolverMemory m;
    m.grid = grid_.bytes() + list_.bytes() + x_list_.capacity() * sizeof(Vec3) +
             moved_.capacity() * sizeof(Index);
    m.step = x_old_.capacity() * sizeof(Vec3);
    // The explicit viscosity's velocity field doubles as the correction's
    // positions array: it is counted once, under viscosity when that is on.
    const std::size_t shared = u_visc_.capacity() * sizeof(Vec3);
    const bool explicit_visc = prm_.viscosity == ViscosityMethod::Explicit && prm_.nu > 0;
    m.viscosity = (explicit_visc ? shared : 0) + implicit_.bytes() + stokes_.bytes();
    m.correction = corrector_.bytes() + (explicit_visc ? 0 : shared);
    m.clusters = clusters_.bytes() + x_rigid_.capacity() * sizeof(Vec3) + frozen_.bytes() +
                 frozen_group_.capacity() * sizeof(std::int32_t);
    return m;
  }

  /// The solver's part of a restart point, after a step: time, steps, the
  /// reordering schedule, the positions the neighbour list was built at, the
  /// implicit viscosity's warm start.
  void capture(const Particles& p, SolverState& r) const {
    r.step = steps_;
    r.time = time_;
    r.dt = prm_.dt;
    r.since_sort = since_sort_;
    const bool list_valid = list_layout_ == p.layout && list_.size() == p.size();
    r.list_position = list_valid ? x_list_ : std::vector<Vec3>();
    r.viscosity_increment = implicit_.increment(p.layout);
    r.stokes_pressure = stokes_.saved_pressure(p.layout);
  }

  /// Continues from a restart point: the particles `p` as the snapshot holds
  /// them, and the state capture() wrote beside them.
  void restore(const Particles& p, const SolverState& r) {
    time_ = r.time;
    steps_ = r.step;
    prm_.dt = r.dt > 0 ? r.dt : prm_.dt;
    since_sort_ = r.since_sort;
    if (r.list_position.size() == static_cast<std::size_t>(p.size()) && p.size() > 0) {
      x_list_ = r.list_position;
      bin(x_list_, p);
      list_from_grid(x_list_, p);
      list_layout_ = p.layout;
      // The uninterrupted run ended this step with the density current where
      // step() marks it so; the snapshot holds that density, to the bit.
      if (reuses_density()) mark_density_current(p);
    }
    implicit_.restore_increment(r.viscosity_increment, p.layout);
    stokes_.restore_pressure(r.stokes_pressure, p.layout);
  }

  /// One time step (docs/model.md §1.1), its stages in order.
  StepStats step(Particles& p) {
    if (prm_.regime == Regime::Stokes) return stokes_step(p);
    StepStats st;
    st.dt = prm_.dt;
    builds_ = 0;
    StageClock clock;
    // Only the clusters read the last step's velocity: without them it is
    // not kept (and with them it is, whoever built the particles).
    p.keep_v_prev(prm_.clusters);
    grid_stage(p);
    // The rigid correction's bodies exist from the start (ClusterStage::seed).
    if (prm_.clusters && prm_.rigid_correction && steps_ == 0)
      clusters_.seed(p, list_, grid_, link_reach(), prm_.cluster_epsilon, prm_.exec);
    st.times.grid = clock.lap();
    viscosity_stage(p, st);
    st.times.viscosity = clock.lap();
    if (prm_.correction) correction_stage(p, st);
    st.times.correction = clock.lap();
    velocity_stage(p);
    st.times.other = clock.lap();
    if (prm_.clusters) {
      form_clusters(p, st);
      clusters_.shift_members(p);
      check_state(p, WatchdogStage::Clusters);
      if (prm_.correction) final_density_error(p, st);
    }
    st.times.clusters = clock.lap();
    finish_step(p, st);
    st.times.other += clock.lap();
    return st;
  }

  /// The Stokes solve's pressure [Pa], every particle (empty before the first
  /// step of the Stokes regime).
  const std::vector<real>& pressure() const { return stokes_.pressure(); }
  /// Its viscosity [Pa a] and squared effective strain rate [a^-2], fluid particles.
  const std::vector<real>& viscosity() const { return stokes_.viscosity(); }
  const std::vector<real>& strain_rate2() const { return stokes_.strain_rate2(); }

 private:
  // Group formation's reach: clusters.link_distance, else the kernel support.
  real link_reach() const {
    return prm_.cluster_link_distance > 0 ? prm_.cluster_link_distance : kernel_.support();
  }

  // One step of the Stokes regime (docs/model.md §1.16): the velocity and the
  // pressure solve the Stokes problem at the current positions, the particles
  // move with that velocity for dt, and the density correction (where on)
  // only removes the drift of the density; the velocity stays the solve's.
  StepStats stokes_step(Particles& p) {
    StepStats st;
    st.dt = prm_.dt;
    builds_ = 0;
    StageClock clock;
    p.keep_v_prev(false);
    grid_stage(p);
    st.times.grid = clock.lap();
    compute_fluid_density(p, list_, grid_, kernel_, prm_.exec);
    ++density_passes_;
    x_old_ = p.x;
    const StokesBed bed{&prm_.friction, bed_column_weight_};
    const StokesStats ss =
        stokes_.solve(p, list_, grid_, kernel_, prm_.rheology, prm_.rho0, prm_.gravity,
                      prm_.wall_velocity, prm_.stokes, prm_.exec, bed);
    st.viscosity_iterations = ss.cg_iterations;
    st.viscosity_residual = ss.divergence;
    st.viscosity_converged = ss.converged;
    st.stokes = ss;
    check_state(p, WatchdogStage::Viscosity);
    if (!ss.converged) {
      std::ostringstream os;
      os << "the Stokes solve did not converge in " << ss.iterations
         << " outer iterations (stokes.max_iterations): velocity change " << ss.change
         << ", divergence " << ss.divergence << ", stokes.tolerance " << prm_.stokes.tolerance;
      throw StokesConvergenceError(os.str(), steps_ + 1, time_ + prm_.dt, ss);
    }
    const real dt = prm_.dt;
    parallel_for(prm_.exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid) p.x[i] = provisional(x_old_[i], p.v[i], dt);
    });
    st.times.viscosity = clock.lap();
    if (prm_.correction) correction_stage(p, st);
    st.times.correction = clock.lap();
    finish_step(p, st);
    st.times.other += clock.lap();
    return st;
  }

  // Grid: wrap into the periodic box. The list of the last step (built where
  // the correction left the particles) serves while it is valid; every
  // sort_interval steps, and whenever particles were added, removed or
  // reordered, the particles are binned afresh and every field is reordered
  // by cell for locality.
  void grid_stage(Particles& p) {
    const Index n = p.size();
    if (prm_.periodic[0] || prm_.periodic[1] || prm_.periodic[2])
      parallel_for(prm_.exec, n, [&](Index i) { p.x[i] = grid_.wrap(p.x[i]); });
    if (p.layout != list_layout_ || list_.size() != n || since_sort_ >= prm_.sort_interval) {
      bin(p.x, p);
      const std::uint64_t before = p.layout;
      p.permute(grid_.cell_order(), prm_.exec);
      implicit_.permute(grid_.cell_order(), before, p.layout);
      stokes_.permute(grid_.cell_order(), before, p.layout);
      grid_.renumber_to_cell_order();
      list_layout_ = p.layout;
      since_sort_ = 0;
      build_list(p);
    } else {
      refresh_list(p);
    }
    ++since_sort_;
  }

  // Viscosity and gravity give the provisional velocity and position.
  void viscosity_stage(Particles& p, StepStats& st) {
    const real dt = prm_.dt;
    x_old_ = p.x;
    const bool need_density = prm_.nu > 0 && prm_.viscosity != ViscosityMethod::Off;
    if (need_density && !density_current(p)) {
      compute_fluid_density(p, list_, grid_, kernel_, prm_.exec);
      ++density_passes_;
    }
    if (prm_.viscosity == ViscosityMethod::Explicit && prm_.nu > 0) {
      wall_velocity_field(p, list_, grid_, kernel_, prm_.wall_velocity, u_visc_, prm_.exec,
                          prm_.friction, prm_.wall_planes);
      // Over a split list the step sums into the correction's sums buffer,
      // dead until the correction.
      corrector_.lend_sums_buffer(visc_sums_);
      apply_viscous_step(p, u_visc_, list_, grid_, kernel_, prm_.nu, step_gravity(), dt, visc_sums_,
                         prm_.exec, prm_.morris_regularization);
      corrector_.lend_sums_buffer(visc_sums_);
    } else {
      const Vec3 dv = dt * step_gravity();
      parallel_for(prm_.exec, p.span(Kind::Fluid), [&](Index i) {
        if (p.kind[i] == Kind::Fluid) p.v[i] += dv;
      });
    }
    if (prm_.viscosity == ViscosityMethod::Implicit && prm_.nu > 0) {
      const BasalDrag basal{&prm_.friction, bed_column_weight_,
                            prm_.clusters ? p.cluster.data() : nullptr};
      ImplicitViscosityParams ip = prm_.implicit;
      ip.regularization = prm_.morris_regularization;
      const ImplicitViscosityStats vs = implicit_.solve(p, list_, grid_, kernel_, prm_.nu, dt,
                                                        prm_.wall_velocity, ip, prm_.exec, basal);
      st.viscosity_iterations = vs.iterations;
      st.viscosity_residual = vs.residual;
      st.viscosity_converged = vs.converged;
    }
    // A cluster moves as one body: its particles share the mass-weighted mean
    // of their provisional velocities (the cluster's momentum after the summed
    // forces). The correction then sees the cluster where it would go; after
    // it, form_clusters moves cluster particles rigidly again.
    const bool own_test = prm_.clusters && prm_.fluidize_on_provisional;
    if (prm_.clusters) clusters_.rigid_velocities(p, own_test);
    // The bed's grip on the ice near it (physics/friction.hpp), after the
    // clusters' mean: a cluster is slowed as one body by its members' drag.
    // With the implicit viscosity the fluid was slid inside its system, and
    // only the clusters are left.
    const bool implicit_visc = prm_.viscosity == ViscosityMethod::Implicit && prm_.nu > 0;
    if (prm_.friction.on() && prm_.friction.column_thickness > 0) {
      apply_column_friction(p, prm_.friction, prm_.rho0, Vec3::UnitZ(), dt, prm_.exec);
    } else if (prm_.friction.on() && (!implicit_visc || prm_.clusters)) {
      const FrictionBodies bodies = clusters_.bodies(p);
      apply_basal_friction(p, list_, grid_, kernel_, prm_.friction, bed_column_weight_, dt,
                           prm_.exec, prm_.clusters ? &bodies : nullptr, implicit_visc);
    }
    if (own_test) clusters_.test_own_velocities(p, prm_.cluster_epsilon, prm_.fluidization);
    // The rigid correction's bodies on the bed (ClusterStage::support_bodies).
    if (prm_.clusters && prm_.correction && prm_.rigid_correction) {
      if (yield_zone_beyond_support() && obstacle_points_.empty()) gather_obstacle(p);
      clusters_.support_bodies(p, [&](Index i) { return bed_contact(p, i); },
                               prm_.rho0 * (1 - prm_.correction_params.tolerance));
      if (prm_.cluster_yield_bodies)
        clusters_.mark_body_contacts(p, list_, grid_, kernel_.support(),
                                     prm_.cluster_yield_body_size);
    }
    parallel_for(prm_.exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid) p.x[i] = provisional(x_old_[i], p.v[i], dt);
    });
    check_state(p, WatchdogStage::Viscosity);
  }

  // Density uniformization at fixed time.
  void correction_stage(Particles& p, StepStats& st) {
    auto refresh = [&] { refresh_list(p); };
    // The viscosity's velocity field is dead until the next step: its storage
    // serves the correction, so the two share one allocation.
    corrector_.lend_vector_buffer(u_visc_, prm_.correction_params);
    // A rigid correction moves each cluster as one body at every iteration.
    const bool rigid = prm_.clusters && prm_.rigid_correction;
    if (rigid)
      clusters_.start_rigid_correction(
          p, prm_.cluster_yield ? prm_.cluster_epsilon * prm_.dt : real(0), prm_.fluidization,
          prm_.cluster_yield_bodies && prm_.cluster_yield_compressed
              ? prm_.rho0 * (1 + prm_.correction_params.tolerance)
              : real(0));
    auto rigid_move = [&] { clusters_.rigid_move(p, x_old_, prm_.dt, prm_.exec); };
    // clusters.member_shift: the rigid iterations are capped at its count;
    // where they fall short of the tolerance, the rest of the iterations move
    // members alone, as a shift of position (ClusterStage::hold_member_shifts).
    const int shift_after = rigid ? prm_.cluster_member_shift : 0;
    CorrectionParams rigid_prm = prm_.correction_params;
    if (shift_after > 0) rigid_prm.max_iterations = std::min(rigid_prm.max_iterations, shift_after);
    // clusters.frozen_pairs: the pairs inside a body, summed once; a list
    // rebuilt in the correction is filtered again.
    const bool freeze = rigid && prm_.cluster_frozen_pairs && split_list();
    std::int32_t held = -1;  // the group held still (the members' shift where they are not pressed)
    auto freeze_pairs = [&] {
      frozen_.build(p, list_, grid_, kernel_, FrozenGroups{frozen_group_.data(), held}, prm_.exec);
    };
    auto refresh_frozen = [&] {
      const int before = builds_;
      refresh_list(p);
      if (builds_ != before) freeze_pairs();
    };
    if (freeze) {
      clusters_.rigid_groups(p, frozen_group_);
      refresh_list(p);
      freeze_pairs();
    }
    CorrectionStats cs = corrector_.apply(
        p, list_, grid_, kernel_, prm_.rho0, rigid_prm, prm_.exec,
        freeze ? std::function<void()>(refresh_frozen) : std::function<void()>(refresh),
        rigid ? std::function<void()>(rigid_move) : std::function<void()>(),
        freeze ? &frozen_ : nullptr);
    const int left = prm_.correction_params.max_iterations - cs.iterations;
    if (shift_after > 0 && !cs.converged && left > 0) {
      x_rigid_ = p.x;
      CorrectionParams alone = prm_.correction_params;
      alone.max_iterations = left;
      alone.min_iterations = 0;
      // clusters.member_shift_chebyshev: these iterations accelerated, the
      // rigid ones before them plain.
      if (prm_.cluster_shift_chebyshev > 0) alone.chebyshev_rho = prm_.cluster_shift_chebyshev;
      // clusters.member_shift_zone = pressed: members away from the pressed
      // particles hold still (group 0), their pairs frozen.
      const bool zone = freeze && prm_.cluster_shift_pressed_only;
      auto regroup = [&] {
        if (!free_pressed_members(p, false)) return false;
        frozen_.release(p, list_, grid_, kernel_, zone_freed_, prm_.exec);
        return true;
      };
      if (zone) {
        held = 0;
        for (Index i = 0; i < p.size(); ++i)
          frozen_group_[i] = p.kind[i] == Kind::Fluid && p.cluster[i] != kNoCluster ? 0 : -1;
        free_pressed_members(p, true);
        freeze_pairs();
      }
      const CorrectionStats more = corrector_.apply(
          p, list_, grid_, kernel_, prm_.rho0, alone, prm_.exec,
          zone ? std::function<void()>(refresh_frozen) : std::function<void()>(refresh), {},
          zone ? &frozen_ : nullptr,
          zone ? std::function<bool()>(regroup) : std::function<bool()>());
      clusters_.hold_member_shifts(p, x_rigid_);
      st.shift_iterations = more.iterations;
      cs.iterations += more.iterations;
      cs.max_error = more.max_error;
      cs.mean_error = more.mean_error;
      cs.converged = more.converged;
    }
    corrector_.lend_vector_buffer(u_visc_, prm_.correction_params);
    st.iterations = cs.iterations;
    st.max_density_error = st.final_max_density_error = cs.max_error;
    st.mean_density_error = st.final_mean_density_error = cs.mean_error;
    st.converged = cs.converged;
    st.correction_rounds = cs.rounds;
    st.correction_fallbacks = cs.fallbacks;
  }

  // clusters.member_shift_zone = pressed, in the iterations where members
  // move alone. The first call (`first`) frees the particles whose density is
  // above the tolerance (rho0 (1 + correction.tolerance), where the last
  // evaluation left p.rho), and the members held still (frozen_group_ 0)
  // within the support of one, in kZoneRings rings; a later call frees a held
  // member pressed above the tolerance since, with its ring. Returns whether
  // any was freed.
  bool free_pressed_members(const Particles& p, bool first) {
    const real limit = prm_.rho0 * (1 + prm_.correction_params.tolerance);
    const real s2 = kernel_.support() * kernel_.support();
    zone_sources_.clear();
    zone_freed_.clear();
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Fluid || !(p.rho[i] > limit)) continue;
      if (!first && frozen_group_[i] != 0) continue;  // a free one moves itself
      if (frozen_group_[i] == 0) zone_freed_.push_back(i);
      frozen_group_[i] = -1;
      zone_sources_.push_back(i);
    }
    for (int ring = 0; ring < (first ? kZoneRings : 1); ++ring) {
      zone_next_.clear();
      for (const Index i : zone_sources_) {
        const Index* js = list_.neighbors(i);
        for (Index k = 0; k < list_.counts[i]; ++k) {
          const Index j = js[k];
          if (frozen_group_[j] != 0 || p.kind[j] != Kind::Fluid) continue;
          if (grid_.displacement(p.x[i], p.x[j]).squaredNorm() >= s2) continue;
          frozen_group_[j] = -1;
          zone_next_.push_back(j);
          zone_freed_.push_back(j);
        }
      }
      zone_sources_.swap(zone_next_);
    }
    return !zone_freed_.empty();
  }
  // The rings of the first zone: one support would put held members at the
  // edge of the compression, which the moves then press (a release each).
  static constexpr int kZoneRings = 2;

  // The corrected position is the true one; the velocity follows from it:
  // (x - x_old) / dt, written as v* + (correction's move) / dt. The two are
  // equal, but at a dt so small that dt v* is below the rounding of x the
  // first loses v* entirely; the second keeps it exactly when nothing moved.
  void velocity_stage(Particles& p) {
    const real dt = prm_.dt;
    const real inv_dt = 1 / dt;
    parallel_for(prm_.exec, p.span(Kind::Fluid), [&](Index i) {
      if (p.kind[i] == Kind::Fluid)
        p.v[i] += (p.x[i] - provisional(x_old_[i], p.v[i], dt)) * inv_dt;
    });
    check_state(p, prm_.correction ? WatchdogStage::Correction : WatchdogStage::Velocity);
  }

  // Statistics (energy, speed), the velocity the clusters compare with next
  // step, the density kept for the next step's viscosity, the clock.
  void finish_step(Particles& p, StepStats& st) {
    st.kinetic_energy = parallel_sum(prm_.exec, p.span(Kind::Fluid), [&](Index i) {
      return p.kind[i] == Kind::Fluid ? real(0.5) * p.mass[i] * p.v[i].squaredNorm() : real(0);
    });
    st.max_speed = parallel_max(prm_.exec, p.span(Kind::Fluid), 0, [&](Index i) {
      return p.kind[i] == Kind::Fluid ? p.v[i].norm() : real(0);
    });
    if (p.kept_v_prev) p.v_prev = p.v;
    // The correction's last evaluation left every fluid density at the final
    // positions; with clusters, which move particles after it,
    // final_density_error did.
    if (reuses_density())
      mark_density_current(p);
    else
      density_fingerprint_ = 0;
    time_ += prm_.dt;
    ++steps_;
    st.list_builds = builds_;
  }
  // Wall time between successive laps.
  struct StageClock {
    std::chrono::steady_clock::time_point t = std::chrono::steady_clock::now();
    double lap() {
      const auto now = std::chrono::steady_clock::now();
      const double s = std::chrono::duration<double>(now - t).count();
      t = now;
      return s;
    }
  };

  // The density a correction leaves serves the next step's viscosity stage in
  // place of a density pass, while it is still current: the list is the one
  // it was summed over, and no position, density, mass or kind has changed
  // (their fingerprint; a periodic wrap, say, changes it). It is the same sum
  // over the same pairs in the same order, so the result is the same whether
  // it is reused or summed again.
  //
  // reuses_density(): whether a step leaves the density for the next. The
  // correction's last evaluation sums it, or with clusters the pass after
  // their rigid moves (final_density_error), and only the viscosity stage
  // reads it (without viscosity no fingerprint is taken).
  bool reuses_density() const {
    return prm_.correction && prm_.nu > 0 && prm_.viscosity != ViscosityMethod::Off &&
           prm_.regime == Regime::Inertial;
  }

  void mark_density_current(const Particles& p) {
    density_fingerprint_ = state_fingerprint(p, prm_.exec);
    density_list_ = list_version_;
  }

  bool density_current(const Particles& p) const {
    return density_fingerprint_ != 0 && density_list_ == list_version_ &&
           state_fingerprint(p, prm_.exec) == density_fingerprint_;
  }

  // The bed's normal at fluid particle i (from the bed into the ice), from
  // its bed neighbours (friction.hpp's BedContactTerm), zero where it has
  // none; and whether it lies in the obstacle's yield zone (the obstacle,
  // SolverParams::obstacle_id_begin, within its support or within
  // cluster_yield_distance).
  BedContact bed_contact(const Particles& p, Index i) const {
    const BedContactTerm term{p.kind.data(),           p.id.data(),           p.mass.data(),
                              p.rho.data(),            prm_.friction,         prm_.obstacle_id_begin,
                              prm_.obstacle_id_end};
    const PairContext c{list_, grid_, p.x, &kernel_};
    BedContactTerm::Sum s{};
    if (!list_.split.on) {
      s = sum_whole_list(c, term, i, s);
    } else {
      const Index nf = list_.split.forward[i];
      detail::add_group<Group::Wall, Entries::Support>(c, term, i, nf, nf + list_.split.walls[i], s,
                                                       term.self(i));
    }
    const Vec3 g(s.gx, s.gy, s.gz);
    const bool zone = s.obstacle > 0 || (yield_zone_beyond_support() && near_obstacle(p.x[i]));
    return {s.gamma > 0 && g.norm() > 0 ? Vec3(-g.normalized()) : Vec3::Zero(), zone};
  }

  // clusters.yield_distance beyond the kernel support: the zone is found
  // from the obstacle's particles, which do not move (gather_obstacle, once).
  bool yield_zone_beyond_support() const {
    return prm_.cluster_yield && prm_.cluster_yield_distance > kernel_.support();
  }
  void gather_obstacle(const Particles& p) {
    obstacle_lo_ = Vec3::Constant(std::numeric_limits<real>::infinity());
    obstacle_hi_ = -obstacle_lo_;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.kind[i] != Kind::Boundary || p.id[i] < prm_.obstacle_id_begin ||
          p.id[i] >= prm_.obstacle_id_end)
        continue;
      obstacle_points_.push_back(p.x[i]);
      obstacle_lo_ = obstacle_lo_.cwiseMin(p.x[i]);
      obstacle_hi_ = obstacle_hi_.cwiseMax(p.x[i]);
    }
  }
  bool near_obstacle(const Vec3& x) const {
    const real d = prm_.cluster_yield_distance;
    if (obstacle_points_.empty()) return false;
    // Outside the obstacle's box grown by d: not near (the box's centre's
    // nearest image stands in for the box's).
    const Vec3 mid = (obstacle_lo_ + obstacle_hi_) / 2, half = (obstacle_hi_ - obstacle_lo_) / 2;
    const Vec3 off = grid_.displacement(x, mid).cwiseAbs() - half;
    if ((off.array() > d).any()) return false;
    for (const Vec3& o : obstacle_points_)
      if (grid_.displacement(x, o).squaredNorm() < d * d) return true;
    return false;
  }

  // The provisional position, computed the same way wherever it is needed.
  static Vec3 provisional(const Vec3& x_old, const Vec3& v, real dt) { return x_old + dt * v; }

  static GridSpec grid_spec(const SolverParams& prm) {
    GridSpec g;
    g.radius = CubicSpline(prm.h).support() * (1 + prm.skin);
    g.periodic = prm.periodic;
    g.lo = prm.domain_lo;
    g.hi = prm.domain_hi;
    return g;
  }

  // Verlet-list reuse: the list holds every pair within support + skin when
  // built. A pair's distance has shrunk since by at most the sum of its two
  // particles' moves, which is at most the sum of the two largest moves of any
  // particles, so the list still holds every pair within the support while
  // that sum is at most the skin. (Twice the largest move, the usual test,
  // also bounds it, but a few fast particles then rebuild the list for all.)
  // Distances are minimum-image, so a wrap across a periodic seam is no move.
  void refresh_list(Particles& p) {
    const real skin = grid_.radius() - kernel_.support();
    // Boundary particles never move: only fluid is measured.
    const auto [first2, second2] = parallel_top2(prm_.exec, p.span(Kind::Fluid), 0, [&](Index i) {
      return p.kind[i] == Kind::Fluid ? grid_.displacement(p.x[i], x_list_[i]).squaredNorm()
                                      : real(0);
    });
    if (std::sqrt(first2) + std::sqrt(second2) <= skin) return;
    if (list_still_holds(p, skin)) return;
    bin(p.x, p);
    build_list(p);
  }

  // Where the moves fail that test, most often a few particles moved far
  // (the correction's largest moves): when few of them moved more than half
  // the skin (at most a sixteenth of the fluid, 8 at least and kMaxMoved at
  // most), the list still serves if it holds every pair within the support
  // that involves one of them (list_holds_pairs, an exact check), and the
  // build is saved. The pairs of two others were within support + skin at
  // the build, so they are listed. The check of moved particles against each
  // other grows with the square of their number, hence the cap.
  bool list_still_holds(const Particles& p, real skin) {
    const IndexRange fluid = p.span(Kind::Fluid);
    const Index cap = std::min<Index>(kMaxMoved, std::max<Index>(8, fluid.size() / 16));
    const real half2 = skin * skin / 4;
    moved_.clear();
    for (Index i = fluid.begin; i < fluid.end; ++i) {
      if (p.kind[i] != Kind::Fluid) continue;
      if (grid_.displacement(p.x[i], x_list_[i]).squaredNorm() <= half2) continue;
      if (static_cast<Index>(moved_.size()) >= cap) return false;
      moved_.push_back(i);
    }
    return list_holds_pairs(grid_, list_, p.x, boundary_pairs() ? nullptr : &p.kind, moved_,
                            kernel_.support(), prm_.exec);
  }
  static constexpr Index kMaxMoved = 1024;

  // Boundary particles list only fluid neighbours, except for the paper's
  // shift, which compares the densities of boundary particles too.
  bool boundary_pairs() const {
    const CorrectionParams& cp = prm_.correction_params;
    return prm_.correction && cp.method == CorrectionMethod::GradientShift &&
           cp.shift_weight == ShiftWeight::Paper;
  }
  // With the correction on (and not the paper's shift) the list is split, so
  // that its passes, the density pass and the explicit viscous step evaluate
  // each fluid pair once (ListSplit). It is a half list, which leaves out
  // the pairs a fluid particle is not forward of and does not search for
  // them, unless a stage reads whole fluid lists: the clusters and the
  // implicit viscosity do.
  bool split_list() const { return prm_.correction && !boundary_pairs(); }
  bool half_list() const {
    return split_list() && !prm_.clusters && prm_.viscosity != ViscosityMethod::Implicit &&
           prm_.regime == Regime::Inertial;
  }

  // Bins positions x of particles p; by kind where the list will be half.
  void bin(const std::vector<Vec3>& x, const Particles& p) {
    grid_.build(x, prm_.exec, half_list() ? &p.kind : nullptr);
  }

  void list_from_grid(const std::vector<Vec3>& x, const Particles& p) {
    grid_.build_list(x, list_, prm_.exec, boundary_pairs() ? nullptr : &p.kind, split_list(),
                     half_list());
    ++list_version_;
  }

  void build_list(Particles& p) {
    list_from_grid(p.x, p);
    x_list_.resize(p.x.size());
    parallel_for(prm_.exec, p.size(), [&](Index i) { x_list_[i] = p.x[i]; });
    ++builds_;
  }

  // The density error where the clusters' rigid moves left the particles
  // (the correction measured it before them). The density stays for the
  // next step's viscosity (reuses_density).
  void final_density_error(Particles& p, StepStats& st) {
    refresh_list(p);
    compute_fluid_density(p, list_, grid_, kernel_, prm_.exec);
    ++density_passes_;
    CorrectionStats cs;
    measure_density_error(p, prm_.rho0, prm_.correction_params, p.count(Kind::Fluid), prm_.exec,
                          cs);
    st.final_max_density_error = cs.max_error;
    st.final_mean_density_error = cs.mean_error;
  }

  // Group formation over a list that holds every pair within the support.
  void form_clusters(Particles& p, StepStats& st) {
    refresh_list(p);
    clusters_.form(p, list_, grid_, link_reach(), prm_.cluster_epsilon, prm_.fluidization,
                   x_old_, prm_.dt, st, prm_.exec);
  }

  void check_state(const Particles& p, WatchdogStage stage) const {
    watchdog_check(p, stage, prm_, steps_, time_);
  }

  SolverParams prm_;
  CubicSpline kernel_;
  NeighborGrid grid_;
  real bed_column_weight_;  ///< friction: bed_column_weight (0 without friction)
  NeighborList list_;
  DensityCorrector corrector_;
  ImplicitViscosity implicit_;
  StokesSolver stokes_;
  ClusterStage clusters_;
  std::vector<Vec3> obstacle_points_;  ///< clusters.yield_distance: the obstacle's particles
  Vec3 obstacle_lo_ = Vec3::Zero(), obstacle_hi_ = Vec3::Zero();  ///< and their box
  std::vector<Vec3> x_old_, x_list_, u_visc_;
  std::vector<Vec3> x_rigid_;  ///< clusters.member_shift: where the rigid iterations left p.x
  FrozenPairs frozen_;         ///< clusters.frozen_pairs: the correction's frozen pairs
  std::vector<std::int32_t> frozen_group_;  ///< and each particle's group
  std::vector<Index> zone_sources_, zone_next_;  ///< free_pressed_members' rings
  std::vector<Index> zone_freed_;                ///< and the members it freed
  std::vector<Vec3> visc_sums_;  ///< empty but during the viscous step (the corrector's sums)
  std::vector<Index> moved_;     ///< refresh_list: the fluid particles that moved far
  real time_ = 0;
  long steps_ = 0;
  int builds_ = 0;
  std::uint64_t list_version_ = 0;                 ///< list builds so far
  std::uint64_t density_fingerprint_ = 0;          ///< 0: the density is not known to be current
  std::uint64_t density_list_ = 0;                 ///< list_version_ the density was summed over
  long density_passes_ = 0;                        ///< step-start density passes taken
  std::uint64_t list_layout_ = ~std::uint64_t(0);  ///< p.layout the list was built for
  int since_sort_ = 0;                             ///< steps since the last reordering
};

}  // namespace glacier
