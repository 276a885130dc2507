// Typed errors. Each family maps to one documented process exit code.
#pragma once

#include <stdexcept>
#include <string>

namespace glacier {

/// Process exit codes of glacier_sph (documented in README.md).
enum ExitCode : int {
  kExitOk = 0,
  kExitUsage = 1,        ///< bad command line
  kExitConfig = 2,       ///< bad scene or parameter
  kExitIo = 3,           ///< a file could not be read or written
  kExitNumerical = 4,    ///< a non-finite value, blow-up or collapsed time step
  kExitInterrupted = 5,  ///< stopped by a signal after writing its state
  kExitInternal = 70,    ///< a bug: an invariant of the code itself failed
};

class Error : public std::runtime_error {
 public:
  Error(const std::string& what, int exit_code) : std::runtime_error(what), code_(exit_code) {}
  int exit_code() const noexcept { return code_; }

 private:
  int code_;
};

/// A parameter or scene that cannot be run as given.
class ConfigError : public Error {
 public:
  explicit ConfigError(const std::string& what) : Error(what, kExitConfig) {}
};

/// A file that cannot be read or written.
class IoError : public Error {
 public:
  explicit IoError(const std::string& what) : Error(what, kExitIo) {}
};

/// The state of the simulation stopped being meaningful (NaN, blow-up, ...).
/// `step` and `time` say where the run was: the step that failed, and the
/// time it was advancing to (-1 and 0 when not known).
class NumericalError : public Error {
 public:
  explicit NumericalError(const std::string& what, long step = -1, double time = 0)
      : Error(what, kExitNumerical), step_(step), time_(time) {}
  long step() const noexcept { return step_; }
  double time() const noexcept { return time_; }

 private:
  long step_;
  double time_;
};

/// A stop asked for (SIGINT, SIGTERM) inside a step that takes long (the
/// Stokes solve): the step is abandoned, its particles are not those of a
/// finished step, and the run keeps what it wrote before it.
class InterruptedError : public Error {
 public:
  explicit InterruptedError(const std::string& what) : Error(what, kExitInterrupted) {}
};

}  // namespace glacier
