# The workbench page of `blockflow serve`: TypeScript (src/) bundled by esbuild into the build
# tree's share/blockflow/web, the place the program looks beside its bin/ (and installed there).
# The packages are those of package-lock.json, installed by `npm ci` into the build tree once per
# change of the lock file. Without npm the rest of blockflow builds, and the server says the page
# is missing.
find_program(BLOCKFLOW_NPM npm)
find_program(BLOCKFLOW_NODE node)
if(NOT BLOCKFLOW_NPM OR NOT BLOCKFLOW_NODE)
  message(STATUS "npm or node not found: the workbench page (web/) is not built; "
                 "`blockflow serve` serves the API only (scripts/setup-deps installs npm)")
  set(BLOCKFLOW_HAVE_WEB OFF PARENT_SCOPE)
  return()
endif()
set(BLOCKFLOW_HAVE_WEB ON PARENT_SCOPE)

set(modules ${CMAKE_CURRENT_BINARY_DIR}/node_modules)
set(BLOCKFLOW_WEB_MODULES ${modules} PARENT_SCOPE)
set(out ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_DATADIR}/blockflow/web)
set(BLOCKFLOW_WEB_DIR ${out} PARENT_SCOPE)
configure_file(package.json ${CMAKE_CURRENT_BINARY_DIR}/package.json COPYONLY)
configure_file(package-lock.json ${CMAKE_CURRENT_BINARY_DIR}/package-lock.json COPYONLY)
set(stamp ${CMAKE_CURRENT_BINARY_DIR}/npm-ci.stamp)
add_custom_command(OUTPUT ${stamp}
  COMMAND ${BLOCKFLOW_NPM} ci --no-audit --no-fund --loglevel=error
  COMMAND ${CMAKE_COMMAND} -E touch ${stamp}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
  COMMENT "npm ci (web/package-lock.json)"
  VERBATIM)
file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
add_custom_command(OUTPUT ${out}/app.js ${out}/app.css ${out}/index.html
  COMMAND ${CMAKE_COMMAND} -E env NODE_PATH=${modules}
          ${modules}/.bin/esbuild ${CMAKE_CURRENT_SOURCE_DIR}/src/main.tsx
          --bundle --minify --format=esm --target=es2020 --loader:.css=css --log-level=warning
          "--define:process.env.NODE_ENV=\"production\"" --outfile=${out}/app.js
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/index.html ${out}/index.html
  DEPENDS ${stamp} ${sources} ${CMAKE_CURRENT_SOURCE_DIR}/index.html
  COMMENT "Bundling the workbench page (esbuild)"
  VERBATIM)
add_custom_target(blockflow_web ALL DEPENDS ${out}/app.js)

# esbuild strips the types without checking them: `tsc --noEmit` does, as the CTest test
# web.typecheck (tests/CMakeLists.txt), over the sources with the build tree's node_modules.
set(BLOCKFLOW_WEB_TSCONFIG ${CMAKE_CURRENT_BINARY_DIR}/tsconfig.check.json PARENT_SCOPE)
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/tsconfig.check.json "{
  \"extends\": \"${CMAKE_CURRENT_SOURCE_DIR}/tsconfig.json\",
  \"compilerOptions\": {
    \"baseUrl\": \".\",
    \"paths\": {\"*\": [\"node_modules/@types/*\", \"node_modules/*\"]},
    \"typeRoots\": [\"node_modules/@types\"],
    \"types\": []
  },
  \"include\": [\"${CMAKE_CURRENT_SOURCE_DIR}/src\"]
}
")
install(DIRECTORY ${out} DESTINATION ${CMAKE_INSTALL_DATADIR}/blockflow)
