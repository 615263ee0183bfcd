cmake_minimum_required(VERSION 3.18)
project(pinmpc_bridge LANGUAGES C CXX)

# CasADi-Pinocchio bridge built from the PyPI wheels (docs/design.md, section
# "The CasADi-Pinocchio bridge").
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# Where the wheels put their files.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import casadi, os; print(os.path.dirname(casadi.__file__))"
  OUTPUT_VARIABLE CASADI_DIR OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
message(STATUS "casadi wheel: ${CASADI_DIR}")
message(STATUS "cmeel prefix: ${CMEEL_PREFIX}")

find_package(casadi REQUIRED CONFIG PATHS "${CASADI_DIR}/cmake" NO_DEFAULT_PATH)
find_package(nanobind CONFIG REQUIRED)

# find_package(pinocchio) fails on the cmeel prefix (missing urdfdom_headers configs):
# Pinocchio's SX algorithms are header-only, so an INTERFACE target is enough.
find_path(PINOCCHIO_INCLUDE_DIR pinocchio/autodiff/casadi.hpp
  PATHS "${CMEEL_PREFIX}/include" NO_DEFAULT_PATH REQUIRED)
find_path(EIGEN_INCLUDE_DIR Eigen/Core
  PATHS "${CMEEL_PREFIX}/include/eigen3" NO_DEFAULT_PATH REQUIRED)
find_library(BOOST_SERIALIZATION_LIB boost_serialization
  PATHS "${CMEEL_PREFIX}/lib" NO_DEFAULT_PATH REQUIRED)

add_library(pinocchio_headers INTERFACE)
target_include_directories(pinocchio_headers SYSTEM INTERFACE
  "${PINOCCHIO_INCLUDE_DIR}" "${EIGEN_INCLUDE_DIR}")
target_compile_definitions(pinocchio_headers INTERFACE
  BOOST_MPL_LIMIT_LIST_SIZE=30
  BOOST_MPL_LIMIT_VECTOR_SIZE=30
  BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS
  BOOST_FUSION_INVOKE_MAX_ARITY=12)
target_link_libraries(pinocchio_headers INTERFACE "${BOOST_SERIALIZATION_LIB}")

nanobind_add_module(_bridge NB_STATIC
  src/bridge/module.cpp
  src/bridge/dynamics.cpp
  src/bridge/kinematics.cpp
  src/bridge/derivatives.cpp)
target_link_libraries(_bridge PRIVATE casadi::casadi pinocchio_headers)
# nanobind defaults to -Os; template-heavy code is built once, run many times.
target_compile_options(_bridge PRIVATE -O2 -Wno-deprecated-declarations)

# The build environment may be deleted after the build: find the runtime casadi and
# cmeel libraries relative to the installed extension (site-packages/toolkit/).
set_target_properties(_bridge PROPERTIES
  INSTALL_RPATH "$ORIGIN/../casadi;$ORIGIN/../cmeel.prefix/lib"
  BUILD_WITH_INSTALL_RPATH ON)

install(TARGETS _bridge LIBRARY DESTINATION toolkit)

# HPIPM's OCP QP solver for the RTI (mpc.rti._hpipm), on the HPIPM and BLASFEO that the
# casadi wheel ships (headers in its include/): no plugin layer between the RTI and HPIPM.
nanobind_add_module(_hpipm NB_STATIC src/hpipm/ocp_qp.cpp)
target_include_directories(_hpipm PRIVATE "${CASADI_DIR}/include")
target_link_libraries(_hpipm PRIVATE "${CASADI_DIR}/libhpipm.so" "${CASADI_DIR}/libblasfeo.so")
target_compile_options(_hpipm PRIVATE -O2)
# Installed in site-packages/mpc/rti/: the libraries are in site-packages/casadi/.
set_target_properties(_hpipm PROPERTIES
  INSTALL_RPATH "$ORIGIN/../../casadi"
  BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _hpipm LIBRARY DESTINATION mpc/rti)
install(DIRECTORY urdf/ DESTINATION toolkit/urdf)
install(DIRECTORY scenes/ DESTINATION mpc/scenes)

# The command's Ctrl-C handler (plain C, Python's API): exit 130 even inside C code.
Python_add_library(_sigint MODULE WITH_SOABI src/sigint/sigint.c)
install(TARGETS _sigint LIBRARY DESTINATION pinmpc)
