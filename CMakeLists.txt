cmake_minimum_required(VERSION 3.22)
project(qtraj VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

option(QTRAJ_WERROR "Treat warnings as errors" OFF)
option(QTRAJ_BUILD_TESTS "Build the tests" ON)
option(QTRAJ_BUILD_BENCH "Build the benchmarks" ON)
option(QTRAJ_WITH_DDS "Build the DDS service (server, client library, CLI plan/status/mpc)" ON)
# Only the libFuzzer targets of tests/fuzz and the libraries they need, with clang and
# -fsanitize=fuzzer,address,undefined (scripts/run-fuzzers.sh configures build-fuzz/ so).
option(QTRAJ_FUZZ "Build only the fuzz targets (clang)" OFF)
option(QTRAJ_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer (scripts/run-sanitized-tests.sh)" OFF)
# The target instruction set. "auto" (the default): x86-64-v4 (AVX-512 F/BW/CD/DQ/VL) when the
# build host has it, else x86-64-v3 (AVX2 + FMA) when it has that, else the compiler's portable
# target: the binaries are built for the host that builds them, as BLASFEO's X64_AUTOMATIC target
# (acados' QP kernels) is. v3: 20-25 % less solve time on the reference tasks than SSE2, v4 another
# 8-12 % (docs/performance.md). Valgrind 3.19 does not decode AVX-512: to profile with callgrind,
# configure with -DQTRAJ_MARCH=x86-64-v3. "" forces the portable target (binaries for other
# machines); any other value is passed as -march= (e.g. x86-64-v3). With a target above SSE2,
# Eigen's alignment stays 16 bytes (EIGEN_MAX_ALIGN_BYTES), the ABI of Debian's Eigen-based
# libraries (orocos-kdl): their matrices are allocated 16-byte aligned, and 32-byte aligned AVX
# loads on them fault.
set(QTRAJ_MARCH "auto" CACHE STRING "-march= for all of qtraj (auto: x86-64-v4 / v3 as the host has AVX-512 / AVX2 + FMA; empty: portable)")
set(qtraj_march "${QTRAJ_MARCH}")
if(qtraj_march STREQUAL "auto")
  set(qtraj_march "")
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    include(CheckCXXSourceRuns)
    check_cxx_source_runs([=[
      int main() {
        __builtin_cpu_init();
        return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
               __builtin_cpu_supports("bmi2") ? 0 : 1;
      }]=] QTRAJ_HOST_HAS_X86_64_V3)
    check_cxx_source_runs([=[
      int main() {
        __builtin_cpu_init();
        return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
               __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512dq") &&
               __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx2") &&
               __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2") ? 0 : 1;
      }]=] QTRAJ_HOST_HAS_X86_64_V4)
    if(QTRAJ_HOST_HAS_X86_64_V4)
      set(qtraj_march "x86-64-v4")
    elseif(QTRAJ_HOST_HAS_X86_64_V3)
      set(qtraj_march "x86-64-v3")
    endif()
  endif()
endif()
if(qtraj_march)
  add_compile_options(-march=${qtraj_march})
  add_compile_definitions(EIGEN_MAX_ALIGN_BYTES=16)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    # GCC 12's own AVX-512 intrinsics (avx512fintrin.h, _mm512_undefined_pd) warn
    # -W(maybe-)uninitialized wherever Eigen's packet code inlines them (GCC bug 105593): the
    # header is included first, its diagnostics silenced by location, ours kept.
    add_compile_options(-include ${CMAKE_CURRENT_SOURCE_DIR}/cmake/quiet_gcc12_intrinsics.h)
  endif()
endif()
message(STATUS "qtraj: target instruction set -march=${qtraj_march} (empty: portable)")

add_compile_options(-Wall -Wextra -Wimplicit-fallthrough)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12)
  # GCC 12 reports a false use-after-free inside Eigen's aligned allocator.
  add_compile_options(-Wno-use-after-free)
endif()
if(QTRAJ_WERROR)
  add_compile_options(-Werror)
endif()
if(QTRAJ_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "QTRAJ_FUZZ needs clang (CXX=clang++ CC=clang; scripts/run-fuzzers.sh)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
    -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()
if(QTRAJ_SANITIZE)
  # Every target, the qtraj-worker processes included; -O1 after the build type's -O2 wins.
  set(QTRAJ_SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=undefined
    -fno-omit-frame-pointer)
  add_compile_options(${QTRAJ_SANITIZE_FLAGS} -O1 -g)
  add_link_options(${QTRAJ_SANITIZE_FLAGS})
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(PkgConfig REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(SUNDIALS 6.4 REQUIRED COMPONENTS cvodes arkode nvecserial sunlinsoldense sunmatrixdense)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

set(QTRAJ_SOURCE_DIR ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(models)
add_subdirectory(solver)
add_subdirectory(task)
if(QTRAJ_FUZZ)
  find_package(CycloneDDS REQUIRED)
  add_subdirectory(idl)
  add_subdirectory(tests/fuzz)
  return()
endif()
if(QTRAJ_WITH_DDS)
  find_package(CycloneDDS QUIET)
  if(CycloneDDS_FOUND AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/idl/CMakeLists.txt)
    add_subdirectory(idl)
    add_subdirectory(server)
  else()
    message(WARNING "Cyclone DDS not found: building without the DDS service")
    set(QTRAJ_WITH_DDS OFF)
  endif()
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/client/CMakeLists.txt)
  add_subdirectory(client)
endif()
add_subdirectory(deploy)  # cmake --install: configuration, systemd unit, models (docs/deployment.md)

if(QTRAJ_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(QTRAJ_BUILD_BENCH)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
    add_subdirectory(bench)
  endif()
endif()
