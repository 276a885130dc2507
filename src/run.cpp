#include "glacier/run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ostream>

namespace glacier {

void apply_flow_boundaries(Scene& sc, StepStats& st) {
  st.removed = sc.outflow ? sc.outflow->apply(sc.particles) : 0;
  st.inserted = sc.inflow ? sc.inflow->apply(sc.particles, sc.next_id) : 0;
}

RunSummary run_scene(
    Scene& sc, std::ostream* log, long report_every,
    const std::function<void(const Solver&, const Particles&, const StepStats&)>& on_step) {
  RunSummary sum;
  const auto t0 = std::chrono::steady_clock::now();
  const real dt = sc.solver.dt;
  const long nsteps = static_cast<long>(std::ceil(sc.end_time / dt - 1e-9));
  Solver solver(sc.solver);
  for (long k = 0; k < nsteps; ++k) {
    StepStats flow;
    apply_flow_boundaries(sc, flow);
    StepStats st = solver.step(sc.particles);
    st.inserted = flow.inserted;
    st.removed = flow.removed;
    sum.particle_steps += sc.particles.size();
    sum.inserted += st.inserted;
    sum.removed += st.removed;
    sum.last = st;
    sum.worst_density_error = std::max(sum.worst_density_error, st.max_density_error);
    sum.most_iterations = std::max(sum.most_iterations, st.iterations);
    sum.unconverged_steps += st.converged ? 0 : 1;
    if (on_step) on_step(solver, sc.particles, st);
    if (log && report_every > 0 && (k % report_every == 0 || k + 1 == nsteps)) {
      *log << "step " << solver.step_count() << "  t " << solver.time() << "  iter "
           << st.iterations << "  max_err " << st.max_density_error << "  mean_err "
           << st.mean_density_error << "  v_max " << st.max_speed << "  E_kin " << st.kinetic_energy
           << "\n";
    }
  }
  sum.steps = solver.step_count();
  sum.time = solver.time();
  sum.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace glacier
