#include "schedule.hpp"

#include <iterator>

#include <boost/graph/adjacency_list.hpp>
#include <boost/graph/strong_components.hpp>
#include <boost/graph/topological_sort.hpp>

namespace blockflow::assembly {

std::vector<std::size_t> schedule(const std::string& file, const Wiring& w) {
  using Graph = boost::adjacency_list<boost::vecS, boost::vecS, boost::directedS>;
  Graph g(w.nodes.size());
  for (const Connection& c : w.connections)
    if (w.nodes[c.to.block].block->input_ports()[c.to.port].feedthrough)
      boost::add_edge(c.from.block, c.to.block, g);
  std::vector<std::size_t> reverse_order;
  try {
    boost::topological_sort(g, std::back_inserter(reverse_order));
  } catch (const boost::not_a_dag&) {
    std::vector<std::size_t> comp(w.nodes.size());
    const std::size_t ncomp = boost::strong_components(
        g, boost::make_iterator_property_map(comp.begin(), boost::get(boost::vertex_index, g)));
    std::vector<std::vector<std::string>> members(ncomp);
    for (std::size_t b = 0; b < w.nodes.size(); ++b)
      members[comp[b]].push_back(w.nodes[b].id);
    std::vector<std::string> loops;
    for (std::size_t k = 0; k < ncomp; ++k) {
      bool self = members[k].size() == 1 &&
                  boost::edge(w.index.at(members[k][0]), w.index.at(members[k][0]), g).second;
      if (members[k].size() > 1 || self) loops.push_back(join(members[k]));
    }
    fail(file, "/connections",
         "algebraic loop through blocks " + join(loops, "; and through ") +
             ": each feeds its input straight to its output; break the loop "
             "with an integrator or a transport_delay");
  }
  return {reverse_order.rbegin(), reverse_order.rend()};
}
}  // namespace blockflow::assembly
