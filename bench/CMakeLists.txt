# The benchmark suite (Google Benchmark). `scripts/bench` builds it in Release and prints the
# markdown table; CTest only runs `bench_smoke`: every benchmark once, at a tiny size.
find_package(benchmark REQUIRED)

# blockflow_add_benchmark(<name> SOURCES <files>...): a benchmark executable with the project's
# warnings, linked against the runtime, the built-in blocks and Google Benchmark, and told where
# the blockflow executable is (for the benchmarks that run it as a child process).
function(blockflow_add_benchmark name)
  cmake_parse_arguments(ARG "" "" "SOURCES" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE blockflow::runtime blockflow::blocks blockflow::studies
                        benchmark::benchmark blockflow_warnings)
  # Benchmarks are always optimised, whatever the tree's build type (asserts stay as configured).
  target_compile_options(${name} PRIVATE $<$<NOT:$<CONFIG:Release>>:-O2>)
  target_compile_definitions(${name} PRIVATE BLOCKFLOW_EXE="$<TARGET_FILE:blockflow>"
                             BLOCKFLOW_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(${name} blockflow ${BLOCKFLOW_PLUGIN_TARGETS}
                   bench_leaky_integrator)
  target_compile_definitions(${name} PRIVATE
    BLOCKFLOW_BENCH_PLUGIN_DIR="${CMAKE_CURRENT_BINARY_DIR}/plugins")
endfunction()

# The plugin of docs/writing-a-plugin.md, built from its very file, in a folder of its own: the
# plain block that the scaling rows compare with the built-in lowpass.
add_library(bench_leaky_integrator MODULE ${PROJECT_SOURCE_DIR}/tests/external_plugin/leaky_integrator.cpp)
set_target_properties(bench_leaky_integrator PROPERTIES PREFIX "" OUTPUT_NAME leaky_integrator
  CXX_VISIBILITY_PRESET hidden LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/plugins)
target_link_libraries(bench_leaky_integrator PRIVATE blockflow::sdk)
target_compile_options(bench_leaky_integrator PRIVATE $<$<NOT:$<CONFIG:Release>>:-O2>)

blockflow_add_benchmark(blockflow_bench SOURCES
  main.cpp
  bench_blocks.cpp
  bench_paper.cpp
  bench_scaling.cpp
  bench_system.cpp
  bench_study.cpp
)

if(BLOCKFLOW_BUILD_TESTS)
  # Builds and one short iteration of every benchmark, at small sizes (--smoke); no timing is
  # checked here.
  add_test(NAME bench_smoke COMMAND blockflow_bench --smoke --rounds=2 --benchmark_min_time=0)
  set_tests_properties(bench_smoke PROPERTIES TIMEOUT 60)
endif()
