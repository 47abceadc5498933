# The engine's compiled core: one nanobind extension, odt_cli.engine._core.
# Built by scikit-build-core when `pip install .` runs; for a build in the source
# tree see the README's "Developing" section.
cmake_minimum_required(VERSION 3.18...3.31)
project(odt_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# one file per concern (csrc/*.cpp); bindings.cpp is the only one that sees nanobind
file(GLOB ODT_CORE_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/*.cpp")
nanobind_add_module(_core NB_STATIC ${ODT_CORE_SOURCES})
target_compile_options(_core PRIVATE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-O3 -Wall -Wextra -fno-math-errno -fno-trapping-math -ffp-contract=off>)
# no -ffast-math: the kernels must give the numba engine's results bit for bit.
# -fno-trapping-math only says no code traps on or reads the FP exception flags
# (none does): loops with selects then vectorise, each lane the same IEEE
# operations, so the same bits (the polish's trials, 12 % of its time).
target_link_libraries(_core PRIVATE Threads::Threads)

install(TARGETS _core LIBRARY DESTINATION odt_cli/engine)
