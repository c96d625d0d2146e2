# Builds `liggghts-attrition`: the stock LIGGGHTS library (libliggghts.so, Debian package)
# plus our fix styles (attrition/log, gas/drag), registered at start-up in main.cpp.
cmake_minimum_required(VERSION 3.13)
project(liggghts_attrition CXX)

set(CMAKE_CXX_STANDARD 11)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2")

find_package(MPI REQUIRED COMPONENTS CXX)

set(LIGGGHTS_INCLUDE_DIR "/usr/include/liggghts" CACHE PATH "LIGGGHTS headers")
find_library(LIGGGHTS_LIBRARY NAMES liggghts REQUIRED)
# generated style_*.h headers (the dev package does not ship them), see build.sh
set(STYLE_DIR "${CMAKE_BINARY_DIR}/styles")

add_executable(liggghts-attrition
  src/main.cpp
  src/fix_attrition_log.cpp
  src/fix_gas_drag.cpp
  src/line_geometry.cpp)
target_include_directories(liggghts-attrition PRIVATE ${STYLE_DIR} ${LIGGGHTS_INCLUDE_DIR})
target_compile_definitions(liggghts-attrition PRIVATE LAMMPS_SMALLBIG)
target_compile_options(liggghts-attrition PRIVATE -Wno-deprecated-declarations)
target_link_libraries(liggghts-attrition PRIVATE ${LIGGGHTS_LIBRARY} MPI::MPI_CXX)
