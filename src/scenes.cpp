#include "glacier/scenes.hpp"

#include <cmath>

#include "glacier/lattice.hpp"

namespace glacier {

namespace {
real deg2rad(real d) { return d * M_PI / 180; }

real film_g_sin(const FilmSetup& f) { return 2 * f.nu * f.surface_speed / (f.depth * f.depth); }
}  // namespace

Scene make_film(const FilmSetup& f) {
  Scene sc;
  sc.name = "film";
  const real s = f.depth / f.layers;
  const real rho0 = 1;
  std::uint64_t id = 0;
  // Fluid layer centres at (k + 1/2) s, bed layer centres at -(k + 1/2) s: the
  // no-slip wall lies half a spacing below the first fluid layer, at z = 0.
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), f.width, f.width,
              f.layers, s, rho0, id);
  add_lattice(sc.particles, Kind::Boundary, Vec3(0.5 * s, 0.5 * s, (0.5 - f.bed_layers) * s),
              f.width, f.width, f.bed_layers, s, rho0, id);
  SolverParams& sp = sc.solver;
  sp.h = s;
  sp.rho0 = rho0;
  const real alpha = deg2rad(f.slope_deg);
  const real g = film_g_sin(f) / std::sin(alpha);
  sp.gravity = Vec3(g * std::sin(alpha), 0, -g * std::cos(alpha));
  sp.viscosity = ViscosityMethod::Explicit;
  sp.nu = f.nu;
  sp.dt = f.dt_fraction * explicit_viscous_dt_limit(s, f.nu);
  sp.periodic = {true, true, false};
  sp.domain_lo = Vec3(0, 0, 0);
  sp.domain_hi = Vec3(f.width * s, f.width * s, 0);
  sc.end_time = f.end_time;
  return sc;
}

real film_velocity(const FilmSetup& f, real z) {
  return film_g_sin(f) / f.nu * (f.depth * z - 0.5 * z * z);
}

FilmProfile measure_film(const Particles& p, const FilmSetup& f) {
  const real s = f.depth / f.layers;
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
  const int w = c.wall_layers;
  std::uint64_t id = 0;
  add_lattice(sc.particles, Kind::Fluid, Vec3(0.5 * s, 0.5 * s, 0.5 * s), c.nx, c.ny, c.nz, s,
              rho0, id);
  // Open box: a floor under the whole footprint, side walls up to 1.5 x the
  // column height.
  const int tx = c.nx + 2 * w, ty = c.ny + 2 * w, tz = c.nz + c.nz / 2;
  for (int iz = -w; iz < tz; ++iz)
    for (int iy = -w; iy < ty - w; ++iy)
      for (int ix = -w; ix < tx - w; ++ix) {
        const bool inside = ix >= 0 && ix < c.nx && iy >= 0 && iy < c.ny && iz >= 0;
        if (inside) continue;
        sc.particles.add(Kind::Boundary, Vec3((ix + 0.5) * s, (iy + 0.5) * s, (iz + 0.5) * s),
                         rho0 * s * s * s, rho0, id++);
      }
  SolverParams& sp = sc.solver;
  sp.h = s;
  sp.rho0 = rho0;
  sp.gravity = Vec3(0, 0, -c.g);
  sp.viscosity = ViscosityMethod::Explicit;
  sp.nu = c.nu;
  sp.dt = c.dt;
  sc.end_time = c.dt * c.steps;
  return sc;
}

}  // namespace glacier
