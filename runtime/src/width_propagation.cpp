#include "width_propagation.hpp"

namespace blockflow::assembly {

Widths propagate_widths(const std::string& file, const Wiring& w) {
  const std::size_t n = w.nodes.size();
  Widths widths;
  widths.in.resize(n);
  widths.out.resize(n);
  for (std::size_t b = 0; b < n; ++b) {
    const Block& blk = *w.nodes[b].block;
    for (const auto& p : blk.input_ports())
      widths.in[b].push_back(p.width);
    for (const auto& p : blk.output_ports())
      widths.out[b].push_back(p.width);
  }
  // Fixpoint by worklist: an inherited input takes its driver's width as soon as that is known,
  // and a block is asked again to fill its outputs only when one of its inputs changed, so a
  // long chain resolves in linear time.
  std::vector<std::vector<std::size_t>> fanout(n);  // connections by driving block
  for (std::size_t i = 0; i < w.connections.size(); ++i)
    fanout[w.connections[i].from.block].push_back(i);
  std::vector<std::size_t> work;
  std::vector<char> queued(n, 0);
  auto feed = [&](const Connection& c) {
    int& in = widths.in[c.to.block][c.to.port];
    const int out = widths.out[c.from.block][c.from.port];
    if (in != kInherit || out <= 0 ||
        w.nodes[c.to.block].block->input_ports()[c.to.port].width != kInherit)
      return;
    in = out;
    if (!queued[c.to.block]) {
      queued[c.to.block] = 1;
      work.push_back(c.to.block);
    }
  };
  for (std::size_t b = 0; b < n; ++b) {
    queued[b] = 1;
    work.push_back(b);
  }
  for (const Connection& c : w.connections)
    feed(c);
  std::vector<int> before;
  while (!work.empty()) {
    const std::size_t b = work.back();
    work.pop_back();
    queued[b] = 0;
    before = widths.out[b];
    try {
      w.nodes[b].block->propagate_widths(widths.in[b], widths.out[b]);
    } catch (const std::exception& e) {  // a width beyond int (a mux of very wide inputs)
      fail(file, "/blocks/" + json_pointer_token(w.nodes[b].id), e.what());
    }
    for (std::size_t i : fanout[b])
      if (before[w.connections[i].from.port] != widths.out[b][w.connections[i].from.port])
        feed(w.connections[i]);
  }
  for (std::size_t b = 0; b < n; ++b)
    for (std::size_t p = 0; p < widths.out[b].size(); ++p)
      if (widths.out[b][p] <= 0)
        fail(file, "/blocks/" + json_pointer_token(w.nodes[b].id),
             "cannot infer the width of output '" + w.port_name({b, p}, false) +
                 "': nothing upstream fixes it (give a source or an initial value a width)");
  for (const Connection& c : w.connections) {
    const int in = widths.in[c.to.block][c.to.port];
    const int out = widths.out[c.from.block][c.from.port];
    if (in != out)
      fail(file, "/connections/" + std::to_string(c.index),
           "output '" + w.port_name(c.from, false) + "' (width " + std::to_string(out) +
               ") cannot drive input '" + w.port_name(c.to, true) + "' (width " +
               std::to_string(in) + ")");
  }
  return widths;
}

}  // namespace blockflow::assembly
