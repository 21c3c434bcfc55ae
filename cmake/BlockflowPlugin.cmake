# blockflow_add_plugin(<name> SOURCES <files>... [LIBRARIES <targets>...])
#
# Builds a blockflow plugin: a MODULE library linked against the runtime SDK, named <name>.so and
# placed where the runtime looks for plugins. In the blockflow tree that is the build's plugin
# folder; in an out-of-tree project it is the project's build folder (point --plugin-path or
# BLOCKFLOW_PLUGIN_PATH at it, or install it into <prefix>/lib/blockflow/plugins).
function(blockflow_add_plugin name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBRARIES" ${ARGN})
  if(NOT ARG_SOURCES)
    message(FATAL_ERROR "blockflow_add_plugin(${name}): SOURCES is required")
  endif()
  add_library(${name} MODULE ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES PREFIX "" CXX_VISIBILITY_PRESET hidden)
  target_compile_features(${name} PRIVATE cxx_std_20)
  if(TARGET blockflow::sdk)
    target_link_libraries(${name} PRIVATE blockflow::sdk ${ARG_LIBRARIES})
  else()
    target_link_libraries(${name} PRIVATE blockflow::runtime ${ARG_LIBRARIES})
  endif()
  if(DEFINED BLOCKFLOW_PLUGIN_OUTPUT_DIR)
    set_target_properties(${name} PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${BLOCKFLOW_PLUGIN_OUTPUT_DIR})
  endif()
endfunction()
