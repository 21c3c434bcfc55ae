cmake_minimum_required(VERSION 3.25)
project(blockflow VERSION 0.1.0 DESCRIPTION "A small, fast block-diagram runtime" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(BLOCKFLOW_WERROR "Treat warnings as errors" OFF)
option(BLOCKFLOW_BUILD_TESTS "Build the tests" ON)
option(BLOCKFLOW_BUILD_BENCH "Build the benchmarks" ON)

include(GNUInstallDirs)

# The build tree mirrors the installed layout, so the runtime finds its plugins the same way in
# both: <prefix>/bin/blockflow, <prefix>/lib/libblockflow_runtime.so, <prefix>/lib/blockflow/plugins.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_BINDIR})
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_LIBDIR})
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_LIBDIR})
set(BLOCKFLOW_PLUGIN_SUBDIR ${CMAKE_INSTALL_LIBDIR}/blockflow/plugins)
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR};$ORIGIN/../..")

find_package(Boost 1.74 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)

add_library(blockflow_warnings INTERFACE)
target_compile_options(blockflow_warnings INTERFACE -Wall -Wextra -Wpedantic
                       # designated initialisers may leave members at their defaults
                       -Wno-missing-field-initializers
                       # GCC 12 reports std::string concatenation at -O3 falsely (GCC bug 105329)
                       $<$<AND:$<CXX_COMPILER_ID:GNU>,$<VERSION_LESS:$<CXX_COMPILER_VERSION>,13>>:-Wno-restrict>
                       $<$<BOOL:${BLOCKFLOW_WERROR}>:-Werror>)

add_subdirectory(runtime)
add_subdirectory(blocks)
add_subdirectory(runtime/cli)
add_subdirectory(plugins)

if(BLOCKFLOW_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(BLOCKFLOW_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# The CMake package: find_package(blockflow CONFIG) gives blockflow::sdk and
# blockflow_add_plugin() to out-of-tree plugin projects.
include(CMakePackageConfigHelpers)
set(BLOCKFLOW_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/blockflow)
configure_package_config_file(cmake/blockflowConfig.cmake.in
  ${PROJECT_BINARY_DIR}/blockflowConfig.cmake
  INSTALL_DESTINATION ${BLOCKFLOW_CMAKE_DIR}
  PATH_VARS BLOCKFLOW_PLUGIN_SUBDIR)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/blockflowConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(EXPORT blockflowTargets NAMESPACE blockflow:: DESTINATION ${BLOCKFLOW_CMAKE_DIR})
install(FILES ${PROJECT_BINARY_DIR}/blockflowConfig.cmake
              ${PROJECT_BINARY_DIR}/blockflowConfigVersion.cmake
              cmake/BlockflowPlugin.cmake
        DESTINATION ${BLOCKFLOW_CMAKE_DIR})
