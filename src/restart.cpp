#include "glacier/app/restart.hpp"

#include <map>
#include <sstream>

#include "glacier/app/config.hpp"

namespace glacier {

namespace {
// section.key -> value of a resolved config (Config::to_ini), read by the
// config's own INI parser.
std::map<std::string, std::string> resolved_values(const std::string& text,
                                                   const std::string& name) {
  std::istringstream in(text);
  std::map<std::string, std::string> out;
  for (const IniEntry& e : parse_ini(in, name)) out[e.key] = e.value;
  return out;
}

// Declared as changing the physics (ParamSpec::changes_physics), or no longer
// declared, so that nobody can say it does not.
bool changes_physics(const std::string& key) {
  const ParamSpec* p = find_param(key);
  return !p || p->changes_physics;
}
}  // namespace

std::vector<ConfigDifference> physics_differences(const std::string& snapshot_config,
                                                  const std::string& current_config,
                                                  std::vector<std::string>* defaulted) {
  const auto a = resolved_values(snapshot_config, "the snapshot's config");
  const auto b = resolved_values(current_config, "the current config");
  std::vector<ConfigDifference> out;
  for (const auto& [key, value] : b) {
    if (!changes_physics(key)) continue;
    const auto it = a.find(key);
    if (it == a.end()) {
      // Declared (changes_physics is true for any key that is not): a key
      // the snapshot's version did not have, at its default then.
      const std::string def = find_param(key)->default_value;
      if (value == def) {
        if (defaulted) defaulted->push_back(key);
      } else {
        out.push_back({key, def + " (not in the snapshot's older version: its default)", value});
      }
      continue;
    }
    if (it->second != value) out.push_back({key, it->second, value});
  }
  for (const auto& [key, value] : a)
    if (changes_physics(key) && !b.count(key)) out.push_back({key, value, "(no such key now)"});
  return out;
}

}  // namespace glacier
