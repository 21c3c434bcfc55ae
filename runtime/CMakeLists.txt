add_library(blockflow_runtime SHARED
  src/block.cpp
  src/block_arena.cpp
  src/block_configuration.cpp
  src/builder.cpp
  src/csv.cpp
  src/cvode.cpp
  src/diagram.cpp
  src/dopri5.cpp
  src/elf_check.cpp
  src/evaluation_plan.cpp
  src/graph.cpp
  src/graph_reader.cpp
  src/layout.cpp
  src/linear.cpp
  src/output_claims.cpp
  src/output_file.cpp
  src/plugins.cpp
  src/registry.cpp
  src/schedule.cpp
  src/solver.cpp
  src/step_stability.cpp
  src/text.cpp
  src/width_propagation.cpp
)
add_library(blockflow::runtime ALIAS blockflow_runtime)
target_include_directories(blockflow_runtime PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(blockflow_runtime
  PUBLIC nlohmann_json::nlohmann_json Boost::headers
  PRIVATE blockflow_warnings Eigen3::Eigen dragonbox::dragonbox_to_chars ${CMAKE_DL_LIBS}
          SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared SUNDIALS::sunmatrixdense_shared
          SUNDIALS::sunlinsoldense_shared)
target_compile_definitions(blockflow_runtime PUBLIC BOOST_DLL_USE_STD_FS)
set_target_properties(blockflow_runtime PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  EXPORT_NAME runtime)

# The plugin SDK: what a plugin links against (headers, the runtime library, nlohmann-json).
add_library(blockflow_sdk INTERFACE)
add_library(blockflow::sdk ALIAS blockflow_sdk)
target_link_libraries(blockflow_sdk INTERFACE blockflow_runtime)
set_target_properties(blockflow_sdk PROPERTIES EXPORT_NAME sdk)

install(TARGETS blockflow_runtime blockflow_sdk EXPORT blockflowTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/blockflow DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
