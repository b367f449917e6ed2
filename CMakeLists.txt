cmake_minimum_required(VERSION 3.18)
project(grainbreak LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(GRAINBREAK_NATIVE "Compile for this machine's CPU (-march=native)" OFF)
option(GRAINBREAK_BENCHMARKS "Build the C++ benchmark executables" ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(CGAL REQUIRED)
find_package(Threads REQUIRED)

# The core: one concept per file. CGAL (and its -frounding-math) only in the *_cgal.cpp
# translation units, compiled apart behind small headers.
file(GLOB GRAINBREAK_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/grainbreak/*.cpp)
file(GLOB GRAINBREAK_CGAL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/grainbreak/*_cgal.cpp)
list(REMOVE_ITEM GRAINBREAK_CORE_SOURCES ${GRAINBREAK_CGAL_SOURCES})
add_library(grainbreak_cgal OBJECT ${GRAINBREAK_CGAL_SOURCES})
target_include_directories(grainbreak_cgal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
target_link_libraries(grainbreak_cgal PUBLIC Eigen3::Eigen PRIVATE CGAL::CGAL)
add_library(grainbreak_core STATIC ${GRAINBREAK_CORE_SOURCES} $<TARGET_OBJECTS:grainbreak_cgal>)
target_include_directories(grainbreak_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
target_link_libraries(grainbreak_core PUBLIC Eigen3::Eigen gmp mpfr Threads::Threads)
foreach(target grainbreak_core grainbreak_cgal)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-maybe-uninitialized)
  if(GRAINBREAK_NATIVE)
    target_compile_options(${target} PUBLIC -march=native)
  endif()
endforeach()

# The load ramp reproduces crushing.crush's Python arithmetic operation for operation: no contraction.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/cpp/grainbreak/force_ramp.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

# Python bindings: one file per domain, module grainbreak._core.
if(SKBUILD OR GRAINBREAK_PYTHON)
  find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB GRAINBREAK_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  pybind11_add_module(_core MODULE ${GRAINBREAK_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE grainbreak_core)
  install(TARGETS _core LIBRARY DESTINATION grainbreak)
endif()

if(GRAINBREAK_BENCHMARKS)
  file(GLOB GRAINBREAK_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/benchmarks/cpp/*.cpp)
  foreach(src ${GRAINBREAK_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE grainbreak_core)
    if(SKBUILD)
      install(TARGETS ${name} RUNTIME DESTINATION ${SKBUILD_SCRIPTS_DIR})
    endif()
  endforeach()
endif()
