// The run loop shared by the executable and the integration tests.
#pragma once

#include <functional>
#include <iosfwd>

#include "glacier/scenes.hpp"

namespace glacier {

struct RunSummary {
  long steps = 0;
  real time = 0;
  double particle_steps = 0;  ///< sum over steps of the particle count
  double wall_seconds = 0;
  StepStats last;
  real worst_density_error = 0;  ///< largest per-step max density error seen
  int most_iterations = 0;
  long unconverged_steps = 0;  ///< steps whose correction stopped at the cap
  long inserted = 0;           ///< particles the inflow added
  long removed = 0;            ///< particles the outflow removed
};

/// Applies the scene's outflow, then its inflow (between steps). Returns the
/// counts in st.inserted and st.removed.
void apply_flow_boundaries(Scene& sc, StepStats& st);

/// Runs ceil(end_time / dt) steps of the scene's fixed dt, applying the scene's inflow and
/// outflow before each step. Writes one line every `report_every`
/// steps to `log` when given; `on_step` (optional) sees the state after each step.
RunSummary run_scene(
    Scene& sc, std::ostream* log, long report_every = 0,
    const std::function<void(const Solver&, const Particles&, const StepStats&)>& on_step = {});

}  // namespace glacier
