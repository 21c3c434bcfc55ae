# An out-of-tree plugin project, built against an installed blockflow by the test suite.
cmake_minimum_required(VERSION 3.25)
project(leaky_integrator_plugin LANGUAGES CXX)

find_package(blockflow CONFIG REQUIRED)

blockflow_add_plugin(leaky_integrator SOURCES leaky_integrator.cpp)
install(TARGETS leaky_integrator LIBRARY DESTINATION ${BLOCKFLOW_PLUGIN_INSTALL_DIR})
