# flexbeam C99 runtime: builds standalone (cmake + ctest) and inside the Python package build.
# Two roles: flexbeam_controller (flexbeam.h: what runs on a target) and flexbeam_sim
# (flexbeam_sim.h: truth plant, sensors, friction, fast loop), which uses the controller.
# The controller never depends on the simulator.
cmake_minimum_required(VERSION 3.15)
project(flexbeam_runtime LANGUAGES C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
option(FLEXBEAM_SANITIZE "Build tests with -fsanitize=address,undefined" OFF)
option(FLEXBEAM_TESTS "Build the C tests" ON)

set(FLEXBEAM_CONTROLLER_SOURCES src/propagate.c src/inner.c src/locate.c src/controller.c
    src/status.c)
set(FLEXBEAM_SIM_SOURCES src/sim.c src/layout.c)
set(FLEXBEAM_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)

# the Python binding loads one shared library holding both roles
add_library(flexbeam_runtime SHARED ${FLEXBEAM_CONTROLLER_SOURCES} ${FLEXBEAM_SIM_SOURCES})
target_include_directories(flexbeam_runtime PUBLIC include)
target_compile_options(flexbeam_runtime PRIVATE ${FLEXBEAM_WARNINGS} -O3)
# the vector kernels in AVX2 lanes where the CPU has them, picked at load (inner.c), where
# the toolchain can build and link target_clones (an ifunc: GNU/Linux with glibc)
include(CheckCSourceCompiles)
check_c_source_compiles("
__attribute__((target_clones(\"avx2\", \"default\"))) static double twice(double x)
{ return x + x; }
int main(void) { return twice(1.0) == 2.0 ? 0 : 1; }" FLEXBEAM_HAVE_TARGET_CLONES)
if(FLEXBEAM_HAVE_TARGET_CLONES)
  target_compile_definitions(flexbeam_runtime PRIVATE FLEXBEAM_CLONES)
endif()
target_link_libraries(flexbeam_runtime PRIVATE m)
# link-time optimisation where the toolchain has it: the controller's step (inner.c) and the
# reference step (propagate.c) are inlined into the simulator's fast loops (sim.c). It
# changes no arithmetic (no contraction in ISO C, no reassociation): the same bits, as
# tests/test_fixed_kernels.py checks against a plain build (6 % on the default's loop, N39)
include(CheckIPOSupported)
check_ipo_supported(RESULT FLEXBEAM_HAVE_IPO LANGUAGES C)
if(FLEXBEAM_HAVE_IPO)
  set_property(TARGET flexbeam_runtime PROPERTY INTERPROCEDURAL_OPTIMIZATION TRUE)
endif()

if(SKBUILD)
  install(TARGETS flexbeam_runtime LIBRARY DESTINATION flexbeam RUNTIME DESTINATION flexbeam)
  # the sources that `flexbeam export` copies into an exported controller's folder
  install(FILES include/flexbeam.h include/flexbeam_sim.h DESTINATION flexbeam/csrc/include)
  install(FILES ${FLEXBEAM_CONTROLLER_SOURCES} src/sim.c DESTINATION flexbeam/csrc/src)
  install(FILES export/example.c export/flexbeam_rt.c export/Makefile export/CMakeLists.txt
          DESTINATION flexbeam/csrc/export)
  # the FMI 2.0 wrappers of `flexbeam fmu`, the FMI 3.0 adapter and the FMI headers
  # (2-clause BSD, in their text)
  install(FILES fmu/fmu_common.h fmu/fmu_common.c fmu/fmu_controller.c fmu/fmu_plant.c
          fmu/fmu_fmi3.c fmu/fmi2Functions.h fmu/fmi2FunctionTypes.h fmu/fmi2TypesPlatform.h
          fmu/fmi3Functions.h fmu/fmi3FunctionTypes.h fmu/fmi3PlatformTypes.h
          DESTINATION flexbeam/csrc/fmu)
else()
  add_library(flexbeam_controller STATIC ${FLEXBEAM_CONTROLLER_SOURCES})
  target_include_directories(flexbeam_controller PUBLIC include)
  target_compile_options(flexbeam_controller PRIVATE ${FLEXBEAM_WARNINGS} -O2)
  target_link_libraries(flexbeam_controller PUBLIC m)      # fabs only (see flexbeam.h)
  add_library(flexbeam_sim STATIC ${FLEXBEAM_SIM_SOURCES})
  target_compile_options(flexbeam_sim PRIVATE ${FLEXBEAM_WARNINGS} -O2)
  target_link_libraries(flexbeam_sim PUBLIC flexbeam_controller m)
  if(FLEXBEAM_SANITIZE)
    foreach(lib flexbeam_controller flexbeam_sim)
      target_compile_options(${lib} PUBLIC -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
      target_link_options(${lib} PUBLIC -fsanitize=address,undefined)
    endforeach()
  endif()
  if(FLEXBEAM_TESTS)
    enable_testing()
    file(GLOB FLEXBEAM_TEST_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.c)
    add_executable(bench_runtime bench/bench_runtime.c)
    target_link_libraries(bench_runtime PRIVATE flexbeam_sim)
    foreach(src ${FLEXBEAM_TEST_SOURCES})
      get_filename_component(name ${src} NAME_WE)
      add_executable(${name} ${src})
      target_link_libraries(${name} PRIVATE flexbeam_sim)
      add_test(NAME ${name} COMMAND ${name} ${CMAKE_CURRENT_SOURCE_DIR}/tests/vectors)
    endforeach()
  endif()
endif()
