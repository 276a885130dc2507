// The paper's test scene (docs/model.md §4.2): ice fed at the top of a
// tilted slope of solid particles flows past a pillar at mid-slope.
//
// Frame: the scene is built in the slope's frame, x down the slope, y across
// it (periodic), z normal to the bed; the tilt enters through gravity,
// g = |g| (sin a, 0, -cos a). That is the paper's geometry rotated rigidly by
// the slope angle, so the flow is the same; the pillar stands normal to the
// bed. The bed's top surface (half a spacing above its top particle layer) is
// z = 0 and its upstream end x = 0.
#pragma once

#include <cstdint>
#include <string>

#include "glacier/scene/scenes.hpp"

namespace glacier {

enum class PillarShape { Cylinder, Square };
/// Where the slope's gravity comes from (slope.gravity): the balance speed
/// (slope_balance_gravity), a Froude number (slope_froude_gravity), or
/// physics.gravity as given.
enum class SlopeGravity { Balance, Froude, Vector };

/// The slope's geometry (the members start at zero; see scenes.hpp).
struct SlopeSetup {
  // Bed: a lattice of solid particles.
  int length = 0;  ///< particles along x
  int width = 0;   ///< particles across y
  int layers = 0;  ///< particles through the bed thickness
  real spacing = 0;
  real angle_deg = 0;
  bool periodic_y = false;
  // Walls above the bed.
  bool headwall = false;    ///< a wall across the upstream end
  bool side_walls = false;  ///< walls along both sides (for a slope not periodic in y)
  int wall_layers = 0;
  int wall_height = 0;  ///< in spacings above the bed surface
  // Pillar.
  bool pillar = false;
  PillarShape pillar_shape = PillarShape::Cylinder;
  real pillar_x = 0, pillar_y = 0;  ///< axis position on the bed
  real pillar_size = 0;             ///< diameter (cylinder) or side (square)
  real pillar_height = 0;           ///< above the bed surface
  // Ice.
  int ice_layers = 0;  ///< thickness in particles
  int ice_length = 0;  ///< initial block, in layers along x from the top
  real ice_jitter = 0;         ///< the block's random offsets, at most this (in spacings) per axis
  std::uint64_t jitter_seed = 1;
  real inflow_phase = 0;  ///< the block starts this far (in spacings) down from the inlet
  bool inflow = false;
  bool outflow = false;
  real outflow_depth = 0;  ///< ice below z = -depth is removed too
  bool outflow_with_inflow = false;  ///< outflow.timing = inflow (Outflow::with_inflow)

  real ice_thickness() const { return ice_layers * spacing; }
  real bed_length() const { return length * spacing; }
  real bed_width() const { return width * spacing; }
};

/// Gravity in the slope frame such that a laminar film of the ice thickness H
/// moves at mean speed 1 (the reference velocity) at viscosity nu,
/// g sin a H^2 / (3 nu) = 1; zero on a flat bed, which has no balance speed.
Vec3 slope_balance_gravity(const SlopeSetup& s, real nu);

/// Gravity in the slope frame such that the Froude number of ice of the
/// thickness H at the reference speed 1 is `froude`: 1 / sqrt(g cos a H) =
/// froude, g = 1 / (froude^2 cos a H) (docs/model.md §4.7).
Vec3 slope_froude_gravity(const SlopeSetup& s, real froude);

/// The Froude number U / sqrt(g_n H) of ice of thickness H moving at speed U
/// under the gravity's component g_n normal to the bed.
real froude_number(real speed, const Vec3& gravity, real H);

/// Which solid a boundary particle of the slope scene belongs to.
enum class SolidPart : std::uint8_t { Bed, Headwall, SideWall, Pillar };
const char* solid_part_name(SolidPart s);

/// Builds the scene (scenes.hpp says what `sp` brings). Throws ConfigError
/// when an ice particle overlaps a solid one at the start (naming the solid
/// and the place), when the pillar is off the bed, or when a wall is thinner
/// than the kernel support.
Scene make_obstacle_slope(const SlopeSetup& s, const SolverParams& sp, real end_time);

}  // namespace glacier
