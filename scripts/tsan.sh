#!/usr/bin/env bash
# The tests that run the parallel stages (neighbour grid, density correction,
# viscosity, implicit viscosity, clusters, solver, thread determinism) under
# ThreadSanitizer, on 2 OpenMP threads. Built with clang 14 and LLVM's OpenMP
# runtime, with the Archer tool loaded so that TSan sees OpenMP's own
# synchronization (barriers, reductions) instead of reporting it as races.
# Any report fails the run.
#   scripts/tsan.sh
set -euo pipefail
cd "$(dirname "$0")/.."
tests=(test_neighbor_grid test_density_correction test_viscosity test_implicit_viscosity
       test_clusters test_solver test_restart)
cmake --preset tsan -DGLACIER_WERROR=ON > /dev/null
cmake --build --preset tsan --target "${tests[@]}" glacier_sph
archer=$(find /usr/lib/llvm-14/lib -name 'libarcher.so' | head -n 1)
if [ -z "$archer" ]; then
  echo "tsan.sh: libarcher.so (libomp-14-dev) not found" >&2
  exit 1
fi
export OMP_NUM_THREADS=2 OMP_TOOL_LIBRARIES="$archer"
# The runtime itself is not instrumented: Archer asks for its reports to be ignored.
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:ignore_noninstrumented_modules=1"
export ARCHER_OPTIONS="verbose=0"
for t in "${tests[@]}"; do
  filter=""
  # Of the restart tests, the thread-count determinism one: the others run the
  # same parallel stages as test_solver, for minutes under TSan.
  [ "$t" = test_restart ] && filter="[threads]"
  # The [slow] tests are long physics runs of the same parallel loops.
  [ "$t" = test_solver ] && filter="~[slow]~[.]"
  echo "tsan.sh: $t"
  "build/tsan/tests/$t" $filter
done
echo "tsan.sh: no ThreadSanitizer report"
