# mobman_pin._core: the compiled engine, a nanobind extension against the Pinocchio C++ library
# that the `pin` wheel ships (found through cmeel's prefix). Built by scikit-build-core
# (pyproject.toml); see src/README.md for the layout.
cmake_minimum_required(VERSION 3.18)
project(mobman_pin_core LANGUAGES NONE)

# package data: the shipped robots and scenarios (installed whether or not the extension builds)
install(DIRECTORY urdf/ DESTINATION mobman_pin/data/urdf)
install(DIRECTORY scenarios/ DESTINATION mobman_pin/data/scenarios)

# Without a C++ compiler the package installs without its extension: mobman_pin.sim._engine then
# warns once and the python engine runs.
include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(WARNING "no C++ compiler found: installing mobman_pin without its compiled engine "
                  "(install g++ and reinstall to get it)")
  return()
endif()
enable_language(CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# No -march/-mtune: the extension calls the wheel's explicitly instantiated Pinocchio templates,
# compiled for the baseline x86-64; other flags change Eigen's alignment and it crashes.
foreach(flag IN ITEMS CMAKE_CXX_FLAGS CMAKE_CXX_FLAGS_RELEASE)
  if(${flag} MATCHES "-march=|-mtune=|-mavx")
    message(FATAL_ERROR "${flag} = '${${flag}}' sets an instruction set: the extension must use the "
                        "pin wheel's flags (no -march, -mavx), or it crashes inside Pinocchio")
  endif()
endforeach()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# cmeel's prefix (pin, libpinocchio, coal, boost, eigen, urdfdom): one or more folders
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR CMEEL_PREFIX STREQUAL "")
  message(FATAL_ERROR "`${Python_EXECUTABLE} -m cmeel cmake` failed: install the build "
                      "requirements (pip install pin cmeel-eigen cmeel-urdfdom-headers)")
endif()
string(REPLACE ":" ";" CMEEL_PREFIX "${CMEEL_PREFIX}")
list(APPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIX})

set(Boost_NO_WARN_NEW_VERSIONS ON)  # cmeel-boost is newer than this CMake's FindBoost
find_package(pinocchio REQUIRED)
if(DEFINED MOBMAN_PIN_VERSION AND NOT pinocchio_VERSION VERSION_EQUAL MOBMAN_PIN_VERSION)
  message(FATAL_ERROR "found Pinocchio ${pinocchio_VERSION} in ${pinocchio_DIR}, but pyproject.toml "
                      "pins pin==${MOBMAN_PIN_VERSION}: build with that pin")
endif()

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
find_package(nanobind CONFIG REQUIRED)

# NOMINSIZE: nanobind would otherwise compile with -Os (it optimizes the bindings for size);
# -DMOBMAN_NOSTRIP=ON keeps the symbols (for profiling)
option(MOBMAN_NOSTRIP "keep the extension's symbols (profiling)" OFF)
set(_strip "")
if(MOBMAN_NOSTRIP)
  set(_strip NOSTRIP)
endif()
nanobind_add_module(_core NB_STATIC NOMINSIZE ${_strip}
  src/mobman/constrained_model.cpp
  src/mobman/model_io.cpp
  src/mobman/engine.cpp
  src/mobman/contact.cpp
  src/bindings.cpp
  src/bindings_contact.cpp)
target_include_directories(_core PRIVATE src)
# The engine's matrices are small (n <= ~20): Eigen's blocked GEMM (packing, kernels) costs more
# than the arithmetic there, so products up to rows + cols + depth < 64 use the
# coefficient-based kernel (a speed choice only: results equal to round-off).
target_compile_definitions(_core PRIVATE EIGEN_GEMM_TO_COEFFBASED_THRESHOLD=64)
target_link_libraries(_core PRIVATE pinocchio::pinocchio_default)
# libpinocchio_default.so sits in site-packages/cmeel.prefix/lib, the extension in
# site-packages/mobman_pin/
set_target_properties(_core PROPERTIES
  INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib"
  BUILD_WITH_INSTALL_RPATH OFF)

# the pin version the extension was built against, readable without loading the extension
configure_file(src/_build_info.py.in "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py" @ONLY)

install(TARGETS _core LIBRARY DESTINATION mobman_pin)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py" DESTINATION mobman_pin)
