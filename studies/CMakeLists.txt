# Studies: sweeps and Monte Carlo over one graph, on a pool of threads (blockflow/study.hpp).
# A library above the runtime, for the CLI's `blockflow study` and for other front ends.
add_library(blockflow_studies STATIC
  src/study_file.cpp
  src/study_runner.cpp
)
add_library(blockflow::studies ALIAS blockflow_studies)
set_target_properties(blockflow_studies PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_studies PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(blockflow_studies PUBLIC blockflow::runtime
                      PRIVATE Threads::Threads dragonbox::dragonbox_to_chars blockflow_warnings)
target_compile_definitions(blockflow_studies PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}")
