find_package(GTest REQUIRED)
include(GoogleTest)

# Broken and throwing plugin fixtures, and "hold" (tests/fixtures/hold.cpp: holds a run at a
# simulated time until the test releases it), in their own folder (never on the default search
# path). Every test knows the folder and has "hold" built.
set(BLOCKFLOW_FIXTURE_PLUGIN_DIR ${CMAKE_CURRENT_BINARY_DIR}/plugin_fixtures)
foreach(fixture wrong_abi no_symbols throwing register_throws abi_throws throws_non_std
        forged_build no_build_info takes_a_builtin_name hold)
  add_library(fixture_${fixture} MODULE fixtures/${fixture}.cpp)
  set_target_properties(fixture_${fixture} PROPERTIES PREFIX "" OUTPUT_NAME ${fixture}
                        LIBRARY_OUTPUT_DIRECTORY ${BLOCKFLOW_FIXTURE_PLUGIN_DIR})
  target_link_libraries(fixture_${fixture} PRIVATE blockflow::sdk)
endforeach()
# One test executable per unit; all share tests/support.hpp.
function(blockflow_add_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE blockflow::runtime blockflow::blocks blockflow::studies
                        Eigen3::Eigen
                        GTest::gtest_main GTest::gmock blockflow_warnings)
  target_compile_definitions(${name} PRIVATE
    BLOCKFLOW_EXE="$<TARGET_FILE:blockflow>"
    BLOCKFLOW_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    BLOCKFLOW_BINARY_DIR="${PROJECT_BINARY_DIR}"
    BLOCKFLOW_MPIEXEC="$<$<BOOL:${BLOCKFLOW_HAVE_MPI}>:${MPIEXEC_EXECUTABLE}>"
    BLOCKFLOW_FIXTURE_PLUGIN_DIR="${BLOCKFLOW_FIXTURE_PLUGIN_DIR}")
  add_dependencies(${name} blockflow ${BLOCKFLOW_PLUGIN_TARGETS} fixture_hold)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${test_sources})
  get_filename_component(name ${src} NAME_WE)
  blockflow_add_test(${name})
endforeach()

# cmake --install, then an out-of-tree plugin project built with find_package(blockflow).
add_test(NAME install_and_external_plugin
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
                 $<$<BOOL:${BLOCKFLOW_HAVE_PYTHON}>:${BLOCKFLOW_PYTHON_EXECUTABLE}>)
set_tests_properties(install_and_external_plugin PROPERTIES TIMEOUT 300)

# The plugin of docs/writing-a-plugin.md, from its very file: a block written the plain way.
add_library(fixture_docs_leaky MODULE external_plugin/leaky_integrator.cpp)
set_target_properties(fixture_docs_leaky PROPERTIES PREFIX "" OUTPUT_NAME leaky_integrator
                      CXX_VISIBILITY_PRESET hidden
                      LIBRARY_OUTPUT_DIRECTORY ${BLOCKFLOW_FIXTURE_PLUGIN_DIR})
target_link_libraries(fixture_docs_leaky PRIVATE blockflow::sdk)
add_dependencies(test_plugins fixture_docs_leaky)
target_include_directories(test_plugins PRIVATE ${PROJECT_SOURCE_DIR}/runtime/src)  # elf_check.hpp
target_include_directories(test_study_units PRIVATE ${PROJECT_SOURCE_DIR}/studies/src)  # its units
add_dependencies(test_plugins fixture_wrong_abi fixture_no_symbols fixture_throwing fixture_register_throws
                 fixture_abi_throws fixture_throws_non_std fixture_forged_build
                 fixture_no_build_info fixture_takes_a_builtin_name)
add_dependencies(test_faults fixture_throws_non_std)
foreach(t test_differentiators test_paper_graphs test_compensation test_step_stability
        test_taylor_shift test_savitzky_golay)
  target_link_libraries(${t} PRIVATE blockflow::differentiator_core)
endforeach()

option(BLOCKFLOW_FUZZ "Build the libFuzzer targets for the graph and study loaders (clang only)" OFF)
if(BLOCKFLOW_FUZZ)
  add_subdirectory(fuzz)
endif()

# The Python module's tests (pytest), on the module of this build tree and the CLI beside it.
if(BLOCKFLOW_HAVE_PYTHON)
  foreach(t run api study threads docs display)
    add_test(NAME python.${t}
             COMMAND ${BLOCKFLOW_PYTHON_EXECUTABLE} -m pytest -q -p no:cacheprovider
                     ${CMAKE_CURRENT_SOURCE_DIR}/python/test_${t}.py)
    set_tests_properties(python.${t} PROPERTIES
      ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;BLOCKFLOW_CLI=$<TARGET_FILE:blockflow>;BLOCKFLOW_FIXTURE_PLUGIN_DIR=${BLOCKFLOW_FIXTURE_PLUGIN_DIR};MPLBACKEND=Agg"
      TIMEOUT 300)
  endforeach()
endif()

# `blockflow serve` is tested over HTTP with the same library it serves with.
target_link_libraries(test_serve PRIVATE PkgConfig::HTTPLIB)

# The workbench page in headless Chromium (tests/browser/workbench.mjs, playwright-core from the
# page's own node_modules); skipped, saying why, without Chromium or the page's bundle.
if(BLOCKFLOW_HAVE_WEB)
  add_test(NAME browser.workbench
           COMMAND ${BLOCKFLOW_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/workbench.mjs)
  set_tests_properties(browser.workbench PROPERTIES
    ENVIRONMENT "BLOCKFLOW_EXE=$<TARGET_FILE:blockflow>;BLOCKFLOW_SOURCE_DIR=${PROJECT_SOURCE_DIR};BLOCKFLOW_WEB_MODULES=${BLOCKFLOW_WEB_MODULES};BLOCKFLOW_WEB_DIR=${BLOCKFLOW_WEB_DIR};BLOCKFLOW_FIXTURE_PLUGIN_DIR=${BLOCKFLOW_FIXTURE_PLUGIN_DIR};CHROMIUM=/usr/bin/chromium"
    SKIP_RETURN_CODE 77 TIMEOUT 600 RUN_SERIAL ON)
  add_test(NAME web.typecheck
           COMMAND ${BLOCKFLOW_WEB_MODULES}/.bin/tsc --noEmit -p ${BLOCKFLOW_WEB_TSCONFIG})
  set_tests_properties(web.typecheck PROPERTIES TIMEOUT 300)
else()
  add_test(NAME browser.workbench
           COMMAND sh -c "echo 'SKIPPED: the workbench page was not built (no npm)'; exit 77")
  set_tests_properties(browser.workbench PROPERTIES SKIP_RETURN_CODE 77)
endif()
