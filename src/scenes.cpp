#include "glacier/scene/scenes.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <memory>
#include <ostream>
#include <sstream>

#include "glacier/app/config.hpp"
#include "glacier/core/error.hpp"
#include "glacier/core/expression.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/scene/lattice.hpp"
#include "glacier/scene/scene_params.hpp"

namespace glacier {

namespace {
// Masses and densities of particles built at unit density, scaled to rho0.
void scale_density(Particles& p, real rho0) {
  for (Index i = 0; i < p.size(); ++i) {
    p.mass[i] *= rho0;
    p.rho[i] = rho0;
  }
}
}  // namespace

real stokes_slab_deformation(const FilmSetup& f, const SolverParams& sp, real z) {
  // Stokes regime: the shear stress at height z is tau = rho0 g_x (H - z).
  const RheologyParams& r = sp.rheology;
  const real H = f.depth();
  const real load = sp.rho0 * std::abs(sp.gravity.x());
  real u = 0;
  if (r.law == RheologyLaw::Glen)
    u = 2 * r.A / (r.n + 1) * std::pow(load, r.n) *
        (std::pow(H, r.n + 1) - std::pow(H - z, r.n + 1));
  else if (r.viscosity > 0)
    u = load / r.viscosity * (H * z - real(0.5) * z * z);
  return sp.gravity.x() < 0 ? -u : u;
}

real FilmSetup::bed_height(real x) const {
  if (amplitude == 0) return 0;
  return amplitude * std::sin(2 * kPi * x / extent_x());
}

namespace {
// The film in columns over an undulating bed (docs/model.md §2.5): column ix,
// centred at x = (ix + 1/2) s, holds n = round(H(x) / s) particles between its
// bed z_b(x) and the surface z = depth. Counted from the top, layer k is
// t_k = s + c k thick, c such that the layers fill H(x): every column's top
// particle sits s/2 under the surface, so the free surface's pressure is taken
// at one depth everywhere. A particle's volume is s^2 t_k. The bed under the
// column continues with the bottom layer's thickness, so that the no-slip
// surface lies midway between the two (as on the flat bed).
std::uint64_t add_columns(Particles& p, const FilmSetup& f) {
  const real s = f.spacing;
  std::uint64_t id = 0;
  struct Column {
    real x, zb, c;
    int n;
  };
  std::vector<Column> cols;
  for (int ix = 0; ix < f.columns(); ++ix) {
    const real x = (ix + real(0.5)) * s;
    const real zb = f.bed_height(x);
    const real H = f.depth() - zb;
    const int n = std::max(2, static_cast<int>(std::lround(H / s)));
    cols.push_back({x, zb, 2 * (H - n * s) / (n * (n - 1)), n});
  }
  for (const Column& c : cols)
    for (int iy = 0; iy < f.width; ++iy) {
      real top = f.depth();
      for (int k = 0; k < c.n; ++k) {
        const real t = s + c.c * k;
        p.add(Kind::Fluid, Vec3(c.x, (iy + real(0.5)) * s, top - real(0.5) * t), s * s * t, 1,
              id++);
        top -= t;
      }
    }
  const std::uint64_t bed_first = id;
  for (const Column& c : cols) {
    const real t = s + c.c * (c.n - 1);
    for (int iy = 0; iy < f.width; ++iy)
      for (int k = 0; k < f.bed_layers; ++k)
        p.add(Kind::Boundary, Vec3(c.x, (iy + real(0.5)) * s, c.zb - (k + real(0.5)) * t),
              s * s * t, 1, id++);
  }
  return bed_first;
}
}  // namespace

Scene make_film(const FilmSetup& f, const SolverParams& params, real end_time) {
  Scene sc;
  sc.name = "film";
  const real s = f.spacing;
  std::uint64_t id = 0;
  std::uint64_t bed_first = 0;
  if (f.length > 0) {
    bed_first = add_columns(sc.particles, f);
    id = static_cast<std::uint64_t>(sc.particles.size());
  } else {
    // Fluid layer centres at (k + 1/2) s, bed layer centres at -(k + 1/2) s: the
    // no-slip wall lies half a spacing below the first fluid layer, at z = 0.
    add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), f.width, f.width,
                f.layers, s, 1, id);
    bed_first = id;
    add_lattice(sc.particles, Kind::Boundary, Vec3(0.5 * s, 0.5 * s, (0.5 - f.bed_layers) * s),
                f.width, f.width, f.bed_layers, s, 1, id);
  }
  scale_density(sc.particles, params.rho0);
  sc.solver = params;
  SolverParams& sp = sc.solver;
  sp.periodic = {true, true, false};
  sp.domain_lo = Vec3(0, 0, 0);
  sp.domain_hi = Vec3(f.extent_x(), f.width * s, 0);
  // The flat bed's interface, half a spacing below the first fluid layer.
  if (f.length == 0) sp.wall_planes = {{Vec3::Zero(), Vec3(0, 0, 1)}};
  sp.friction.bed_id_begin = bed_first;
  sp.friction.bed_id_end = id;
  sp.friction.spacing = s;
  sc.end_time = end_time;
  // The analytic surface speed; without viscosity there is none, and the
  // free-fall speed over the depth stands in.
  const bool flows = sp.nu > 0 || sp.friction.on() || sp.regime == Regime::Stokes;
  sc.velocity_scale =
      flows ? std::abs(film_velocity(f, sp, f.depth())) : std::sqrt(sp.gravity.norm() * f.depth());
  // The Stokes solve's first viscosity, where the ice starts at rest: at the
  // mean shear of the analytic profile.
  if (sp.regime == Regime::Stokes) {
    // A slab with no down-slope gravity does not move: its scale is the
    // speed the whole of |g| would drive down a slope.
    if (!(sc.velocity_scale > 0)) {
      SolverParams tilted = sp;
      tilted.gravity = Vec3(sp.gravity.norm(), 0, 0);
      sc.velocity_scale = std::abs(stokes_slab_deformation(f, tilted, f.depth()));
    }
    sp.stokes.initial_rate = sc.velocity_scale / f.depth();
    sp.stokes.velocity_scale = sc.velocity_scale;
    sp.stokes.spacing = s;
  }
  sc.length_scale = f.depth();
  sc.thickness = f.depth();
  sc.thickness_max = f.max_thickness();
  sc.spacing = s;
  sc.next_id = id;
  if (f.amplitude > 0 || !sp.friction.uniform()) {
    // No slab solution: the surface velocity along x is the measure.
    sc.epilogue = [f](const Particles& end, std::ostream& os, const std::string& profile_csv) {
      const SurfaceProfile prof = measure_surface(end, f);
      os << std::defaultfloat << std::setprecision(5) << "surface velocity (x, u, w):\n";
      for (std::size_t k = 0; k < prof.x.size(); ++k)
        os << "  " << prof.x[k] << "  " << prof.u[k] << "  " << prof.w[k] << "\n";
      os << "surface velocity mean " << prof.mean << ", min " << prof.min << ", max " << prof.max
         << "\n";
      if (profile_csv.empty()) return;
      std::ofstream out(profile_csv);
      if (!out) throw IoError("cannot write the profile file '" + profile_csv + "'");
      out << "x,u_surface,w_surface\n" << std::setprecision(10);
      for (std::size_t k = 0; k < prof.x.size(); ++k)
        out << prof.x[k] << "," << prof.u[k] << "," << prof.w[k] << "\n";
      if (!out) throw IoError("writing the profile file '" + profile_csv + "' failed");
    };
    sc.measures = [f](const Particles& end) {
      const SurfaceProfile prof = measure_surface(end, f);
      return std::vector<SceneMeasure>{{"surface_speed_mean", prof.mean},
                                       {"surface_speed_min", prof.min},
                                       {"surface_speed_max", prof.max}};
    };
    return sc;
  }
  sc.epilogue = [f, sp](const Particles& end, std::ostream& os, const std::string& profile_csv) {
    const FilmProfile prof = measure_film(end, f, sp);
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
  sc.measures = [f, sp](const Particles& end) {
    const FilmProfile prof = measure_film(end, f, sp);
    std::vector<SceneMeasure> m{{"film_rel_l2", prof.rel_l2}};
    if (!prof.u.empty()) {
      m.push_back({"surface_speed", prof.u.back()});
      m.push_back({"surface_speed_exact", prof.u_exact.back()});
    }
    return m;
  };
  return sc;
}

real film_velocity(const FilmSetup& f, const SolverParams& sp, real z) {
  auto deformation = [&](real zz) {
    if (sp.regime == Regime::Stokes) return stokes_slab_deformation(f, sp, zz);
    return sp.nu > 0 ? sp.gravity.x() / sp.nu * (f.depth() * zz - 0.5 * zz * zz) : real(0);
  };
  if (!sp.friction.on()) return deformation(z);
  // The law grips the basal layer, half a spacing above the bed surface: it
  // moves at the sliding speed, and the deformation profile is counted from it.
  return film_sliding_speed(f, sp) + deformation(z) - deformation(real(0.5) * f.spacing);
}

real film_sliding_speed(const FilmSetup& f, const SolverParams& sp) {
  const real gx = sp.gravity.x();
  if (!sp.friction.on() || gx == 0) return 0;
  const real u = steady_sliding_speed(sp.friction, sp.rho0, std::abs(gx), f.depth());
  return gx > 0 ? u : -u;
}

FilmProfile measure_film(const Particles& p, const FilmSetup& f, const SolverParams& sp) {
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
    const real ue = film_velocity(f, sp, z);
    prof.z.push_back(z);
    prof.u.push_back(u);
    prof.u_exact.push_back(ue);
    num += (u - ue) * (u - ue);
    den += ue * ue;
  }
  prof.rel_l2 = den > 0 ? std::sqrt(num / den) : 0;
  return prof;
}

SurfaceProfile measure_surface(const Particles& p, const FilmSetup& f) {
  const real s = f.spacing;
  const int nx = f.columns();
  auto column = [&](real x) {
    const int b = static_cast<int>(std::floor(x / s));
    return ((b % nx) + nx) % nx;
  };
  std::vector<real> top(nx, -std::numeric_limits<real>::infinity());
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid)
      top[column(p.x[i].x())] = std::max(top[column(p.x[i].x())], p.x[i].z());
  std::vector<real> u(nx, 0), w(nx, 0), cnt(nx, 0);
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    const int b = column(p.x[i].x());
    if (p.x[i].z() < top[b] - real(0.5) * s) continue;
    u[b] += p.v[i].x();
    w[b] += p.v[i].z();
    cnt[b] += 1;
  }
  SurfaceProfile prof;
  for (int b = 0; b < nx; ++b) {
    if (cnt[b] == 0) continue;
    prof.x.push_back((b + real(0.5)) * s);
    prof.u.push_back(u[b] / cnt[b]);
    prof.w.push_back(w[b] / cnt[b]);
  }
  if (prof.u.empty()) return prof;
  prof.min = *std::min_element(prof.u.begin(), prof.u.end());
  prof.max = *std::max_element(prof.u.begin(), prof.u.end());
  for (real v : prof.u) prof.mean += v;
  prof.mean /= static_cast<real>(prof.u.size());
  return prof;
}

Scene make_column(const ColumnSetup& c, const SolverParams& params, real end_time) {
  Scene sc;
  sc.name = "column";
  const real s = c.spacing;
  std::uint64_t id = 0;
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), c.nx, c.ny, c.nz, s, 1,
              id);
  // Open box: a floor under the whole footprint, side walls up to 1.5 x the
  // column height.
  add_open_box(sc.particles, c.nx, c.ny, c.nz + c.nz / 2, c.wall_layers, s, 1, id);
  scale_density(sc.particles, params.rho0);
  sc.solver = params;
  // The box's interfaces, half a spacing outside the fluid's outer layers.
  const real lx = c.nx * s, ly = c.ny * s;
  sc.solver.wall_planes = {{Vec3::Zero(), Vec3(0, 0, 1)},
                           {Vec3::Zero(), Vec3(1, 0, 0)},
                           {Vec3(lx, 0, 0), Vec3(-1, 0, 0)},
                           {Vec3::Zero(), Vec3(0, 1, 0)},
                           {Vec3(0, ly, 0), Vec3(0, -1, 0)}};
  sc.end_time = end_time;
  sc.velocity_scale = std::sqrt(sc.solver.gravity.norm() * c.nz * s);
  sc.length_scale = c.nz * s;
  sc.spacing = s;
  sc.next_id = id;
  return sc;
}

std::array<int, 3> dam_break_counts(const DamBreakSetup& d) {
  std::array<int, 3> n{};
  const int gap = d.periodic_y ? 0 : 1;  // periodic_y: the block fills [0, size]
  for (int k = 0; k < 3; ++k)
    n[k] = std::max(0, static_cast<int>(std::lround(d.dam[k] / d.spacing)) - gap);
  return n;
}

Scene make_dam_break(const DamBreakSetup& d, const SolverParams& params, real end_time) {
  Scene sc;
  sc.name = "dam_break";
  const real s = d.spacing;
  std::uint64_t id = 0;
  const std::array<int, 3> n = dam_break_counts(d);
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), n[0], n[1], n[2], s, 1,
              id);
  // The tank: its inside is [0, tank] on each axis, in whole spacings.
  std::array<int, 3> cells{};
  for (int k = 0; k < 3; ++k) cells[k] = static_cast<int>(std::lround(d.tank[k] / s));
  add_open_box(sc.particles, cells[0], cells[1], cells[2], d.wall_layers, s, 1, id,
               !d.periodic_y);
  scale_density(sc.particles, params.rho0);
  sc.solver = params;
  if (d.periodic_y) {
    sc.solver.periodic = {false, true, false};
    sc.solver.domain_lo = Vec3::Zero();
    sc.solver.domain_hi = Vec3(0, cells[1] * s, 0);
  }
  sc.end_time = end_time;
  sc.length_scale = d.dam.z();
  sc.velocity_scale = std::sqrt(2 * sc.solver.gravity.norm() * d.dam.z());
  sc.spacing = s;
  sc.next_id = id;
  const real front_height = 0.1 * d.dam.z();
  sc.epilogue = [front_height](const Particles& end, std::ostream& os, const std::string&) {
    os << std::defaultfloat << std::setprecision(5)
       << "dam break surge front (fluid below z = " << front_height
       << ") at x = " << surge_front(end, front_height) << "\n";
  };
  sc.measures = [front_height](const Particles& end) {
    return std::vector<SceneMeasure>{{"surge_front", surge_front(end, front_height)}};
  };
  return sc;
}

real surge_front(const Particles& p, real height) {
  real front = 0;
  for (Index i = 0; i < p.size(); ++i)
    if (p.kind[i] == Kind::Fluid && p.x[i].z() < height) front = std::max(front, p.x[i].x());
  return front;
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

namespace {
enum class SceneType { Film, Column, ObstacleSlope, DamBreak };

// scene.resolution r: spacing / r, particle counts x r, time.dt / r^2.
real resolution(const Config& cfg) {
  return cfg.real_value("scene.resolution");
}
int scaled_count(const Config& cfg, const char* key) {
  return std::max(1, static_cast<int>(std::lround(cfg.int_value(key) * resolution(cfg))));
}
int int_value(const Config& cfg, const char* key) {
  return static_cast<int>(cfg.int_value(key));
}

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

// The keys the scene type rules out, and the values it cannot take.
void check_scene_keys(const Config& cfg, SceneType type) {
  const std::string by = "by scene.type = " + cfg.string_value("scene.type");
  if (type != SceneType::ObstacleSlope)
    reject_unused(cfg, {"slope.", "walls.", "pillar.", "ice.", "inflow.", "outflow."}, by);
  if (type != SceneType::DamBreak) reject_unused(cfg, {"tank.", "dam."}, by);
  if (type != SceneType::Film) reject_unused(cfg, {"bed."}, by);
  if (type == SceneType::DamBreak)
    reject_unused(cfg, {"scene.layers", "scene.width"},
                  by + " (its sizes are tank.size and dam.size)");
  if (type != SceneType::ObstacleSlope) return;
  if (resolution(cfg) != 1)
    throw ConfigError(cfg.setting("scene.resolution").origin +
                      ": scene.resolution = " + cfg.setting("scene.resolution").value +
                      " is not allowed for scene.type = obstacle_slope (its sizes are counted "
                      "in particles of diameter scene.spacing); the only value is 1");
  reject_unused(cfg, {"scene.layers", "scene.width", "scene.wall_layers"},
                by + " (its sizes are in [slope], [walls] and [ice])");
}

// slope.gravity, checked: balance and froude take no physics.gravity, only
// froude takes slope.froude, and balance needs a tilted bed.
SlopeGravity slope_gravity(const Config& cfg) {
  const SlopeGravity g =
      cfg.choice<SlopeGravity>("slope.gravity", {{"balance", SlopeGravity::Balance},
                                                 {"froude", SlopeGravity::Froude},
                                                 {"vector", SlopeGravity::Vector}});
  if (g != SlopeGravity::Vector)
    reject_unused(cfg, {"physics.gravity"},
                  "with slope.gravity = " + cfg.string_value("slope.gravity") +
                      " (set slope.gravity = vector to give g)");
  if (g != SlopeGravity::Froude)
    reject_unused(cfg, {"slope.froude"}, "without slope.gravity = froude");
  if (g == SlopeGravity::Balance && !(cfg.real_value("slope.angle") > 0))
    throw ConfigError(cfg.setting("slope.angle").origin +
                      ": slope.angle = " + cfg.setting("slope.angle").value +
                      " with slope.gravity = balance: a flat bed has no balance speed to set |g| "
                      "from; set slope.gravity = vector and give physics.gravity");
  return g;
}

// A wall of the film, the column or the dam break thinner than the kernel
// support lets fluid see through it.
void check_wall(const Config& cfg, real spacing, real h) {
  const real support = CubicSpline(h).support();
  const real wall = cfg.int_value("scene.wall_layers") * spacing;
  if (wall < support)
    throw ConfigError(cfg.setting("scene.wall_layers").origin +
                      ": scene.wall_layers = " + cfg.setting("scene.wall_layers").value +
                      " gives walls " + std::to_string(wall) +
                      " thick, thinner than the kernel support 2h = " + std::to_string(support) +
                      "; use at least " +
                      std::to_string(static_cast<int>(std::ceil(support / spacing - 1e-9))));
}

DamBreakSetup dam_break_geometry(const Config& cfg, real spacing) {
  DamBreakSetup d;
  d.tank = cfg.vec3_value("tank.size");
  d.dam = cfg.vec3_value("dam.size");
  d.wall_layers = int_value(cfg, "scene.wall_layers");
  d.spacing = spacing;
  d.periodic_y = cfg.bool_value("tank.periodic_y");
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
  if (d.periodic_y && std::abs(d.dam.y() - d.tank.y()) > 1e-9 * d.tank.y())
    throw ConfigError(origin("dam.size") + ": dam.size = " + cfg.setting("dam.size").value +
                      " must span the tank's width with tank.periodic_y = true: its y must equal "
                      "that of tank.size = " + cfg.setting("tank.size").value);
  return d;
}

SlopeSetup slope_geometry(const Config& cfg, real spacing) {
  SlopeSetup s;
  s.length = int_value(cfg, "slope.length");
  s.width = int_value(cfg, "slope.width");
  s.layers = int_value(cfg, "slope.layers");
  s.spacing = spacing;
  s.angle_deg = cfg.real_value("slope.angle");
  s.periodic_y = cfg.bool_value("slope.periodic_y");
  s.headwall = cfg.bool_value("walls.headwall");
  s.side_walls = cfg.bool_value("walls.sides");
  s.wall_layers = int_value(cfg, "walls.layers");
  s.wall_height = int_value(cfg, "walls.height");
  s.pillar = cfg.bool_value("pillar.enabled");
  s.pillar_shape = cfg.choice<PillarShape>(
      "pillar.shape", {{"cylinder", PillarShape::Cylinder}, {"square", PillarShape::Square}});
  s.pillar_x = cfg.real_value("pillar.x");
  s.pillar_y = cfg.real_value("pillar.y");
  s.pillar_size = cfg.real_value("pillar.size");
  s.pillar_height = cfg.real_value("pillar.height");
  s.ice_layers = int_value(cfg, "ice.layers");
  s.ice_length = int_value(cfg, "ice.length");
  s.ice_jitter = cfg.real_value("ice.jitter");
  s.jitter_seed = static_cast<std::uint64_t>(int_value(cfg, "ice.jitter_seed"));
  s.inflow_phase = cfg.real_value("inflow.phase");
  s.inflow = cfg.bool_value("inflow.enabled");
  s.outflow = cfg.bool_value("outflow.enabled");
  s.outflow_depth = cfg.real_value("outflow.depth");
  s.outflow_with_inflow = cfg.choice<bool>("outflow.timing", {{"step", false}, {"inflow", true}});
  if (s.outflow_with_inflow && !(s.outflow && s.inflow))
    throw ConfigError(cfg.setting("outflow.timing").origin +
                      ": outflow.timing = inflow is used only with outflow.enabled = true and "
                      "inflow.enabled = true; allowed without them: step");
  return s;
}

FilmSetup film_geometry(const Config& cfg, real spacing) {
  FilmSetup f;
  f.layers = scaled_count(cfg, "scene.layers");
  f.width = scaled_count(cfg, "scene.width");
  f.bed_layers = int_value(cfg, "scene.wall_layers");
  f.spacing = spacing;
  const real wavelength = cfg.real_value("bed.wavelength");
  f.amplitude = cfg.real_value("bed.amplitude");
  const Setting& wl = cfg.setting("bed.wavelength");
  if (f.amplitude > 0 && !(wavelength > 0))
    throw ConfigError(cfg.setting("bed.amplitude").origin +
                      ": bed.amplitude = " + cfg.setting("bed.amplitude").value +
                      " needs bed.wavelength, the bed's period along x (> 0 m)");
  if (!(wavelength > 0)) return f;
  const real columns = wavelength / spacing;
  f.length = static_cast<int>(std::lround(columns));
  if (f.length < 3 || std::abs(columns - f.length) > 1e-6 * columns)
    throw ConfigError(wl.origin + ": bed.wavelength = " + wl.value +
                      " is not a whole number of spacings (at least 3): it is " +
                      std::to_string(columns) + " x " + std::to_string(spacing) +
                      " m; allowed: k x the spacing, k = 3, 4, ...");
  // The thinnest column, depth - amplitude, keeps at least 2 spacings.
  if (f.depth() - f.amplitude < 2 * spacing)
    throw ConfigError(cfg.setting("bed.amplitude").origin +
                      ": bed.amplitude = " + cfg.setting("bed.amplitude").value +
                      " leaves the thinnest column " + std::to_string(f.depth() - f.amplitude) +
                      " m of ice, under 2 spacings (" + std::to_string(2 * spacing) +
                      " m); allowed: [0, " + std::to_string(f.depth() - 2 * spacing) +
                      "] m at scene.layers = " + cfg.setting("scene.layers").value);
  return f;
}

ColumnSetup column_geometry(const Config& cfg, real spacing) {
  ColumnSetup c;
  c.nx = c.ny = scaled_count(cfg, "scene.width");
  c.nz = scaled_count(cfg, "scene.layers");
  c.wall_layers = int_value(cfg, "scene.wall_layers");
  c.spacing = spacing;
  return c;
}

// The scene's geometry; the walls of the film, the column and the dam break
// checked against the kernel support (the slope's builder checks its own).
SceneGeometry geometry(const Config& cfg, SceneType type, real spacing, real h) {
  if (type == SceneType::ObstacleSlope) return slope_geometry(cfg, spacing);
  SceneGeometry g = type == SceneType::Film     ? SceneGeometry(film_geometry(cfg, spacing))
                    : type == SceneType::Column ? SceneGeometry(column_geometry(cfg, spacing))
                                                : SceneGeometry(dam_break_geometry(cfg, spacing));
  check_wall(cfg, spacing, h);
  return g;
}

void read_correction(const Config& cfg, CorrectionParams& cp) {
  cp.method = cfg.choice<CorrectionMethod>("correction.method",
                                           {{"pbf", CorrectionMethod::PositionBased},
                                            {"gradient_shift", CorrectionMethod::GradientShift}});
  cp.tolerance = cfg.real_value("correction.tolerance");
  cp.norm = cfg.choice<ErrorNorm>("correction.norm",
                                  {{"max", ErrorNorm::Max}, {"mean", ErrorNorm::Mean}});
  cp.max_tolerance = cfg.real_value("correction.max_tolerance");
  cp.min_iterations = int_value(cfg, "correction.min_iterations");
  cp.max_iterations = int_value(cfg, "correction.max_iterations");
  cp.clamp = cfg.bool_value("correction.clamp");
  cp.omega = cfg.real_value("correction.omega");
  cp.relaxation = cfg.real_value("correction.relaxation");
  cp.shift_step = cfg.real_value("correction.shift_step");
  cp.chebyshev_rho = cfg.real_value("correction.chebyshev");
  cp.denominator = cfg.choice<Denominator>(
      "correction.denominator", {{"each", Denominator::Each}, {"first", Denominator::First}});
  cp.linearize = cfg.bool_value("correction.linearize");
  cp.linear_target = cfg.real_value("correction.linear_target");
  cp.linear_forcing = cfg.real_value("correction.linear_forcing");
  cp.linear_rounds = int_value(cfg, "correction.linear_rounds");
  cp.linear_update = cfg.choice<LinearUpdate>(
      "correction.linear_update",
      {{"jacobi", LinearUpdate::Jacobi}, {"orthomin", LinearUpdate::Orthomin}});
  cp.shift_weight = cfg.choice<ShiftWeight>(
      "correction.shift_weight", {{"kernel", ShiftWeight::Kernel}, {"paper", ShiftWeight::Paper}});
  cp.wall_lambda = cfg.choice<WallLambda>(
      "correction.wall_lambda", {{"shepard", WallLambda::Shepard}, {"linear", WallLambda::Linear}});
  if (cp.wall_lambda == WallLambda::Linear && cp.method == CorrectionMethod::GradientShift &&
      cp.shift_weight == ShiftWeight::Paper)
    throw ConfigError(cfg.setting("correction.wall_lambda").origin +
                      ": correction.wall_lambda = linear is not used by correction.shift_weight = "
                      "paper (its shift reads no wall lambda); allowed there: shepard");
}

// The friction keys but the law.
const std::vector<std::string> kFrictionValues = {"friction.beta2", "friction.speed",
                                                  "friction.grip", "friction.m",
                                                  "friction.regularization"};

// The friction law's keys (docs/model.md §1.14), checked; beta2 itself where
// given (friction.speed derives it once the geometry is known).
void read_friction(const Config& cfg, SolverParams& sp) {
  FrictionParams& f = sp.friction;
  f.law = cfg.choice<FrictionLaw>("friction.law", {{"off", FrictionLaw::Off},
                                                   {"linear", FrictionLaw::Linear},
                                                   {"weertman", FrictionLaw::Weertman}});
  if (f.law == FrictionLaw::Off) {
    reject_unused(cfg, kFrictionValues, "with friction.law = off");
    return;
  }
  if (f.law == FrictionLaw::Linear)
    reject_unused(cfg, {"friction.m", "friction.regularization"},
                  "with friction.law = linear (m = 1)");
  f.m = f.law == FrictionLaw::Linear ? real(1) : cfg.real_value("friction.m");
  f.u0 = f.law == FrictionLaw::Weertman ? cfg.real_value("friction.regularization") : real(0);
  const Setting& bs = cfg.setting("friction.beta2");
  Expression beta2;
  try {
    beta2 = Expression::parse(bs.value, {"x", "y", "L"});
  } catch (const ConfigError& e) {
    throw ConfigError(bs.origin + ": friction.beta2 = " + bs.value + ": " + e.what());
  }
  if (beta2.is_constant()) {
    f.beta2 = beta2({0, 0, 0});
    if (!(f.beta2 >= 0) || !std::isfinite(f.beta2))
      throw ConfigError(bs.origin + ": friction.beta2 = " + bs.value +
                        " is out of range; allowed: [0, inf) or an expression of x, y and L");
  } else {
    f.beta2_field = std::make_shared<const Expression>(beta2);
  }
  const real speed = cfg.real_value("friction.speed");
  const std::string where = cfg.setting("friction.law").origin;
  if ((f.beta2 > 0 || f.beta2_field) == (speed > 0))
    throw ConfigError(where + ": friction.law = " + cfg.string_value("friction.law") +
                      " needs exactly one of friction.beta2 (the coefficient) and "
                      "friction.speed (the steady sliding speed it is derived for) positive; "
                      "friction.beta2 = " +
                      cfg.setting("friction.beta2").value +
                      ", friction.speed = " + cfg.setting("friction.speed").value);
}

// beta2 as an expression: the scene's x extent L it reads, and its values
// over the bed's surface (every spacing) checked finite and >= 0.
void check_friction_field(const Config& cfg, const SceneGeometry& geo, FrictionParams& f) {
  if (!f.beta2_field) return;
  int nx = 0, ny = 0;
  real s = 0;
  if (const auto* slope = std::get_if<SlopeSetup>(&geo)) {
    nx = slope->length;
    ny = slope->width;
    s = slope->spacing;
  }
  if (const auto* film = std::get_if<FilmSetup>(&geo)) {
    nx = film->columns();
    ny = film->width;
    s = film->spacing;
  }
  f.period = nx * s;
  real sum = 0;
  for (int ix = 0; ix < nx; ++ix)
    for (int iy = 0; iy < ny; ++iy) {
      const Vec3 x((ix + real(0.5)) * s, (iy + real(0.5)) * s, 0);
      const real b = f.beta2_at(x);
      sum += b;
      if (std::isfinite(b) && b >= 0) continue;
      std::ostringstream os;
      os << cfg.setting("friction.beta2").origin
         << ": friction.beta2 = " << cfg.setting("friction.beta2").value << " is " << b
         << " at x = " << x.x() << ", y = " << x.y() << " (L = " << f.period
         << "); allowed: finite and >= 0 all over the bed";
      throw ConfigError(os.str());
    }
  f.beta2_mean = sum / (nx * ny);
}

// friction.speed: beta2 = rho0 g_x H / speed^m for the scene's thickness H.
void derive_friction(const Config& cfg, const SceneGeometry& geo, SolverParams& sp) {
  FrictionParams& f = sp.friction;
  check_friction_field(cfg, geo, f);
  const real speed = f.law == FrictionLaw::Off ? real(0) : cfg.real_value("friction.speed");
  if (!(speed > 0)) return;
  real H = 0;
  if (const auto* slope = std::get_if<SlopeSetup>(&geo)) H = slope->ice_thickness();
  if (const auto* film = std::get_if<FilmSetup>(&geo)) H = film->depth();
  const real gx = std::abs(sp.gravity.x());
  if (!(H > 0) || !(gx > 0))
    throw ConfigError(cfg.setting("friction.speed").origin +
                      ": friction.speed = " + cfg.setting("friction.speed").value +
                      " needs a down-slope gravity (physics.gravity x, or a tilted slope) to "
                      "derive beta2 from; give friction.beta2 instead");
  f.beta2 = beta2_for_speed(f.m, sp.rho0, gx, H, speed);
}

// friction.grip = column: the ice thickness each particle's share of its
// column's bed area is taken over, on the flat bed it needs.
void read_grip(const Config& cfg, const SceneGeometry& geo, SolverParams& sp) {
  FrictionParams& f = sp.friction;
  if (f.law == FrictionLaw::Off ||
      cfg.choice<bool>("friction.grip", {{"basal", false}, {"column", true}}) == false)
    return;
  const Setting& g = cfg.setting("friction.grip");
  const auto* slope = std::get_if<SlopeSetup>(&geo);
  const auto* film = std::get_if<FilmSetup>(&geo);
  const bool flat_film = film && (film->length == 0 || film->amplitude == 0);
  std::string why;
  if (!slope && !flat_film)
    why = "scene.type = " + cfg.string_value("scene.type") + (film ? " with an undulating bed" : "");
  else if (!f.uniform()) why = "an expression for friction.beta2";
  else if (sp.regime == Regime::Stokes) why = "physics.regime = stokes";
  else if (sp.viscosity != ViscosityMethod::Explicit)
    why = "viscosity.method = " + cfg.string_value("viscosity.method");
  if (!why.empty())
    throw ConfigError(g.origin + ": friction.grip = column is not supported with " + why +
                      "; allowed: a flat bed (the obstacle slope, the film without "
                      "bed.wavelength) with a uniform beta2 and the explicit viscosity, or "
                      "friction.grip = basal");
  f.column_thickness = slope ? slope->ice_thickness() : film->depth();
}

// The solver's switches: viscosity, walls, correction, clusters, the lists.
void read_switches(const Config& cfg, SolverParams& sp) {
  sp.viscosity =
      cfg.choice<ViscosityMethod>("viscosity.method", {{"explicit", ViscosityMethod::Explicit},
                                                       {"implicit", ViscosityMethod::Implicit},
                                                       {"off", ViscosityMethod::Off}});
  sp.implicit.tolerance = cfg.real_value("viscosity.tolerance");
  sp.implicit.max_iterations = int_value(cfg, "viscosity.max_iterations");
  sp.implicit.warm_start = cfg.bool_value("viscosity.warm_start");
  sp.morris_regularization = cfg.real_value("viscosity.regularization");
  sp.wall_velocity = cfg.choice<WallVelocity>(
      "physics.wall_velocity", {{"mirrored", WallVelocity::Mirrored},
                                {"own", WallVelocity::Own},
                                {"extrapolated", WallVelocity::Extrapolated}});
  sp.correction = cfg.bool_value("correction.enabled");
  read_correction(cfg, sp.correction_params);
  sp.clusters = cfg.bool_value("clusters.enabled");
  sp.cluster_epsilon = cfg.real_value("clusters.epsilon");
  {
    // In particle spacings (sp.h is kernel.h_factor spacings).
    const real spacing = sp.h / cfg.real_value("kernel.h_factor");
    sp.cluster_link_distance = cfg.real_value("clusters.link_distance") * spacing;
    const real most = CubicSpline(sp.h).support() / spacing;
    if (sp.cluster_link_distance > CubicSpline(sp.h).support() * (1 + 1e-12)) {
      std::ostringstream os;
      os << cfg.setting("clusters.link_distance").origin
         << ": clusters.link_distance = " << cfg.string_value("clusters.link_distance")
         << " reaches past the kernel support 2h, the neighbour lists' reach; allowed: [0, "
         << most << "] spacings";
      throw ConfigError(os.str());
    }
  }
  sp.fluidization = cfg.choice<FluidizationRule>(
      "clusters.fluidization", {{"any", FluidizationRule::Any}, {"all", FluidizationRule::All}});
  sp.fluidize_on_provisional =
      cfg.choice<bool>("clusters.fluidize_on", {{"after", false}, {"provisional", true}});
  sp.skin = cfg.real_value("grid.skin");
  sp.rigid_correction = cfg.bool_value("clusters.rigid_correction");
  if (sp.rigid_correction && sp.correction_params.linearize)
    throw ConfigError(cfg.setting("clusters.rigid_correction").origin +
                      ": clusters.rigid_correction = true with correction.linearize = true is not "
                      "supported (the linearized rounds do not move clusters as bodies); set "
                      "correction.linearize = false");
  sp.cluster_yield = cfg.bool_value("clusters.yield");
  if (sp.cluster_yield && !(sp.clusters && sp.rigid_correction))
    throw ConfigError(cfg.setting("clusters.yield").origin +
                      ": clusters.yield = true needs clusters.enabled = true and "
                      "clusters.rigid_correction = true (members yield from bodies that the "
                      "correction moves as one)");
  if (sp.cluster_yield && cfg.string_value("scene.type") != "obstacle_slope")
    throw ConfigError(cfg.setting("clusters.yield").origin +
                      ": clusters.yield = true is not used by scene.type = " +
                      cfg.string_value("scene.type") +
                      " (members yield against the obstacle_slope's pillar); allowed there: false");
  // In spacings, as the slope's sizes are (its resolution is 1).
  sp.cluster_yield_distance =
      cfg.real_value("clusters.yield_distance") * cfg.real_value("scene.spacing");
  if (sp.cluster_yield_distance > 0 && !sp.cluster_yield)
    throw ConfigError(cfg.setting("clusters.yield_distance").origin +
                      ": clusters.yield_distance = " + cfg.string_value("clusters.yield_distance") +
                      " is used only with clusters.yield = true; allowed without it: 0");
  sp.cluster_yield_bodies = cfg.bool_value("clusters.yield_bodies");
  if (sp.cluster_yield_bodies && !sp.cluster_yield)
    throw ConfigError(cfg.setting("clusters.yield_bodies").origin +
                      ": clusters.yield_bodies = true is used only with clusters.yield = true; "
                      "allowed without it: false");
  sp.cluster_yield_compressed = cfg.bool_value("clusters.yield_compressed");
  if (!sp.cluster_yield_compressed && !sp.cluster_yield_bodies)
    throw ConfigError(cfg.setting("clusters.yield_compressed").origin +
                      ": clusters.yield_compressed = false is used only with "
                      "clusters.yield_bodies = true; allowed without it: true");
  sp.cluster_yield_body_size =
      static_cast<std::int32_t>(cfg.int_value("clusters.yield_body_size"));
  if (sp.cluster_yield_body_size > 1 && !sp.cluster_yield_bodies)
    throw ConfigError(cfg.setting("clusters.yield_body_size").origin +
                      ": clusters.yield_body_size = " +
                      cfg.string_value("clusters.yield_body_size") +
                      " is used only with clusters.yield_bodies = true; allowed without it: 1");
  sp.cluster_member_shift = static_cast<int>(cfg.int_value("clusters.member_shift"));
  if (sp.cluster_member_shift > 0 && !(sp.clusters && sp.rigid_correction))
    throw ConfigError(cfg.setting("clusters.member_shift").origin +
                      ": clusters.member_shift = " + cfg.string_value("clusters.member_shift") +
                      " is used only with clusters.enabled = true and clusters.rigid_correction "
                      "= true; allowed without them: 0");
  sp.cluster_shift_pressed_only =
      cfg.choice<bool>("clusters.member_shift_zone", {{"all", false}, {"pressed", true}});
  // (A choice set as a default counts as not set: no scene has a use for it.)
  const bool zone_set = cfg.setting("clusters.member_shift_zone").origin != "default";
  if (sp.cluster_shift_pressed_only && sp.cluster_member_shift == 0 && zone_set)
    throw ConfigError(cfg.setting("clusters.member_shift_zone").origin +
                      ": clusters.member_shift_zone = pressed is used only with "
                      "clusters.member_shift > 0; allowed without it: all");
  sp.cluster_shift_chebyshev = cfg.real_value("clusters.member_shift_chebyshev");
  if (sp.cluster_shift_chebyshev > 0 && sp.cluster_member_shift == 0)
    throw ConfigError(cfg.setting("clusters.member_shift_chebyshev").origin +
                      ": clusters.member_shift_chebyshev = " +
                      cfg.string_value("clusters.member_shift_chebyshev") +
                      " is used only with clusters.member_shift > 0; allowed without it: 0");
  if (sp.cluster_shift_chebyshev > 0 &&
      sp.correction_params.method == CorrectionMethod::GradientShift &&
      sp.correction_params.shift_weight == ShiftWeight::Paper)
    throw ConfigError(cfg.setting("clusters.member_shift_chebyshev").origin +
                      ": clusters.member_shift_chebyshev = " +
                      cfg.string_value("clusters.member_shift_chebyshev") +
                      " accelerates a Jacobi iteration, and correction.shift_weight = paper is "
                      "not one; allowed with it: 0");
  sp.cluster_frozen_pairs = cfg.bool_value("clusters.frozen_pairs");
  if (sp.cluster_shift_pressed_only && !sp.cluster_frozen_pairs && zone_set)
    throw ConfigError(cfg.setting("clusters.member_shift_zone").origin +
                      ": clusters.member_shift_zone = pressed holds members still through "
                      "frozen pairs, and clusters.frozen_pairs is false; allowed with it: all");
  if (!sp.cluster_frozen_pairs && !(sp.clusters && sp.rigid_correction))
    throw ConfigError(cfg.setting("clusters.frozen_pairs").origin +
                      ": clusters.frozen_pairs = false is used only with clusters.enabled = true "
                      "and clusters.rigid_correction = true; allowed without them: true");
  read_friction(cfg, sp);
}

// The Stokes regime's keys (docs/model.md §1.16), checked: the rheology and
// the solve; in the inertial regime none of them may be set.
void read_stokes(const Config& cfg, SceneType type, SolverParams& sp) {
  sp.regime = cfg.choice<Regime>("physics.regime",
                                 {{"inertial", Regime::Inertial}, {"stokes", Regime::Stokes}});
  const std::string where = cfg.setting("physics.regime").origin;
  if (sp.regime == Regime::Inertial) {
    reject_unused(cfg, {"rheology.", "stokes."}, "with physics.regime = inertial");
    return;
  }
  const std::string by = " with physics.regime = stokes";
  if (type != SceneType::Film)
    throw ConfigError(where + ": physics.regime = stokes is not supported by scene.type = " +
                      cfg.string_value("scene.type") +
                      "; allowed there: inertial (the Stokes "
                      "regime runs the film scene)");
  // reject_unused puts the space before its reason itself.
  const std::string unused_by = by.substr(1);
  reject_unused(
      cfg, {"physics.nu", "viscosity.", "scales."},
      unused_by + " (the viscosity is the rheology's, the units metres, years and pascals)");
  reject_unused(cfg, {"physics.gravity_ramp"},
                unused_by + " (a Stokes flow has no inertia: each step balances the full gravity)");
  if (sp.clusters)
    throw ConfigError(cfg.setting("clusters.enabled").origin + ": clusters.enabled = true" + by +
                      " is not supported (the group formation is a model of the inertial step); "
                      "set clusters.enabled = false");
  RheologyParams& r = sp.rheology;
  r.law = cfg.choice<RheologyLaw>(
      "rheology.law", {{"newtonian", RheologyLaw::Newtonian}, {"glen", RheologyLaw::Glen}});
  r.mean = cfg.choice<PairMean>("rheology.pair_mean", {{"harmonic", PairMean::Harmonic},
                                                       {"arithmetic", PairMean::Arithmetic}});
  if (r.law == RheologyLaw::Newtonian) {
    reject_unused(
        cfg, {"rheology.n", "rheology.A", "rheology.temperature", "rheology.strain_rate_floor"},
        "with rheology.law = newtonian");
    r.viscosity = cfg.real_value("rheology.viscosity");
    if (!(r.viscosity > 0))
      throw ConfigError(cfg.setting("rheology.viscosity").origin +
                        ": rheology.viscosity = " + cfg.setting("rheology.viscosity").value +
                        " with rheology.law = newtonian: the viscosity must be positive "
                        "(allowed: (0, inf) Pa a)");
  } else {
    reject_unused(cfg, {"rheology.viscosity"}, "with rheology.law = glen");
    r.n = cfg.real_value("rheology.n");
    r.rate_floor = cfg.real_value("rheology.strain_rate_floor");
    r.A = cfg.real_value("rheology.A");
    const bool given_t = cfg.setting("rheology.temperature").origin != "default";
    if (r.A > 0 && given_t)
      throw ConfigError(cfg.setting("rheology.A").origin +
                        ": rheology.A = " + cfg.setting("rheology.A").value +
                        " and rheology.temperature = " + cfg.setting("rheology.temperature").value +
                        " both given: the rate factor is one or the other; remove one");
    if (!(r.A > 0)) {
      if (r.n != 3)
        throw ConfigError(cfg.setting("rheology.n").origin +
                          ": rheology.n = " + cfg.setting("rheology.n").value +
                          " with the rate factor from rheology.temperature: Cuffey & "
                          "Paterson's relation is for n = 3; give rheology.A");
      r.A = rate_factor_cuffey_paterson(cfg.real_value("rheology.temperature")) * kSecondsPerYear;
    }
  }
  StokesParams& st = sp.stokes;
  st.tolerance = cfg.real_value("stokes.tolerance");
  st.max_iterations = int_value(cfg, "stokes.max_iterations");
  st.cg_tolerance = cfg.real_value("stokes.cg_tolerance");
  st.cg_max_iterations = int_value(cfg, "stokes.cg_max_iterations");
  st.pressure_step = cfg.real_value("stokes.pressure_step");
  st.anderson_depth = int_value(cfg, "stokes.anderson_depth");
  st.full_stress = cfg.choice<bool>("stokes.stress", {{"full", true}, {"laplacian", false}});
  sp.nu = 0;
}

TimeStepping read_time_stepping(const Config& cfg, real dt) {
  TimeStepping ts;
  ts.policy = cfg.choice<DtPolicy>("time.dt_policy",
                                   {{"fixed", DtPolicy::Fixed}, {"adaptive", DtPolicy::Adaptive}});
  ts.cfl = cfg.real_value("time.cfl");
  ts.safety = cfg.real_value("time.safety");
  ts.growth = cfg.real_value("time.dt_growth");
  ts.floor = cfg.real_value("time.dt_floor");
  ts.dt_max = dt;
  return ts;
}
}  // namespace

// physics.wall_velocity = extrapolated needs plane walls the scene lists (the
// flat film's bed, the column's box) and the explicit viscous step, which
// reads the walls' velocity field; the implicit and Stokes solves put the
// pairwise mirror into their systems.
void check_extrapolated_walls(const Config& cfg, SceneType type, const SceneGeometry& geo,
                              const SolverParams& sp) {
  if (sp.wall_velocity != WallVelocity::Extrapolated) return;
  const std::string head = cfg.setting("physics.wall_velocity").origin +
                           ": physics.wall_velocity = extrapolated is not supported with ";
  const FilmSetup* film = std::get_if<FilmSetup>(&geo);
  std::string why;
  if (type != SceneType::Film && type != SceneType::Column)
    why = "scene.type = " + cfg.string_value("scene.type") + " (its walls are not all planes)";
  else if (film && film->length > 0)
    why = "a bed built in columns (bed.wavelength > 0)";
  else if (sp.regime == Regime::Stokes)
    why = "physics.regime = stokes";
  else if (sp.friction.on())
    why = "friction.law = " + cfg.string_value("friction.law") +
          " (the bed is free-slip in the viscous term, and the law grips the ice)";
  else if (sp.viscosity != ViscosityMethod::Explicit)
    why = "viscosity.method = " + cfg.string_value("viscosity.method");
  if (!why.empty())
    throw ConfigError(head + why +
                      "; it needs the explicit viscous step and a scene whose walls are planes "
                      "(the flat film, the column); allowed here: mirrored, own");
}

SceneParams scene_params(const Config& cfg) {
  const SceneType type =
      cfg.choice<SceneType>("scene.type", {{"film", SceneType::Film},
                                           {"column", SceneType::Column},
                                           {"obstacle_slope", SceneType::ObstacleSlope},
                                           {"dam_break", SceneType::DamBreak}});
  check_scene_keys(cfg, type);
  const SlopeGravity slope_g =
      type == SceneType::ObstacleSlope ? slope_gravity(cfg) : SlopeGravity::Vector;
  const bool bed_scene = type == SceneType::ObstacleSlope || type == SceneType::Film;
  if (!bed_scene && cfg.string_value("friction.law") != "off" &&
      cfg.setting("friction.law").origin != "default")
    throw ConfigError(cfg.setting("friction.law").origin +
                      ": friction.law = " + cfg.string_value("friction.law") +
                      " is not used by scene.type = " + cfg.string_value("scene.type") +
                      " (friction acts on the bed of the film and of the obstacle slope); "
                      "allowed there: off");
  const real r = resolution(cfg);  // 1 for the slope (check_scene_keys)
  const real spacing = cfg.real_value("scene.spacing") / r;
  const RunUnits units = run_units(cfg);
  SceneParams p;
  SolverParams& sp = p.solver;
  sp.h = cfg.real_value("kernel.h_factor") * spacing;
  sp.rho0 = cfg.real_value("physics.rho0");
  sp.nu = units.nu;
  sp.gravity = units.gravity;
  sp.dt = cfg.real_value("time.dt") / (r * r);
  sp.gravity_ramp = cfg.real_value("physics.gravity_ramp");
  read_switches(cfg, sp);
  read_stokes(cfg, type, sp);
  if (!bed_scene) sp.friction = FrictionParams{};  // no bed to slide on
  p.geometry = geometry(cfg, type, spacing, sp.h);
  // After the geometry: |g| follows from the ice thickness, and beta2 from |g|.
  if (slope_g == SlopeGravity::Balance)
    sp.gravity = slope_balance_gravity(std::get<SlopeSetup>(p.geometry), sp.nu);
  if (slope_g == SlopeGravity::Froude)
    sp.gravity =
        slope_froude_gravity(std::get<SlopeSetup>(p.geometry), cfg.real_value("slope.froude"));
  derive_friction(cfg, p.geometry, sp);
  read_grip(cfg, p.geometry, sp);
  check_extrapolated_walls(cfg, type, p.geometry, sp);
  p.time_stepping = read_time_stepping(cfg, sp.dt);
  p.end_time = cfg.real_value("time.end");
  p.speed_factor = cfg.real_value("watchdog.speed_factor");
  return p;
}

namespace {
Scene make(const FilmSetup& g, const SceneParams& p) {
  return make_film(g, p.solver, p.end_time);
}
Scene make(const ColumnSetup& g, const SceneParams& p) {
  return make_column(g, p.solver, p.end_time);
}
Scene make(const DamBreakSetup& g, const SceneParams& p) {
  return make_dam_break(g, p.solver, p.end_time);
}
Scene make(const SlopeSetup& g, const SceneParams& p) {
  return make_obstacle_slope(g, p.solver, p.end_time);
}
}  // namespace

Scene build_scene(const SceneParams& p) {
  Scene sc = std::visit([&](const auto& g) { return make(g, p); }, p.geometry);
  sc.time_stepping = p.time_stepping;
  SolverParams& sp = sc.solver;
  sp.max_speed = p.speed_factor * sc.velocity_scale;
  sc.escape = EscapeBound::around(sc.particles, sp.periodic);
  sc.particles.keep_v_prev(sp.clusters);  // only the clusters read it
  // The builders append particle by particle, which leaves up to half of every
  // field's capacity spare; the run does not need it.
  sc.particles.for_each_field([](auto& field) { field.shrink_to_fit(); });
  return sc;
}

Scene make_scene(const Config& cfg) {
  return build_scene(scene_params(cfg));
}

}  // namespace glacier
