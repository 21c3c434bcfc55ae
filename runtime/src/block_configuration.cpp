#include "block_configuration.hpp"

#include <exception>
#include <filesystem>

#include "output_claims.hpp"

namespace blockflow::assembly {

void configure_blocks(const std::string& file, Wiring& w, const Widths& widths,
                      const BuildInfo& info, OutputClaims& claims) {
  for (std::size_t b = 0; b < w.nodes.size(); ++b) {
    std::vector<std::string> sources;
    for (const auto& drv : w.drivers[b])
      sources.push_back(w.port_name(w.connections[*drv].from, false));
    Configuration c{widths.in[b],
                    widths.out[b],
                    sources,
                    &info,
                    [&w](const std::string& id) -> const Block* {
                      auto it = w.index.find(id);
                      return it == w.index.end() ? nullptr : w.nodes[it->second].block.get();
                    },
                    [&claims, &w, b](const std::filesystem::path& file) {
                      return claims.claim(file, "block '" + w.nodes[b].id + "'", w.nodes[b].id);
                    },
                    [&w, b](std::size_t port) {
                      return "/connections/" +
                             std::to_string(w.connections[*w.drivers[b][port]].index);
                    },
                    [&claims, &w, b](const std::filesystem::path& file, const std::string& param) {
                      claims.reads(file, w.nodes[b].id, param);
                    }};
    try {
      w.nodes[b].block->configure(c);
    } catch (const GraphError&) {
      throw;
    } catch (...) {  // a plugin's `throw 42;` too
      fail(file, "/blocks/" + json_pointer_token(w.nodes[b].id),
           "block '" + w.nodes[b].id + "' (" + w.nodes[b].type + ", " + w.nodes[b].origin +
               ") cannot be configured: " + what_was_thrown());
    }
    // The runtime reads states in place of outputs declared as states: they must be there.
    const Block& block = *w.nodes[b].block;
    for (std::size_t p = 0; p < widths.out[b].size(); ++p)
      if (const auto first = block.output_states(p);
          first && (*first >= block.num_states() ||
                    static_cast<std::size_t>(widths.out[b][p]) > block.num_states() - *first))
        throw Error("block type '" + w.nodes[b].type + "' (block '" + w.nodes[b].id +
                    "') declares its output '" + block.output_ports()[p].name + "' as states " +
                    std::to_string(*first) + ".." +
                    std::to_string(*first + static_cast<std::size_t>(widths.out[b][p]) - 1) +
                    " but has " + std::to_string(block.num_states()) + " states");
    // The runtime writes a recorded input's samples into the block's history: they must fit.
    for (const Block::RecordedInput& r : block.recorded_inputs())
      if (r.port >= widths.in[b].size() || r.history == nullptr ||
          r.history->width() != static_cast<std::size_t>(widths.in[b][r.port]) ||
          r.history->capacity() == 0)
        throw Error(
            "block type '" + w.nodes[b].type + "' (block '" + w.nodes[b].id + "') records input " +
            std::to_string(r.port) +
            (r.port < widths.in[b].size()
                 ? " (width " + std::to_string(widths.in[b][r.port]) + ")"
                 : std::string(" (it has ") + std::to_string(widths.in[b].size()) + " inputs)") +
            " in a history of width " + std::to_string(r.history ? r.history->width() : 0) +
            " and capacity " + std::to_string(r.history ? r.history->capacity() : 0) +
            ": assign() the history the input's width and a capacity first");
  }
}
}  // namespace blockflow::assembly
