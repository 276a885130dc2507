// Every switch and parameter of the solver (docs/model.md §1.1): what a
// scene's config maps onto (app/config.hpp, src/scenes.cpp). Each stage is
// off by default where it is optional, and costs nothing when off.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "glacier/core/parallel.hpp"
#include "glacier/core/types.hpp"
#include "glacier/correction/params.hpp"
#include "glacier/physics/clusters.hpp"
#include "glacier/physics/friction.hpp"
#include "glacier/physics/implicit_viscosity.hpp"
#include "glacier/physics/rheology.hpp"
#include "glacier/physics/stokes.hpp"
#include "glacier/physics/wall_velocity.hpp"

namespace glacier {

enum class ViscosityMethod { Off, Explicit, Implicit };

/// Inertial: the paper's step (viscosity and gravity, then the density
/// correction, the velocity from the displacement). Stokes: no inertia; the
/// velocity and pressure solve the Stokes problem at each step (stokes.hpp),
/// in metres, years and pascals (docs/model.md §1.16).
enum class Regime { Inertial, Stokes };

struct SolverParams {
  real h = 1;     ///< smoothing length [length]; kernel support 2h
  real rho0 = 1;  ///< rest density [mass/length^3]
  Regime regime = Regime::Inertial;
  RheologyParams rheology;  ///< Stokes: the ice's viscosity law
  StokesParams stokes;      ///< Stokes: the solve's settings
  real dt = 0.01;           ///< time step [time]
  Vec3 gravity = Vec3(0, 0, -1);
  /// Inertial regime: gravity rises from 0 to `gravity` over this time as
  /// (1 - cos(pi t / T)) / 2, taken at each step's end (0: full from the
  /// first step). A scene started from a lattice that is not yet the
  /// correction's equilibrium then settles without a start-up jolt
  /// (docs/model.md §1.1).
  real gravity_ramp = 0;
  ViscosityMethod viscosity = ViscosityMethod::Explicit;
  real nu = 0;                       ///< kinematic viscosity [length^2/time]
  ImplicitViscosityParams implicit;  ///< conjugate-gradient settings of ViscosityMethod::Implicit
  /// eta^2 / h^2 of the Morris weight, in the explicit and the implicit step
  /// (morris.hpp; docs/model.md §1.5).
  real morris_regularization = kMorrisRegularization;
  WallVelocity wall_velocity = WallVelocity::Mirrored;
  /// The scene's plane walls, for WallVelocity::Extrapolated (the scene's
  /// builder lists them; none elsewhere).
  std::vector<WallPlane> wall_planes;
  FrictionParams friction;  ///< basal sliding law (off by default)
  bool correction = true;   ///< density uniformization on/off
  CorrectionParams correction_params;
  bool clusters = false;     ///< group formation and fluidization on/off
  real cluster_epsilon = 0;  ///< velocity tolerance of group formation [length/time]
  /// Group formation links pairs closer than this (0: the kernel support, 2h).
  real cluster_link_distance = 0;
  FluidizationRule fluidization = FluidizationRule::Any;
  /// Fluidization tests a member's own provisional velocity (after the
  /// forces, before its cluster's mean replaces it) instead of its velocity
  /// after the step (clusters.fluidize_on = provisional).
  bool fluidize_on_provisional = false;
  bool rigid_correction = false;  ///< the correction moves clusters as bodies (§1.15)
  /// With the rigid correction: a member in the obstacle's yield zone that the
  /// correction pushes by epsilon dt or more across its bed normal leaves its
  /// body at once (§1.15). The obstacle's particles have ids in
  /// [obstacle_id_begin, obstacle_id_end) (the scene's builder sets them).
  bool cluster_yield = false;
  /// The yield zone: members whose centre lies within this distance of an
  /// obstacle particle's (0: the kernel support, 2h).
  real cluster_yield_distance = 0;
  /// ... and members touching another cluster (where bodies slide past each
  /// other) yield by the same test.
  bool cluster_yield_bodies = false;
  /// ... and with it, a member compressed at the step's start leaves its body
  /// at once (clusters.yield_compressed).
  bool cluster_yield_compressed = true;
  /// ... and a contact counts only with a cluster of at least this many
  /// particles (clusters.yield_body_size; 1: any).
  std::int32_t cluster_yield_body_size = 1;
  /// With the rigid correction: after this many iterations short of the
  /// tolerance, members move alone for the rest of the correction, and their
  /// moves shift their positions without entering their velocity (§1.15;
  /// 0: never).
  int cluster_member_shift = 0;
  /// With the rigid correction: the pairs inside a body are summed once a
  /// correction (correction/frozen_pairs.hpp; clusters.frozen_pairs).
  bool cluster_frozen_pairs = true;
  /// With the member shift: only members within the support of a particle
  /// above the tolerance move alone, the rest hold still
  /// (clusters.member_shift_zone = pressed).
  bool cluster_shift_pressed_only = false;
  /// With the member shift: where positive, the Chebyshev acceleration (the
  /// estimated spectral radius) of the iterations in which members move
  /// alone (clusters.member_shift_chebyshev; 0: those iterations take
  /// correction.chebyshev).
  real cluster_shift_chebyshev = 0;
  std::uint64_t obstacle_id_begin = 0, obstacle_id_end = 0;
  std::array<bool, 3> periodic{false, false, false};
  Vec3 domain_lo = Vec3::Zero();  ///< periodic box (periodic axes only)
  Vec3 domain_hi = Vec3::Zero();
  real skin = 0.1;         ///< neighbour-list skin as a fraction of the support
  int sort_interval = 10;  ///< steps between reorderings of the particles by cell
  /// Watchdog: a fluid speed above this after any stage stops the run (0: no
  /// speed check; non-finite values are always checked).
  real max_speed = 0;
  Exec exec = Exec::Parallel;
};

}  // namespace glacier
