# The Python module: `import blockflow` (python/blockflow, over the native blockflow._core),
# built with Debian's pybind11 when it and Python's headers are present. In the build tree it is
# build/python/blockflow (PYTHONPATH=build/python); `cmake --install` puts it in the
# interpreter's site-packages layout under the prefix (BLOCKFLOW_PYTHON_INSTALL_DIR).
# Debian's interpreter, for which python3-numpy is installed, unless -DPython_EXECUTABLE names
# another (a pyenv or virtualenv python3 first on PATH would have no numpy).
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.6 CONFIG QUIET)
if(NOT pybind11_FOUND OR NOT Python_FOUND)
  message(STATUS "blockflow: no Python module (pybind11-dev and python3-dev add it)")
  set(BLOCKFLOW_HAVE_PYTHON OFF PARENT_SCOPE)
  return()
endif()

set(BLOCKFLOW_PYTHON_DIR ${PROJECT_BINARY_DIR}/python/blockflow)
pybind11_add_module(blockflow_python MODULE src/module.cpp)
set_target_properties(blockflow_python PROPERTIES
  OUTPUT_NAME _core
  LIBRARY_OUTPUT_DIRECTORY ${BLOCKFLOW_PYTHON_DIR})
target_link_libraries(blockflow_python PRIVATE blockflow::app blockflow_warnings)
target_compile_definitions(blockflow_python PRIVATE BLOCKFLOW_VERSION="${PROJECT_VERSION}")

# The package's Python files beside the module, in the build tree as they will be installed.
set(BLOCKFLOW_PYTHON_FILES __init__.py errors.py _html.py _core.pyi py.typed)
foreach(f ${BLOCKFLOW_PYTHON_FILES})
  configure_file(blockflow/${f} ${BLOCKFLOW_PYTHON_DIR}/${f} COPYONLY)
endforeach()

# Where `cmake --install` puts the package: the interpreter's platlib below the prefix
# (lib/python3.11/dist-packages on Debian, lib/python3.11/site-packages elsewhere).
execute_process(
  COMMAND ${Python_EXECUTABLE} -c
          "import sysconfig; p=sysconfig.get_path('platlib'); print(p[p.rindex('/lib/')+1:])"
  OUTPUT_VARIABLE BLOCKFLOW_PYTHON_PLATLIB OUTPUT_STRIP_TRAILING_WHITESPACE)
set(BLOCKFLOW_PYTHON_INSTALL_DIR ${BLOCKFLOW_PYTHON_PLATLIB} CACHE STRING
    "where `cmake --install` puts the blockflow Python package, relative to the prefix")
# The installed module finds libblockflow_runtime.so (and through it the plugins) in <prefix>/lib.
file(RELATIVE_PATH to_lib
     ${CMAKE_INSTALL_PREFIX}/${BLOCKFLOW_PYTHON_INSTALL_DIR}/blockflow
     ${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR})
set_target_properties(blockflow_python PROPERTIES INSTALL_RPATH "$ORIGIN/${to_lib}")
install(TARGETS blockflow_python LIBRARY DESTINATION ${BLOCKFLOW_PYTHON_INSTALL_DIR}/blockflow)
list(TRANSFORM BLOCKFLOW_PYTHON_FILES PREPEND blockflow/)
install(FILES ${BLOCKFLOW_PYTHON_FILES} DESTINATION ${BLOCKFLOW_PYTHON_INSTALL_DIR}/blockflow)

set(BLOCKFLOW_HAVE_PYTHON ON PARENT_SCOPE)
set(BLOCKFLOW_PYTHON_EXECUTABLE ${Python_EXECUTABLE} PARENT_SCOPE)
message(STATUS "blockflow: Python module for ${Python_EXECUTABLE} (${Python_VERSION})")
