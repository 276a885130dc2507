// The run's machine-readable summary, OUTPUT_DIR/summary.json: how the run
// ended, where it got to, and its key numbers, for batch runs and scripts
// (docs/running.md "Output").
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "glacier/scene/scenes.hpp"

namespace glacier {

struct RunReport {
  /// "running" (written when the run starts: a run killed outright leaves
  /// it), "finished", "interrupted" (SIGINT/SIGTERM, exit code 5) or "failed".
  std::string status = "running";
  int exit_code = 0;
  std::string error;  ///< the error message of an interrupted or failed run
  std::string scene;  ///< scene.type
  std::string config;  ///< the config file's path as given
  std::string restarted_from;  ///< the snapshot the run continued from, "" for a fresh start
  long steps = 0;         ///< the step the run got to (counted from the run's start, restarts included)
  double time = 0;        ///< the simulated time it got to
  double end_time = 0;    ///< time.end
  double wall_seconds = 0;  ///< this invocation's wall time
  long particles = 0, moving_particles = 0;  ///< at the end
  /// The summary's numbers, where the run finished: the worst density error and
  /// the peak speed over the whole run (a restart's earlier part included), the
  /// throughput over this invocation's steps.
  std::optional<double> worst_density_error, peak_speed, moving_particle_steps_per_second;
  std::vector<SceneMeasure> measures;  ///< the scene's own (Scene::measures), where it finished
};

/// The report as a JSON object (non-finite numbers as null).
std::string run_report_json(const RunReport& r);

/// Writes `path` atomically (a temporary file renamed over it); throws IoError.
void write_run_report(const std::string& path, const RunReport& r);

}  // namespace glacier
