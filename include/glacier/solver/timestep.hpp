// Time-step limits (docs/model.md §3) and the adaptive step controller.
//   CFL          C h / v_max          (C the CFL number, 0.25 by default)
//   body force   0.25 sqrt(h / |g|)
//   viscosity    0.125 h^2 / nu       (explicit viscosity only)
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "glacier/core/error.hpp"
#include "glacier/physics/explicit_viscosity.hpp"
#include "glacier/solver/solver.hpp"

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

/// The limits for the solver's settings at flow speed `speed`.
inline DtLimits dt_limits(const SolverParams& sp, real speed, real cfl = real(0.25)) {
  DtLimits l;
  if (speed > 0) l.cfl.dt = cfl * sp.h / speed;
  // Without inertia the body force accelerates nothing: only the CFL limit.
  if (sp.regime == Regime::Stokes) return l;
  const real g = sp.gravity.norm();
  if (g > 0) l.body_force.dt = real(0.25) * std::sqrt(sp.h / g);
  if (sp.viscosity == ViscosityMethod::Explicit)
    l.viscous.dt = explicit_viscous_dt_limit(sp.h, sp.nu);
  return l;
}

enum class DtPolicy { Fixed, Adaptive };

/// The adaptive step fell below its floor. what() gives the step, the limit
/// that set it and the floor; the app adds which settings these are
/// (explain_failure, app/run.hpp).
class DtCollapseError : public NumericalError {
 public:
  using NumericalError::NumericalError;
};

struct TimeStepping {
  DtPolicy policy = DtPolicy::Fixed;
  real cfl = 0.25;    ///< C of the CFL limit C h / v_max
  real safety = 1;    ///< adaptive: dt = safety x the smallest limit
  real growth = 1.2;  ///< adaptive: dt may grow by at most this factor per step
  real dt_max = 0;    ///< adaptive: largest dt; also the first step's bound
  real floor = 1e-4;  ///< adaptive: a dt below floor x dt_max stops the run
};

/// Chooses each step's dt under DtPolicy::Adaptive: the smallest of the limits
/// at the last step's maximum speed times the safety factor, no more than
/// `growth` times the last dt, no more than dt_max, and clipped so the run ends
/// at `end` exactly. `reason` names what set it.
class DtController {
 public:
  explicit DtController(const TimeStepping& ts) : ts_(ts), last_(ts.dt_max) {}

  real next(const SolverParams& sp, real max_speed, real time, real end) {
    const DtLimits lim = dt_limits(sp, max_speed, ts_.cfl);
    const DtLimit& a = lim.active();
    real dt = ts_.safety * a.dt;
    reason_ = a.name;
    if (steps_ > 0 && dt > ts_.growth * last_) {
      dt = ts_.growth * last_;
      reason_ = "growth";
    }
    if (!(dt <= ts_.dt_max)) {
      dt = ts_.dt_max;
      reason_ = "dt_max";
    }
    if (!(dt >= ts_.floor * ts_.dt_max)) {
      std::ostringstream os;
      os << "the adaptive time step collapsed to " << dt << " at t = " << time << " (the " << a.name
         << " limit at maximum speed " << max_speed << "), below the floor "
         << ts_.floor * ts_.dt_max;
      throw DtCollapseError(os.str(), steps_ + 1, time);
    }
    const real left = end - time;
    if (left < dt * (1 + 1e-9)) {
      dt = left;
      reason_ = "end";
    } else if (left < 2 * dt) {
      dt = real(0.5) * left;  // two equal last steps rather than one sliver
    }
    last_ = dt;
    ++steps_;
    return dt;
  }

  const char* reason() const { return reason_; }

  /// Continues after `steps` steps, the last of them `last_dt` long.
  void restore(long steps, real last_dt) {
    steps_ = steps;
    if (last_dt > 0) last_ = last_dt;
  }

 private:
  TimeStepping ts_;
  real last_;
  long steps_ = 0;
  const char* reason_ = "dt_max";
};

}  // namespace glacier
