// The run loop shared by the executable, the benchmark and the integration tests.
#pragma once

#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "glacier/app/restart.hpp"
#include "glacier/core/error.hpp"
#include "glacier/scene/scenes.hpp"

namespace glacier {

struct RunSummary {
  long steps = 0;
  real time = 0;
  double particle_steps = 0;        ///< sum over steps of the particle count
  double fluid_particle_steps = 0;  ///< the same, fluid particles only
  double wall_seconds = 0;
  StageTimes times;  ///< summed over the steps
  StepStats last;
  real worst_density_error = 0;         ///< largest per-step max density error seen
  real mean_of_mean_density_error = 0;  ///< per-step mean density error, averaged over the steps
  real peak_speed = 0;                  ///< largest fluid speed at the end of any step
  int most_iterations = 0;
  long total_iterations = 0;             ///< correction iterations summed over the steps
  long unconverged_steps = 0;            ///< steps whose correction stopped at the cap
  long shifted_steps = 0;                ///< clusters.member_shift: steps with member shifts
  long list_builds = 0;                  ///< neighbour lists built from scratch (not refreshed)
  long viscosity_iterations = 0;         ///< implicit viscosity: CG iterations summed
  int most_viscosity_iterations = 0;     ///< implicit viscosity: most CG iterations in a step
  real worst_viscosity_residual = 0;     ///< implicit viscosity: largest final residual
  long viscosity_unconverged_steps = 0;  ///< implicit viscosity: steps that hit the CG cap
  long inserted = 0;                     ///< particles the inflow added
  long removed = 0;                      ///< particles the outflow removed, escaped ones included
  long escaped = 0;  ///< fluid particles removed for leaving the scene's EscapeBound
};

/// Sees the state after each step; st.last marks the run's last step.
using StepObserver = std::function<void(const Solver&, const Particles&, const StepStats&)>;

/// Applies the scene's outflow, then its inflow, before step `step` (with
/// outflow.timing = inflow: the inflow, then the outflow where it is due,
/// Outflow::due). Returns the counts in st.inserted and st.removed.
void apply_flow_boundaries(Scene& sc, long step, StepStats& st);

/// The limits (at the scene's velocity scale) that a fixed time step exceeds;
/// none under the adaptive policy, whose time.dt is only the largest step.
std::vector<DtLimit> exceeded_dt_limits(const Scene& sc);

/// Neighbours per particle within the support plus the list's skin, on the
/// scene's lattice.
real listed_neighbours(const Scene& sc);

/// Heap bytes the run needs at the start (an upper bound of the peaks measured
/// in the dam break; docs/performance.md): what --dry-run prints.
double memory_estimate_bytes(const Scene& sc);

/// Sets the C library's allocator up for large, regrown arrays: blocks of
/// 128 KiB and more are mapped and unmapped on their own, so memory freed is
/// returned to the system (glibc only; elsewhere a no-op). Process-wide: the
/// executables call it first thing in main.
void configure_allocator();

/// A numerical failure as the user reads it: a watchdog stop (WatchdogError)
/// with the settings that would likely fix it (time.dt, viscosity.method,
/// watchdog.speed_factor, ...) added to the core's description; any other
/// failure's message as it is.
std::string explain_failure(const NumericalError& e);

/// Steps of a fixed-dt run: ceil(end_time / dt).
long fixed_step_count(const Scene& sc);

/// The restart point after a step: the solver's state, the scene's inflow,
/// outflow and escape counters and its next particle id.
RestartState restart_state(const Scene& sc, const Solver& s);

/// Puts a restart point's particles and flow-boundary state into a scene built
/// from the same config.
void restore_scene(Scene& sc, Particles particles, const RestartState& r);

/// Runs the scene to its end time: ceil(end_time / dt) steps of the fixed dt,
/// or adaptive steps (DtController) that end exactly at end_time. Applies the
/// scene's inflow and outflow before each step. Writes one line every
/// `report_every` steps to `log` when given. `max_steps` > 0 stops the run
/// after that many steps (the last of them is then marked last).
/// With `resume`, the run continues from that restart point (restore_scene
/// done): the solver and the time-step controller take up its state, and the
/// steps it takes are those the uninterrupted run would have taken.
RunSummary run_scene(Scene& sc, std::ostream* log, long report_every = 0,
                     const StepObserver& on_step = {}, long max_steps = 0,
                     const RestartState* resume = nullptr);

}  // namespace glacier
