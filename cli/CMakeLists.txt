# The blockflow command-line program: an application over the runtime library, the built-in
# blocks and the plugins it loads, so it is added after all of them.
add_executable(blockflow main.cpp common.cpp dot.cpp plot.cpp progress.cpp schema.cpp study.cpp)
target_link_libraries(blockflow PRIVATE blockflow::runtime blockflow::blocks blockflow::studies CLI11::CLI11
                      blockflow_warnings)
target_compile_definitions(blockflow PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}")
install(TARGETS blockflow RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
