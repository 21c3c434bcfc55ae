# The application layer: what every front end (the blockflow program in cli/, the Python module
# in python/) does the same way over the runtime, the blocks and the studies: a graph's run with
# its output folder, lock, metrics.json and figures; a study's run; the block types' docs and
# the graph format's schema; DOT. The front ends add their own words (option names, printing,
# exit statuses) around it.
add_library(blockflow_app STATIC
  src/block_docs.cpp
  src/dot.cpp
  src/graph_run.cpp
  src/output_folder.cpp
  src/plots.cpp
  src/registry_setup.cpp
  src/study_job.cpp)
add_library(blockflow::app ALIAS blockflow_app)
set_target_properties(blockflow_app PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(blockflow_app PUBLIC blockflow::runtime blockflow::blocks blockflow::studies
                      PRIVATE blockflow_warnings)
