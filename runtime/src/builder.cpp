// Diagram::build: the single point where a graph document becomes a runnable diagram. Every
// check on user input happens here, once; the stepping loop then trusts its data. The checks are
// the collaborators' (assembly.hpp lists them); DiagramAssembler runs them in order.
#include <algorithm>

#include "assembly.hpp"
#include "block_arena.hpp"
#include "block_configuration.hpp"
#include "graph_reader.hpp"
#include "layout.hpp"
#include "output_claims.hpp"
#include "schedule.hpp"
#include "step_stability.hpp"
#include "width_propagation.hpp"

namespace blockflow {

/// The nodes in the order the graph writes its blocks: those of `written` first, then any other
/// (a document not parsed from text has no order of its own) by id.
template <class Nodes, class Index>
std::vector<std::size_t> graph_order(const std::vector<std::string>& written, const Nodes& nodes,
                                     const Index& index) {
  std::vector<std::size_t> order;
  std::vector<bool> placed(nodes.size(), false);
  for (const std::string& id : written)
    if (const auto it = index.find(id); it != index.end()) {  // ids are unique (parse_graph)
      order.push_back(it->second);
      placed[it->second] = true;
    }
  std::vector<std::size_t> rest;
  for (std::size_t i = 0; i < nodes.size(); ++i)
    if (!placed[i]) rest.push_back(i);
  std::sort(rest.begin(), rest.end(),
            [&](std::size_t a, std::size_t b) { return nodes[a].id < nodes[b].id; });
  order.insert(order.end(), rest.begin(), rest.end());
  return order;
}

std::unique_ptr<Diagram> DiagramAssembler::build() {
  using namespace assembly;
  d_.reset(new Diagram());
  d_->arena_ = std::make_unique<BlockArena>();
  const std::string& file = spec_.file;
  const GraphReader reader(spec_, registry_, options_);
  OutputClaims claims(file, options_);
  Wiring w;  // its nodes go before d_, which owns their arena

  reader.read_document();
  auto [solver, settings] = reader.read_simulation(d_->info_);
  d_->solver_ = std::move(solver);
  d_->settings_ = std::move(settings);
  d_->budget_ = MemoryBudget(options_.max_buffer_bytes);  // blocks charge it as they are made
  d_->info_.budget = &d_->budget_;
  reader.read_blocks(w, *d_->arena_, d_->info_);
  reader.read_connections(w);
  for (const auto& [name, who] : options_.reserved_outputs)  // claimed first: the caller's
    claims.claim(options_.output_dir / name, who);
  d_->plots_ = reader.read_plots(claims);
  reader.check_drivers(w);
  const Widths widths = propagate_widths(file, w);
  charge_signals(file, widths, d_->budget_);
  configure_blocks(file, w, widths, d_->info_, claims);
  if (d_->solver_) {
    check_step_stability(file, *d_->solver_, d_->settings_.name, d_->info_.dt, w.nodes);
  } else {
    check_variable_step(file, d_->settings_.name, w.nodes);
  }
  claims.check_inputs_are_not_written();
  // In memory nothing is written: the files are claimed (two sinks of one file, a plot of no
  // sink's file are still faults of the graph), but where they would go need not be writable.
  if (!options_.in_memory) claims.check_outputs_can_be_written();
  claims.check_plot_sources(d_->plots_, [&](const std::string& id) {
    return file_format_of(*w.nodes[w.index.at(id)].block);
  });
  const std::vector<std::size_t> order = schedule(file, w);
  d_->connections_ = describe_connections(w, widths);

  Layout layout = lay_out(file, w, widths, order, d_->budget_);
  d_->signals_ = std::move(layout.signals);  // the nodes' views point into its buffer
  d_->x_ = std::move(layout.x);
  d_->nodes_ = std::move(layout.nodes);
  d_->node_index_ = std::move(layout.node_index);
  d_->graph_order_ = graph_order(spec_.block_order, d_->nodes_, d_->node_index_);
  d_->plan(file);
  return std::move(d_);
}

std::unique_ptr<Diagram> Diagram::build(const GraphSpec& spec, const Registry& registry,
                                        const BuildOptions& options) {
  return DiagramAssembler(spec, registry, options).build();
}

}  // namespace blockflow
