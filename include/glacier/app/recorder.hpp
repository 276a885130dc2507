// What a run writes: HDF5 snapshots on a schedule of simulated time, their XDMF
// series, and one diagnostics row per step, in one output folder.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "glacier/app/output.hpp"
#include "glacier/solver/solver.hpp"

namespace glacier {

struct RecorderOptions {
  std::string dir = "out";
  std::string prefix = "snapshot";
  real interval = 0;  ///< simulated time between snapshots; 0: first and last only
  bool snapshots = true;
  bool diagnostics = true;
  bool overwrite = false;  ///< allow a folder that already holds this prefix's snapshots
  SnapshotMeta meta;       ///< config text, version, revision and layout of every snapshot
  /// Every this many snapshots (by index: 0, n, 2n, ...) is a restart point,
  /// and always the last one (the end, or a SIGINT/SIGTERM stop).
  int restart_every = 1;
  /// The Stokes fields snapshots carry (output.fields), of solver_fields' names.
  std::vector<std::string> extra_fields{"pressure_kpa", "viscosity", "strain_rate"};
  /// Continue the output of a run restarted from this restart point: the
  /// snapshots up to its index are kept (later ones, an abandoned future,
  /// removed), the series rebuilt from them, the diagnostics cut after its
  /// step and appended to.
  std::optional<RestartState> resume;
  /// The Stokes regime: snapshots carry the solve's pressure (kPa), viscosity
  /// (Pa a) and strain rate (a^-1), and stokes_convergence.csv its residuals.
  bool stokes = false;
};

/// output.fields read: the particle datasets a snapshot holds at its root
/// (SnapshotLayout::fields) and the Stokes fields it carries.
struct OutputFields {
  std::vector<std::string> particle;
  std::vector<std::string> extra;
};

/// Parses output.fields: `all`, or a list (commas or spaces) of position (always
/// written), velocity, density, mass, kind, cluster_id, cluster_size, id, and
/// in the Stokes regime pressure_kpa, viscosity, strain_rate. Another name, or a
/// Stokes field outside that regime, is a ConfigError naming the key, the
/// value, the names allowed and `origin` (file:line).
OutputFields parse_output_fields(const std::string& value, const std::string& origin,
                                 bool stokes);

/// The extra fields of a snapshot of particles `p` after a step of `s`: in the
/// Stokes regime pressure_kpa, viscosity and strain_rate (0 on boundary
/// particles but the walls' extrapolated pressure); none otherwise.
std::vector<ScalarField> solver_fields(const Solver& s, const Particles& p);

class Recorder {
 public:
  /// Creates the folder and checks, before anything is simulated, that it is
  /// writable and holds no earlier snapshots of the same prefix (unless
  /// `overwrite`). Throws IoError naming the folder and what is wrong.
  explicit Recorder(RecorderOptions opt);

  /// Called for each snapshot: the restart point to store beside the particles.
  void set_restart_source(std::function<RestartState()> source) { source_ = std::move(source); }

  /// The initial state, before the first step.
  void start(const Particles& p);

  /// After each step: a diagnostics row, and a snapshot when one is due.
  void after_step(const Solver& s, const Particles& p, const StepStats& st,
                  const std::string& dt_limit, double wall_seconds);

  /// The final state (written unless the last step already wrote it); flushes.
  void finish(const Solver& s, const Particles& p);

  /// The outer iterations of a step whose Stokes solve failed, into
  /// stokes_convergence.csv (where the run writes it); flushed.
  void write_failed_solve(long step, const std::vector<real>& change,
                          const std::vector<real>& divergence);

  /// The state a numerical failure left, as PREFIX_failure.h5 beside the
  /// snapshots (not in the series); flushes the diagnostics. Returns the
  /// path, or "" when snapshots are off.
  std::string write_failure(const Particles& p, real time, long step);

  const std::vector<std::string>& written() const { return written_; }
  std::string snapshot_path(int index) const;
  std::string xmf_path() const;
  std::string failure_path() const;
  std::string diagnostics_path() const;
  std::string convergence_path() const;

 private:
  void snapshot(const Particles& p, real time, long step, const Solver* s = nullptr,
                bool last = false);

  RecorderOptions opt_;
  std::function<RestartState()> source_;
  std::optional<XdmfSeries> series_;
  std::unique_ptr<DiagnosticsCsv> csv_;
  std::unique_ptr<StokesConvergenceCsv> convergence_;
  std::vector<std::string> written_;
  int next_index_ = 0;
  bool last_restart_point_ = false;  ///< whether the latest snapshot is a restart point
  real next_time_ = 0;
  long last_snapshot_step_ = -1;
};

}  // namespace glacier
