// Built-in verification scenes (docs/model.md §2) and their analytic solutions.
#pragma once

#include <array>
#include <functional>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "glacier/core/particles.hpp"
#include "glacier/scene/flow_boundaries.hpp"
#include "glacier/solver/solver.hpp"
#include "glacier/solver/timestep.hpp"

namespace glacier {

class Config;

/// What a scene measures at the end of a run and adds to the run's summary
/// (the film's velocity profile, the dam break's surge front), from the
/// particles at the end. `profile_csv`, where not empty, is a file the scene
/// writes its profile to (--profile-csv; the film only).
using SceneEpilogue = std::function<void(const Particles& end, std::ostream& summary,
                                         const std::string& profile_csv)>;

struct Scene {
  std::string name;
  Particles particles;
  SolverParams solver;
  TimeStepping time_stepping;  ///< fixed dt (solver.dt) or adaptive, with dt_max = solver.dt
  real end_time = 0;
  real velocity_scale = 1;       ///< expected flow speed (film: analytic u_s; column: sqrt(g H))
  real length_scale = 1;         ///< length of the Reynolds number (film depth, column height, ...)
  real spacing = 0;              ///< particle spacing (set by make_scene; 0: take h)
  std::optional<Inflow> inflow;  ///< ice fed in between steps, when the scene has an inflow
  std::optional<Outflow> outflow;     ///< ice removed between steps, when it has an outflow
  std::optional<EscapeBound> escape;  ///< fluid that leaves it is removed (set by make_scene)
  std::uint64_t next_id = 0;          ///< the id the next inserted particle gets
  SceneEpilogue epilogue;             ///< the scene's own closing lines, where it has any
};

/// A Newtonian film on an incline, in the slope's frame: periodic in x and y,
/// a no-slip bed of boundary particles below z = 0, a free surface at
/// z = depth = layers x spacing; gravity's x component drives it down the slope.
struct FilmSetup {
  int layers = 10;     ///< fluid particles across the depth
  int width = 6;       ///< particles across the periodic x and y extent
  int bed_layers = 3;  ///< boundary layers of the bed (support 2h = 2 spacings)
  real spacing = 0.1;
  real h_factor = 1;                    ///< h / spacing
  real nu = 1;                          ///< kinematic viscosity
  Vec3 gravity = Vec3(2, 0, -11.3426);  ///< g sin(10 deg) = 2: u_s = 1 for depth 1, nu 1
  real dt = 1.125e-3;                   ///< 0.9 x the explicit viscous limit at spacing 0.1
  real end_time = 2.5;  ///< ~ 6 decay times 4 depth^2 / (pi^2 nu) of the slowest mode
  real depth() const { return layers * spacing; }
};

Scene make_film(const FilmSetup& f);

/// u(z) = (g_x / nu) (delta z - z^2 / 2) (docs/model.md §2.1, g_x = g sin alpha).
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
  real h_factor = 1;
  real g = 1;
  real nu = 1;
  real dt = 0.05;
  int steps = 200;
};

Scene make_column(const ColumnSetup& c);

/// A block of water released in a corner of an open tank (the dam break of
/// the benchmark). The tank's inside is [0, tank] on each axis; walls and the
/// floor lie outside it, wall_layers thick, up to the tank's height.
struct DamBreakSetup {
  Vec3 tank = Vec3(4, 3, 1.5);
  Vec3 dam = Vec3(1, 1, 1);
  int wall_layers = 2;
  real spacing = 0.025;
  real h_factor = 1;
  real nu = 0.01;
  Vec3 gravity = Vec3(0, 0, -9.81);
  real dt = 0.005;
  real end_time = 1;
};

Scene make_dam_break(const DamBreakSetup& d);

/// Fluid particles along each axis of the block: round(size / spacing) - 1.
std::array<int, 3> dam_break_counts(const DamBreakSetup& d);

/// The surge front: the largest x of a fluid particle whose height is below
/// `height` (the front along the floor).
real surge_front(const Particles& p, real height);

/// The viscosity and gravity a run uses: as given, or with [scales] set, made
/// dimensionless with the reference velocity U and length L.
struct RunUnits {
  real velocity = 0;            ///< U [m/s], 0 when the config's units are used as they are
  real length = 1;              ///< L [m]
  real nu = 0;                  ///< kinematic viscosity of the run (nu / (U L) when scaled)
  Vec3 gravity = Vec3::Zero();  ///< physics.gravity in the run's units
  bool scaled() const { return velocity > 0; }
  real reynolds() const { return nu > 0 ? 1 / nu : 0; }  ///< U L / nu, when scaled
};
RunUnits run_units(const Config& cfg);

/// The scene a config describes, with every solver switch set from it.
Scene make_scene(const Config& cfg);
FilmSetup film_setup(const Config& cfg);
DamBreakSetup dam_break_setup(const Config& cfg);

}  // namespace glacier
