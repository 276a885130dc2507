// libFuzzer target: the config reader. The input is an INI file; after a line
// "--" the rest are --set overrides, one per line. Every input must either load
// or be refused with glacier's ConfigError or IoError (exit codes 2 and 3):
// any other exception, a crash, a hang or a sanitizer report is a finding.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "glacier/app/config.hpp"
#include "glacier/core/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string path = "/tmp/glacier_fuzz_config_" + std::to_string(getpid()) + ".ini";
  std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> sets;
  const auto split = text.find("\n--\n");
  if (split != std::string::npos) {
    std::string rest = text.substr(split + 4), line;
    text.resize(split);
    std::size_t start = 0;
    while (start <= rest.size()) {
      const auto end = rest.find('\n', start);
      line = rest.substr(start, end == std::string::npos ? std::string::npos : end - start);
      if (!line.empty()) sets.push_back(line);
      if (end == std::string::npos) break;
      start = end + 1;
    }
  }
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << text;
  }
  try {
    const glacier::Config cfg = glacier::load_config(path, sets);
    // A loaded config resolves every key and prints back.
    (void)cfg.to_ini();
    (void)cfg.real_value("time.dt");
  } catch (const glacier::Error& e) {
    if (e.exit_code() != glacier::kExitConfig && e.exit_code() != glacier::kExitIo)
      __builtin_trap();
    if (std::string(e.what()).empty()) __builtin_trap();  // every refusal says why
  }
  return 0;
}
