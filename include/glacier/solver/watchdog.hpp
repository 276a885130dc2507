// The watchdog (docs/stability.md): after each stage of a step, every
// position and velocity finite and no fluid faster than the limit, or the run
// stops with the particle and the stage named (the application adds the
// likely fix, in terms of its own settings).
#pragma once

#include <sstream>
#include <string>

#include "glacier/core/error.hpp"
#include "glacier/core/parallel.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/solver/params.hpp"

namespace glacier {

/// The stages after which the watchdog looks.
enum class WatchdogStage { Viscosity, Correction, Velocity, Clusters };

/// A watchdog stop. what() describes the state: the particle, the stage, the
/// step, time and dt, the position and velocity. The members say what an
/// application needs to add which of its settings would help (the app's
/// explain_failure, app/run.hpp).
class WatchdogError : public NumericalError {
 public:
  /// `subject`: the particle and, when `speeding`, its speed and the limit;
  /// `where`: the stage, step and time, position and velocity.
  WatchdogError(WatchdogStage stage, bool speeding, ViscosityMethod viscosity,
                const std::string& subject, const std::string& where, long step, double time)
      : NumericalError("watchdog: " + subject + ", " + where, step, time),
        stage_(stage),
        speeding_(speeding),
        viscosity_(viscosity),
        subject_(subject),
        where_(where) {}
  WatchdogStage stage() const noexcept { return stage_; }
  /// Finite but faster than the limit (otherwise: a non-finite value).
  bool speeding() const noexcept { return speeding_; }
  ViscosityMethod viscosity() const noexcept { return viscosity_; }
  const std::string& subject() const noexcept { return subject_; }
  const std::string& where() const noexcept { return where_; }

 private:
  WatchdogStage stage_;
  bool speeding_;
  ViscosityMethod viscosity_;
  std::string subject_, where_;
};

/// The watchdog: every position and velocity finite, and no fluid particle
/// faster than prm.max_speed, after `stage` of step steps + 1 (from time t).
/// Throws WatchdogError naming the first offending particle (lowest index,
/// so the message is the same with any number of threads), the stage, step,
/// time and dt.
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
  std::ostringstream subject, where;
  if (finite)
    subject << "particle id " << p.id[i] << " moves at speed " << p.v[i].norm()
            << ", above the watchdog's limit " << vmax;
  else
    subject << "non-finite state: particle id " << p.id[i];
  where << "after the " << names[static_cast<int>(stage)] << " stage of step " << steps + 1
        << " (t = " << t << " to " << t + prm.dt << ", dt = " << prm.dt << "), at (" << p.x[i].x()
        << ", " << p.x[i].y() << ", " << p.x[i].z() << ") with velocity (" << p.v[i].x() << ", "
        << p.v[i].y() << ", " << p.v[i].z() << ")";
  throw WatchdogError(stage, finite, prm.viscosity, subject.str(), where.str(), steps + 1,
                      t + prm.dt);
}

}  // namespace glacier
