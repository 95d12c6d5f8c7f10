# CMake build of an exported flexbeam controller (generated folder).
# Targets: flexbeam_controller (what runs on the target: no allocation, no I/O, fabs only
# from libm) and example (the two-rate loop against the C plant, a CSV log).
cmake_minimum_required(VERSION 3.15)
project(flexbeam_exported_controller LANGUAGES C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

# the controller's real type (flexbeam export --float): ON for float
set(FLEXBEAM_FLOAT OFF)

add_library(flexbeam_controller STATIC propagate.c inner.c locate.c controller.c status.c
            flexbeam_controller_data.c)
target_include_directories(flexbeam_controller PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(flexbeam_controller PRIVATE -Wall -Wextra -pedantic)
if(FLEXBEAM_FLOAT)
  target_compile_definitions(flexbeam_controller PUBLIC FLEXBEAM_FLOAT)
endif()
find_library(FLEXBEAM_LIBM m)
if(FLEXBEAM_LIBM)
  target_link_libraries(flexbeam_controller PUBLIC ${FLEXBEAM_LIBM})
endif()

add_library(flexbeam_plant STATIC sim.c flexbeam_plant_data.c)
target_link_libraries(flexbeam_plant PUBLIC flexbeam_controller)

add_executable(example example.c)
target_link_libraries(example PRIVATE flexbeam_plant flexbeam_controller)

# the real-time runner (POSIX threads; C11 atomics)
find_package(Threads)
if(Threads_FOUND AND NOT WIN32)
  add_executable(flexbeam-rt flexbeam_rt.c)
  set_target_properties(flexbeam-rt PROPERTIES C_STANDARD 11)
  target_link_libraries(flexbeam-rt PRIVATE flexbeam_plant flexbeam_controller Threads::Threads)
endif()
