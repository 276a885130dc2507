// Snapshot output: HDF5 particle snapshots, the XDMF series that lets ParaView
// read them as one time series, and the per-step diagnostics CSV.
//
// Snapshot layout (one HDF5 file per snapshot, everything at the root):
//   datasets   position (N x 3 double), velocity (N x 3 double), density (N double),
//              mass (N double), kind (N uint8), cluster_id (N int32),
//              cluster_size (N int32), id (N uint64), connectivity (N int64, 0..N-1)
//   attributes time (double), step (int64), particle_count (int64),
//              config, version, git_revision (fixed-length strings)
//   group restart (when the run wrote one): datasets list_position (M x 3,
//              M = N or 0), viscosity_increment (M x 3, M = N or 0); attributes
//              step, time, dt, since_sort, next_id, inflow_tracking,
//              inflow_last_first, inflow_inserted, inflow_layers, inflow_skipped,
//              outflow_removed, escaped, snapshot_index, next_snapshot_time
// `connectivity` exists only for the XDMF Polyvertex topology; `mass` is there
// so that a restart can rebuild the particles without the scene builder. The
// previous velocities of fluidization are the velocities (a snapshot is taken
// at the end of a step).
#pragma once

#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <optional>

#include "glacier/app/restart.hpp"
#include "glacier/core/particles.hpp"
#include "glacier/core/types.hpp"

namespace glacier {

/// A per-particle scalar a snapshot carries beside the particles' own fields
/// (the Stokes regime's pressure, viscosity and strain rate), written as a
/// dataset of its name and listed in the attribute `fields`.
struct ScalarField {
  std::string name;
  std::vector<real> values;  ///< one per particle (empty where only the name was read)
};

struct SnapshotMeta {
  double time = 0;
  long step = 0;
  std::string config_text;  ///< the full configuration the run was started with
  std::string version;
  std::string git_revision;
  /// The gravity the run uses, in its units (derived where the config derives
  /// it: slope.gravity = balance or froude); written as the attribute `gravity`.
  Vec3 gravity = Vec3::Zero();
  /// The units of the run, written as the attribute `units` ("run" where the
  /// config's own; the Stokes regime's SI units otherwise).
  std::string units = "run";
  std::vector<ScalarField> fields;      ///< extra per-particle scalars
  std::optional<RestartState> restart;  ///< the solver and scene state beside the particles
};

struct SnapshotData {
  Particles particles;  ///< v_prev is set to v: a snapshot is taken at the end of a step
  SnapshotMeta meta;
};

/// Keeps the HDF5 library from closing its files when the process exits. A
/// write that fails for a full disk can leave a file HDF5 cannot close; its
/// own exit handler then crashes (a segmentation fault inside H5F__close_cb,
/// HDF5 1.10) instead of the run ending with its I/O error's exit code. The
/// executable calls this before any HDF5 use; every snapshot it writes is
/// closed, or removed, by write_snapshot itself.
void skip_hdf5_exit_cleanup();

/// Writes `path` atomically: the data goes to `path + ".tmp"`, which is renamed
/// over `path` only once complete, so a crash never leaves a half-written
/// snapshot under the final name. Throws IoError (temp file removed) on failure.
void write_snapshot(const std::string& path, const Particles& p, const SnapshotMeta& meta);

/// Reads a snapshot written by write_snapshot. A missing, truncated or foreign
/// file, or datasets of inconsistent shape, throw IoError naming the file.
SnapshotData read_snapshot(const std::string& path);

/// The attributes of a snapshot (time, step, particle count in `n`), without
/// its datasets; throws IoError like read_snapshot.
SnapshotMeta read_snapshot_meta(const std::string& path, Index& n);

/// The `.xmf` index of a series of snapshots. Paths inside it are relative to
/// the folder of the `.xmf`, so the output folder can be moved as a whole.
/// Snapshots with N = 0 are left out of the series: a Polyvertex topology with
/// no elements and zero-size HDF items is not something XDMF readers accept
/// reliably, and an empty time step would show nothing anyway.
class XdmfSeries {
 public:
  explicit XdmfSeries(std::string xmf_path);

  /// Records one snapshot and the extra scalar datasets it holds; adding the
  /// same h5 path again replaces its entry.
  void add(const std::string& h5_path, double time, Index n, std::vector<std::string> fields = {});

  /// (Re)writes the whole `.xmf` atomically (temp file + rename).
  void write() const;

 private:
  struct Entry {
    std::string h5_path;
    double time;
    Index n;
    std::vector<std::string> fields;
  };
  std::string xmf_path_;
  std::vector<Entry> entries_;
};

/// One line of the diagnostics CSV.
struct DiagnosticsRow {
  long step = 0;
  double time = 0;
  double dt = 0;
  std::string dt_limit;  ///< which limit set dt (e.g. "fixed", "viscous")
  long n_fluid = 0;
  long n_boundary = 0;
  int iterations = 0;
  double max_density_error = 0;
  double mean_density_error = 0;
  int viscosity_iterations = 0;   ///< implicit viscosity: conjugate-gradient iterations
  double viscosity_residual = 0;  ///< implicit viscosity: final relative residual
  long clusters = 0;
  long largest_cluster = 0;
  long cluster_particles = 0;  ///< ice particles in a cluster
  long fluidized = 0;          ///< cluster particles returned to fluid this step
  long inserted = 0;           ///< particles the inflow added before this step
  long removed = 0;            ///< particles the outflow removed before this step
  double kinetic_energy = 0;
  double max_speed = 0;  ///< largest fluid particle speed
  double wall_seconds = 0;
  int stokes_iterations = 0;     ///< Stokes regime: outer iterations (0 in the inertial one)
  double stokes_change = 0;      ///< Stokes: the last relative velocity change
  double stokes_divergence = 0;  ///< Stokes: the last h |div u| / |u|
};

/// A CSV file the writers below hold open (closed with them).
struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using CsvFile = std::unique_ptr<std::FILE, FileCloser>;

/// The Stokes solve's convergence, one row per outer iteration of every step:
/// step, iteration, velocity change, divergence (stokes_convergence.csv).
class StokesConvergenceCsv {
 public:
  /// Creates (truncates) `path`, or, with step >= 0, continues it after that
  /// step like DiagnosticsCsv; throws IoError.
  explicit StokesConvergenceCsv(const std::string& path, long step = -1);
  void write(long step, const std::vector<real>& change, const std::vector<real>& divergence);
  void flush();

 private:
  std::string path_;
  CsvFile file_;
};

/// Per-step diagnostics, one CSV row per step, reals at full precision.
class DiagnosticsCsv {
 public:
  /// Creates (truncates) `path` and writes the header; throws IoError.
  explicit DiagnosticsCsv(const std::string& path);

  /// Continues `path` after step `step`: rows of later steps (an abandoned
  /// future) are dropped, new rows are appended. A missing file starts afresh.
  DiagnosticsCsv(const std::string& path, long step);

  void write_row(const DiagnosticsRow& row);

  /// Pushes buffered rows to the file, so a crash loses at most the unflushed rows.
  void flush();

 private:
  std::string path_;
  CsvFile file_;
};

}  // namespace glacier
