#include "glacier/app/restart.hpp"

#include <map>
#include <sstream>

namespace glacier {

namespace {
// section.key -> value of a Config::to_ini text ("key = value  # origin").
std::map<std::string, std::string> parse_resolved(const std::string& text) {
  std::map<std::string, std::string> out;
  std::istringstream in(text);
  std::string line, section;
  auto trim = [](std::string s) {
    const auto b = s.find_first_not_of(" \t");
    if (b == std::string::npos) return std::string();
    const auto e = s.find_last_not_of(" \t");
    return s.substr(b, e - b + 1);
  };
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    if (line.front() == '[') {
      section = line.substr(1, line.find(']') - 1);
      continue;
    }
    const auto eq = line.find(" = ");
    if (eq == std::string::npos) continue;
    std::string value = line.substr(eq + 3);
    const auto hash = value.rfind("  # ");
    if (hash != std::string::npos) value = value.substr(0, hash);
    out[section + "." + trim(line.substr(0, eq))] = trim(value);
  }
  return out;
}

bool free_to_differ(const std::string& key) {
  return key.compare(0, 7, "output.") == 0 || key == "time.end";
}
}  // namespace

std::vector<ConfigDifference> physics_differences(const std::string& snapshot_config,
                                                  const std::string& current_config) {
  const auto a = parse_resolved(snapshot_config), b = parse_resolved(current_config);
  std::vector<ConfigDifference> out;
  for (const auto& [key, value] : b) {
    if (free_to_differ(key)) continue;
    const auto it = a.find(key);
    const std::string old = it == a.end() ? "(not set: an older version)" : it->second;
    if (old != value) out.push_back({key, old, value});
  }
  for (const auto& [key, value] : a)
    if (!free_to_differ(key) && !b.count(key)) out.push_back({key, value, "(no such key now)"});
  return out;
}

}  // namespace glacier
