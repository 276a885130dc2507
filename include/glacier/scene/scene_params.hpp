// A config mapped onto what a run is built from: the one place the scene's
// and the solver's keys are read (docs/config.md lists them). The spacing is
// worked out once (scene.spacing / scene.resolution) and the smoothing length
// once from it, h = kernel.h_factor x spacing; every default comes from the
// declaration table (src/config.cpp).
#pragma once

#include <variant>

#include "glacier/scene/scenes.hpp"
#include "glacier/scene/slope.hpp"
#include "glacier/solver/params.hpp"
#include "glacier/solver/timestep.hpp"

namespace glacier {

/// The built-in scene (scene.type) and its geometry, the spacing among it.
using SceneGeometry = std::variant<FilmSetup, ColumnSetup, DamBreakSetup, SlopeSetup>;

struct SceneParams {
  SceneGeometry geometry;
  SolverParams solver;         ///< every switch; h = kernel.h_factor x the geometry's spacing
  TimeStepping time_stepping;  ///< with dt_max = solver.dt
  real end_time = 0;           ///< time.end
  real speed_factor = 0;       ///< watchdog.speed_factor: the watchdog's limit over the
                               ///< scene's velocity scale (0: no speed limit)
};

/// Maps a validated config (load_config) onto the scene's and the solver's
/// parameters. Throws ConfigError, naming the key and where it was set, for
/// what the keys' own checks cannot see: a key the scene does not use, a wall
/// thinner than the kernel support, a dam that does not fit in its tank, a
/// balance gravity on a flat bed, or a choice value the mapping does not know
/// (Config::choice).
SceneParams scene_params(const Config& cfg);

/// Builds the scene the parameters describe (make_film, make_column,
/// make_dam_break or make_obstacle_slope), then what depends on its particles:
/// the watchdog's speed limit, the region fluid may not leave, the fields kept.
Scene build_scene(const SceneParams& p);

}  // namespace glacier
