// Scene configuration: every key declared once (name, unit, default, bounds,
// description), INI files read through CLI11 with [section] key = value mapped
// onto the option "section.key", command-line overrides, validation with
// messages that name the key, the value, the allowed range and file:line.
#pragma once

#include <iosfwd>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "glacier/core/types.hpp"

namespace glacier {

enum class ParamType { Real, Int, Bool, String, Vec3, Choice };

struct ParamSpec {
  std::string key;  ///< "section.name"
  ParamType type = ParamType::Real;
  std::string default_value;  ///< as written in a config file
  std::string unit;           ///< "" for dimensionless
  std::string description;
  double min = 0, max = 0;           ///< inclusive bounds for Real / Int (and each Vec3 component)
  bool min_open = false;             ///< min itself excluded
  std::vector<std::string> choices;  ///< for Choice
  /// Whether the key changes the physics, how a step is taken: a restart
  /// refuses a config that changes it (without --force). Output keys and
  /// time.end say what to write and how far to go: false.
  bool changes_physics = true;

  std::string range_text() const;  ///< "[0, 1]", "(0, inf)", "pbf | gradient_shift", ...
};

/// The declaration table: the only place a key is defined.
const std::vector<ParamSpec>& parameter_specs();

/// The declaration of `key`; nullptr when no key of that name is declared.
const ParamSpec* find_param(const std::string& key);

/// A resolved value and where it came from ("file.ini:12", "--set", "default").
struct Setting {
  std::string value;
  std::string origin;
};

class Config {
 public:
  /// Every declared key at its default.
  Config();

  real real_value(const std::string& key) const;
  long int_value(const std::string& key) const;
  bool bool_value(const std::string& key) const;
  std::string string_value(const std::string& key) const;
  Vec3 vec3_value(const std::string& key) const;

  /// The value of a choice key mapped onto what the code takes: `values`
  /// pairs each of the key's choices (as the declaration table spells them)
  /// with its value. A value without a pair is a ConfigError naming the key,
  /// the value, the values paired and where it was set (file:line).
  template <class E>
  E choice(const std::string& key, const std::vector<std::pair<std::string, E>>& values) const {
    const std::string& v = setting(key).value;
    std::vector<std::string> names;
    for (const auto& [name, e] : values) {
      if (name == v) return e;
      names.push_back(name);
    }
    unmatched_choice(key, names);
  }

  const Setting& setting(const std::string& key) const;
  /// Validates and stores a value; throws ConfigError naming key, value, range and origin.
  void set(const std::string& key, const std::string& value, const std::string& origin);
  const std::map<std::string, Setting>& settings() const { return values_; }

  /// The resolved configuration as an INI text (every key, with its origin as a comment).
  std::string to_ini() const;

  std::string source_file;  ///< the file it was read from, if any

 private:
  [[noreturn]] void unmatched_choice(const std::string& key,
                                     const std::vector<std::string>& allowed) const;

  std::map<std::string, Setting> values_;
};

/// One `key = value` read from an INI file.
struct IniEntry {
  std::string key;  ///< "section.name"
  std::string value;
  int line = 0;
};

/// Reads an INI file through CLI11's config interface (our formatter maps
/// `[section] key = value` onto "section.key" and keeps line numbers). Throws
/// IoError when the file cannot be read and ConfigError on a malformed line.
std::vector<IniEntry> read_ini(const std::string& path);

/// The same from a stream: an INI text such as Config::to_ini writes. `name`
/// stands for the file in messages ("name:line: ...").
std::vector<IniEntry> parse_ini(std::istream& in, const std::string& name);

/// Loads `path`, then applies `overrides` ("section.key=value"). Every unknown
/// key in the file or the overrides is reported in one ConfigError, each with
/// its file:line and the nearest valid key.
Config load_config(const std::string& path, const std::vector<std::string>& overrides);

/// A named set of key values (scene.accuracy).
struct AccuracyPreset {
  std::string name;
  std::vector<std::pair<std::string, std::string>> values;
};
const std::vector<AccuracyPreset>& accuracy_presets();

/// Sets the keys of the preset named by scene.accuracy that are still at their
/// defaults (explicit keys win), with the preset as their origin. load_config
/// calls it last.
void apply_accuracy_preset(Config& cfg);

/// The nearest declared key by edit distance.
std::string nearest_key(const std::string& key);

/// docs/config.md, generated from the declaration table.
std::string config_reference_markdown();

}  // namespace glacier
