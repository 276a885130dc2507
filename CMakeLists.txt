cmake_minimum_required(VERSION 3.25)
project(glacier_sph VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GLACIER_WERROR "Treat compiler warnings as errors (CI turns this on)" OFF)
option(GLACIER_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(GLACIER_THREAD_SANITIZE "Build with ThreadSanitizer (clang with libomp: scripts/tsan.sh)" OFF)
option(GLACIER_FUZZ "Build the libFuzzer targets in fuzz/ (clang: scripts/fuzz.sh)" OFF)
option(GLACIER_BUILD_TESTS "Build the test suite" ${PROJECT_IS_TOP_LEVEL})
option(GLACIER_BUILD_BENCH "Build the speed benchmark glacier_bench" ON)
option(GLACIER_NATIVE
       "Compile for the build machine's instruction set (-march=native); OFF: the compiler's default target"
       ON)

include(GNUInstallDirs)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(CLI11 2.1 REQUIRED)
# Debian ships no HDF5 CMake config package: FindHDF5 locates the serial C library.
find_package(HDF5 REQUIRED COMPONENTS C)

# Warnings and sanitizers travel through one interface target that every
# project target links privately.
add_library(glacier_warnings INTERFACE)
target_compile_options(glacier_warnings INTERFACE -Wall -Wextra -Wpedantic
                       $<$<BOOL:${GLACIER_WERROR}>:-Werror>)
if(GLACIER_SANITIZE)
  target_compile_options(glacier_warnings INTERFACE -fsanitize=address,undefined
                         -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(glacier_warnings INTERFACE -fsanitize=address,undefined)
endif()
if(GLACIER_THREAD_SANITIZE)
  target_compile_options(glacier_warnings INTERFACE -fsanitize=thread -fno-omit-frame-pointer)
  target_link_options(glacier_warnings INTERFACE -fsanitize=thread)
endif()
if(GLACIER_FUZZ)
  # Everything instrumented for coverage and checked by ASan and UBSan; the
  # fuzz targets add libFuzzer's main.
  target_compile_options(glacier_warnings INTERFACE -fsanitize=fuzzer-no-link,address,undefined
                         -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(glacier_warnings INTERFACE -fsanitize=address,undefined)
endif()

# The header-heavy numerical core.
add_library(glacier_core INTERFACE)
add_library(glacier::core ALIAS glacier_core)
target_include_directories(glacier_core INTERFACE $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
                                                  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(glacier_core INTERFACE Eigen3::Eigen OpenMP::OpenMP_CXX)
target_compile_features(glacier_core INTERFACE cxx_std_17)
# No errno from sqrt: nothing reads it, and without this the compiler guards
# every square root with a branch and cannot vectorize the kernel loops
# (include/glacier/core/kernel.hpp). The results are unchanged.
# No multiply and add fused into one rounding: every expression rounds as
# written, so a build for any instruction set gives the same bits (and the
# batch forms of the kernel match the scalar ones, which tests check).
target_compile_options(glacier_core INTERFACE -fno-math-errno -fno-trapping-math -ffp-contract=off)
# The build machine's own instructions (AVX2 where it has them): the fine dam
# break takes 0.88 of the time it takes without (the median of 6 pairs, 0.80 to
# 0.96), with the same results to the bit (docs/performance.md, The build machine's instruction set). Every
# target compiles the core's headers with the same flag, so Eigen's alignment
# assumptions agree across the program.
if(GLACIER_NATIVE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native GLACIER_HAS_MARCH_NATIVE)
  if(GLACIER_HAS_MARCH_NATIVE)
    target_compile_options(glacier_core INTERFACE -march=native)
    # GCC 12.0-12.2 (Debian 12's) flags its own AVX-512 headers: Eigen's
    # reductions inline _mm512_extractf64x4_pd, whose `__Y = __Y` placeholder
    # it reports as maybe uninitialized (a false positive, fixed in 12.3).
    # Off for that compiler only, so -Werror builds on AVX-512 machines.
    if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12
       AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 12.3)
      target_compile_options(glacier_warnings INTERFACE -Wno-maybe-uninitialized)
    endif()
  else()
    message(STATUS "glacier_sph: the compiler takes no -march=native; building for its default target")
  endif()
endif()

# Compiled support: scenes, the run loop, I/O.
add_library(glacier_app STATIC src/scenes.cpp src/slope.cpp src/run.cpp src/config.cpp src/output.cpp
            src/recorder.cpp src/restart.cpp src/run_summary.cpp)
add_library(glacier::app ALIAS glacier_app)
target_include_directories(glacier_app PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
                                              $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(glacier_app PUBLIC glacier::core ${HDF5_C_LIBRARIES}
                      PRIVATE CLI11::CLI11 $<BUILD_INTERFACE:glacier_warnings>)
target_include_directories(glacier_app SYSTEM PUBLIC ${HDF5_C_INCLUDE_DIRS})
target_compile_definitions(glacier_app PRIVATE GLACIER_VERSION="${PROJECT_VERSION}")

add_executable(glacier_sph apps/glacier_sph.cpp)
target_link_libraries(glacier_sph PRIVATE glacier::app CLI11::CLI11 glacier_warnings)
# The revision the sources are at when the build runs, stored in every
# snapshot: a header regenerated at each build (rewritten only when it changes).
set(GLACIER_REVISION_HEADER ${PROJECT_BINARY_DIR}/generated/glacier/git_revision.hpp)
add_custom_target(glacier_git_revision
                  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${GLACIER_REVISION_HEADER}
                          -P ${PROJECT_SOURCE_DIR}/cmake/git_revision.cmake
                  BYPRODUCTS ${GLACIER_REVISION_HEADER}
                  COMMENT "git revision"
                  VERBATIM)
add_dependencies(glacier_sph glacier_git_revision)
target_include_directories(glacier_sph PRIVATE ${PROJECT_BINARY_DIR}/generated)
target_compile_definitions(glacier_sph PRIVATE GLACIER_VERSION="${PROJECT_VERSION}")

# The speed benchmark (docs/performance.md). The sanitizer and fuzz presets
# leave it out: nothing runs it there, and it is the longest file to compile.
if(GLACIER_BUILD_BENCH)
  add_executable(glacier_bench bench/glacier_bench.cpp)
  target_link_libraries(glacier_bench PRIVATE glacier::app CLI11::CLI11 glacier_warnings)
endif()

if(GLACIER_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Fuzz targets over the config and snapshot readers (docs/reliability.md).
if(GLACIER_FUZZ)
  foreach(t IN ITEMS fuzz_config fuzz_snapshot)
    add_executable(${t} fuzz/${t}.cpp)
    target_link_libraries(${t} PRIVATE glacier::app glacier_warnings)
    target_link_options(${t} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

# The installable core (docs/running.md, "Using the core from another project"):
# `cmake --install` puts the headers, the app library and a package config in
# place; find_package(glacier) then gives glacier::core (the header-only
# numerics) and glacier::app (scenes, run loop, I/O).
set_target_properties(glacier_core PROPERTIES EXPORT_NAME core)
set_target_properties(glacier_app PROPERTIES EXPORT_NAME app)
install(TARGETS glacier_core glacier_app EXPORT glacierTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/glacier DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS glacier_sph RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT glacierTargets NAMESPACE glacier:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/glacier)
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/glacierConfig.cmake.in
                              ${PROJECT_BINARY_DIR}/glacierConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/glacier)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/glacierConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/glacierConfig.cmake
              ${PROJECT_BINARY_DIR}/glacierConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/glacier)
