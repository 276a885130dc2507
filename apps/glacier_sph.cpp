// glacier_sph: incompressible SPH of glacier flow.
#include <omp.h>

#include <CLI/CLI.hpp>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>

#include "glacier/config.hpp"
#include "glacier/error.hpp"
#include "glacier/run.hpp"
#include "glacier/scenes.hpp"

using namespace glacier;

namespace {

// The derived numbers a user checks before a long run.
void print_summary(std::ostream& os, const Config& cfg, const Scene& sc) {
  const SolverParams& sp = sc.solver;
  const real h = sp.h;
  const real s = cfg.real_value("scene.spacing");
  const real g = sp.gravity.norm();
  const real u = sc.velocity_scale;
  const real length = cfg.int_value("scene.layers") * s;
  os << "resolved parameters:\n" << cfg.to_ini() << "\n";
  os << "derived:\n" << std::setprecision(4);
  os << "  particles        " << sc.particles.size() << " (" << sc.particles.count(Kind::Fluid)
     << " fluid, " << sc.particles.count(Kind::Boundary) << " boundary)\n";
  os << "  h                " << h << " m (support " << 2 * h << " m)\n";
  os << "  velocity scale   " << u << " m/s, length scale " << length << " m\n";
  if (sp.nu > 0) os << "  Reynolds number  " << u * length / sp.nu << "\n";
  struct Limit {
    const char* name;
    real dt;
  };
  const Limit limits[] = {
      {"CFL (0.25 h / U)", u > 0 ? 0.25 * h / u : INFINITY},
      {"body force (0.25 sqrt(h/|g|))", g > 0 ? 0.25 * std::sqrt(h / g) : INFINITY},
      {"explicit viscosity (0.125 h^2/nu)",
       sp.viscosity == ViscosityMethod::Explicit ? explicit_viscous_dt_limit(h, sp.nu) : INFINITY},
  };
  std::size_t active = 0;
  for (std::size_t k = 1; k < 3; ++k)
    if (limits[k].dt < limits[active].dt) active = k;
  os << "  dt               " << sp.dt << " s\n";
  for (std::size_t k = 0; k < 3; ++k) {
    os << "  dt limit         " << std::setw(34) << std::left << limits[k].name << std::right;
    if (std::isinf(limits[k].dt))
      os << " none";
    else
      os << " " << limits[k].dt << " s" << (k == active ? "   <- active" : "")
         << (sp.dt > limits[k].dt ? "   (dt ABOVE this limit)" : "");
    os << "\n";
  }
  const real neighbours = 4.0 / 3.0 * M_PI * std::pow(2 * h * (1 + sp.skin) / s, 3);
  const real bytes = sc.particles.size() * (106.0 + 4.0 * neighbours + 48.0);
  os << "  neighbours       ~" << std::lround(neighbours) << " per particle in the lists\n";
  os << "  memory estimate  ~" << std::setprecision(3) << bytes / (1 << 20) << " MiB\n";
  os << "  steps            " << std::lround(std::ceil(sc.end_time / sp.dt - 1e-9))
     << " to t = " << sc.end_time << " s\n";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"glacier_sph " GLACIER_VERSION
               " -- incompressible SPH of glacier flow with group formation.\n"
               "Runs the scene described by CONFIG (INI); see docs/config.md."};
  std::string config_path;
  std::vector<std::string> sets;
  int threads = 0;
  long report_every = 200;
  std::string profile_csv;
  bool serial = false, quiet = false, dry_run = false, print_doc = false;
  app.add_option("config", config_path, "scene file (INI)");
  app.add_option("--set", sets, "override a key: --set section.key=value (repeatable)");
  app.add_flag("--dry-run", dry_run,
               "validate, print the resolved parameters and derived numbers, exit");
  app.add_option("--threads", threads, "OpenMP threads (default: OMP_NUM_THREADS or all cores)")
      ->check(CLI::Range(1, 1024));
  app.add_flag("--serial", serial, "run every stage serially");
  app.add_option("--report-every", report_every, "steps between progress lines")
      ->check(CLI::Range(1L, 1000000000L))
      ->capture_default_str();
  app.add_option("--profile-csv", profile_csv, "film: write the final profile z,u,u_exact to FILE");
  app.add_flag("-q,--quiet", quiet, "no progress lines");
  app.add_flag("--print-config-doc", print_doc,
               "print docs/config.md (the key reference) and exit");
  // Every config key is also an option --section.key, listed by --help.
  std::map<std::string, std::string> cli_values;
  for (const ParamSpec& p : parameter_specs()) {
    std::string desc = p.description + "; " + p.range_text();
    if (!p.unit.empty()) desc += " [" + p.unit + "]";
    desc += "; default " + p.default_value;
    app.add_option("--" + p.key, cli_values[p.key], desc)->group("Scene keys (override the file)");
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version exit 0; every other command-line error exits 1.
    return app.exit(e) == 0 ? kExitOk : kExitUsage;
  }
  if (print_doc) {
    std::cout << config_reference_markdown();
    return kExitOk;
  }
  if (config_path.empty()) {
    std::cerr << "glacier_sph: error: a scene file is required (see --help)\n";
    return kExitUsage;
  }

  try {
    for (const ParamSpec& p : parameter_specs()) {
      const auto* opt = app.get_option("--" + p.key);
      if (opt->count() > 0) sets.push_back(p.key + "=" + cli_values[p.key]);
    }
    const Config cfg = load_config(config_path, sets);
    if (threads > 0) omp_set_num_threads(threads);
    Scene sc = make_scene(cfg);
    sc.solver.exec = serial ? Exec::Serial : Exec::Parallel;
    std::cout << "glacier_sph " << GLACIER_VERSION << "  config " << config_path << "  threads "
              << (serial ? 1 : omp_get_max_threads()) << "\n";
    if (dry_run) {
      print_summary(std::cout, cfg, sc);
      return kExitOk;
    }
    std::cout << "scene " << sc.name << "  particles " << sc.particles.size() << " ("
              << sc.particles.count(Kind::Fluid) << " fluid)  dt " << sc.solver.dt << "  end "
              << sc.end_time << "\n";
    const RunSummary sum = run_scene(sc, quiet ? nullptr : &std::cout, report_every);
    std::cout << "done: " << sum.steps << " steps in " << std::fixed << std::setprecision(2)
              << sum.wall_seconds << " s (" << std::setprecision(0)
              << (sum.wall_seconds > 0 ? sum.steps * double(sc.particles.size()) / sum.wall_seconds
                                       : 0)
              << " particle-steps/s), worst density error " << std::scientific
              << std::setprecision(3) << sum.worst_density_error << ", most iterations "
              << sum.most_iterations << ", steps at the iteration cap " << sum.unconverged_steps
              << "\n";
    if (sc.name == "film") {
      const FilmSetup film = film_setup(cfg);
      const FilmProfile prof = measure_film(sc.particles, film);
      std::cout << std::defaultfloat << std::setprecision(5) << "film profile (z, u, u_exact):\n";
      for (std::size_t k = 0; k < prof.z.size(); ++k)
        std::cout << "  " << prof.z[k] << "  " << prof.u[k] << "  " << prof.u_exact[k] << "\n";
      std::cout << "film relative L2 error " << prof.rel_l2 << "\n";
      if (!profile_csv.empty()) {
        std::ofstream out(profile_csv);
        if (!out) throw IoError("cannot write the profile file '" + profile_csv + "'");
        out << "z,u,u_exact\n" << std::setprecision(10);
        for (std::size_t k = 0; k < prof.z.size(); ++k)
          out << prof.z[k] << "," << prof.u[k] << "," << prof.u_exact[k] << "\n";
        if (!out) throw IoError("writing the profile file '" + profile_csv + "' failed");
      }
    }
    return kExitOk;
  } catch (const Error& e) {
    std::cerr << "glacier_sph: error: " << e.what() << "\n";
    return e.exit_code();
  } catch (const std::exception& e) {
    std::cerr << "glacier_sph: internal error: " << e.what() << "\n";
    return kExitInternal;
  }
}
