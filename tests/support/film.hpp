// The film the solver's and the friction's tests run (docs/model.md §2.1):
// 10 layers of spacing 0.1 across the depth 1, 6 x 6 across, a bed 3 layers
// thick; nu = 1, g = (2, 0, -11.3426) (g sin alpha = 2 at alpha = 10 deg),
// dt = 1.125e-3 (0.9 x the explicit limit).
#pragma once

#include "glacier/scene/scenes.hpp"
#include "glacier/solver/params.hpp"

namespace glacier::test {

inline FilmSetup film_setup() {
  FilmSetup f;
  f.layers = 10;
  f.width = 6;
  f.bed_layers = 3;
  f.spacing = 0.1;
  return f;
}

inline SolverParams film_solver(const FilmSetup& f) {
  SolverParams sp;
  sp.h = f.spacing;
  sp.nu = 1;
  sp.gravity = Vec3(2, 0, -11.3426);
  sp.dt = 1.125e-3;
  return sp;
}

}  // namespace glacier::test
