#include "glacier/scene/scenes.hpp"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <ostream>

#include "glacier/app/config.hpp"
#include "glacier/core/error.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/slope.hpp"

namespace glacier {

Scene make_film(const FilmSetup& f) {
  Scene sc;
  sc.name = "film";
  const real s = f.spacing;
  const real rho0 = 1;
  std::uint64_t id = 0;
  // Fluid layer centres at (k + 1/2) s, bed layer centres at -(k + 1/2) s: the
  // no-slip wall lies half a spacing below the first fluid layer, at z = 0.
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), f.width, f.width,
              f.layers, s, rho0, id);
  add_lattice(sc.particles, Kind::Boundary, Vec3(0.5 * s, 0.5 * s, (0.5 - f.bed_layers) * s),
              f.width, f.width, f.bed_layers, s, rho0, id);
  SolverParams& sp = sc.solver;
  sp.h = f.h_factor * s;
  sp.rho0 = rho0;
  sp.gravity = f.gravity;
  sp.viscosity = ViscosityMethod::Explicit;
  sp.nu = f.nu;
  sp.dt = f.dt;
  sp.periodic = {true, true, false};
  sp.domain_lo = Vec3(0, 0, 0);
  sp.domain_hi = Vec3(f.width * s, f.width * s, 0);
  sc.end_time = f.end_time;
  // The analytic surface speed; without viscosity there is none, and the
  // free-fall speed over the depth stands in.
  sc.velocity_scale =
      f.nu > 0 ? std::abs(film_velocity(f, f.depth())) : std::sqrt(f.gravity.norm() * f.depth());
  sc.length_scale = f.depth();
  sc.next_id = id;
  sc.epilogue = [f](const Particles& end, std::ostream& os, const std::string& profile_csv) {
    const FilmProfile prof = measure_film(end, f);
    os << std::defaultfloat << std::setprecision(5) << "film profile (z, u, u_exact):\n";
    for (std::size_t k = 0; k < prof.z.size(); ++k)
      os << "  " << prof.z[k] << "  " << prof.u[k] << "  " << prof.u_exact[k] << "\n";
    os << "film relative L2 error " << prof.rel_l2 << "\n";
    if (profile_csv.empty()) return;
    std::ofstream out(profile_csv);
    if (!out) throw IoError("cannot write the profile file '" + profile_csv + "'");
    out << "z,u,u_exact\n" << std::setprecision(10);
    for (std::size_t k = 0; k < prof.z.size(); ++k)
      out << prof.z[k] << "," << prof.u[k] << "," << prof.u_exact[k] << "\n";
    if (!out) throw IoError("writing the profile file '" + profile_csv + "' failed");
  };
  return sc;
}

real film_velocity(const FilmSetup& f, real z) {
  return f.gravity.x() / f.nu * (f.depth() * z - 0.5 * z * z);
}

FilmProfile measure_film(const Particles& p, const FilmSetup& f) {
  const real s = f.spacing;
  std::vector<real> zsum(f.layers, 0), usum(f.layers, 0), cnt(f.layers, 0);
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    int b = static_cast<int>(std::floor(p.x[i].z() / s));
    b = std::max(0, std::min(f.layers - 1, b));
    zsum[b] += p.x[i].z();
    usum[b] += p.v[i].x();
    cnt[b] += 1;
  }
  FilmProfile prof;
  real num = 0, den = 0;
  for (int b = 0; b < f.layers; ++b) {
    if (cnt[b] == 0) continue;
    const real z = zsum[b] / cnt[b];
    const real u = usum[b] / cnt[b];
    const real ue = film_velocity(f, z);
    prof.z.push_back(z);
    prof.u.push_back(u);
    prof.u_exact.push_back(ue);
    num += (u - ue) * (u - ue);
    den += ue * ue;
  }
  prof.rel_l2 = den > 0 ? std::sqrt(num / den) : 0;
  return prof;
}

Scene make_column(const ColumnSetup& c) {
  Scene sc;
  sc.name = "column";
  const real s = c.spacing;
  const real rho0 = 1;
  std::uint64_t id = 0;
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), c.nx, c.ny, c.nz, s, rho0,
              id);
  // Open box: a floor under the whole footprint, side walls up to 1.5 x the
  // column height.
  add_open_box(sc.particles, c.nx, c.ny, c.nz + c.nz / 2, c.wall_layers, s, rho0, id);
  SolverParams& sp = sc.solver;
  sp.h = c.h_factor * s;
  sp.rho0 = rho0;
  sp.gravity = Vec3(0, 0, -c.g);
  sp.viscosity = ViscosityMethod::Explicit;
  sp.nu = c.nu;
  sp.dt = c.dt;
  sc.end_time = c.dt * c.steps;
  sc.velocity_scale = std::sqrt(c.g * c.nz * s);
  sc.length_scale = c.nz * s;
  sc.next_id = id;
  return sc;
}

namespace {
// scene.resolution r: spacing / r, particle counts x r, time.dt / r^2.
real resolution(const Config& cfg) {
  return cfg.real_value("scene.resolution");
}
real scaled_spacing(const Config& cfg) {
  return cfg.real_value("scene.spacing") / resolution(cfg);
}
int scaled_count(const Config& cfg, const char* key) {
  return std::max(1, static_cast<int>(std::lround(cfg.int_value(key) * resolution(cfg))));
}
real scaled_dt(const Config& cfg) {
  const real r = resolution(cfg);
  return cfg.real_value("time.dt") / (r * r);
}
}  // namespace

std::array<int, 3> dam_break_counts(const DamBreakSetup& d) {
  std::array<int, 3> n{};
  for (int k = 0; k < 3; ++k)
    n[k] = std::max(0, static_cast<int>(std::lround(d.dam[k] / d.spacing)) - 1);
  return n;
}

Scene make_dam_break(const DamBreakSetup& d) {
  Scene sc;
  sc.name = "dam_break";
  const real s = d.spacing;
  const real rho0 = 1;
  std::uint64_t id = 0;
  const std::array<int, 3> n = dam_break_counts(d);
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), n[0], n[1], n[2], s, rho0,
              id);
  // The tank: its inside is [0, tank] on each axis, in whole spacings.
  std::array<int, 3> cells{};
  for (int k = 0; k < 3; ++k) cells[k] = static_cast<int>(std::lround(d.tank[k] / s));
  add_open_box(sc.particles, cells[0], cells[1], cells[2], d.wall_layers, s, rho0, id);
  SolverParams& sp = sc.solver;
  sp.h = d.h_factor * s;
  sp.rho0 = rho0;
  sp.gravity = d.gravity;
  sp.viscosity = ViscosityMethod::Explicit;
  sp.nu = d.nu;
  sp.dt = d.dt;
  sc.end_time = d.end_time;
  sc.length_scale = d.dam.z();
  sc.velocity_scale = std::sqrt(2 * d.gravity.norm() * d.dam.z());
  sc.next_id = id;
  const real front_height = 0.1 * d.dam.z();
  sc.epilogue = [front_height](const Particles& end, std::ostream& os, const std::string&) {
    os << std::defaultfloat << std::setprecision(5)
       << "dam break surge front (fluid below z = " << front_height
       << ") at x = " << surge_front(end, front_height) << "\n";
  };
  return sc;
}

real surge_front(const Particles& p, real height) {
  real front = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid && p.x[i].z() < height) front = std::max(front, p.x[i].x());
  return front;
}

DamBreakSetup dam_break_setup(const Config& cfg) {
  const RunUnits units = run_units(cfg);
  DamBreakSetup d;
  d.tank = cfg.vec3_value("tank.size");
  d.dam = cfg.vec3_value("dam.size");
  d.wall_layers = static_cast<int>(cfg.int_value("scene.wall_layers"));
  d.spacing = scaled_spacing(cfg);
  d.h_factor = cfg.real_value("kernel.h_factor");
  d.nu = units.nu;
  d.gravity = units.gravity;
  d.dt = scaled_dt(cfg);
  d.end_time = cfg.real_value("time.end");
  auto origin = [&](const char* key) { return cfg.setting(key).origin; };
  for (int k = 0; k < 3; ++k) {
    if (!(d.tank[k] > 0) || !(d.dam[k] > 0))
      throw ConfigError(origin(d.tank[k] > 0 ? "dam.size" : "tank.size") + ": " +
                        (d.tank[k] > 0 ? "dam.size" : "tank.size") +
                        " must be positive on every axis");
    if (d.dam[k] > d.tank[k])
      throw ConfigError(origin("dam.size") + ": dam.size = " + cfg.setting("dam.size").value +
                        " does not fit in tank.size = " + cfg.setting("tank.size").value);
  }
  return d;
}

RunUnits run_units(const Config& cfg) {
  RunUnits u;
  u.velocity = cfg.real_value("scales.velocity");
  u.length = cfg.real_value("scales.length");
  u.nu = cfg.real_value("physics.nu");
  u.gravity = cfg.vec3_value("physics.gravity");
  if (u.scaled()) {
    u.nu /= u.velocity * u.length;
    u.gravity *= u.length / (u.velocity * u.velocity);
  }
  return u;
}

FilmSetup film_setup(const Config& cfg) {
  const RunUnits units = run_units(cfg);
  FilmSetup f;
  f.layers = scaled_count(cfg, "scene.layers");
  f.width = scaled_count(cfg, "scene.width");
  f.bed_layers = static_cast<int>(cfg.int_value("scene.wall_layers"));
  f.spacing = scaled_spacing(cfg);
  f.h_factor = cfg.real_value("kernel.h_factor");
  f.nu = units.nu;
  f.gravity = units.gravity;
  f.dt = scaled_dt(cfg);
  f.end_time = cfg.real_value("time.end");
  return f;
}

namespace {
// A key set in the file or on the command line that the scene does not use is
// an error, like an unknown key: it would otherwise be silently ignored.
void reject_unused(const Config& cfg, const std::vector<std::string>& prefixes,
                   const std::string& why) {
  for (const auto& [key, st] : cfg.settings()) {
    if (st.origin == "default") continue;
    for (const std::string& pre : prefixes)
      if (key.compare(0, pre.size(), pre) == 0)
        throw ConfigError(st.origin + ": " + key + " = " + st.value + " is not used " + why +
                          "; remove it");
  }
}
}  // namespace

Scene make_scene(const Config& cfg) {
  Scene sc;
  const std::string type = cfg.string_value("scene.type");
  const std::vector<std::string> slope_keys = {"slope.", "walls.",  "pillar.",
                                               "ice.",   "inflow.", "outflow."};
  if (type == "obstacle_slope") {
    reject_unused(cfg, {"tank.", "dam."}, "by scene.type = obstacle_slope");
    if (resolution(cfg) != 1)
      throw ConfigError(cfg.setting("scene.resolution").origin +
                        ": scene.resolution = " + cfg.setting("scene.resolution").value +
                        " is not allowed for scene.type = obstacle_slope (its sizes are counted "
                        "in particles of diameter scene.spacing); the only value is 1");
    reject_unused(cfg, {"scene.layers", "scene.width", "scene.wall_layers"},
                  "by scene.type = obstacle_slope (its sizes are in [slope], [walls] and [ice])");
    if (cfg.string_value("slope.gravity") == "balance")
      reject_unused(cfg, {"physics.gravity"},
                    "with slope.gravity = balance (set slope.gravity = vector to give g)");
    if (cfg.string_value("slope.gravity") == "balance" && !(cfg.real_value("slope.angle") > 0))
      throw ConfigError(cfg.setting("slope.angle").origin +
                        ": slope.angle = " + cfg.setting("slope.angle").value +
                        " with slope.gravity = balance: a flat bed has no balance speed to set |g| "
                        "from; set slope.gravity = vector and give physics.gravity");
    sc = make_obstacle_slope(slope_setup(cfg));
  } else {
    reject_unused(cfg, slope_keys, "by scene.type = " + type);
    if (type != "dam_break") reject_unused(cfg, {"tank.", "dam."}, "by scene.type = " + type);
    const RunUnits units = run_units(cfg);
    if (type == "film") {
      sc = make_film(film_setup(cfg));
    } else if (type == "dam_break") {
      reject_unused(cfg, {"scene.layers", "scene.width"},
                    "by scene.type = dam_break (its sizes are tank.size and dam.size)");
      sc = make_dam_break(dam_break_setup(cfg));
    } else {
      ColumnSetup c;
      c.nx = c.ny = scaled_count(cfg, "scene.width");
      c.nz = scaled_count(cfg, "scene.layers");
      c.wall_layers = static_cast<int>(cfg.int_value("scene.wall_layers"));
      c.spacing = scaled_spacing(cfg);
      c.h_factor = cfg.real_value("kernel.h_factor");
      c.nu = units.nu;
      c.dt = scaled_dt(cfg);
      sc = make_column(c);
      sc.solver.gravity = units.gravity;
      sc.end_time = cfg.real_value("time.end");
      sc.velocity_scale = std::sqrt(sc.solver.gravity.norm() * c.nz * c.spacing);
    }
    // A wall thinner than the kernel support lets fluid see through it.
    const real support = 2 * sc.solver.h;
    const real wall = cfg.int_value("scene.wall_layers") * scaled_spacing(cfg);
    if (wall < support)
      throw ConfigError(
          cfg.setting("scene.wall_layers").origin + ": scene.wall_layers = " +
          cfg.setting("scene.wall_layers").value + " gives walls " + std::to_string(wall) +
          " thick, thinner than the kernel support 2h = " + std::to_string(support) +
          "; use at least " +
          std::to_string(static_cast<int>(std::ceil(support / scaled_spacing(cfg) - 1e-9))));
    // Particle masses follow rho0 (the slope scene builds them with it).
    const real rho0 = cfg.real_value("physics.rho0");
    for (Index i = 0; i < sc.particles.size(); ++i) {
      sc.particles.mass[i] *= rho0;
      sc.particles.rho[i] = rho0;
    }
  }
  SolverParams& sp = sc.solver;
  sp.rho0 = cfg.real_value("physics.rho0");
  const std::string visc = cfg.string_value("viscosity.method");
  sp.viscosity = visc == "explicit"   ? ViscosityMethod::Explicit
                 : visc == "implicit" ? ViscosityMethod::Implicit
                                      : ViscosityMethod::Off;
  sp.implicit.tolerance = cfg.real_value("viscosity.tolerance");
  sp.implicit.max_iterations = static_cast<int>(cfg.int_value("viscosity.max_iterations"));
  sp.implicit.warm_start = cfg.bool_value("viscosity.warm_start");
  sp.wall_velocity = cfg.string_value("physics.wall_velocity") == "mirrored"
                         ? WallVelocity::Mirrored
                         : WallVelocity::Own;
  sp.correction = cfg.bool_value("correction.enabled");
  CorrectionParams& cp = sp.correction_params;
  cp.method = cfg.string_value("correction.method") == "pbf" ? CorrectionMethod::PositionBased
                                                             : CorrectionMethod::GradientShift;
  cp.tolerance = cfg.real_value("correction.tolerance");
  cp.norm = cfg.string_value("correction.norm") == "max" ? ErrorNorm::Max : ErrorNorm::Mean;
  cp.max_tolerance = cfg.real_value("correction.max_tolerance");
  cp.min_iterations = static_cast<int>(cfg.int_value("correction.min_iterations"));
  cp.max_iterations = static_cast<int>(cfg.int_value("correction.max_iterations"));
  cp.clamp = cfg.bool_value("correction.clamp");
  cp.omega = cfg.real_value("correction.omega");
  cp.relaxation = cfg.real_value("correction.relaxation");
  cp.shift_step = cfg.real_value("correction.shift_step");
  cp.chebyshev_rho = cfg.real_value("correction.chebyshev");
  cp.denominator =
      cfg.string_value("correction.denominator") == "each" ? Denominator::Each : Denominator::First;
  cp.linearize = cfg.bool_value("correction.linearize");
  cp.linear_target = cfg.real_value("correction.linear_target");
  cp.linear_forcing = cfg.real_value("correction.linear_forcing");
  cp.linear_rounds = static_cast<int>(cfg.int_value("correction.linear_rounds"));
  cp.linear_update = cfg.string_value("correction.linear_update") == "orthomin"
                         ? LinearUpdate::Orthomin
                         : LinearUpdate::Jacobi;
  cp.shift_weight = cfg.string_value("correction.shift_weight") == "kernel" ? ShiftWeight::Kernel
                                                                            : ShiftWeight::Paper;
  sp.clusters = cfg.bool_value("clusters.enabled");
  sp.cluster_epsilon = cfg.real_value("clusters.epsilon");
  sp.fluidization = cfg.string_value("clusters.fluidization") == "any" ? FluidizationRule::Any
                                                                       : FluidizationRule::All;
  sp.skin = cfg.real_value("grid.skin");
  TimeStepping& ts = sc.time_stepping;
  ts.policy =
      cfg.string_value("time.dt_policy") == "adaptive" ? DtPolicy::Adaptive : DtPolicy::Fixed;
  ts.cfl = cfg.real_value("time.cfl");
  ts.safety = cfg.real_value("time.safety");
  ts.growth = cfg.real_value("time.dt_growth");
  ts.floor = cfg.real_value("time.dt_floor");
  ts.dt_max = sp.dt;
  sp.max_speed = cfg.real_value("watchdog.speed_factor") * sc.velocity_scale;
  sc.escape = EscapeBound::around(sc.particles, sp.periodic);
  sc.spacing = sp.h / cfg.real_value("kernel.h_factor");
  sc.particles.keep_v_prev(sp.clusters);  // only the clusters read it
  // The builders append particle by particle, which leaves up to half of every
  // field's capacity spare; the run does not need it.
  sc.particles.for_each_field([](auto& field) { field.shrink_to_fit(); });
  return sc;
}

}  // namespace glacier
