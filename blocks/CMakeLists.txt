add_library(blockflow_blocks STATIC
  src/builtin.cpp
  src/continuous.cpp
  src/csv_source.cpp
  src/delay.cpp
  src/filters.cpp
  src/math.cpp
  src/metrics.cpp
  src/noise.cpp
  src/signals.cpp
  src/sinks.cpp
  src/sources.cpp
  src/variable_delay.cpp
)
add_library(blockflow::blocks ALIAS blockflow_blocks)
set_target_properties(blockflow_blocks PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(blockflow_blocks PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(blockflow_blocks PUBLIC blockflow::runtime PRIVATE Eigen3::Eigen Threads::Threads
                      blockflow_warnings)
