# The blockflow command-line program: an application over the runtime library, the built-in
# blocks and the plugins it loads, so it is added after all of them. Its commands are a library,
# which the Python module (python/) shares: the output folder's lock, metrics.json, DOT, plots.
add_library(blockflow_cli_commands STATIC common.cpp dot.cpp plot.cpp progress.cpp schema.cpp
            study.cpp)
set_target_properties(blockflow_cli_commands PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_cli_commands PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(blockflow_cli_commands PUBLIC blockflow::runtime blockflow::blocks blockflow::studies
                      PRIVATE blockflow_warnings)

add_executable(blockflow main.cpp)
target_link_libraries(blockflow PRIVATE blockflow_cli_commands CLI11::CLI11
                      blockflow_warnings)
target_compile_definitions(blockflow PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}")
install(TARGETS blockflow RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
