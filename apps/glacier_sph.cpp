// glacier_sph: incompressible SPH of glacier flow.
#include <omp.h>

#include <unistd.h>

#include <csignal>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/recorder.hpp"
#include "glacier/app/restart.hpp"
#include "glacier/app/run.hpp"
#include "glacier/core/error.hpp"
#include "glacier/git_revision.hpp"  // generated at build time: cmake/git_revision.cmake
#include "glacier/scene/scenes.hpp"
#include "glacier/solver/timestep.hpp"

using namespace glacier;

namespace {

// The one piece of global state: a signal handler can only set a flag. The run
// loop reads it after each step.
volatile std::sig_atomic_t g_stop_signal = 0;

extern "C" void on_stop_signal(int sig) {
  g_stop_signal = sig;
}

void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  // A file-size limit (ulimit -f) would kill the process at the write that
  // crosses it; ignored, that write fails and is reported as an I/O error,
  // like a full disk.
  std::signal(SIGXFSZ, SIG_IGN);
}

// The derived numbers a user checks before a long run.
void print_summary(std::ostream& os, const Config& cfg, const Scene& sc) {
  const SolverParams& sp = sc.solver;
  const real h = sp.h;
  const real s = sp.h / cfg.real_value("kernel.h_factor");  // the spacing, after scene.resolution
  const real u = sc.velocity_scale;
  const RunUnits units = run_units(cfg);
  const char* tu = units.scaled() ? " L/U" : " s";
  os << "resolved parameters:\n" << cfg.to_ini() << "\n";
  os << "derived:\n" << std::setprecision(4);
  os << "  particles        " << sc.particles.size() << " (" << sc.particles.count(Kind::Fluid)
     << " fluid, " << sc.particles.count(Kind::Boundary) << " boundary)\n";
  os << "  h                " << h << " (support " << 2 * h << ")\n";
  if (units.scaled()) {
    os << "  units            dimensionless: U = " << units.velocity << " m/s, L = " << units.length
       << " m, time unit L/U = " << units.length / units.velocity << " s ("
       << units.length / units.velocity / 86400 << " days)\n";
    os << "  Reynolds number  U L / nu = " << units.reynolds() << " (nu in the run: " << sp.nu
       << ")\n";
    os << "  end time         " << sc.end_time
       << " L/U = " << sc.end_time * units.length / units.velocity / (365.25 * 86400) << " years\n";
  } else {
    os << "  velocity scale   " << u << ", length scale " << sc.length_scale << "\n";
    if (sp.nu > 0) os << "  Reynolds number  " << u * sc.length_scale / sp.nu << "\n";
  }
  os << "  gravity          (" << sp.gravity.x() << ", " << sp.gravity.y() << ", " << sp.gravity.z()
     << "), |g| = " << sp.gravity.norm() << "\n";
  if (sc.inflow)
    os << "  inflow           a layer of " << sc.inflow->layer_size()
       << " particles at x = " << sc.inflow->spec().x_insert
       << " each time the last layer advances " << s << "\n";
  if (sc.outflow)
    os << "  outflow          ice past x = " << sc.outflow->x_end
       << " or below z = " << sc.outflow->z_floor << " is removed\n";
  const TimeStepping& ts = sc.time_stepping;
  const bool adaptive = ts.policy == DtPolicy::Adaptive;
  const DtLimits lim = dt_limits(sp, u, ts.cfl);
  const DtLimit* limits[] = {&lim.cfl, &lim.body_force, &lim.viscous};
  std::ostringstream cfl;
  cfl << "CFL (" << ts.cfl << " h / U)";
  const std::string formula[] = {cfl.str(), "body force (0.25 sqrt(h/|g|))",
                                 "explicit viscosity (0.125 h^2/nu)"};
  if (adaptive)
    os << "  dt               adaptive: " << ts.safety << " x the smallest limit at the flow's "
       << "maximum speed, at most " << sp.dt << tu << ", growth <= " << ts.growth
       << " per step, floor " << ts.floor * sp.dt << tu << "\n";
  else
    os << "  dt               " << sp.dt << tu << " (fixed)\n";
  for (std::size_t k = 0; k < 3; ++k) {
    os << "  dt limit         " << std::setw(34) << std::left << formula[k] << std::right;
    if (std::isinf(limits[k]->dt))
      os << " none";
    else
      os << " " << limits[k]->dt << tu << (limits[k] == &lim.active() ? "   <- active" : "")
         << (!adaptive && sp.dt > limits[k]->dt ? "   (dt ABOVE this limit)" : "");
    os << "\n";
  }
  if (sp.max_speed > 0)
    os << "  watchdog         a fluid speed above " << sp.max_speed
       << " (watchdog.speed_factor x U) or a non-finite value stops the run\n";
  else
    os << "  watchdog         a non-finite value stops the run (no speed limit)\n";
  const real neighbours = listed_neighbours(sc);
  const real bytes = memory_estimate_bytes(sc);
  os << "  neighbours       ~" << std::lround(neighbours) << " per particle in the lists\n";
  os << "  memory estimate  ~" << std::setprecision(3) << bytes / (1 << 20)
     << " MiB for the particles at the start\n";
  if (adaptive) {
    const real first = std::min<real>(sp.dt, ts.safety * lim.active().dt);
    os << "  steps            at least " << std::lround(std::ceil(sc.end_time / sp.dt - 1e-9))
       << " to t = " << sc.end_time << tu << " (about " << std::lround(sc.end_time / first)
       << " at the limits for speed U)\n";
  } else {
    os << "  steps            " << fixed_step_count(sc) << " to t = " << sc.end_time << tu << "\n";
  }
}

// Why a fixed dt above the stability limits `over` is refused, and what to change.
std::string dt_limit_message(const Config& cfg, const Scene& sc, const std::vector<DtLimit>& over) {
  const SolverParams& sp = sc.solver;
  std::ostringstream os;
  os << std::setprecision(4) << cfg.setting("time.dt").origin << ": time.dt = " << sp.dt
     << " (fixed) is above ";
  for (std::size_t k = 0; k < over.size(); ++k) {
    const std::string name = over[k].name;
    os << (k == 0 ? "" : k + 1 == over.size() ? " and " : ", ");
    if (name == "viscous")
      os << "the explicit viscous limit 0.125 h^2 / nu = " << over[k].dt << " (h = " << sp.h
         << ", nu = " << sp.nu << ")";
    else if (name == "cfl")
      os << "the CFL limit " << sc.time_stepping.cfl << " h / U = " << over[k].dt
         << " (time.cfl, at the scene's velocity scale U = " << sc.velocity_scale << ")";
    else
      os << "the body-force limit 0.25 sqrt(h / |g|) = " << over[k].dt
         << " (|g| = " << sp.gravity.norm() << ")";
  }
  real smallest = over.front().dt;
  bool viscous = false;
  for (const DtLimit& l : over) {
    smallest = std::min(smallest, l.dt);
    viscous = viscous || std::string(l.name) == "viscous";
  }
  os << "; lower time.dt to at most " << smallest;
  if (viscous) os << ", set viscosity.method = implicit (no viscous limit)";
  os << ", or set time.dt_policy = adaptive (which keeps every step within the limits)";
  return os.str();
}

// The newest snapshot PREFIX_NNNNNN.h5 in `dir` that reads as a complete
// restart point; "" when there is none (the run then starts afresh).
std::string newest_snapshot(const std::string& dir, const std::string& prefix) {
  namespace fs = std::filesystem;
  std::vector<std::pair<long, std::string>> found;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const std::string head = prefix + "_";
    if (name.size() != head.size() + 9 || name.compare(0, head.size(), head) != 0 ||
        name.compare(name.size() - 3, 3, ".h5") != 0)
      continue;
    const std::string digits = name.substr(head.size(), 6);
    if (digits.find_first_not_of("0123456789") != std::string::npos) continue;
    found.emplace_back(std::stol(digits), e.path().string());
  }
  std::sort(found.rbegin(), found.rend());
  for (const auto& [index, path] : found) {
    try {
      if (read_snapshot(path).meta.restart) return path;
    } catch (const IoError& e) {
      std::cerr << "glacier_sph: --resume: skipping " << path << ": " << e.what() << "\n";
    }
  }
  return "";
}

// The implicit viscosity's solver statistics, one line.
std::string viscosity_line(const RunSummary& sum) {
  std::ostringstream os;
  os << "implicit viscosity: mean " << std::setprecision(4)
     << (sum.steps > 0 ? double(sum.viscosity_iterations) / sum.steps : 0.0)
     << " conjugate-gradient iterations per step, most " << sum.most_viscosity_iterations
     << ", worst residual " << std::scientific << std::setprecision(3)
     << sum.worst_viscosity_residual << ", steps at the iteration cap "
     << sum.viscosity_unconverged_steps << "\n";
  return os.str();
}

// Progress on a terminal as one rewritten line, elsewhere (and in the log) as
// a plain line every `every_s` seconds.
class Progress {
 public:
  Progress(bool quiet, double every_s, std::ostream* log, real end_time)
      : tty_(!quiet && isatty(STDOUT_FILENO)),
        quiet_(quiet),
        every_s_(every_s),
        log_(log),
        end_(end_time) {}

  void update(const Solver& s, const StepStats& st, Index n, double wall, bool last) {
    const bool plain_due = wall - last_plain_ >= every_s_ || last;
    const bool bar_due = tty_ && (wall - last_bar_ >= 0.2 || last);
    if (!plain_due && !bar_due) return;
    const double frac = end_ > 0 ? std::min(1.0, double(s.time() / end_)) : 1.0;
    const double sps = wall > 0 ? s.step_count() / wall : 0;
    const double eta = frac > 0 ? wall * (1 - frac) / frac : 0;
    std::ostringstream os;
    os << std::setprecision(4) << "t " << s.time() << " (" << std::fixed << std::setprecision(1)
       << 100 * frac << "%)  " << std::setprecision(0) << sps << " steps/s  " << std::scientific
       << std::setprecision(2) << sps * n << " particle-steps/s  ETA " << std::fixed
       << std::setprecision(0) << eta << " s  particles " << n << "  clusters " << st.clusters
       << "  density error " << std::scientific << std::setprecision(2) << st.max_density_error;
    if (bar_due) {
      const int width = 24, filled = static_cast<int>(frac * width);
      std::cout << "\r[" << std::string(filled, '#') << std::string(width - filled, '.') << "] "
                << os.str() << "   " << (last ? "\n" : "") << std::flush;
      last_bar_ = wall;
    }
    if (plain_due) {
      if (!tty_ && !quiet_) std::cout << os.str() << "\n" << std::flush;
      if (log_) *log_ << os.str() << "\n" << std::flush;
      last_plain_ = wall;
    }
  }

 private:
  bool tty_, quiet_;
  double every_s_;
  std::ostream* log_;
  real end_;
  double last_plain_ = 0, last_bar_ = -1;
};

}  // namespace

int main(int argc, char** argv) {
  glacier::configure_allocator();
  CLI::App app{"glacier_sph " GLACIER_VERSION
               " -- incompressible SPH of glacier flow with group formation.\n"
               "Runs the scene described by CONFIG (INI); see docs/config.md."};
  std::string config_path, log_path, profile_csv;
  std::vector<std::string> sets;
  int threads = 0;
  double progress_s = 10;
  bool serial = false, quiet = false, dry_run = false, print_doc = false, overwrite = false,
       allow_unstable = false, resume = false, force = false, deterministic = false;
  std::string restart_path;
  app.add_option("config", config_path, "scene file (INI)");
  app.add_option("--set", sets, "override a key: --set section.key=value (repeatable)");
  app.add_flag("--dry-run", dry_run,
               "validate, print the resolved parameters and derived numbers, exit");
  app.add_option("--threads", threads, "OpenMP threads (default: OMP_NUM_THREADS or all cores)")
      ->check(CLI::Range(1, 1024));
  app.add_flag("--serial", serial, "run every stage serially");
  app.add_flag("--allow-unstable", allow_unstable,
               "run a fixed time.dt above a stability limit (a warning instead of exit code 2; for "
               "experiments)");
  app.add_option("--restart", restart_path,
                 "continue the run from this snapshot (every snapshot is a restart point)");
  app.add_flag("--resume", resume,
               "continue from the newest complete snapshot in output.dir (or start afresh when "
               "there is none)");
  app.add_flag("--deterministic", deterministic,
               "require results that are the same to the bit with any thread count and from run "
               "to run (every run is: sums add fixed blocks in order; the flag lets a job script "
               "state the requirement, and the banner confirms it)");
  app.add_flag("--force", force,
               "restart even though the config now differs from the snapshot's in a key that "
               "changes the physics");
  app.add_flag("--overwrite", overwrite, "replace snapshots an earlier run left in output.dir");
  app.add_option("--progress-seconds", progress_s,
                 "seconds between plain progress lines when stdout is not a terminal")
      ->check(CLI::Range(0.0, 1e9))
      ->capture_default_str();
  app.add_option("--log", log_path, "also write the banner, progress and summary to FILE");
  app.add_option("--profile-csv", profile_csv, "film: write the final profile z,u,u_exact to FILE");
  app.add_flag("-q,--quiet", quiet, "no progress on stdout");
  app.add_flag("--print-config-doc", print_doc,
               "print docs/config.md (the key reference) and exit");
  app.set_version_flag("--version", "glacier_sph " GLACIER_VERSION " (" GLACIER_GIT_REVISION ")",
                       "print the version and the git revision built from, and exit");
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
    std::ofstream log_file;
    if (!log_path.empty()) {
      log_file.open(log_path);
      if (!log_file) throw IoError("cannot write the log file '" + log_path + "'");
    }
    std::ostream* log = log_path.empty() ? nullptr : &log_file;
    std::ostringstream banner;
    banner << "glacier_sph " << GLACIER_VERSION << " (" << GLACIER_GIT_REVISION << ")  config "
           << config_path << "  threads " << (serial ? 1 : omp_get_max_threads())
           << (deterministic ? "  deterministic (bit-identical with any thread count)" : "")
           << "\n";
    print_summary(banner, cfg, sc);
    std::cout << banner.str();
    if (log) *log << banner.str();
    if (const std::vector<DtLimit> over = exceeded_dt_limits(sc); !over.empty()) {
      const std::string what = dt_limit_message(cfg, sc, over);
      if (!allow_unstable) throw ConfigError(what + "; --allow-unstable runs it anyway");
      std::cerr << "glacier_sph: warning (--allow-unstable): " << what << "\n";
      if (log) *log << "warning (--allow-unstable): " << what << "\n";
    }
    if (dry_run) return kExitOk;

    RecorderOptions ro;
    ro.dir = cfg.string_value("output.dir");
    ro.prefix = cfg.string_value("output.prefix");
    ro.interval = cfg.real_value("output.interval");
    ro.snapshots = cfg.bool_value("output.snapshots");
    ro.diagnostics = cfg.bool_value("output.diagnostics");
    ro.overwrite = overwrite;
    ro.meta.config_text = cfg.to_ini();
    ro.meta.version = GLACIER_VERSION;
    ro.meta.git_revision = GLACIER_GIT_REVISION;
    // A restart point: the snapshot named, or the newest complete one.
    if (resume && restart_path.empty()) restart_path = newest_snapshot(ro.dir, ro.prefix);
    std::optional<RestartState> restart;
    if (!restart_path.empty()) {
      SnapshotData data = read_snapshot(restart_path);
      if (!data.meta.restart)
        throw IoError("snapshot '" + restart_path +
                      "' holds no restart state (written by glacier_sph " + data.meta.version +
                      ", before snapshots were restart points)");
      const std::vector<ConfigDifference> diffs =
          physics_differences(data.meta.config_text, cfg.to_ini());
      if (!diffs.empty()) {
        std::ostringstream os;
        os << "the config differs from the one snapshot '" << restart_path
           << "' was run with, in keys that change the physics:";
        for (const ConfigDifference& d : diffs)
          os << "\n  " << d.key << ": " << d.snapshot_value << " in the snapshot, "
             << d.current_value << " now";
        if (!force) throw ConfigError(os.str() + "\npass --force to continue with the new values");
        std::cerr << "glacier_sph: warning (--force): " << os.str() << "\n";
        if (log) *log << "warning (--force): " << os.str() << "\n";
      }
      restart = data.meta.restart;
      restore_scene(sc, std::move(data.particles), *restart);
      ro.resume = restart;
      std::ostringstream os;
      os << "restarting from " << restart_path << ": step " << restart->step
         << ", t = " << restart->time << ", " << sc.particles.size() << " particles\n";
      std::cout << os.str();
      if (log) *log << os.str();
    }
    Recorder rec(ro);
    const Solver* current = nullptr;  // the run's solver, once it has taken a step
    rec.set_restart_source([&] {
      if (current) return restart_state(sc, *current);
      Solver fresh(sc.solver);  // before the first step: the scene as built
      return restart_state(sc, fresh);
    });
    if (!restart) rec.start(sc.particles);
    install_stop_handlers();
    Progress progress(quiet, progress_s, log, sc.end_time);
    const auto t0 = std::chrono::steady_clock::now();
    SolverMemory memory;
    RunSummary sum;
    long last_step = 0;
    double last_time = 0;
    try {
      sum = run_scene(
          sc, nullptr, 0,
          [&](const Solver& s, const Particles& p, const StepStats& st) {
            const double wall =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            current = &s;
            rec.after_step(s, p, st, st.dt_limit, wall);
            last_step = s.step_count();
            last_time = s.time();
            progress.update(s, st, p.size(), wall, st.last);
            if (st.last) {
              rec.finish(s, p);
              memory = s.memory();
            }
            // SIGINT or SIGTERM: the step is done; write it and stop.
            if (g_stop_signal != 0 && !st.last) {
              rec.finish(s, p);
              std::ostringstream os;
              os << (g_stop_signal == SIGINT ? "SIGINT" : "SIGTERM")
                 << " received: stopped after step " << s.step_count() << " (t = " << s.time()
                 << ") with its snapshot "
                 << (ro.snapshots ? rec.written().back() : std::string("(snapshots off)"))
                 << " and the diagnostics written; continue with --resume";
              if (log) *log << os.str() << "\n" << std::flush;
              throw Error(os.str(), kExitInterrupted);
            }
          },
          0, restart ? &*restart : nullptr);
    } catch (const NumericalError& e) {
      // Keep what the run had: the diagnostics so far, the snapshots already
      // written, and the failing state beside them.
      std::string what = e.what();
      try {
        // An error that does not know its step failed in the step after the last one seen.
        const long step = e.step() >= 0 ? e.step() : last_step + 1;
        const double time = e.step() >= 0 ? e.time() : last_time;
        const std::string path = rec.write_failure(sc.particles, time, step);
        what += path.empty() ? "\n  no failure snapshot (output.snapshots = false)"
                             : "\n  the failing state is in " + path;
      } catch (const Error& w) {
        what += std::string("\n  the failure snapshot could not be written: ") + w.what();
      }
      if (!rec.written().empty()) what += "; the last good snapshot is " + rec.written().back();
      if (log) *log << "error: " << what << "\n" << std::flush;
      throw NumericalError(what, e.step(), e.time());  // exit code 4
    }
    std::ostringstream done;
    done << "done: " << sum.steps << " steps in " << std::fixed << std::setprecision(2)
         << sum.wall_seconds << " s (" << std::setprecision(0)
         << (sum.wall_seconds > 0 ? sum.particle_steps / sum.wall_seconds : 0)
         << " particle-steps/s), worst density error " << std::scientific << std::setprecision(3)
         << sum.worst_density_error << ", most iterations " << sum.most_iterations
         << ", steps at the iteration cap " << sum.unconverged_steps << "\n"
         << "mean iterations per step " << std::defaultfloat << std::setprecision(4)
         << (sum.steps > 0 ? double(sum.total_iterations) / sum.steps : 0.0)
         << ", mean density error " << std::scientific << std::setprecision(3)
         << sum.mean_of_mean_density_error << " (per step, averaged), peak speed " << sum.peak_speed
         << "\n"
         << (sc.solver.viscosity == ViscosityMethod::Implicit ? viscosity_line(sum) : std::string())
         << "solver memory " << std::fixed << std::setprecision(2) << memory.total() / 1048576.0
         << " MiB (grid and lists " << memory.grid / 1048576.0 << ", step "
         << memory.step / 1048576.0 << ", viscosity " << memory.viscosity / 1048576.0
         << ", correction " << memory.correction / 1048576.0 << ", clusters "
         << memory.clusters / 1048576.0 << ")\n"
         << "wrote " << rec.written().size() << " snapshots";
    if (ro.snapshots) done << " and " << rec.xmf_path();
    if (ro.diagnostics) done << (ro.snapshots ? ", " : " and ") << rec.diagnostics_path();
    done << "\n";
    if (sc.inflow)
      done << "inflow inserted " << sc.inflow->inserted() << " particles (" << sc.inflow->layers()
           << " layers, " << sc.inflow->skipped()
           << " sites left empty: a particle was in the way)\n";
    if (sc.outflow) done << "outflow removed " << sc.outflow->removed << " particles\n";
    if (sum.escaped > 0)
      done << "WARNING: " << sum.escaped << " fluid particles left the scene's region ["
           << sc.escape->lo.transpose() << "] to [" << sc.escape->hi.transpose()
           << "] and were removed (the diagnostics' removed column has them by step)\n";
    if (sc.inflow || sc.outflow)
      done << "particles at the end " << sc.particles.size() << " ("
           << sc.particles.count(Kind::Fluid) << " ice)\n";
    if (sc.name == "dam_break") {
      const DamBreakSetup d = dam_break_setup(cfg);
      done << std::defaultfloat << std::setprecision(5)
           << "dam break surge front (fluid below z = " << 0.1 * d.dam.z()
           << ") at x = " << surge_front(sc.particles, 0.1 * d.dam.z()) << "\n";
    }
    if (sc.name == "film") {
      const FilmSetup film = film_setup(cfg);
      const FilmProfile prof = measure_film(sc.particles, film);
      done << std::defaultfloat << std::setprecision(5) << "film profile (z, u, u_exact):\n";
      for (std::size_t k = 0; k < prof.z.size(); ++k)
        done << "  " << prof.z[k] << "  " << prof.u[k] << "  " << prof.u_exact[k] << "\n";
      done << "film relative L2 error " << prof.rel_l2 << "\n";
      if (!profile_csv.empty()) {
        std::ofstream out(profile_csv);
        if (!out) throw IoError("cannot write the profile file '" + profile_csv + "'");
        out << "z,u,u_exact\n" << std::setprecision(10);
        for (std::size_t k = 0; k < prof.z.size(); ++k)
          out << prof.z[k] << "," << prof.u[k] << "," << prof.u_exact[k] << "\n";
        if (!out) throw IoError("writing the profile file '" + profile_csv + "' failed");
      }
    }
    std::cout << done.str();
    if (log) *log << done.str();
    return kExitOk;
  } catch (const Error& e) {
    std::cerr << "\nglacier_sph: error: " << e.what() << "\n";
    return e.exit_code();
  } catch (const std::exception& e) {
    std::cerr << "\nglacier_sph: internal error: " << e.what() << "\n";
    return kExitInternal;
  }
}
