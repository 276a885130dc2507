// Built-in verification scenes (REFERENCE §2) and their analytic solutions.
#pragma once

#include <string>
#include <vector>

#include "glacier/particles.hpp"
#include "glacier/solver.hpp"

namespace glacier {

struct Scene {
  std::string name;
  Particles particles;
  SolverParams solver;
  real end_time = 0;
};

/// A Newtonian film on an incline: periodic in x and y, a no-slip bed of
/// boundary particles below z = 0, a free surface at z = depth.
struct FilmSetup {
  int layers = 10;          ///< fluid particles across the depth
  int width = 6;            ///< particles across the periodic x and y extent
  int bed_layers = 3;       ///< boundary layers of the bed (support 2h = 2 spacings)
  real depth = 1;           ///< film depth delta [length]
  real slope_deg = 10;      ///< incline angle alpha
  real nu = 1;              ///< kinematic viscosity [length^2/time]
  real surface_speed = 1;   ///< analytic u_s; sets |g| = 2 nu u_s / (depth^2 sin alpha)
  real dt_fraction = 0.9;   ///< dt as a fraction of the explicit viscous limit
  real end_time = 2.5;      ///< ~ 6 decay times of the slowest mode, 4 delta^2/(pi^2 nu)
};

Scene make_film(const FilmSetup& f);

/// u(z) = (g sin alpha / nu) (delta z - z^2 / 2) (REFERENCE §2).
real film_velocity(const FilmSetup& f, real z);

struct FilmProfile {
  std::vector<real> z;        ///< layer mean height
  std::vector<real> u;        ///< layer mean x velocity, simulated
  std::vector<real> u_exact;  ///< analytic velocity at z
  real rel_l2 = 0;            ///< sqrt(sum (u - u_exact)^2 / sum u_exact^2)
};

/// Bins fluid particles into `layers` slabs of the film and compares the mean x
/// velocity of each slab with the analytic profile at its mean height.
FilmProfile measure_film(const Particles& p, const FilmSetup& f);

/// A column of fluid at rest in an open box of boundary particles.
struct ColumnSetup {
  int nx = 8, ny = 8, nz = 20;  ///< fluid particles
  int wall_layers = 3;
  real spacing = 1;
  real g = 1;
  real nu = 1;
  real dt = 0.05;
  int steps = 200;
};

Scene make_column(const ColumnSetup& c);

}  // namespace glacier
