# Studies: sweeps and Monte Carlo over one graph, on a pool of threads (blockflow/study.hpp).
# A library above the runtime, for the CLI's `blockflow study` and for other front ends.
add_library(blockflow_studies STATIC
  src/graph_keys.cpp
  src/mpi_distribution.cpp
  src/ordered_results.cpp
  src/rank_messages.cpp
  src/replicate_pool.cpp
  src/resume.cpp
  src/row_schema.cpp
  src/run_index.cpp
  src/run_maker.cpp
  src/statistics.cpp
  src/study_file.cpp
  src/study_minimize.cpp
  src/study_plots.cpp
  src/study_files.cpp
  src/study_identity.cpp
  src/study_outputs.cpp
  src/study_process.cpp
  src/study_report.cpp
  src/study_runner.cpp
  src/task_source.cpp
  src/tuning.cpp
)
add_library(blockflow::studies ALIAS blockflow_studies)
set_target_properties(blockflow_studies PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_studies PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(blockflow_studies PUBLIC blockflow::runtime
                      PRIVATE Threads::Threads blockflow_warnings)
target_compile_definitions(blockflow_studies PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}")

# Across ranks and machines (mpirun -n N blockflow study ...): with MPI when CMake finds it.
# The C API from C++, without the deprecated C++ bindings.
set(MPI_CXX_SKIP_MPICXX ON)
find_package(MPI COMPONENTS CXX)
if(MPI_CXX_FOUND)
  target_link_libraries(blockflow_studies PRIVATE MPI::MPI_CXX)
  target_compile_definitions(blockflow_studies PRIVATE BLOCKFLOW_HAVE_MPI)
  message(STATUS "blockflow: studies across MPI ranks (MPI ${MPI_CXX_VERSION})")
else()
  message(STATUS "blockflow: no MPI found; studies run in one process (libopenmpi-dev adds MPI)")
endif()
set(BLOCKFLOW_HAVE_MPI ${MPI_CXX_FOUND} PARENT_SCOPE)
