// What a snapshot holds beyond the particles so that a run continued from it
// takes exactly the steps the uninterrupted run would have taken.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "glacier/types.hpp"

namespace glacier {

struct RestartState {
  long step = 0;    ///< steps taken
  double time = 0;  ///< simulated time reached
  double dt = 0;    ///< the last step's dt (the adaptive controller's growth bound starts from it)
  int since_sort = 0;  ///< steps since the particles were last reordered by cell
  /// Positions at which the current neighbour list was built (empty: none yet).
  /// The list is a function of them, so rebuilding it there reproduces it, pair
  /// order included.
  std::vector<Vec3> list_position;
  /// The implicit viscosity's warm start (empty: none).
  std::vector<Vec3> viscosity_increment;
  std::uint64_t next_id = 0;  ///< the id the next inserted particle gets
  bool inflow_tracking = false;
  std::uint64_t inflow_last_first = 0;  ///< first id of the last inserted layer
  long inflow_inserted = 0, inflow_layers = 0, inflow_skipped = 0;
  long outflow_removed = 0;
  long escaped = 0;
  int snapshot_index = 0;         ///< index k of the snapshot PREFIX_k.h5 holding this state
  double next_snapshot_time = 0;  ///< when the next snapshot is due
};

/// One config key whose value differs between a snapshot and the run that
/// would continue it.
struct ConfigDifference {
  std::string key, snapshot_value, current_value;
};

/// The keys that change the physics and differ between two resolved configs
/// (Config::to_ini text). Output keys and time.end may differ freely: they say
/// what to write and how far to go, not how a step is taken.
std::vector<ConfigDifference> physics_differences(const std::string& snapshot_config,
                                                  const std::string& current_config);

}  // namespace glacier
