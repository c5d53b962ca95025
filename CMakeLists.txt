cmake_minimum_required(VERSION 3.25)
project(stmarray VERSION 0.1.0 LANGUAGES C CXX)

# One build for the whole project: a static library per room, the Python module, tests and
# benchmarks. Sources are picked up per room by glob (CONFIGURE_DEPENDS), so a new file in a
# room needs no edit here.

option(STMARRAY_WITH_DDS "Build the Cyclone DDS node/orchestrator (core/dds)" ON)
option(STMARRAY_WITH_PYTHON "Build the pybind11 module stmarray._core" ON)
option(STMARRAY_WITH_TESTS "Build GoogleTest suites" ON)
option(STMARRAY_WITH_BENCHMARKS "Build benchmark executables (ctest label 'benchmark')" ON)
option(STMARRAY_NATIVE "Optimise for the build machine's CPU (-march=native)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

add_compile_options(-Wall -Wextra -Wpedantic -Wno-unused-parameter)
# No fused multiply-add contraction: a tip computes bit-identically whether it lands in a
# vectorised loop body or a scalar remainder, so results do not depend on array size or threads.
add_compile_options(-ffp-contract=off)
# Nothing enables floating-point traps or reads errno after a math call, so the compiler may
# evaluate both arms of a select (if-conversion) and inline sqrt without an errno branch,
# which lets loops with floors, clamps and square roots vectorise. Results are unchanged:
# neither permits reassociation or a change of rounding.
add_compile_options(-fno-trapping-math -fno-math-errno)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  # -O3 with vectorisation; no -ffast-math: the reference engine must stay IEEE-exact so that
  # thread counts and tip groupings give identical results.
  add_compile_options(-O3)
endif()
if(STMARRAY_NATIVE)
  add_compile_options(-march=native)
  # GCC 12 reports false maybe-uninitialized warnings inside its AVX-512 intrinsics headers.
  add_compile_options(-Wno-maybe-uninitialized)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
include(cmake/FindOpenCVParts.cmake)
find_package(SQLite3 QUIET)

# --- rooms ---------------------------------------------------------------------------------
function(stmarray_room target)
  set(dirs ${ARGN})
  set(sources ${CMAKE_CURRENT_SOURCE_DIR}/cmake/empty.cpp)  # a room may start empty
  foreach(d IN LISTS dirs)
    file(GLOB s CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${d}/*.cpp)
    list(APPEND sources ${s})
  endforeach()
  add_library(${target} STATIC ${sources})
  target_include_directories(${target} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${target} PUBLIC Eigen3::Eigen Threads::Threads)
endfunction()

stmarray_room(stmarray_sim sim)
stmarray_room(stmarray_multiplexer multiplexer)
stmarray_room(stmarray_tips tips)
target_link_libraries(stmarray_tips PUBLIC stmarray_sim stmarray_multiplexer)
# core is built from one static library per sub-room so that independent parts (stitch, io)
# build and test on their own; stmarray_core is the aggregate everything else links.
stmarray_room(stmarray_core_io core/io)
stmarray_room(stmarray_core_stitch core/stitch)
target_link_libraries(stmarray_core_stitch PUBLIC stmarray_core_io stmarray::opencv)
stmarray_room(stmarray_core_loop core/loop)
target_link_libraries(stmarray_core_loop PUBLIC stmarray_multiplexer)
stmarray_room(stmarray_core_engine core/engine core/scan core/litho core/sysid)
target_link_libraries(stmarray_core_engine PUBLIC stmarray_core_loop stmarray_tips stmarray_core_io)
if(SQLite3_FOUND)
  target_link_libraries(stmarray_core_engine PUBLIC SQLite::SQLite3)
  target_compile_definitions(stmarray_core_engine PUBLIC STMARRAY_HAVE_SQLITE=1)
endif()
add_library(stmarray_core INTERFACE)
target_link_libraries(stmarray_core INTERFACE stmarray_core_engine stmarray_core_stitch)

if(STMARRAY_WITH_DDS)
  find_package(CycloneDDS REQUIRED)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/core/dds/CMakeLists.txt)
    add_subdirectory(core/dds)
  endif()
endif()

# --- Python --------------------------------------------------------------------------------
if(STMARRAY_WITH_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 2.12 CONFIG REQUIRED)
  file(GLOB binding_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/bindings/*.cpp)
  pybind11_add_module(_core MODULE ${binding_sources})
  target_link_libraries(_core PRIVATE stmarray_core)
  if(TARGET stmarray_dds)
    target_link_libraries(_core PRIVATE stmarray_dds)
    target_compile_definitions(_core PRIVATE STMARRAY_HAVE_DDS=1)
  endif()
  # The package is assembled in the build tree: pure-Python files copied next to the module,
  # so every build directory is self-contained (PYTHONPATH=<build>/python).
  set(pkg_out ${CMAKE_CURRENT_BINARY_DIR}/python/stmarray)
  set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${pkg_out})
  file(GLOB_RECURSE py_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/python/stmarray
       ${CMAKE_CURRENT_SOURCE_DIR}/python/stmarray/*.py)
  set(py_outputs)
  foreach(f IN LISTS py_sources)
    add_custom_command(OUTPUT ${pkg_out}/${f}
                       COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/python/stmarray/${f}
                               ${pkg_out}/${f}
                       DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/stmarray/${f})
    list(APPEND py_outputs ${pkg_out}/${f})
  endforeach()
  add_custom_target(stmarray_python ALL DEPENDS ${py_outputs} _core)
endif()

# --- tests and benchmarks ------------------------------------------------------------------
if(STMARRAY_WITH_TESTS OR STMARRAY_WITH_BENCHMARKS)
  enable_testing()
  add_subdirectory(tests)
endif()
