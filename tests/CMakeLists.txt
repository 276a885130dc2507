find_package(Catch2 2.13 REQUIRED)
include(Catch)

set(GLACIER_TESTS
  test_kernel
  test_neighbor_grid
  test_particles
  test_viscosity
  test_density_correction
  test_clusters
  test_solver
  test_config
  test_output
  test_recorder
  test_slope
  test_timestep
  test_implicit_viscosity
  test_extremes
  test_restart
  test_friction
  test_stokes
  test_expression
)
foreach(t IN LISTS GLACIER_TESTS)
  # catch_discover_tests splits a test name at ';' (a CMake list separator):
  # such a test would be registered under a fragment of its name and run
  # nothing. Refuse it here (re-checked whenever the file changes).
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${t}.cpp)
  file(STRINGS ${t}.cpp bad_names REGEX "TEST_CASE\\(\"[^\"]*;")
  if(bad_names)
    message(FATAL_ERROR "${t}.cpp: a TEST_CASE name holds ';', which CTest cannot register: "
                        "${bad_names}")
  endif()
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE glacier::app Catch2::Catch2WithMain glacier_warnings)
  target_compile_definitions(${t} PRIVATE GLACIER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                             GLACIER_APP="$<TARGET_FILE:glacier_sph>")
  # Tests tagged [slow] are long runs of loops that shorter tests also drive
  # (a column held for 1000 steps, a viscosity sweep): they check physics, and
  # run in the Release suite only. Under the sanitizers they would take half
  # the suite's time and reach no code the rest does not.
  if(GLACIER_SANITIZE)
    catch_discover_tests(${t} TEST_SPEC "~[slow]~[.]" TEST_PREFIX "${t}:" PROPERTIES TIMEOUT 600)
  else()
    catch_discover_tests(${t} TEST_PREFIX "${t}:" PROPERTIES TIMEOUT 600)
  endif()
endforeach()
add_dependencies(test_config glacier_sph)
add_dependencies(test_slope glacier_sph)
add_dependencies(test_implicit_viscosity glacier_sph)
add_dependencies(test_solver glacier_sph)
add_dependencies(test_extremes glacier_sph)
add_dependencies(test_restart glacier_sph)

# The output as users open it: h5py through scripts/glacier_tools, and ParaView's
# default XDMF reader. Each is skipped (exit 77) when its tool is not installed.
foreach(mode IN ITEMS h5py paraview)
  add_test(NAME output_opens_in_${mode}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_output_check.sh ${mode}
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(output_opens_in_${mode} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
                       RESOURCE_LOCK virtual_display)
endforeach()
# scripts/paraview_views.py: the seed scene's top, bed and side views rendered in
# ParaView from a short obstacle-slope run's XDMF series (skipped, exit 77,
# without pvpython, or without a display and Xvfb). Not in the sanitizer build,
# as seed_scene_scripts: the run is covered there by test_slope.
if(NOT GLACIER_SANITIZE)
  add_test(NAME seed_views_in_paraview
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_paraview_views_check.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(seed_views_in_paraview PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
                       RESOURCE_LOCK virtual_display)
endif()

# The installed package, used by a project outside the tree. Not in the
# instrumented builds: their library needs the sanitizer's runtime, which the
# outside project does not link.
if(NOT GLACIER_SANITIZE AND NOT GLACIER_THREAD_SANITIZE AND NOT GLACIER_FUZZ)
  add_test(NAME installed_package_builds_a_program
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_install_check.sh ${PROJECT_BINARY_DIR}
                   ${PROJECT_SOURCE_DIR})
  set_tests_properties(installed_package_builds_a_program PROPERTIES TIMEOUT 600)
endif()

# The paper's figures and measures, remade from a short obstacle-slope run.
# Not in the sanitizer build: the run itself is covered there by test_slope,
# and the scripts are Python.
if(NOT GLACIER_SANITIZE)
  add_test(NAME seed_scene_scripts
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_seed_scripts.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(seed_scene_scripts PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
  # The seed scene in the glacier regime, reduced (a shorter bed, the pillar
  # nearer the inlet, earlier times): the six observations against their
  # thresholds (docs/seed_scene.md, "The reduced scene in CI").
  add_test(NAME seed_glacier_observations
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_seed_glacier_check.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(seed_glacier_observations PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 1200)
  # scripts/batch.py: a sweep of four film runs interrupted with SIGTERM and
  # resumed (finished runs skipped, the others continued, the result bit-equal
  # to an uninterrupted run), and bad sweeps refused.
  add_test(NAME batch_script
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_batch_check.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(batch_script PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
  # The benchmark and the trade-off sweep run and write complete results.
  if(TARGET glacier_bench)
    add_test(NAME bench_and_tradeoff_scripts
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_bench_scripts.sh
                     $<TARGET_FILE:glacier_bench> $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
    set_tests_properties(bench_and_tradeoff_scripts PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
  endif()
  # The film's convergence study runs, writes its section, and shows order 1 in dt.
  add_test(NAME convergence_script
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_convergence_script.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(convergence_script PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900)
  # The resolution studies of the film and the column run and write their sections.
  add_test(NAME resolution_scripts
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts/run_resolution_scripts.sh
                   $<TARGET_FILE:glacier_sph> ${PROJECT_SOURCE_DIR})
  set_tests_properties(resolution_scripts PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
endif()
