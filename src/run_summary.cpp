// summary.json: the run's end state as JSON.
#include "glacier/app/run_summary.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "glacier/core/error.hpp"

namespace glacier {
namespace {

std::string quoted(const std::string& s) {
  std::string out = "\"";
  for (const char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      case '\r': out += "\\r"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(c));
          out += buf;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

// Round-trip precision; JSON has no inf or nan.
std::string number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string number(const std::optional<double>& v) { return v ? number(*v) : "null"; }

}  // namespace

std::string run_report_json(const RunReport& r) {
  std::ostringstream os;
  os << "{\n"
     << "  \"status\": " << quoted(r.status) << ",\n"
     << "  \"exit_code\": " << r.exit_code << ",\n"
     << "  \"error\": " << quoted(r.error) << ",\n"
     << "  \"scene\": " << quoted(r.scene) << ",\n"
     << "  \"config\": " << quoted(r.config) << ",\n"
     << "  \"restarted_from\": " << quoted(r.restarted_from) << ",\n"
     << "  \"steps\": " << r.steps << ",\n"
     << "  \"time\": " << number(r.time) << ",\n"
     << "  \"end_time\": " << number(r.end_time) << ",\n"
     << "  \"wall_seconds\": " << number(r.wall_seconds) << ",\n"
     << "  \"particles\": " << r.particles << ",\n"
     << "  \"moving_particles\": " << r.moving_particles << ",\n"
     << "  \"worst_density_error\": " << number(r.worst_density_error) << ",\n"
     << "  \"peak_speed\": " << number(r.peak_speed) << ",\n"
     << "  \"moving_particle_steps_per_second\": " << number(r.moving_particle_steps_per_second)
     << ",\n"
     << "  \"measures\": {";
  for (std::size_t k = 0; k < r.measures.size(); ++k)
    os << (k > 0 ? ", " : "") << quoted(r.measures[k].name) << ": " << number(r.measures[k].value);
  os << "}\n}\n";
  return os.str();
}

void write_run_report(const std::string& path, const RunReport& r) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << run_report_json(r);
    out.close();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw IoError("cannot write the run summary '" + path + "'");
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    throw IoError("cannot write the run summary '" + path + "': " + ec.message());
  }
}

}  // namespace glacier
