#!/usr/bin/env bash
# Installs the dependencies, then builds and runs the test suite in Release;
# checks that a portable build gives the Release (native) build's results to
# the bit (scripts/portable_check.sh); runs the suite again under
# AddressSanitizer + UndefinedBehaviorSanitizer; then fuzzes the config and
# snapshot readers (20 000 inputs each; scripts/fuzz.sh alone runs 100 000)
# and runs the OpenMP tests under ThreadSanitizer.
# Warnings are errors.
# `scripts/test.sh --release-only` runs the Release suite alone.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh --test
# The Python side (h5py reader, plots) lives in a virtual environment; the
# output tests open snapshots with it.
scripts/python_env.sh
# Tests run one at a time: each uses every core through OpenMP, and
# oversubscribed OpenMP threads spin against each other.
: "${OMP_NUM_THREADS:=$(nproc)}"
export OMP_NUM_THREADS
run_suite() {
  local preset=$1
  cmake --preset "$preset" -DGLACIER_WERROR=ON
  cmake --build --preset "$preset"
  ctest --preset "$preset"
}
run_suite release
if [ "${1:-}" != "--release-only" ]; then
  scripts/portable_check.sh build/release/glacier_sph
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    run_suite asan
  # The hostile-input and thread checks (docs/reliability.md), with clang 14.
  GLACIER_SEED_APP=build/release/glacier_sph scripts/fuzz.sh 20000
  scripts/tsan.sh
fi
echo "test.sh: all suites passed"
