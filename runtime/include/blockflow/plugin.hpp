// The plugin ABI: the one header a plugin library needs besides the block SDK.
//
// A plugin is a shared library that exports, through Boost.DLL aliases,
//   blockflow_plugin_abi      -> int(): the ABI version it was built against,
//   blockflow_plugin_build    -> const char*(): what it was built with (BLOCKFLOW_PLUGIN_BUILD),
//   blockflow_plugin_register -> void(blockflow::Registry&): adds its block types.
// Write it as:
//
//   void register_blocks(blockflow::Registry& r) { r.add({.name = "my_block", ...}); }
//   BLOCKFLOW_PLUGIN(register_blocks)
//
// The runtime refuses a library whose ABI version differs from its own, and one built with
// another compiler family, C++ standard library or nlohmann-json version (their types, as
// std::string, std::function and json, cross between the two). Bump kPluginAbiVersion
// whenever Block, Params, Registry or BlockType change layout or meaning.
#pragma once

#include <boost/dll/alias.hpp>

#include "blockflow/registry.hpp"

#define BLOCKFLOW_DETAIL_STR2(x) #x
#define BLOCKFLOW_DETAIL_STR(x) BLOCKFLOW_DETAIL_STR2(x)
#if defined(__clang__)
#define BLOCKFLOW_DETAIL_COMPILER "clang"
#elif defined(__GNUC__)
#define BLOCKFLOW_DETAIL_COMPILER "gcc"
#else
#define BLOCKFLOW_DETAIL_COMPILER "another compiler"
#endif
#if defined(_GLIBCXX_RELEASE)
#define BLOCKFLOW_DETAIL_STDLIB \
  "libstdc++ " BLOCKFLOW_DETAIL_STR(_GLIBCXX_RELEASE) " (" BLOCKFLOW_DETAIL_STR(__GLIBCXX__) ")"
#elif defined(_LIBCPP_VERSION)
#define BLOCKFLOW_DETAIL_STDLIB "libc++ " BLOCKFLOW_DETAIL_STR(_LIBCPP_VERSION)
#else
#define BLOCKFLOW_DETAIL_STDLIB "another standard library"
#endif

#define BLOCKFLOW_DETAIL_JSON                                                                  \
  "nlohmann-json " BLOCKFLOW_DETAIL_STR(NLOHMANN_JSON_VERSION_MAJOR) "." BLOCKFLOW_DETAIL_STR( \
      NLOHMANN_JSON_VERSION_MINOR) "." BLOCKFLOW_DETAIL_STR(NLOHMANN_JSON_VERSION_PATCH)

/// What this translation unit is built with, as a plugin records it and the runtime compares it
/// with its own: "gcc, libstdc++ 12 (20220819), nlohmann-json 3.11.2".
#define BLOCKFLOW_PLUGIN_BUILD \
  BLOCKFLOW_DETAIL_COMPILER ", " BLOCKFLOW_DETAIL_STDLIB ", " BLOCKFLOW_DETAIL_JSON

namespace blockflow {

// What each version changed: docs/plugin-abi.md.
inline constexpr int kPluginAbiVersion = 17;

using PluginRegisterFn = void(Registry&);
using PluginAbiFn = int();
using PluginBuildFn = const char*();

namespace detail {
inline int plugin_abi_version() {
  return kPluginAbiVersion;
}
}  // namespace detail

}  // namespace blockflow

/// Exports `register_fn` (a `void(blockflow::Registry&)`), the ABI version of this build and
/// what it is built with. The latter is a function of the plugin's own translation unit (with
/// internal linkage, so that no other library's copy stands in for it).
#define BLOCKFLOW_PLUGIN(register_fn)                                          \
  namespace {                                                                  \
  const char* blockflow_detail_plugin_build() {                                \
    return BLOCKFLOW_PLUGIN_BUILD;                                             \
  }                                                                            \
  }                                                                            \
  BOOST_DLL_ALIAS(blockflow::detail::plugin_abi_version, blockflow_plugin_abi) \
  BOOST_DLL_ALIAS(blockflow_detail_plugin_build, blockflow_plugin_build)       \
  BOOST_DLL_ALIAS(register_fn, blockflow_plugin_register)
