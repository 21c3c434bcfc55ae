# The blockflow command-line program: its arguments, its words and its server, over the
# application layer (app/), which the Python module (python/) shares.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib>=0.11)
add_executable(blockflow main.cpp commands.cpp progress.cpp study.cpp serve.cpp)
target_link_libraries(blockflow PRIVATE blockflow::app CLI11::CLI11 PkgConfig::HTTPLIB
                      Threads::Threads blockflow_warnings)
# The workbench's page (web/, built into the build tree's share/blockflow/web) beside the program:
# the build tree mirrors the installed layout.
target_compile_definitions(blockflow PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}"
                           BLOCKFLOW_WEB_SUBDIR="${CMAKE_INSTALL_DATADIR}/blockflow/web")
install(TARGETS blockflow RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
