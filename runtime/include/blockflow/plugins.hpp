// Finding and loading plugin libraries (Boost.DLL).
//
// Search path, first match of a type name wins:
//   1. folders given by the caller (the CLI's --plugin-path DIR, repeatable),
//   2. BLOCKFLOW_PLUGIN_PATH (colon-separated),
//   3. the project's own plugins: <folder of libblockflow_runtime>/blockflow/plugins, which is
//      right in both the build tree and an installed tree.
// Graphs name block types only, never files: a graph cannot make the runtime load code.
#pragma once

#include <filesystem>
#include <vector>

#include "blockflow/registry.hpp"

namespace blockflow {

/// The folders BLOCKFLOW_PLUGIN_PATH names (':'-separated, empty entries skipped).
std::vector<std::filesystem::path> plugin_path_from_environment();

/// The folders searched for plugins, in order (existing or not): `extra`, then
/// BLOCKFLOW_PLUGIN_PATH's, then default_plugin_dir().
std::vector<std::filesystem::path> plugin_search_path(
    const std::vector<std::filesystem::path>& extra = {});

/// The project's own plugin folder, next to the runtime library.
std::filesystem::path default_plugin_dir();

/// Loads one plugin library into `registry`. Its block types get `origin` = the file.
/// @throws Error when the file is not a loadable blockflow plugin of this ABI version.
void load_plugin(Registry& registry, const std::filesystem::path& file);

/// Loads every "*.so" file of every folder on the search path. A file that fails is recorded in
/// registry.failed_plugins() (file -> reason) and loading goes on. A folder or file that another
/// user could have written (docs/writing-a-plugin.md, "Search path and failures") is skipped
/// and recorded the same way, as is a file that is not a whole ELF shared object for this
/// machine.
void load_plugins(Registry& registry, const std::vector<std::filesystem::path>& extra = {});

}  // namespace blockflow
