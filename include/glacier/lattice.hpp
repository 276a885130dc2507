// Scene building blocks: regular lattices of particles.
#pragma once

#include <cstdint>

#include "glacier/particles.hpp"

namespace glacier {

/// Adds nx*ny*nz particles of kind k on a cubic lattice of spacing s whose first
/// particle sits at `first`. Each particle has the lattice volume s^3 and mass
/// rho0 s^3. `next_id` is advanced by the number added.
inline void add_lattice(Particles& p, Kind k, const Vec3& first, int nx, int ny, int nz, real s,
                        real rho0, std::uint64_t& next_id) {
  const real m = rho0 * s * s * s;
  for (int iz = 0; iz < nz; ++iz)
    for (int iy = 0; iy < ny; ++iy)
      for (int ix = 0; ix < nx; ++ix) p.add(k, first + s * Vec3(ix, iy, iz), m, rho0, next_id++);
}

}  // namespace glacier
