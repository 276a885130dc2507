// libFuzzer target: the snapshot reader (what --restart reads). Every input
// must either read as a consistent snapshot or be refused with an IoError that
// names the file: any other exception, a crash, a hang or a sanitizer report is
// a finding.
#include <unistd.h>

#include <cstdint>
#include <fstream>
#include <string>

#include "glacier/app/output.hpp"
#include "glacier/core/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::string path = "/tmp/glacier_fuzz_snapshot_" + std::to_string(getpid()) + ".h5";
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    const glacier::SnapshotData s = glacier::read_snapshot(path);
    const glacier::Particles& p = s.particles;
    const std::size_t n = p.x.size();
    if (p.v.size() != n || p.mass.size() != n || p.id.size() != n || p.kind.size() != n)
      __builtin_trap();
    if (s.meta.restart && !s.meta.restart->list_position.empty() &&
        s.meta.restart->list_position.size() != n)
      __builtin_trap();
  } catch (const glacier::IoError& e) {
    if (std::string(e.what()).find(path) == std::string::npos) __builtin_trap();
  }
  return 0;
}
