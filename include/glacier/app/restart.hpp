// What a snapshot holds beyond the particles so that a run continued from it
// takes exactly the steps the uninterrupted run would have taken.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "glacier/core/types.hpp"
#include "glacier/solver/state.hpp"

namespace glacier {

/// The solver's state (solver/state.hpp) and the scene's and the output's.
struct RestartState : SolverState {
  std::uint64_t next_id = 0;  ///< the id the next inserted particle gets
  bool inflow_tracking = false;
  std::uint64_t inflow_last_first = 0;  ///< first id of the last inserted layer
  long inflow_inserted = 0, inflow_layers = 0, inflow_skipped = 0;
  long outflow_removed = 0;
  long escaped = 0;
  int snapshot_index = 0;         ///< index k of the snapshot PREFIX_k.h5 holding this state
  double next_snapshot_time = 0;  ///< when the next snapshot is due
  /// The run's summary so far (summary.json): the largest per-step max density
  /// error and fluid speed up to this state, so that a resumed run reports the
  /// whole run's (0 in snapshots written before they were kept).
  double worst_density_error = 0;
  double peak_speed = 0;
};

/// One config key whose value differs between a snapshot and the run that
/// would continue it.
struct ConfigDifference {
  std::string key, snapshot_value, current_value;
};

/// The keys that change the physics (ParamSpec::changes_physics, and any key
/// no longer declared) and differ between two resolved configs
/// (Config::to_ini text, read by the config's INI parser: a malformed text is
/// a ConfigError). Output keys and time.end may differ freely: they say what
/// to write and how far to go, not how a step is taken. A key the snapshot's
/// config lacks (written by a version before the key existed) counts at its
/// default, which is the behaviour before the key existed; such keys whose
/// current value is the default are listed in `defaulted` where given.
std::vector<ConfigDifference> physics_differences(const std::string& snapshot_config,
                                                  const std::string& current_config,
                                                  std::vector<std::string>* defaulted = nullptr);

}  // namespace glacier
