// Uses the installed core and app: the kernel's normalisation (glacier::core)
// and a film scene run a few steps (glacier::app). Prints "ok" when both hold.
#include <cmath>
#include <cstdio>

#include "glacier/app/run.hpp"
#include "glacier/core/kernel.hpp"
#include "glacier/scene/scenes.hpp"

int main() {
  using namespace glacier;
  const CubicSpline W(1);
  // W(0) = sigma = 1 / pi for h = 1.
  if (std::abs(W.W(0) - 1 / 3.14159265358979323846) > 1e-12) return 1;
  FilmSetup f;
  f.layers = 4;
  f.width = 6;
  f.bed_layers = 2;
  f.spacing = 1;
  SolverParams sp;
  sp.h = 1;
  sp.nu = 1;
  sp.gravity = Vec3(0.1, 0, -1);
  sp.dt = 0.05;
  Scene sc = make_film(f, sp, 0.5);
  const RunSummary sum = run_scene(sc, nullptr);
  if (sum.steps != 10 || !(sum.worst_density_error <= sp.correction_params.tolerance)) return 2;
  std::printf("ok: %ld steps, worst density error %g\n", sum.steps, sum.worst_density_error);
  return 0;
}
