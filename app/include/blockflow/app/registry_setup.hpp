// The block types a front end offers: the built-in blocks and the plugins of the folders it is
// given, of BLOCKFLOW_PLUGIN_PATH and of the install, with what it should warn of.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "blockflow/registry.hpp"

namespace blockflow::app {

/// Why `dir` is no folder to load plugins from ("no such folder", "not a folder"); "" when it
/// is one.
std::string folder_problem(const std::filesystem::path& dir);

/// A registry of the built-in blocks and the plugins found in `dirs`, then in
/// BLOCKFLOW_PLUGIN_PATH's folders and the installed ones.
std::unique_ptr<Registry> load_registry(const std::vector<std::filesystem::path>& dirs);

/// What a front end warns of on every command: BLOCKFLOW_PLUGIN_PATH folders that are not there
/// (a search path may name those), and folders or files refused as others could have written
/// them. A broken plugin file is no warning: it shows in the list of block types and in the
/// error for a type it would have provided.
std::vector<std::string> plugin_warnings(const Registry& registry);

}  // namespace blockflow::app
