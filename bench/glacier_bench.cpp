// glacier_bench: the speed benchmark (docs/performance.md).
//   glacier_bench scene CONFIG      whole runs of a scene, no output written:
//                                   per-stage ms per step, particle-steps/s,
//                                   iterations, density errors, memory
//   glacier_bench neighbors         the neighbour search alone: bin + list
//                                   (the whole list, and the half list the
//                                   solver builds for its split passes)
//   glacier_bench snapshot FILE     the output choices on the particles of a
//                                   snapshot: bytes and write seconds for each
//                                   output.compression, output.fields all or
//                                   position + velocity, restart point or not
// The output stage is timed apart: one snapshot of the final state per run.
// Each measurement is repeated; thread counts alternate within each repeat so
// that the runs compared are measured side by side, and the speedup is the
// median of the paired ratios. Every run is one CSV row; the table printed at
// the end gives medians.
#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/run.hpp"
#include "glacier/core/error.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/scene/scenes.hpp"

using namespace glacier;

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

/// Resets the kernel's peak-resident mark (VmHWM) to the current resident set
/// (Linux >= 4.0: "5" written to /proc/self/clear_refs), so that each run's
/// peak is its own and not that of an earlier run or snapshot write in this
/// process. Returns false where that is refused.
bool reset_peak_rss() {
  std::ofstream f("/proc/self/clear_refs");
  if (!f) return false;
  f << "5" << std::flush;
  return static_cast<bool>(f);
}

/// Peak resident set since the last reset_peak_rss [bytes]: VmHWM from
/// /proc/self/status, or getrusage's peak over the process's life where that
/// is unreadable.
double peak_rss_bytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return 1024.0 * std::stod(line.substr(6));  // in kB
  }
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) * 1024.0;
}

/// Current resident set [bytes], from /proc/self/statm.
double current_rss_bytes() {
  std::ifstream in("/proc/self/statm");
  long pages = 0, resident = 0;
  in >> pages >> resident;
  return static_cast<double>(resident) * 4096.0;
}

using Row = std::map<std::string, double>;

struct Table {
  std::vector<std::string> columns;
  std::vector<std::pair<std::string, Row>> rows;  // label, values

  void write_csv(const std::string& path, const std::string& head_label) const {
    std::ofstream out(path);
    if (!out) throw IoError("cannot write the CSV file '" + path + "'");
    out << head_label;
    for (const auto& c : columns) out << "," << c;
    out << "\n" << std::setprecision(8);
    for (const auto& [label, row] : rows) {
      out << label;
      for (const auto& c : columns) {
        const auto it = row.find(c);
        out << ",";
        if (it != row.end()) out << it->second;
      }
      out << "\n";
    }
    if (!out) throw IoError("writing the CSV file '" + path + "' failed");
  }
};

std::vector<double> column(const std::vector<Row>& runs, const std::string& key) {
  std::vector<double> v;
  for (const Row& r : runs) v.push_back(r.at(key));
  return v;
}

// The median of each key for each thread count, as a table, and the speedup
// of the last thread count over the first: the median of the per-repeat
// ratios of `time_key` (runs measured side by side).
void print_medians(std::map<int, std::vector<Row>>& runs, const std::vector<int>& threads,
                   const std::vector<std::string>& keys, const std::string& time_key) {
  std::cout << std::left << std::setw(30) << "threads";
  for (int t : threads) std::cout << std::right << std::setw(14) << t;
  std::cout << "\n";
  for (const std::string& k : keys) {
    std::cout << std::left << std::setw(30) << k;
    for (int t : threads)
      std::cout << std::right << std::setw(14) << std::setprecision(4) << std::defaultfloat
                << median(column(runs[t], k));
    std::cout << "\n";
  }
  if (threads.size() < 2) return;
  const int t0 = threads.front(), t1 = threads.back();
  std::vector<double> ratios;
  for (std::size_t rep = 0; rep < runs[t0].size() && rep < runs[t1].size(); ++rep)
    ratios.push_back(runs[t0][rep].at(time_key) / runs[t1][rep].at(time_key));
  std::cout << "speedup " << t1 << " threads over " << t0
            << " (median of paired ratios): " << std::setprecision(3) << median(ratios) << "\n";
}

// ---------------------------------------------------------------- scene ---

Row run_scene_once(const Config& cfg, int threads, long max_steps) {
  omp_set_num_threads(threads);
#if defined(__GLIBC__)
  // Memory an earlier run in this process freed but the allocator kept would
  // be reused here without raising the resident size: hand it back first, so
  // that this run's growth is all its own.
  malloc_trim(0);
#endif
  const bool own_peak = reset_peak_rss();
  const double base_rss = current_rss_bytes();
  Scene sc = make_scene(cfg);
  sc.solver.exec = Exec::Parallel;
  const Index n0 = sc.particles.size();
  long list_builds = 0;  // summed over the steps (the solver counts per step)
  long rounds = 0;       // the linearized correction's rounds, likewise
  long fallbacks = 0;    // its Orthomin rounds finished with Jacobi updates, likewise
  const RunSummary s = run_scene(
      sc, nullptr, 0,
      [&](const Solver&, const Particles&, const StepStats& st) {
        list_builds += st.list_builds;
        rounds += st.correction_rounds;
        fallbacks += st.correction_fallbacks;
      },
      max_steps);
  const double steps = std::max<long>(1, s.steps);
  const double run_peak = peak_rss_bytes();
  // The output stage, timed apart from the run: one snapshot of the final
  // state (HDF5, temporary name, flush, rename), into the system's temp folder.
  const std::string snap = (std::filesystem::temp_directory_path() /
                            ("glacier_bench_" + std::to_string(getpid()) + ".h5"))
                               .string();
  SnapshotMeta meta;
  meta.config_text = cfg.to_ini();
  meta.time = s.time;
  meta.step = s.steps;
  const auto w0 = std::chrono::steady_clock::now();
  write_snapshot(snap, sc.particles, meta);
  const double output_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  std::filesystem::remove(snap);
  const double output_peak = peak_rss_bytes();
  Row r;
  r["threads"] = threads;
  r["particles"] = n0;
  r["fluid"] = sc.particles.count(Kind::Fluid);
  r["steps"] = s.steps;
  r["sim_time"] = s.time;
  r["wall_s"] = s.wall_seconds;
  r["particle_steps_per_s"] = s.particle_steps / s.wall_seconds;
  r["fluid_particle_steps_per_s"] = s.fluid_particle_steps / s.wall_seconds;
  r["ms_per_step"] = 1e3 * s.wall_seconds / steps;
  r["grid_ms"] = 1e3 * s.times.grid / steps;
  r["viscosity_ms"] = 1e3 * s.times.viscosity / steps;
  r["correction_ms"] = 1e3 * s.times.correction / steps;
  r["correction_ms_per_iteration"] =
      s.total_iterations > 0 ? 1e3 * s.times.correction / s.total_iterations : 0;
  r["clusters_ms"] = 1e3 * s.times.clusters / steps;
  r["other_ms"] = 1e3 * s.times.other / steps;
  r["output_ms_per_snapshot"] = 1e3 * output_s;
  // Peak resident bytes above the resident size before the scene was built,
  // per particle at the start: during the run, and with the snapshot write.
  // Without a resettable peak the process's lifetime peak is all there is.
  r["peak_rss_bytes"] = run_peak;
  r["rss_bytes_per_particle"] = (run_peak - base_rss) / n0;
  r["rss_with_output_bytes_per_particle"] = (output_peak - base_rss) / n0;
  r["rss_peak_is_per_run"] = own_peak ? 1 : 0;
  r["iterations_per_step"] = s.total_iterations / steps;
  r["list_builds_per_step"] = static_cast<double>(list_builds) / steps;
  r["correction_rounds_per_step"] = static_cast<double>(rounds) / steps;
  r["correction_fallbacks_per_step"] = static_cast<double>(fallbacks) / steps;
  r["max_density_error"] = s.worst_density_error;
  r["mean_density_error"] = s.mean_of_mean_density_error;
  r["steps_at_cap"] = s.unconverged_steps;
  return r;
}

int bench_scene(const std::string& path, const std::vector<std::string>& sets,
                const std::vector<int>& threads, int repeats, long max_steps, double end,
                const std::string& csv) {
  std::vector<std::string> all = sets;
  all.push_back("output.snapshots=false");
  all.push_back("output.diagnostics=false");
  if (end > 0) all.push_back("time.end=" + std::to_string(end));
  const Config cfg = load_config(path, all);
  std::map<int, std::vector<Row>> runs;
  Table table;
  for (int rep = 0; rep < repeats; ++rep) {
    for (int t : threads) {
      Row r = run_scene_once(cfg, t, max_steps);
      r["repeat"] = rep;
      std::cerr << "  repeat " << rep << ", " << t << " thread(s): " << std::fixed
                << std::setprecision(2) << r["wall_s"] << " s, " << std::scientific
                << std::setprecision(3) << r["fluid_particle_steps_per_s"]
                << " fluid particle-steps/s\n";
      runs[t].push_back(r);
      table.rows.emplace_back(path, r);
    }
  }
  table.columns = {"repeat",
                   "threads",
                   "particles",
                   "fluid",
                   "steps",
                   "sim_time",
                   "wall_s",
                   "particle_steps_per_s",
                   "fluid_particle_steps_per_s",
                   "ms_per_step",
                   "grid_ms",
                   "viscosity_ms",
                   "correction_ms",
                   "correction_ms_per_iteration",
                   "clusters_ms",
                   "other_ms",
                   "output_ms_per_snapshot",
                   "iterations_per_step",
                   "list_builds_per_step",
                   "max_density_error",
                   "mean_density_error",
                   "steps_at_cap",
                   "peak_rss_bytes",
                   "rss_bytes_per_particle",
                   "rss_with_output_bytes_per_particle",
                   "rss_peak_is_per_run",
                   "correction_rounds_per_step",
                   "correction_fallbacks_per_step"};
  if (!csv.empty()) table.write_csv(csv, "config");

  const Row& any = runs.begin()->second.front();
  std::cout << "scene " << path << ": " << static_cast<long>(any.at("particles")) << " particles ("
            << static_cast<long>(any.at("fluid")) << " fluid), "
            << static_cast<long>(any.at("steps")) << " steps to t = " << any.at("sim_time")
            << ", medians of " << repeats << " runs\n";
  print_medians(
      runs, threads,
      {"wall_s", "fluid_particle_steps_per_s", "particle_steps_per_s", "ms_per_step", "grid_ms",
       "viscosity_ms", "correction_ms", "correction_ms_per_iteration", "clusters_ms", "other_ms",
       "output_ms_per_snapshot", "iterations_per_step", "list_builds_per_step",
       "correction_rounds_per_step", "correction_fallbacks_per_step", "max_density_error",
       "mean_density_error", "rss_bytes_per_particle", "rss_with_output_bytes_per_particle"},
      "wall_s");
  return kExitOk;
}

// ------------------------------------------------------------ neighbors ---

int bench_neighbors(long n, double neighbours, const std::vector<int>& threads, int repeats,
                    const std::string& csv) {
  // A jittered cubic lattice of spacing 1 (fluid at rest is close to one),
  // search radius r with (4/3) pi r^3 = the neighbours wanted.
  const int side = static_cast<int>(std::ceil(std::cbrt(static_cast<double>(n))));
  std::vector<Vec3> x;
  x.reserve(static_cast<std::size_t>(n));
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<real> jitter(-0.1, 0.1);
  for (int k = 0; k < side && static_cast<long>(x.size()) < n; ++k)
    for (int j = 0; j < side && static_cast<long>(x.size()) < n; ++j)
      for (int i = 0; i < side && static_cast<long>(x.size()) < n; ++i) {
        // One draw per statement: the order of a call's arguments is unspecified.
        const real dz = jitter(rng), dy = jitter(rng), dx = jitter(rng);
        x.emplace_back(i + dx, j + dy, k + dz);
      }
  // Shuffle once: the first binning starts from no order, as after a restart.
  std::shuffle(x.begin(), x.end(), rng);
  // The radius for the mean wanted: the lattice's surface particles have
  // fewer neighbours, so the estimate from the density is corrected twice by
  // the count found.
  GridSpec spec;
  spec.radius = std::cbrt(3 * neighbours / (4 * M_PI));
  for (int pass = 0; pass < 2; ++pass) {
    NeighborGrid g(spec);
    NeighborList l;
    std::vector<Vec3> y = x;
    g.build(y, Exec::Parallel);
    g.build_list(y, l, Exec::Parallel);
    const double mean = static_cast<double>(l.pairs()) / y.size();
    spec.radius *= std::cbrt(neighbours / mean);
  }
  std::map<int, std::vector<Row>> runs;
  Table table;
  for (int rep = 0; rep < repeats; ++rep) {
    for (int t : threads) {
      omp_set_num_threads(t);
      NeighborGrid grid(spec);
      NeighborList nl;
      std::vector<Vec3> y = x;
      // Binning and reordering once puts the particles in cell order, as the
      // solver keeps them; the timed pass then bins and searches that state.
      grid.build(y, Exec::Parallel);
      std::vector<Vec3> sorted(y.size());
      for (std::size_t m = 0; m < y.size(); ++m) sorted[m] = y[grid.cell_order()[m]];
      y.swap(sorted);
      const auto t0 = std::chrono::steady_clock::now();
      grid.build(y, Exec::Parallel);
      const auto t1 = std::chrono::steady_clock::now();
      grid.build_list(y, nl, Exec::Parallel);
      const auto t2 = std::chrono::steady_clock::now();
      Row r;
      r["repeat"] = rep;
      r["threads"] = t;
      r["particles"] = static_cast<double>(y.size());
      r["radius"] = spec.radius;
      r["mean_neighbours"] = static_cast<double>(nl.pairs()) / y.size();
      r["build_us_per_particle"] = 1e6 * std::chrono::duration<double>(t1 - t0).count() / y.size();
      r["query_us_per_particle"] = 1e6 * std::chrono::duration<double>(t2 - t1).count() / y.size();
      r["total_us_per_particle"] = r["build_us_per_particle"] + r["query_us_per_particle"];
      // The half list of the same state (ListSplit::half), every particle
      // fluid: the grid binned by kind, each pair found and held once, by
      // the particle it is forward of, as the solver's split passes read it.
      const std::vector<Kind> kind(y.size(), Kind::Fluid);
      NeighborGrid half_grid(spec);
      NeighborList half;
      half_grid.build(y, Exec::Parallel, &kind);  // warm, as the whole list's grid is
      const auto t3 = std::chrono::steady_clock::now();
      half_grid.build(y, Exec::Parallel, &kind);
      const auto t4 = std::chrono::steady_clock::now();
      half_grid.build_list(y, half, Exec::Parallel, &kind, true, true);
      const auto t5 = std::chrono::steady_clock::now();
      r["half_entries_per_particle"] = static_cast<double>(half.pairs()) / y.size();
      r["half_build_us_per_particle"] =
          1e6 * std::chrono::duration<double>(t4 - t3).count() / y.size();
      r["half_query_us_per_particle"] =
          1e6 * std::chrono::duration<double>(t5 - t4).count() / y.size();
      r["half_total_us_per_particle"] =
          r["half_build_us_per_particle"] + r["half_query_us_per_particle"];
      runs[t].push_back(r);
      table.rows.emplace_back("neighbors", r);
    }
  }
  table.columns = {"repeat",
                   "threads",
                   "particles",
                   "radius",
                   "mean_neighbours",
                   "build_us_per_particle",
                   "query_us_per_particle",
                   "total_us_per_particle",
                   "half_entries_per_particle",
                   "half_build_us_per_particle",
                   "half_query_us_per_particle",
                   "half_total_us_per_particle"};
  if (!csv.empty()) table.write_csv(csv, "bench");
  const Row& any = runs.begin()->second.front();
  std::cout << "neighbour search: " << static_cast<long>(any.at("particles")) << " particles, "
            << std::setprecision(3) << any.at("mean_neighbours")
            << " neighbours each on average, medians of " << repeats << " runs\n";
  print_medians(runs, threads,
                {"build_us_per_particle", "query_us_per_particle", "total_us_per_particle",
                 "half_entries_per_particle", "half_total_us_per_particle"},
                "total_us_per_particle");
  return kExitOk;
}

// The output choices (output.compression, output.compress_above,
// output.fields, output.restart_every) on the particles of one snapshot: each
// layout written `repeats` times in turn (side by side), its bytes, and the
// median write and read seconds.
int bench_snapshot(const std::string& file, int repeats, const std::string& csv) {
  const SnapshotData data = read_snapshot(file);
  const Particles& p = data.particles;
  struct Layout {
    std::string name;
    int compression;
    long above;
    bool slim, restart;
  };
  const long never = std::numeric_limits<long>::max();
  const std::vector<Layout> layouts{
      {"contiguous, all, restart point", 0, never, false, true},
      {"gzip 1 (default), all, restart point", 1, 4096, false, true},
      {"gzip 4, all, restart point", 4, 4096, false, true},
      {"gzip 9, all, restart point", 9, 4096, false, true},
      {"contiguous, position+velocity", 0, never, true, false},
      {"gzip 1, position+velocity", 1, 4096, true, false},
      {"gzip 1, position+velocity, restart point", 1, 4096, true, true},
  };
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("glacier_bench_snapshot_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  std::map<std::string, std::vector<double>> write_s, read_s;
  std::map<std::string, double> bytes;
  Table table;
  table.columns = {"repeat", "layout", "bytes", "write_s", "read_s"};
  for (int rep = 0; rep < repeats; ++rep)
    for (std::size_t k = 0; k < layouts.size(); ++k) {
      const Layout& l = layouts[k];
      SnapshotMeta meta = data.meta;
      meta.layout.compression = l.compression;
      meta.layout.compress_above = l.above;
      if (l.slim) meta.layout.fields = {"velocity"};
      if (!l.restart) meta.restart.reset();
      else if (!meta.restart) meta.restart = RestartState{};
      const std::string path = (dir / ("layout" + std::to_string(k) + ".h5")).string();
      const auto t0 = std::chrono::steady_clock::now();
      write_snapshot(path, p, meta);
      const auto t1 = std::chrono::steady_clock::now();
      double rs = 0;
      if (l.restart) {
        const auto r0 = std::chrono::steady_clock::now();
        const SnapshotData back = read_snapshot(path);
        rs = std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
        if (back.particles.size() != p.size()) throw std::logic_error("snapshot read back short");
      }
      const double ws = std::chrono::duration<double>(t1 - t0).count();
      write_s[l.name].push_back(ws);
      read_s[l.name].push_back(rs);
      bytes[l.name] = static_cast<double>(std::filesystem::file_size(path));
      Row r{{"repeat", rep}, {"layout", static_cast<double>(k)}, {"bytes", bytes[l.name]},
            {"write_s", ws}, {"read_s", rs}};
      table.rows.emplace_back("snapshot", r);
    }
  std::filesystem::remove_all(dir);
  if (!csv.empty()) table.write_csv(csv, "bench");
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  const double base = bytes[layouts[1].name];
  const double base_w = median(write_s[layouts[1].name]);
  std::cout << "snapshot output: " << p.size() << " particles of " << file << ", medians of "
            << repeats << " writes\n"
            << "| layout | bytes | bytes per particle | of the default | write s | of the default "
               "| read s |\n| --- | --- | --- | --- | --- | --- | --- |\n";
  for (const Layout& l : layouts) {
    const double w = median(write_s[l.name]);
    std::cout << "| " << l.name << " | " << static_cast<long>(bytes[l.name]) << " | "
              << std::fixed << std::setprecision(1) << bytes[l.name] / std::max<Index>(1, p.size())
              << " | " << std::setprecision(2) << bytes[l.name] / base << " | "
              << std::setprecision(4) << w << " | " << std::setprecision(2) << w / base_w << " | ";
    if (l.restart) std::cout << std::setprecision(4) << median(read_s[l.name]);
    else std::cout << "-";
    std::cout << " |\n" << std::defaultfloat;
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  glacier::configure_allocator();
  CLI::App app{"glacier_bench -- the speed benchmark of glacier_sph (docs/performance.md)"};
  app.require_subcommand(1);
  app.fallthrough();  // --threads, --repeats and --csv may follow the subcommand
  std::vector<int> threads{1, 2};
  int repeats = 3;
  std::string csv;
  app.add_option("--threads", threads, "thread counts, measured side by side in each repeat")
      ->capture_default_str();
  app.add_option("--repeats", repeats, "runs of each thread count (medians are reported)")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  app.add_option("--csv", csv, "write one row per run to FILE");

  auto* scene = app.add_subcommand("scene", "whole runs of a scene, no output written");
  std::string config;
  std::vector<std::string> sets;
  long max_steps = 0;
  double end = 0;
  scene->add_option("config", config, "scene file (INI)")->required();
  scene->add_option("--set", sets, "override a key: --set section.key=value (repeatable)");
  scene->add_option("--steps", max_steps, "stop after this many steps (0: run to time.end)")
      ->check(CLI::Range(0L, 1000000000L));
  scene->add_option("--end", end, "simulated end time (overrides time.end)")
      ->check(CLI::Range(0.0, 1e30));

  auto* nb = app.add_subcommand(
      "neighbors",
      "the neighbour search alone: bin + list (whole, then half as the solver builds)");
  long particles = 64000;
  double neighbours = 30;
  nb->add_option("--particles", particles, "particles on a jittered lattice")
      ->check(CLI::Range(1L, 100000000L))
      ->capture_default_str();
  nb->add_option("--neighbours", neighbours, "mean neighbours within the search radius")
      ->check(CLI::Range(1.0, 1000.0))
      ->capture_default_str();

  auto* snap = app.add_subcommand(
      "snapshot", "the output choices on a snapshot's particles: bytes, write and read seconds");
  std::string snapshot_file;
  snap->add_option("file", snapshot_file, "a snapshot (its particles are written again)")
      ->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitUsage;
  }
  for (int t : threads)
    if (t < 1) {
      std::cerr << "glacier_bench: error: --threads takes counts of at least 1\n";
      return kExitUsage;
    }
  try {
    if (*scene) return bench_scene(config, sets, threads, repeats, max_steps, end, csv);
    if (*snap) return bench_snapshot(snapshot_file, repeats, csv);
    return bench_neighbors(particles, neighbours, threads, repeats, csv);
  } catch (const Error& e) {
    std::cerr << "glacier_bench: error: " << e.what() << "\n";
    return e.exit_code();
  } catch (const std::exception& e) {
    std::cerr << "glacier_bench: internal error: " << e.what() << "\n";
    return kExitInternal;
  }
}
