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
)
foreach(t IN LISTS GLACIER_TESTS)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE glacier::app Catch2::Catch2WithMain glacier_warnings)
  catch_discover_tests(${t} TEST_PREFIX "${t}:" PROPERTIES TIMEOUT 600)
endforeach()
