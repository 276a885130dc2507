// The run loop shared by the executable and the integration tests.
#pragma once

#include <functional>
#include <iosfwd>

#include "glacier/scenes.hpp"

namespace glacier {

struct RunSummary {
  long steps = 0;
  real time = 0;
  double wall_seconds = 0;
  StepStats last;
  real worst_density_error = 0;  ///< largest per-step max density error seen
  int most_iterations = 0;
  long unconverged_steps = 0;  ///< steps whose correction stopped at the cap
};

/// Runs ceil(end_time / dt) steps of the scene's fixed dt. Writes one line every `report_every`
/// steps to `log` when given; `on_step` (optional) sees the state after each step.
RunSummary run_scene(
    Scene& sc, std::ostream* log, long report_every = 0,
    const std::function<void(const Solver&, const Particles&, const StepStats&)>& on_step = {});

}  // namespace glacier
