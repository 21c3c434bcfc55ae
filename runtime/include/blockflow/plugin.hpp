// The plugin ABI: the one header a plugin library needs besides the block SDK.
//
// A plugin is a shared library that exports, through Boost.DLL aliases,
//   blockflow_plugin_abi      -> int(): the ABI version it was built against, and
//   blockflow_plugin_register -> void(blockflow::Registry&): adds its block types.
// Write it as:
//
//   void register_blocks(blockflow::Registry& r) { r.add({.name = "my_block", ...}); }
//   BLOCKFLOW_PLUGIN(register_blocks)
//
// The runtime refuses a library whose ABI version differs from its own. Bump kPluginAbiVersion
// whenever Block, Params, Registry or BlockType change layout or meaning.
#pragma once

#include <boost/dll/alias.hpp>

#include "blockflow/registry.hpp"

namespace blockflow {

// 2: batch hooks; 3: claim_output; 4: call functions; 5: output states (Block's layout);
// 6: update_keeps_outputs (Block's layout); 7: Configuration::reads_file; 8: call constants
// (BlockCall's layout, Block's virtual functions); 9: Block::eigenvalues, recorded_columns;
// 10: BuildInfo::budget, the run's one memory budget (BuildInfo's layout); 11: make_block's
// direct calls for every type, Batched and call constants gone (BlockCall's layout, Block's
// virtual functions)
inline constexpr int kPluginAbiVersion = 11;

using PluginRegisterFn = void(Registry&);
using PluginAbiFn = int();

namespace detail {
inline int plugin_abi_version() {
  return kPluginAbiVersion;
}
}  // namespace detail

}  // namespace blockflow

/// Exports `register_fn` (a `void(blockflow::Registry&)`) and the ABI version of this build.
#define BLOCKFLOW_PLUGIN(register_fn)                                          \
  BOOST_DLL_ALIAS(blockflow::detail::plugin_abi_version, blockflow_plugin_abi) \
  BOOST_DLL_ALIAS(register_fn, blockflow_plugin_register)
