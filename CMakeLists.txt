cmake_minimum_required(VERSION 3.18)
# The version has one source of truth: this line. It reaches C++ through dslo/version.hpp.
project(dslo VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type (Release unless asked otherwise)" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# A robot builds the library for the machine it runs on; packagers turn this off.
option(DSLO_NATIVE "Compile for this machine's CPU (-march=native)" ON)
# A package for other machines: DSLO_NATIVE=OFF and DSLO_ARCH=x86-64-v3 (AVX2, FMA, BMI, F16C: what
# robot computers have). Built with AVX2 + FMA (-mavx2 -mfma) the engine ran at 1.07-1.21x native
# on the development machine; with the compiler's default (SSE2 on x86-64) at 2.0-2.4x
# (bench/PROFILE.md section 8).
set(DSLO_ARCH "" CACHE STRING "With DSLO_NATIVE=OFF: the -march= target, e.g. x86-64-v3 (empty: the compiler's default)")
option(DSLO_BUILD_TESTS "Build the Catch2 tests" ON)
option(DSLO_BUILD_TOOLS "Build dslo_run, dslo_bench, dslo_eval" ON)
option(DSLO_BUILD_BENCH "Build the benchmarks (dslo_bench, dslo_kernel_bench)" ON)
option(DSLO_WITH_PCL "Build the PCL adapter (never needed by the core)" ON)
option(DSLO_WERROR "Treat warnings on our own targets as errors" OFF)
# The Python module `dslo` (bindings/python): `pip install bindings/python` turns this on.
option(DSLO_PYTHON "Build the Python bindings (nanobind)" OFF)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(nlohmann_json 3 REQUIRED)

# The dense layers' matrix product (kernels/dense.cpp): libxsmm's JIT small-matrix kernels where
# libxsmm is found (Debian's libxsmm-dev: static, PIC archives, linked into libdslo.so with their
# symbols hidden, so no consumer needs it), else Eigen's product. libxsmm generates its code at
# run time for the CPU it runs on, whatever DSLO_NATIVE / DSLO_ARCH (bench/PROFILE.md section 10).
find_path(DSLO_XSMM_INCLUDE libxsmm.h)
find_library(DSLO_XSMM_LIB NAMES libxsmm.a xsmm)
find_library(DSLO_XSMM_NOBLAS_LIB NAMES libxsmmnoblas.a xsmmnoblas)
set(dslo_xsmm_found OFF)
if(DSLO_XSMM_INCLUDE AND DSLO_XSMM_LIB AND DSLO_XSMM_NOBLAS_LIB)
  set(dslo_xsmm_found ON)
endif()
option(DSLO_WITH_LIBXSMM "Run the dense layers' products with libxsmm (default: ON when found)"
       ${dslo_xsmm_found})
set(DSLO_PRODUCT eigen)
find_package(Threads REQUIRED)  # libxsmm's runtime, and the tests' own threads
if(DSLO_WITH_LIBXSMM AND dslo_xsmm_found)
  set(DSLO_PRODUCT libxsmm)
  message(STATUS "dslo: matrix product: libxsmm (${DSLO_XSMM_LIB}), Eigen for the rest")
elseif(DSLO_WITH_LIBXSMM)
  message(WARNING "dslo: DSLO_WITH_LIBXSMM is ON but libxsmm (libxsmm.h, libxsmm.a, "
                  "libxsmmnoblas.a) was not found: the matrix product is Eigen's")
  message(STATUS "dslo: matrix product: Eigen")
else()
  message(STATUS "dslo: matrix product: Eigen (DSLO_WITH_LIBXSMM=OFF)")
endif()

# Strict warnings on our own targets only; third-party headers are included as system headers.
add_library(dslo_warnings INTERFACE)
target_compile_options(dslo_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wcast-align -Wunused -Woverloaded-virtual
  -Wnull-dereference -Wdouble-promotion -Wformat=2 -Wimplicit-fallthrough
  $<$<BOOL:${DSLO_WERROR}>:-Werror>)

add_library(dslo_arch INTERFACE)
if(DSLO_NATIVE)
  target_compile_options(dslo_arch INTERFACE -march=native)
elseif(DSLO_ARCH)
  target_compile_options(dslo_arch INTERFACE -march=${DSLO_ARCH})
endif()
target_compile_definitions(dslo_arch INTERFACE DSLO_NATIVE_BUILD=$<BOOL:${DSLO_NATIVE}>)

configure_file(include/dslo/version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/include/dslo/version.hpp @ONLY)

include(GNUInstallDirs)  # install destinations, shared by every folder

# The dependency direction is the folder order: kernels <- kernels/layers <- src (network,
# odometry) <- tools, and kernels <- src/refine <- src/odometry; tests and benchmarks sit outside
# and may use any of them.
add_subdirectory(kernels)
add_subdirectory(src/refine)  # the scan-to-map refinement (docs/refinement.md), before libdslo
add_subdirectory(src)
if(DSLO_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(DSLO_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(DSLO_PYTHON)
  add_subdirectory(bindings/python)
endif()
if(DSLO_BUILD_TESTS)
  find_package(Catch2 2 REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
