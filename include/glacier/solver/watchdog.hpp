// The watchdog (docs/stability.md): after each stage of a step, every
// position and velocity finite and no fluid faster than the limit, or the run
// stops with the particle, the stage and the likely fix named.
#pragma once

#include <sstream>

#include "glacier/core/error.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/solver/params.hpp"

namespace glacier {

/// The stages after which the watchdog looks.
enum class WatchdogStage { Viscosity, Correction, Velocity, Clusters };

/// The watchdog: every position and velocity finite, and no fluid particle
/// faster than prm.max_speed, after `stage` of step steps + 1 (from time t).
/// Throws NumericalError naming the first offending particle (lowest index,
/// so the message is the same with any number of threads), the stage, step,
/// time and dt, and what to change.
inline void watchdog_check(const Particles& p, WatchdogStage stage, const SolverParams& prm,
                           long steps, real t) {
  const Index n = p.size();
  const real vmax = prm.max_speed;
  auto bad = [&](Index i) {
    if (!p.x[i].allFinite() || !p.v[i].allFinite()) return true;
    return vmax > 0 && p.kind[i] == Kind::Fluid && p.v[i].squaredNorm() > vmax * vmax;
  };
  // The lowest bad index i scores n - i; none scores 0. Only fluid moves
  // within a step: the boundary particles are checked once a step, with
  // the first stage.
  const IndexRange range =
      stage == WatchdogStage::Viscosity ? IndexRange{0, n} : p.span(Kind::Fluid);
  const real score = parallel_max(
      prm.exec, range, 0, [&](Index i) { return bad(i) ? static_cast<real>(n - i) : real(0); });
  if (score == 0) return;
  const Index i = n - static_cast<Index>(score);
  const bool finite = p.x[i].allFinite() && p.v[i].allFinite();
  static const char* const names[] = {"viscosity and gravity", "density correction",
                                      "velocity update", "clusters"};
  const char* const fixes[] = {
      prm.viscosity == ViscosityMethod::Explicit
          ? "lower time.dt, set time.dt_policy = adaptive, or set viscosity.method = implicit "
            "(no viscous limit)"
          : "lower time.dt or set time.dt_policy = adaptive",
      "the correction moved the particle too far in one step: lower time.dt or time.cfl, "
      "raise correction.max_iterations, or lower correction.omega or correction.chebyshev",
      "lower time.dt or set time.dt_policy = adaptive",
      "a cluster's mean velocity ran away: lower time.dt, or raise clusters.epsilon"};
  const int k = static_cast<int>(stage);
  std::ostringstream os;
  os << "watchdog: ";
  if (finite)
    os << "particle id " << p.id[i] << " moves at speed " << p.v[i].norm()
       << ", above the watchdog's limit " << vmax
       << " (watchdog.speed_factor x the scene's velocity scale),";
  else
    os << "non-finite state: particle id " << p.id[i] << ",";
  os << " after the " << names[k] << " stage of step " << steps + 1 << " (t = " << t << " to "
     << t + prm.dt << ", dt = " << prm.dt << "), at (" << p.x[i].x() << ", " << p.x[i].y() << ", "
     << p.x[i].z() << ") with velocity (" << p.v[i].x() << ", " << p.v[i].y() << ", " << p.v[i].z()
     << "); likely fix: " << fixes[k];
  if (finite) os << " (or raise watchdog.speed_factor if such speeds are real)";
  throw NumericalError(os.str(), steps + 1, t + prm.dt);
}

}  // namespace glacier
