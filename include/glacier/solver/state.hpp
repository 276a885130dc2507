// The solver's evolving state beyond the particles: what a continuation
// needs to take exactly the steps the uninterrupted run would have taken
// (Solver::capture and Solver::restore). The app's restart point
// (app/restart.hpp) holds it beside the scene's own state.
#pragma once

#include <vector>

#include "glacier/core/types.hpp"

namespace glacier {

struct SolverState {
  long step = 0;    ///< steps taken
  double time = 0;  ///< simulated time reached
  double dt = 0;    ///< the last step's dt (the adaptive controller's growth bound starts from it)
  int since_sort = 0;  ///< steps since the particles were last reordered by cell
  /// Positions at which the current neighbour list was built (empty: none yet).
  /// The list is a function of them, so rebuilding it there reproduces it, pair
  /// order included.
  std::vector<Vec3> list_position;
  /// The implicit viscosity's warm start (empty: none).
  std::vector<Vec3> viscosity_increment;
  /// The Stokes solve's pressure, its first guess at the next step (empty: none).
  std::vector<real> stokes_pressure;
};

}  // namespace glacier
