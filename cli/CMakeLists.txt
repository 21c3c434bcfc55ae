# The blockflow command-line program: an application over the runtime library, the built-in
# blocks and the plugins it loads, so it is added after all of them. Its commands are a library,
# which the Python module (python/) shares: the output folder's lock, metrics.json, DOT, plots.
add_library(blockflow_cli_commands STATIC common.cpp dot.cpp plot.cpp progress.cpp run.cpp schema.cpp
            study.cpp)
set_target_properties(blockflow_cli_commands PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_cli_commands PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(blockflow_cli_commands PUBLIC blockflow::runtime blockflow::blocks blockflow::studies
                      PRIVATE blockflow_warnings)

# `blockflow serve` (serve.cpp) is the program's alone: the Python module does not serve.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib>=0.11)
add_executable(blockflow main.cpp serve.cpp)
target_link_libraries(blockflow PRIVATE blockflow_cli_commands CLI11::CLI11 PkgConfig::HTTPLIB
                      Threads::Threads blockflow_warnings)
# The workbench's page (web/, built into the build tree's share/blockflow/web) beside the program:
# the build tree mirrors the installed layout.
target_compile_definitions(blockflow PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}"
                           BLOCKFLOW_WEB_SUBDIR="${CMAKE_INSTALL_DATADIR}/blockflow/web")
install(TARGETS blockflow RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
