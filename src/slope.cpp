#include "glacier/scene/slope.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include "glacier/core/error.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/neighbors/neighbor_grid.hpp"
#include "glacier/scene/flow_boundaries.hpp"

namespace glacier {

namespace {

std::string fmt(real v) {
  std::ostringstream os;
  os << v;
  return os.str();
}
std::string fmt(const Vec3& v) {
  std::ostringstream os;
  os << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return os.str();
}

// Minimum-image offset across y when periodic.
real dy_periodic(real dy, real width, bool periodic) {
  return periodic ? dy - width * std::round(dy / width) : dy;
}

bool inside_pillar(const SlopeSetup& s, real x, real y) {
  const real dx = x - s.pillar_x;
  const real dy = dy_periodic(y - s.pillar_y, s.bed_width(), s.periodic_y);
  const real r = 0.5 * s.pillar_size;
  if (s.pillar_shape == PillarShape::Cylinder) return dx * dx + dy * dy <= r * r * (1 + 1e-12);
  return std::abs(dx) <= r * (1 + 1e-12) && std::abs(dy) <= r * (1 + 1e-12);
}

// Overlap at the start: an ice particle closer than half a spacing to a solid one.
void check_overlaps(const Particles& p, const std::vector<SolidPart>& part, const SlopeSetup& s,
                    const SolverParams& sp) {
  GridSpec g;
  g.radius = 0.5 * s.spacing;
  g.periodic = sp.periodic;
  g.lo = sp.domain_lo;
  g.hi = sp.domain_hi;
  NeighborGrid grid(g);
  grid.build(p.x, Exec::Serial);
  for (Index i = 0; i < p.size(); ++i) {
    if (p.kind[i] != Kind::Fluid) continue;
    grid.for_each_neighbor(p.x, i, [&](Index j, const Vec3&, real) {
      if (p.kind[j] != Kind::Boundary) return;
      throw ConfigError("ice and solid overlap at the start: the ice particle at " + fmt(p.x[i]) +
                        " is within half a spacing of a " + solid_part_name(part[j]) +
                        " particle at " + fmt(p.x[j]) +
                        "; move the pillar (pillar.x, pillar.y) or shorten the initial ice "
                        "(ice.length)");
    });
  }
}
}  // namespace

const char* solid_part_name(SolidPart s) {
  switch (s) {
    case SolidPart::Bed:
      return "bed";
    case SolidPart::Headwall:
      return "headwall";
    case SolidPart::SideWall:
      return "side wall";
    case SolidPart::Pillar:
      return "pillar";
  }
  return "solid";
}

Vec3 slope_balance_gravity(const SlopeSetup& s, real nu) {
  const real a = s.angle_deg * kPi / 180;
  const real H = s.ice_thickness();
  const real sin_a = std::sin(a);
  if (!(sin_a > 0)) return Vec3::Zero();  // a flat bed has no balance velocity
  const real g = 3 * nu / (H * H * sin_a);
  return g * Vec3(sin_a, 0, -std::cos(a));
}

Vec3 slope_froude_gravity(const SlopeSetup& s, real froude) {
  const real a = s.angle_deg * kPi / 180;
  const real g = 1 / (froude * froude * std::cos(a) * s.ice_thickness());
  return g * Vec3(std::sin(a), 0, -std::cos(a));
}

real froude_number(real speed, const Vec3& gravity, real H) {
  const real gn = std::abs(gravity.z());
  return gn > 0 && H > 0 ? speed / std::sqrt(gn * H) : std::numeric_limits<real>::infinity();
}

namespace {
// The bed and walls at least as thick as the kernel support, the pillar on the bed.
void check_slope(const SlopeSetup& s, real h) {
  const real d = s.spacing;
  const real support = CubicSpline(h).support();
  auto thick_enough = [&](int layers, const char* what, const char* key) {
    if (layers * d < support * (1 - 1e-12))
      throw ConfigError(std::string(key) + " = " + std::to_string(layers) + ": the " + what +
                        " is " + fmt(layers * d) + " thick, thinner than the kernel support 2h = " +
                        fmt(support) + "; ice would see through it");
  };
  thick_enough(s.layers, "bed", "slope.layers");
  if (s.headwall || s.side_walls) thick_enough(s.wall_layers, "wall", "walls.layers");
  if (!s.pillar) return;
  const real r = 0.5 * s.pillar_size;
  if (s.pillar_x - r < 0 || s.pillar_x + r > s.bed_length())
    throw ConfigError(
        "pillar.x = " + fmt(s.pillar_x) + " with pillar.size = " + fmt(s.pillar_size) +
        " puts the pillar off the bed; allowed: [" + fmt(r) + ", " + fmt(s.bed_length() - r) + "]");
  if (!s.periodic_y && (s.pillar_y - r < 0 || s.pillar_y + r > s.bed_width()))
    throw ConfigError(
        "pillar.y = " + fmt(s.pillar_y) + " with pillar.size = " + fmt(s.pillar_size) +
        " puts the pillar off the bed; allowed: [" + fmt(r) + ", " + fmt(s.bed_width() - r) + "]");
}

// The solid particles, of mass m and density rho0 (ids from `id` on): bed,
// headwall, side walls, pillar. Returns which solid each belongs to.
std::vector<SolidPart> add_solids(Particles& p, const SlopeSetup& s, real m, real rho0,
                                  std::uint64_t& id) {
  const real d = s.spacing;
  std::vector<SolidPart> part;
  auto solid = [&](SolidPart what, const Vec3& x) {
    p.add(Kind::Boundary, x, m, rho0, id++);
    part.push_back(what);
  };
  // Bed: top layer centres half a spacing below z = 0.
  for (int iz = 0; iz < s.layers; ++iz)
    for (int iy = 0; iy < s.width; ++iy)
      for (int ix = 0; ix < s.length; ++ix)
        solid(SolidPart::Bed, Vec3((ix + 0.5) * d, (iy + 0.5) * d, -(iz + 0.5) * d));
  // Headwall upstream of x = 0, from the bed's bottom to wall_height above it;
  // side walls beside y = 0 and y = width, along the whole bed.
  const int zlo = -s.layers, zhi = s.wall_height;
  if (s.headwall) {
    const int ylo = s.side_walls ? -s.wall_layers : 0;
    const int yhi = s.side_walls ? s.width + s.wall_layers : s.width;
    for (int iz = zlo; iz < zhi; ++iz)
      for (int iy = ylo; iy < yhi; ++iy)
        for (int k = 0; k < s.wall_layers; ++k)
          solid(SolidPart::Headwall, Vec3(-(k + 0.5) * d, (iy + 0.5) * d, (iz + 0.5) * d));
  }
  if (s.side_walls) {
    for (int iz = zlo; iz < zhi; ++iz)
      for (int ix = 0; ix < s.length; ++ix)
        for (int k = 0; k < s.wall_layers; ++k) {
          solid(SolidPart::SideWall, Vec3((ix + 0.5) * d, -(k + 0.5) * d, (iz + 0.5) * d));
          solid(SolidPart::SideWall, Vec3((ix + 0.5) * d, (s.width + k + 0.5) * d, (iz + 0.5) * d));
        }
  }
  // Pillar: the lattice sites inside its cross-section, from the bed surface up.
  if (s.pillar) {
    const int nz = static_cast<int>(std::ceil(s.pillar_height / d - 1e-9));
    for (int iy = 0; iy < s.width; ++iy)
      for (int ix = 0; ix < s.length; ++ix) {
        const real x = (ix + 0.5) * d, y = (iy + 0.5) * d;
        if (!inside_pillar(s, x, y)) continue;
        for (int iz = 0; iz < nz; ++iz) solid(SolidPart::Pillar, Vec3(x, y, (iz + 0.5) * d));
      }
  }
  return part;
}

// The inflow's layer at the top of the slope.
InflowSpec inflow_spec(const SlopeSetup& s, real m, real rho0) {
  const real d = s.spacing;
  InflowSpec in;
  in.x_insert = 0.5 * d;
  in.y0 = 0.5 * d;
  in.z0 = 0.5 * d;
  in.ny = s.width;
  in.nz = s.ice_layers;
  in.spacing = d;
  in.mass = m;
  in.rho0 = rho0;
  in.periodic_y = s.periodic_y;
  return in;
}

// The initial ice block, built one x-layer at a time from downstream up, so
// that each layer's ids are contiguous; returns each layer's first id (the
// inflow continues the upstream one, the last). The block starts
// inflow_phase spacings down from the inlet, and each particle is moved by
// ice_jitter's offsets (docs/model.md §4.2): std::mt19937_64's sequence is
// fixed by the standard, and its top 53 bits are mapped to [-1, 1) here
// rather than by a library distribution, whose algorithm the standard leaves
// open, so a seed gives the same start everywhere.
std::vector<std::uint64_t> add_initial_ice(Particles& p, const SlopeSetup& s, const InflowSpec& in,
                                           std::uint64_t& id) {
  const real d = s.spacing;
  const real x0 = in.x_insert + s.inflow_phase * d;
  std::mt19937_64 rng(s.jitter_seed);
  const real a = s.ice_jitter * d;
  auto offset = [&] {
    if (a == 0) return real(0);
    return a * (2 * static_cast<real>(rng() >> 11) * 0x1.0p-53 - 1);
  };
  std::vector<std::uint64_t> layer_first;
  for (int ix = s.ice_length - 1; ix >= 0; --ix) {
    layer_first.push_back(id);
    for (int iz = 0; iz < s.ice_layers; ++iz)
      for (int iy = 0; iy < s.width; ++iy) {
        Vec3 x(x0 + ix * d, in.y0 + iy * d, in.z0 + iz * d);
        for (int k = 0; k < 3; ++k) x[k] += offset();
        p.add(Kind::Fluid, x, in.mass, in.rho0, id++);
      }
  }
  return layer_first;
}
}  // namespace

Scene make_obstacle_slope(const SlopeSetup& s, const SolverParams& params, real end_time) {
  check_slope(s, params.h);
  Scene sc;
  sc.name = "obstacle_slope";
  const real d = s.spacing;
  const real rho0 = params.rho0;
  const real m = rho0 * d * d * d;
  std::uint64_t id = 0;
  const std::vector<SolidPart> part = add_solids(sc.particles, s, m, rho0, id);
  // The bed comes first: its ids are [0, length x width x layers).
  InflowSpec in = inflow_spec(s, m, rho0);
  in.join_bodies = params.clusters && params.rigid_correction;
  const std::vector<std::uint64_t> layer_first = add_initial_ice(sc.particles, s, in, id);
  sc.solver = params;
  SolverParams& sp = sc.solver;
  sp.friction.bed_id_begin = 0;
  sp.friction.bed_id_end = static_cast<std::uint64_t>(s.length) * s.width * s.layers;
  sp.friction.spacing = d;
  // The solids' ids are [0, part.size()), the pillar's last (add_solids): the
  // obstacle of clusters.yield.
  sp.obstacle_id_end = static_cast<std::uint64_t>(part.size());
  sp.obstacle_id_begin =
      sp.obstacle_id_end -
      static_cast<std::uint64_t>(std::count(part.begin(), part.end(), SolidPart::Pillar));
  sp.periodic = {false, s.periodic_y, false};
  sp.domain_lo = Vec3(0, 0, 0);
  sp.domain_hi = Vec3(0, s.bed_width(), 0);
  check_overlaps(sc.particles, part, s, sp);
  if (s.inflow) {
    sc.inflow.emplace(in);
    if (!layer_first.empty()) sc.inflow->track_layer(layer_first.back());
  }
  if (s.outflow) {
    Outflow out;
    out.x_end = s.bed_length();
    out.z_floor = -s.outflow_depth;
    out.with_inflow = s.outflow_with_inflow;
    sc.outflow = out;
  }
  sc.next_id = id;
  sc.end_time = end_time;
  // The fastest the ice can go: no faster than sliding freely down the slope
  // until the end time, nor than the surface of a laminar film of its
  // thickness (1.5 with balance gravity). Used for the CFL estimate and the
  // watchdog.
  const real gx = std::abs(sp.gravity.x());
  const real H = s.ice_thickness();
  // On a flat bed the ice only spreads under its weight, at most at the
  // gravity-wave speed sqrt(|g| H).
  sc.velocity_scale =
      gx > 0 ? std::min(gx * end_time, sp.nu > 0 ? gx * H * H / (2 * sp.nu) : gx * end_time)
             : std::sqrt(sp.gravity.norm() * H);
  // A sliding bed holds the ice at its steady sliding speed; the scale allows
  // 25 % above it (the band docs/seed_scene.md asks the flow to stay in).
  if (sp.friction.on() && gx > 0)
    sc.velocity_scale =
        std::min(sc.velocity_scale, real(1.25) * steady_sliding_speed(sp.friction, sp.rho0, gx, H));
  sc.length_scale = d;  // the reference length L: one particle diameter
  sc.thickness = H;
  sc.spacing = d;
  // The group formation's state at the end: how much of the ice is fluid, and
  // the largest cluster's share of it (scripts/seed_observations.py measures
  // the paper's observations from the snapshots).
  sc.measures = [](const Particles& end) {
    long ice = 0, fluid = 0, largest = 0;
    for (Index i = 0; i < end.size(); ++i) {
      if (end.kind[i] != Kind::Fluid) continue;
      ++ice;
      if (end.cluster[i] == kNoCluster) ++fluid;
      else largest = std::max<long>(largest, end.cluster_size[i]);
    }
    const double n = ice > 0 ? double(ice) : 1.0;
    return std::vector<SceneMeasure>{{"ice_particles", double(ice)},
                                     {"ice_fluid_fraction", fluid / n},
                                     {"largest_cluster_share", largest / n}};
  };
  return sc;
}

}  // namespace glacier
