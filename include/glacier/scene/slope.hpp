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

#include <string>

#include "glacier/scene/scenes.hpp"

namespace glacier {

enum class PillarShape { Cylinder, Square };
enum class SlopeGravity { Balance, Vector };

struct SlopeSetup {
  // Bed: a lattice of solid particles.
  int length = 100;  ///< particles along x
  int width = 26;    ///< particles across y
  int layers = 4;    ///< particles through the bed thickness
  real spacing = 1;
  real angle_deg = 10;
  bool periodic_y = true;
  // Walls above the bed.
  bool headwall = true;     ///< a wall across the upstream end
  bool side_walls = false;  ///< walls along both sides (for a slope not periodic in y)
  int wall_layers = 3;
  int wall_height = 10;  ///< in spacings above the bed surface
  // Pillar.
  bool pillar = true;
  PillarShape pillar_shape = PillarShape::Cylinder;
  real pillar_x = 50, pillar_y = 13;  ///< axis position on the bed
  real pillar_size = 4;               ///< diameter (cylinder) or side (square)
  real pillar_height = 20;            ///< above the bed surface
  // Ice.
  int ice_layers = 6;   ///< thickness in particles
  int ice_length = 10;  ///< initial block, in layers along x from the top
  bool inflow = true;
  bool outflow = true;
  real outflow_depth = 5;  ///< ice below z = -depth is removed too
  // Physics.
  real h_factor = 1;
  real rho0 = 1;
  real nu = 1.0 / 1585;  ///< dimensionless 1 / Re
  SlopeGravity gravity_mode = SlopeGravity::Balance;
  Vec3 gravity = Vec3(0, 0, -1);  ///< with SlopeGravity::Vector, in the slope frame
  real dt = 1;
  real end_time = 4000;

  real ice_thickness() const { return ice_layers * spacing; }
  real bed_length() const { return length * spacing; }
  real bed_width() const { return width * spacing; }
  /// Gravity in the slope frame. Balance: |g| such that a laminar film of the
  /// ice thickness H moves at mean speed 1 (the reference velocity),
  /// g sin a H^2 / (3 nu) = 1.
  Vec3 gravity_vector() const;
};

/// Which solid a boundary particle of the slope scene belongs to.
enum class SolidPart : std::uint8_t { Bed, Headwall, SideWall, Pillar };
const char* solid_part_name(SolidPart s);

/// Builds the scene. Throws ConfigError when an ice particle overlaps a solid
/// one at the start (naming the solid and the place), when the pillar is off
/// the bed, or when a wall is thinner than the kernel support.
Scene make_obstacle_slope(const SlopeSetup& s);

/// The slope scene a config describes (scene.type = obstacle_slope).
SlopeSetup slope_setup(const Config& cfg);

}  // namespace glacier
