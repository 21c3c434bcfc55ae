#include "layout.hpp"

#include <cstdint>

namespace blockflow::assembly {

std::vector<ConnectionInfo> describe_connections(const Wiring& w, const Widths& widths) {
  std::vector<ConnectionInfo> out;
  for (const Connection& c : w.connections) {
    const Block& from = *w.nodes[c.from.block].block;
    const Block& to = *w.nodes[c.to.block].block;
    out.push_back({.from_block = w.nodes[c.from.block].id,
                   .from_port = from.output_ports()[c.from.port].name,
                   .to_block = w.nodes[c.to.block].id,
                   .to_port = to.input_ports()[c.to.port].name,
                   .width = widths.out[c.from.block][c.from.port],
                   .feedthrough = to.input_ports()[c.to.port].feedthrough,
                   .index = c.index});
  }
  return out;
}

void charge_signals(const std::string& file, const Widths& widths, MemoryBudget& budget) {
  double nsig = 0;
  for (const auto& ports : widths.out)
    for (int width : ports)
      nsig += width;
  const double bytes = 8.0 * nsig;
  if (const std::string why = budget.refusal(bytes); !why.empty())
    fail(file, "/blocks", "the diagram's signals would need " + mebibytes(bytes) + ", " + why);
  budget.charge(bytes);
}

Layout lay_out(const std::string& file, Wiring& w, const Widths& widths,
               const std::vector<std::size_t>& order, MemoryBudget& budget) {
  // Offsets first (outputs and states of each block, in evaluation order), so that the size is
  // checked before anything is allocated.
  std::vector<std::size_t> out_offset(w.nodes.size()), x_offset(w.nodes.size());
  std::size_t nsig = 0, nx = 0;
  for (std::size_t b : order) {
    out_offset[b] = nsig;
    for (int width : widths.out[b])
      nsig += static_cast<std::size_t>(width);
    x_offset[b] = nx;
    nx += w.nodes[b].block->num_states();
  }
  // The signals were charged before the blocks were configured (charge_signals).
  const double bytes = 8.0 * static_cast<double>(nx);
  if (const std::string why = budget.refusal(bytes, "the signals and the blocks"); !why.empty())
    fail(file, "/blocks", "the diagram's states would need " + mebibytes(bytes) + ", " + why);
  budget.charge(bytes);
  if (nx > UINT32_MAX || w.nodes.size() > UINT32_MAX)  // the call records' 32-bit indices
    fail(file, "/blocks",
         "the diagram has " + std::to_string(w.nodes.size()) + " blocks and " + std::to_string(nx) +
             " states; the limit is 4294967295 of each");
  Layout out;
  out.signals.assign(nsig, 0.0);
  double* sig = out.signals.data();
  auto signal_of = [&](Endpoint e) {
    std::size_t off = out_offset[e.block];
    for (std::size_t p = 0; p < e.port; ++p)
      off += static_cast<std::size_t>(widths.out[e.block][p]);
    return sig + off;
  };
  // Nodes move into evaluation order; signals and states are laid out in that order, so a step
  // walks memory forwards.
  for (std::size_t b : order) {
    DiagramAssembler::Node& node = w.nodes[b];
    std::size_t off = out_offset[b];
    for (int width : widths.out[b]) {
      node.out.emplace_back(sig + off, static_cast<std::size_t>(width));
      off += static_cast<std::size_t>(width);
    }
    for (std::size_t p = 0; p < w.drivers[b].size(); ++p) {
      const Connection& c = w.connections[*w.drivers[b][p]];
      node.in.emplace_back(signal_of(c.from), static_cast<std::size_t>(widths.in[b][p]));
    }
    node.x_offset = x_offset[b];
    node.nx = node.block->num_states();
  }
  out.x.assign(nx, 0.0);
  for (std::size_t b : order) {
    out.node_index.emplace(w.nodes[b].id, out.nodes.size());
    out.nodes.push_back(std::move(w.nodes[b]));
  }
  return out;
}

}  // namespace blockflow::assembly
