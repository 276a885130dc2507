// glacier_sph: incompressible SPH of glacier flow.
//
// This build runs the built-in verification scenes (REFERENCE §2); scene files
// come with the configuration interface.
#include <omp.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>

#include "glacier/error.hpp"
#include "glacier/run.hpp"
#include "glacier/scenes.hpp"

using namespace glacier;

int main(int argc, char** argv) {
  CLI::App app{"glacier_sph " GLACIER_VERSION
               " -- incompressible SPH of glacier flow with group formation"};
  std::string scene = "film";
  int threads = 0;
  int layers = 10;
  double end_time = -1;
  long report_every = 200;
  std::string profile_csv;
  bool serial = false;
  bool quiet = false;
  app.add_option("--scene", scene, "built-in scene: film (inclined Newtonian film) | column (hydrostatic column)")
      ->check(CLI::IsMember({"film", "column"}))
      ->capture_default_str();
  app.add_option("--layers", layers, "film: fluid particles across the depth")
      ->check(CLI::Range(4, 200))
      ->capture_default_str();
  app.add_option("--end-time", end_time, "simulated end time (default: the scene's own)");
  app.add_option("--threads", threads, "OpenMP threads (default: OMP_NUM_THREADS or all cores)")
      ->check(CLI::Range(1, 1024));
  app.add_flag("--serial", serial, "run every stage serially (deterministic)");
  app.add_option("--report-every", report_every, "steps between progress lines")
      ->check(CLI::Range(1L, 1000000000L))
      ->capture_default_str();
  app.add_option("--profile-csv", profile_csv, "film: write z, u, u_exact to this CSV file");
  app.add_flag("-q,--quiet", quiet, "no progress lines");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    if (threads > 0) omp_set_num_threads(threads);
    FilmSetup film;
    film.layers = layers;
    Scene sc = scene == "film" ? make_film(film) : make_column(ColumnSetup{});
    if (end_time > 0) sc.end_time = end_time;
    sc.solver.exec = serial ? Exec::Serial : Exec::Parallel;
    std::cout << "glacier_sph " << GLACIER_VERSION << "  scene " << sc.name << "  particles "
              << sc.particles.size() << " (" << sc.particles.count(Kind::Fluid) << " fluid)"
              << "  threads " << (serial ? 1 : omp_get_max_threads()) << "  dt " << sc.solver.dt
              << "  end " << sc.end_time << "\n";
    const RunSummary sum = run_scene(sc, quiet ? nullptr : &std::cout, report_every);
    std::cout << "done: " << sum.steps << " steps in " << std::fixed << std::setprecision(2)
              << sum.wall_seconds << " s ("
              << std::setprecision(0)
              << (sum.wall_seconds > 0 ? sum.steps * double(sc.particles.size()) / sum.wall_seconds : 0)
              << " particle-steps/s), worst density error " << std::scientific
              << std::setprecision(3) << sum.worst_density_error << ", most iterations "
              << sum.most_iterations << "\n";
    if (scene == "film") {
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
