#include "blockflow/plugins.hpp"

#include <cstdio>
#include <cstdlib>
#include <set>

#include <dlfcn.h>
#include <sys/stat.h>
#include <unistd.h>

#include <boost/dll/runtime_symbol_info.hpp>
#include <boost/dll/shared_library.hpp>

#include "blockflow/plugin.hpp"
#include "elf_check.hpp"

namespace blockflow {

namespace {

/// A plugin's factory, wrapped so that every block it makes keeps the library loaded, and so
/// that the plugin's own factory object is destroyed before the library reference (members are
/// destroyed in reverse order).
struct PluginFactory {
  std::shared_ptr<const void> library;
  std::function<BlockPtr(const Params&)> inner;
  BlockPtr operator()(const Params& p) const {
    BlockPtr b = inner(p);
    return BlockPtr(b.release(), BlockDeleter{library});
  }
};

/// Why the dynamic loader refuses `file` (an ELF header that is not one, a library it needs
/// that is not found): Boost.DLL clears dlerror() and reports only EBADF, so the loader is asked
/// once more for its reason.
std::string loader_reason(const std::filesystem::path& file) {
  ::dlerror();
  if (void* h = ::dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL)) {
    ::dlclose(h);
    return "the dynamic loader refused it";
  }
  const char* why = ::dlerror();
  return why ? why : "the dynamic loader refused it";
}

std::string mode_text(mode_t mode) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "%04o", static_cast<unsigned>(mode & 07777));
  return buf;
}

/// What is wrong with `path` (lstat's `st`) as a file or folder that code is loaded from or below,
/// or "": owned by a user other than root and this one, or writable by others or its group. A
/// sticky bit excuses the write bits only of an ancestor (`holds_code` false), as on /tmp:
/// there no one can rename or remove what another user made; in the folder that holds the
/// libraries anyone could still add one.
std::string trust_problem(const std::filesystem::path& path, const struct stat& st,
                          bool holds_code) {
  if (st.st_uid != 0 && st.st_uid != ::geteuid())
    return "'" + path.string() + "' is owned by uid " + std::to_string(st.st_uid) +
           ", neither root nor this user (uid " + std::to_string(::geteuid()) + ")";
  const bool sticky = (st.st_mode & S_ISVTX) != 0 && S_ISDIR(st.st_mode);
  if ((st.st_mode & (S_IWOTH | S_IWGRP)) != 0 && (holds_code || !sticky))
    return "'" + path.string() + "' is writable by " +
           ((st.st_mode & S_IWOTH) != 0 ? "others" : "its group") + " (mode " +
           mode_text(st.st_mode) + (S_ISDIR(st.st_mode) && !sticky ? ", no sticky bit" : "") + ")";
  return "";
}

/// What makes the folder `dir` (canonical) untrustworthy to load code from: the folder itself
/// or any folder above it up to `/` (trust_problem), or "".
std::string folder_problem(const std::filesystem::path& dir) {
  bool holds_code = true;
  for (std::filesystem::path p = dir;; p = p.parent_path()) {
    struct stat st {};
    if (::lstat(p.c_str(), &st) != 0) return "cannot stat '" + p.string() + "'";
    if (std::string why = trust_problem(p, st, holds_code); !why.empty()) return why;
    if (p.parent_path() == p) return "";  // `/`
    holds_code = false;
  }
}

/// Why the plugin library `file` must not be loaded (trust_problem of the file it resolves to
/// and of that file's folders), or "". A link names where it leads.
std::string file_trust_problem(const std::filesystem::path& file) {
  std::error_code ec;
  const std::filesystem::path real = std::filesystem::canonical(file, ec);
  if (ec) return "cannot resolve it: " + ec.message();
  struct stat st {};
  std::string why = ::stat(real.c_str(), &st) != 0 ? "cannot stat '" + real.string() + "'"
                                                   : trust_problem(real, st, true);
  const bool link = std::filesystem::is_symlink(file, ec);
  // The caller names the file: "the library is writable by others", not its path again.
  if (const std::string self = "'" + real.string() + "' "; !link && why.starts_with(self))
    why = "the library " + why.substr(self.size());
  if (why.empty()) why = folder_problem(real.parent_path());
  if (why.empty()) return "";
  return (link ? "a link to '" + real.string() + "': " : "") + why + "; refusing to load it";
}

}  // namespace

std::filesystem::path default_plugin_dir() {
  boost::dll::fs::error_code ec;
  std::filesystem::path lib = boost::dll::this_line_location(ec);
  if (ec) return {};
  return lib.parent_path() / "blockflow" / "plugins";
}

std::vector<std::filesystem::path> plugin_path_from_environment() {
  std::vector<std::filesystem::path> dirs;
  if (const char* env = std::getenv("BLOCKFLOW_PLUGIN_PATH")) {
    const std::string s = env;
    std::size_t start = 0;
    while (start <= s.size()) {
      std::size_t end = s.find(':', start);
      if (end == std::string::npos) end = s.size();
      if (end > start) dirs.emplace_back(s.substr(start, end - start));
      start = end + 1;
    }
  }
  return dirs;
}

std::vector<std::filesystem::path> plugin_search_path(
    const std::vector<std::filesystem::path>& extra) {
  std::vector<std::filesystem::path> dirs(extra.begin(), extra.end());
  for (auto& dir : plugin_path_from_environment())
    dirs.push_back(std::move(dir));
  if (auto d = default_plugin_dir(); !d.empty()) dirs.push_back(d);
  return dirs;
}

namespace {

/// A plugin file refused because others could have written it or a folder above it.
class Untrusted : public Error {
 public:
  using Error::Error;
};

/// load_plugin, its reasons without the file's name: the caller names the file.
void load_plugin_file(Registry& registry, const std::filesystem::path& file) {
  // The file and every folder above where it really is, as for load_plugins' folders.
  if (std::string why = file_trust_problem(file); !why.empty()) throw Untrusted(why);
  // dlopen maps a truncated file's segments anyway and dies of SIGBUS reading them.
  if (std::string why = elf_shared_object_problem(file); !why.empty()) throw Error(why);
  auto lib = std::make_shared<boost::dll::shared_library>();
  boost::dll::fs::error_code ec;
  lib->load(file, boost::dll::load_mode::rtld_local | boost::dll::load_mode::rtld_now, ec);
  if (ec) {
    // The loader's own reason starts with the file's name, mostly.
    std::string why = loader_reason(file);
    if (why.starts_with(file.string() + ": ")) why.erase(0, file.string().size() + 2);
    throw Error("cannot load it: " + why);
  }
  if (!lib->has("blockflow_plugin_abi") || !lib->has("blockflow_plugin_register"))
    throw Error(
        "not a blockflow plugin (no blockflow_plugin_abi/blockflow_plugin_register "
        "symbols; see BLOCKFLOW_PLUGIN in blockflow/plugin.hpp)");
  int abi = 0;
  try {
    abi = lib->get_alias<PluginAbiFn>("blockflow_plugin_abi")();
  } catch (...) {
    throw Error("its blockflow_plugin_abi failed: " + what_was_thrown());
  }
  if (abi != kPluginAbiVersion)
    throw Error("built for plugin ABI version " + std::to_string(abi) +
                ", this runtime has version " + std::to_string(kPluginAbiVersion) +
                "; rebuild the plugin against this blockflow");
  // The same ABI version, but another compiler, standard library or nlohmann-json: their
  // types' layouts may differ under the same names.
  if (!lib->has("blockflow_plugin_build"))
    throw Error(
        "built for an older plugin ABI (no blockflow_plugin_build symbol); rebuild the plugin "
        "against this blockflow");
  std::string build;
  try {
    const char* text = lib->get_alias<PluginBuildFn>("blockflow_plugin_build")();
    build = text ? std::string(text).substr(0, 200) : "(nothing)";
  } catch (...) {
    throw Error("its blockflow_plugin_build failed");
  }
  if (build != BLOCKFLOW_PLUGIN_BUILD)
    throw Error("built with " + build +
                ", this runtime with " BLOCKFLOW_PLUGIN_BUILD
                "; rebuild the plugin with the runtime's compiler, standard library and "
                "nlohmann-json");
  Registry staging;
  try {
    lib->get_alias<PluginRegisterFn>("blockflow_plugin_register")(staging);
  } catch (...) {
    throw Error("registration failed: " + what_was_thrown());
  }
  for (const auto& [name, type] : staging.types())
    if (const BlockType* taken = registry.find(name)) {
      // Every type it offered, so that a graph naming any of them learns why it is missing.
      for (const auto& [offered, unused] : staging.types())
        if (!registry.find(offered)) registry.refused_types().emplace(offered, file.string());
      throw Error("block type '" + name + "' is already provided by " + taken->origin);
    }
  std::shared_ptr<const void> keep = lib;
  for (auto& [name, type] : staging.take_types()) {
    BlockType t = std::move(type);
    t.origin = file.filename().string();
    t.factory = PluginFactory{keep, std::move(t.factory)};
    registry.add(std::move(t));
  }
}

}  // namespace

void load_plugin(Registry& registry, const std::filesystem::path& file) {
  try {
    load_plugin_file(registry, file);
  } catch (const Error& e) {
    throw Error(file.string() + ": " + e.what());
  }
}

void load_plugins(Registry& registry, const std::vector<std::filesystem::path>& extra) {
  std::set<std::filesystem::path> seen;
  for (const auto& dir : plugin_search_path(extra)) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) continue;
    const auto canonical = std::filesystem::canonical(dir, ec);
    if (ec) continue;
    if (!seen.insert(canonical).second) continue;
    // The folder's real place and every folder above it: whoever can write to one of them can
    // put other code in place of these libraries.
    if (std::string why = folder_problem(canonical); !why.empty()) {
      registry.failed_plugins()[dir.string()] = why + "; refusing to load code below it";
      registry.untrusted_plugins().insert(dir.string());
      continue;
    }
    std::vector<std::filesystem::path> files;
    for (const auto& entry : std::filesystem::directory_iterator(dir, ec))
      if (entry.path().extension() == ".so" && entry.is_regular_file(ec))
        files.push_back(entry.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      try {
        load_plugin_file(registry, f);
      } catch (const Untrusted& e) {
        registry.failed_plugins()[f.string()] = e.what();
        registry.untrusted_plugins().insert(f.string());
      } catch (const std::exception& e) {
        registry.failed_plugins()[f.string()] = e.what();
      }
    }
  }
}

}  // namespace blockflow
