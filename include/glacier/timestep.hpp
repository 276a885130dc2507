// Time-step limits (REFERENCE §3): CFL, body force and explicit viscosity.
#pragma once

#include <cmath>
#include <limits>

#include "glacier/solver.hpp"
#include "glacier/viscosity.hpp"

namespace glacier {

struct DtLimit {
  const char* name;
  real dt;  ///< infinity when the limit does not apply
};

struct DtLimits {
  DtLimit cfl{"cfl", std::numeric_limits<real>::infinity()};
  DtLimit body_force{"body_force", std::numeric_limits<real>::infinity()};
  DtLimit viscous{"viscous", std::numeric_limits<real>::infinity()};

  /// The smallest limit (the first of them when none applies).
  const DtLimit& active() const {
    const DtLimit* a = &cfl;
    if (body_force.dt < a->dt) a = &body_force;
    if (viscous.dt < a->dt) a = &viscous;
    return *a;
  }
};

/// The limits for the solver's settings at flow speed `speed`:
/// CFL 0.25 h / v, body force 0.25 sqrt(h / |g|), explicit viscosity 0.125 h^2 / nu.
inline DtLimits dt_limits(const SolverParams& sp, real speed) {
  DtLimits l;
  if (speed > 0) l.cfl.dt = real(0.25) * sp.h / speed;
  const real g = sp.gravity.norm();
  if (g > 0) l.body_force.dt = real(0.25) * std::sqrt(sp.h / g);
  if (sp.viscosity == ViscosityMethod::Explicit)
    l.viscous.dt = explicit_viscous_dt_limit(sp.h, sp.nu);
  return l;
}

}  // namespace glacier
