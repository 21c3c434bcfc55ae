# Built only with -DBLOCKFLOW_FUZZ=ON and clang; the rest of the tree should then be compiled
# with -fsanitize=fuzzer-no-link (see scripts/check-sanitizers) so coverage reaches the loader.
add_executable(fuzz_graph_loader fuzz_graph_loader.cpp)
target_link_libraries(fuzz_graph_loader PRIVATE blockflow::runtime blockflow::blocks)
target_compile_options(fuzz_graph_loader PRIVATE -fsanitize=fuzzer)
target_link_options(fuzz_graph_loader PRIVATE -fsanitize=fuzzer)
add_dependencies(fuzz_graph_loader high_gain_differentiator two_step_differentiator)

# The study loader: a study file parsed and checked against its graph.
add_executable(fuzz_study_loader fuzz_study_loader.cpp)
target_link_libraries(fuzz_study_loader PRIVATE blockflow::studies blockflow::blocks)
target_compile_definitions(fuzz_study_loader PRIVATE BLOCKFLOW_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_compile_options(fuzz_study_loader PRIVATE -fsanitize=fuzzer)
target_link_options(fuzz_study_loader PRIVATE -fsanitize=fuzzer)
add_dependencies(fuzz_study_loader ${BLOCKFLOW_PLUGIN_TARGETS})
