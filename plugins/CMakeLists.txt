include(${PROJECT_SOURCE_DIR}/cmake/BlockflowPlugin.cmake)
set(BLOCKFLOW_PLUGIN_OUTPUT_DIR ${PROJECT_BINARY_DIR}/${BLOCKFLOW_PLUGIN_SUBDIR})

# The math both differentiators share (header-only).
add_library(blockflow_differentiator_core INTERFACE)
add_library(blockflow::differentiator_core ALIAS blockflow_differentiator_core)
target_include_directories(blockflow_differentiator_core INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/differentiator_core/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)

set(BLOCKFLOW_PLUGIN_TARGETS high_gain_differentiator two_step_differentiator taylor_shift
    savitzky_golay_differentiator kalman_differentiator levant_differentiator)
set(BLOCKFLOW_PLUGIN_TARGETS ${BLOCKFLOW_PLUGIN_TARGETS} PARENT_SCOPE)  # the tests and bench need them built
foreach(plugin ${BLOCKFLOW_PLUGIN_TARGETS})
  blockflow_add_plugin(${plugin} SOURCES ${plugin}/${plugin}.cpp
                       LIBRARIES blockflow_differentiator_core Eigen3::Eigen blockflow_warnings)
  install(TARGETS ${plugin} LIBRARY DESTINATION ${BLOCKFLOW_PLUGIN_SUBDIR})
endforeach()

set_target_properties(blockflow_differentiator_core PROPERTIES EXPORT_NAME differentiator_core)
install(TARGETS blockflow_differentiator_core EXPORT blockflowTargets)
install(DIRECTORY differentiator_core/include/blockflow DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
