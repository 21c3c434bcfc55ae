// The built-in blocks and the plugins, as every front end loads them.
#include "blockflow/app/registry_setup.hpp"

#include <system_error>

#include "blockflow/blocks/builtin.hpp"
#include "blockflow/plugins.hpp"

namespace blockflow::app {

std::string folder_problem(const std::filesystem::path& dir) {
  std::error_code ec;
  if (std::filesystem::is_directory(dir, ec)) return "";
  return std::filesystem::exists(dir, ec) ? "not a folder" : "no such folder";
}

std::unique_ptr<Registry> load_registry(const std::vector<std::filesystem::path>& dirs) {
  auto registry = std::make_unique<Registry>();
  register_builtin_blocks(*registry);
  load_plugins(*registry, dirs);
  return registry;
}

std::vector<std::string> plugin_warnings(const Registry& registry) {
  std::vector<std::string> out;
  for (const auto& dir : plugin_path_from_environment())
    if (const std::string why = folder_problem(dir); !why.empty())
      out.push_back("BLOCKFLOW_PLUGIN_PATH names " + dir.string() + ": " + why);
  for (const std::string& where : registry.untrusted_plugins()) {
    const std::string& reason = registry.failed_plugins().at(where);
    out.push_back(std::filesystem::is_directory(where)
                      ? "plugin folder " + where + " not used: " + reason
                      : "plugin not loaded: " + where + ": " + reason);
  }
  return out;
}

}  // namespace blockflow::app
