// Snapshot output: HDF5 particle snapshots, the XDMF series that lets ParaView
// read them as one time series, and the per-step diagnostics CSV.
//
// Snapshot layout (one HDF5 file per snapshot):
//   datasets   position (N x 3 double), connectivity (N int64, 0..N-1), and those
//              of output.fields (all by default): velocity (N x 3 double),
//              density (N double), mass (N double), kind (N uint8), cluster_id
//              (N int32), cluster_size (N int32), id (N uint64)
//   attributes time (double), step (int64), particle_count (int64),
//              config, version, git_revision (fixed-length strings)
//   group restart (a restart point, output.restart_every): datasets list_position
//              (M x 3, M = N or 0), viscosity_increment (M x 3, M = N or 0),
//              stokes_pressure (Stokes regime), the particle datasets output.fields
//              left out of the root; attributes
//              step, time, dt, since_sort, next_id, inflow_tracking,
//              inflow_last_first, inflow_inserted, inflow_layers, inflow_skipped,
//              outflow_removed, escaped, snapshot_index, next_snapshot_time,
//              worst_density_error, peak_speed (the run's so far)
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

/// The particle datasets a snapshot can hold beside `position` (always written,
/// with `connectivity`: they are the XDMF geometry), in the order written:
/// velocity, density, mass, kind, cluster_id, cluster_size, id.
const std::vector<std::string>& particle_field_names();

/// What a snapshot holds at its root and how its datasets are stored
/// (output.fields, output.compression, output.compress_above).
struct SnapshotLayout {
  /// The particle datasets at the root, of particle_field_names(); all by default.
  /// A restart point (a snapshot with `restart`) keeps the ones left out in
  /// its restart group, so that it still restarts.
  std::vector<std::string> fields = particle_field_names();
  int compression = 1;  ///< gzip (deflate) level of chunked datasets, 1-9; 0: none
  /// Datasets of more rows than this are chunked (with the shuffle filter and
  /// gzip where compression > 0); smaller ones stay contiguous.
  long compress_above = 4096;
  bool holds(const std::string& name) const;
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
  /// Written: the root's particle datasets and the storage. Read: the
  /// particle datasets found at the root (the storage left at its defaults).
  SnapshotLayout layout;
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

/// Writes `text` to `path` atomically (a temporary file, synced, renamed over
/// it); throws IoError naming the file.
void write_text_atomically(const std::string& path, const std::string& text);

/// Reads a snapshot written by write_snapshot. A particle dataset left out of
/// the root (output.fields) is read from the restart group. A missing,
/// truncated or foreign file, datasets of inconsistent shape, or a particle
/// dataset in neither place, throw IoError naming the file.
SnapshotData read_snapshot(const std::string& path);

/// Whether the snapshot is a restart point (holds the group `restart`); false
/// for a file that cannot be opened as HDF5.
bool snapshot_is_restart_point(const std::string& path);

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

  /// Records one snapshot, the extra scalar datasets it holds, and which of
  /// the particle datasets are at its root (`particle_fields`; empty: all);
  /// adding the same h5 path again replaces its entry.
  void add(const std::string& h5_path, double time, Index n, std::vector<std::string> fields = {},
           std::vector<std::string> particle_fields = {});

  /// (Re)writes the whole `.xmf` atomically (temp file + rename).
  void write() const;

 private:
  struct Entry {
    std::string h5_path;
    double time;
    Index n;
    std::vector<std::string> fields;
    std::vector<std::string> particle_fields;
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
  double final_max_density_error = 0;   ///< at the step's final positions (clusters moved)
  double final_mean_density_error = 0;  ///< of the same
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
