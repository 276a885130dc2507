#include "glacier/app/run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ostream>

#include "glacier/core/kernel.hpp"
#include "glacier/solver/watchdog.hpp"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace glacier {

void apply_flow_boundaries(Scene& sc, long step, StepStats& st) {
  // With outflow.timing = inflow the inflow goes first, as the removal waits
  // for its insertions (it tracks its layer by id: the order is free).
  const bool wait = sc.outflow && sc.outflow->with_inflow;
  st.inserted = wait && sc.inflow ? sc.inflow->apply(sc.particles, sc.next_id) : 0;
  st.removed = sc.outflow && sc.outflow->due(step, st.inserted) ? sc.outflow->apply(sc.particles)
                                                                : 0;
  st.escaped = sc.escape ? sc.escape->apply(sc.particles) : 0;
  st.removed += st.escaped;
  if (!wait && sc.inflow) st.inserted = sc.inflow->apply(sc.particles, sc.next_id);
}

std::vector<DtLimit> exceeded_dt_limits(const Scene& sc) {
  std::vector<DtLimit> out;
  if (sc.time_stepping.policy != DtPolicy::Fixed) return out;
  const DtLimits lim = dt_limits(sc.solver, sc.velocity_scale, sc.time_stepping.cfl);
  for (const DtLimit& l : {lim.cfl, lim.body_force, lim.viscous})
    if (sc.solver.dt > l.dt) out.push_back(l);
  return out;
}

real listed_neighbours(const Scene& sc) {
  const SolverParams& sp = sc.solver;
  const real s = sc.spacing > 0 ? sc.spacing : sp.h;
  return real(4.0 / 3.0 * M_PI) * std::pow(CubicSpline(sp.h).support() * (1 + sp.skin) / s, 3);
}

void configure_allocator() {
#if defined(__GLIBC__)
  // glibc raises its mmap threshold to the size of each large block freed,
  // after which blocks of that size come from the heap and stay resident once
  // freed: the reordering's field copies and the regrown buffers then held
  // a third again as much memory as the live data (522 against 384 bytes per
  // particle on the coarse dam break, docs/performance.md). A fixed threshold
  // returns every large block to the system when it is freed.
  mallopt(M_MMAP_THRESHOLD, 128 * 1024);
#endif
}

double memory_estimate_bytes(const Scene& sc) {
  // Per particle: the fields (81 bytes, and the last step's velocity, 24, with
  // clusters), the grid's sorted copies (32), the solver's step buffers (48),
  // the correction's (32), a field's copy while reordering (24). Per fluid
  // particle, and as many boundary particles beside it: 4 bytes per listed
  // pair, and up to as much again spare in the list's blocks. Then 40 % for
  // the allocator and transients, which brings it above the peaks measured in
  // the dam break (docs/performance.md).
  // The implicit viscosity adds its seven vectors and one scalar (176).
  // The Stokes solve (stokes.hpp) holds per particle eleven reals, six vectors,
  // the renormalization matrix, the moments, its offsets and flags (561), the
  // conjugate gradient's four vectors (96), the outer loop's packed (u, p) and
  // weights (96) and Anderson's two histories of anderson_depth packed
  // states (64 each); the full stress its two matrices, a vector and a real
  // (176). Per fluid list entry: a coefficient (8), and with the full stress a
  // gradient weight (24).
  const double fluid = static_cast<double>(sc.particles.count(Kind::Fluid));
  const double listed = 1.5 * fluid;
  const double implicit = sc.solver.viscosity == ViscosityMethod::Implicit ? 176.0 : 0.0;
  const double v_prev = sc.solver.clusters ? 24.0 : 0.0;
  double stokes = 0, stokes_entries = 0;
  if (sc.solver.regime == Regime::Stokes) {
    const bool full = sc.solver.stokes.full_stress;
    stokes = 561.0 + 96.0 + 96.0 + 64.0 * sc.solver.stokes.anderson_depth + (full ? 176.0 : 0.0);
    stokes_entries = fluid * listed_neighbours(sc) * (full ? 32.0 : 8.0);
  }
  return 1.4 * (static_cast<double>(sc.particles.size()) *
                    (81.0 + v_prev + 32.0 + 48.0 + 32.0 + 24.0 + implicit + stokes) +
                listed * 8.0 * listed_neighbours(sc) + stokes_entries);
}

std::string explain_failure(const NumericalError& e) {
  if (dynamic_cast<const DtCollapseError*>(&e))
    return std::string(e.what()) +
           " = time.dt_floor x time.dt; the flow is blowing up: check the scene, or lower "
           "time.dt_floor to go on";
  const auto* w = dynamic_cast<const WatchdogError*>(&e);
  if (!w) return e.what();
  const char* const fixes[] = {
      w->viscosity() == ViscosityMethod::Explicit
          ? "lower time.dt, set time.dt_policy = adaptive, or set viscosity.method = implicit "
            "(no viscous limit)"
          : "lower time.dt or set time.dt_policy = adaptive",
      "the correction moved the particle too far in one step: lower time.dt or time.cfl, "
      "raise correction.max_iterations, or lower correction.omega or correction.chebyshev",
      "lower time.dt or set time.dt_policy = adaptive",
      "a cluster's mean velocity ran away: lower time.dt, or raise clusters.epsilon"};
  std::string m = "watchdog: " + w->subject();
  if (w->speeding()) m += " (watchdog.speed_factor x the scene's velocity scale)";
  m += ", " + w->where() + "; likely fix: " + fixes[static_cast<int>(w->stage())];
  if (w->speeding()) m += " (or raise watchdog.speed_factor if such speeds are real)";
  return m;
}

long fixed_step_count(const Scene& sc) {
  return static_cast<long>(std::ceil(sc.end_time / sc.solver.dt - 1e-9));
}

RestartState restart_state(const Scene& sc, const Solver& s) {
  RestartState r;
  s.capture(sc.particles, r);
  r.next_id = sc.next_id;
  if (sc.inflow) {
    r.inflow_tracking = sc.inflow->tracking();
    r.inflow_last_first = sc.inflow->last_first();
    r.inflow_inserted = sc.inflow->inserted();
    r.inflow_layers = sc.inflow->layers();
    r.inflow_skipped = sc.inflow->skipped();
  }
  if (sc.outflow) r.outflow_removed = sc.outflow->removed;
  if (sc.escape) r.escaped = sc.escape->removed;
  return r;
}

void restore_scene(Scene& sc, Particles particles, const RestartState& r) {
  sc.particles = std::move(particles);
  sc.next_id = r.next_id;
  if (sc.inflow)
    sc.inflow->restore(r.inflow_tracking, r.inflow_last_first, r.inflow_inserted, r.inflow_layers,
                       r.inflow_skipped);
  if (sc.outflow) sc.outflow->removed = r.outflow_removed;
  if (sc.escape) sc.escape->removed = r.escaped;
}

namespace {
// A step's statistics added to the run's.
void add_step(RunSummary& sum, const StepStats& st, const Particles& p) {
  sum.particle_steps += p.size();
  sum.fluid_particle_steps += p.count(Kind::Fluid);
  sum.inserted += st.inserted;
  sum.removed += st.removed;
  sum.escaped += st.escaped;
  sum.last = st;
  sum.worst_density_error = std::max(sum.worst_density_error, st.final_max_density_error);
  sum.mean_of_mean_density_error += st.final_mean_density_error;
  sum.most_iterations = std::max(sum.most_iterations, st.iterations);
  sum.peak_speed = std::max(sum.peak_speed, st.max_speed);
  sum.total_iterations += st.iterations;
  sum.unconverged_steps += st.converged ? 0 : 1;
  sum.shifted_steps += st.shift_iterations > 0 ? 1 : 0;
  sum.list_builds += st.list_builds;
  sum.viscosity_iterations += st.viscosity_iterations;
  sum.most_viscosity_iterations = std::max(sum.most_viscosity_iterations, st.viscosity_iterations);
  sum.worst_viscosity_residual = std::max(sum.worst_viscosity_residual, st.viscosity_residual);
  sum.viscosity_unconverged_steps += st.viscosity_converged ? 0 : 1;
  sum.times.grid += st.times.grid;
  sum.times.viscosity += st.times.viscosity;
  sum.times.correction += st.times.correction;
  sum.times.clusters += st.times.clusters;
  sum.times.other += st.times.other;
}
}  // namespace

RunSummary run_scene(Scene& sc, std::ostream* log, long report_every, const StepObserver& on_step,
                     long max_steps, const RestartState* resume) {
  RunSummary sum;
  const auto t0 = std::chrono::steady_clock::now();
  const TimeStepping& ts = sc.time_stepping;
  const bool adaptive = ts.policy == DtPolicy::Adaptive;
  const long nsteps = fixed_step_count(sc);
  const real tiny = 1e-9 * sc.solver.dt;
  DtController dt_control(ts);
  Solver solver(sc.solver);
  real max_speed = 0;
  long first = 0;
  if (resume) {
    solver.restore(sc.particles, *resume);
    dt_control.restore(resume->step, resume->dt);
    first = resume->step;
    // The last step's largest fluid speed, as that step computed it.
    const Particles& p = sc.particles;
    max_speed = parallel_max(sc.solver.exec, p.span(Kind::Fluid), 0, [&](Index i) {
      return p.kind[i] == Kind::Fluid ? p.v[i].norm() : real(0);
    });
  }
  for (long k = first;; ++k) {
    if (adaptive ? solver.time() >= sc.end_time - tiny : k >= nsteps) break;
    if (max_steps > 0 && k - first >= max_steps) break;
    StepStats flow;
    apply_flow_boundaries(sc, k, flow);
    const char* reason = "fixed";
    if (adaptive) {
      // The inflow's new particles move at their partners' speed, so the
      // last step's maximum still bounds the flow.
      solver.set_dt(dt_control.next(solver.params(), max_speed, solver.time(), sc.end_time));
      reason = dt_control.reason();
    }
    StepStats st = solver.step(sc.particles);
    max_speed = st.max_speed;
    st.inserted = flow.inserted;
    st.removed = flow.removed;
    st.escaped = flow.escaped;
    st.dt_limit = reason;
    st.last = (adaptive ? solver.time() >= sc.end_time - tiny : k + 1 == nsteps) ||
              (max_steps > 0 && k + 1 - first == max_steps);
    add_step(sum, st, sc.particles);
    if (on_step) on_step(solver, sc.particles, st);
    if (log && report_every > 0 && (k % report_every == 0 || st.last)) {
      *log << "step " << solver.step_count() << "  t " << solver.time() << "  dt " << st.dt
           << "  iter " << st.iterations << "  max_err " << st.max_density_error << "  mean_err "
           << st.mean_density_error << "  v_max " << st.max_speed << "  E_kin " << st.kinetic_energy
           << "\n";
    }
  }
  sum.steps = solver.step_count() - first;
  if (sum.steps > 0) sum.mean_of_mean_density_error /= sum.steps;
  sum.time = solver.time();
  sum.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace glacier
