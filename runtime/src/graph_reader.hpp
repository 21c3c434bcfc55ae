// The graph document's shape, read into a Wiring: the top-level keys and "format", the
// "simulation", the blocks (the rules on their ids, their types and parameters; each block
// constructed), the connections (each an output to an input, one driver an input) and the plots.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "assembly.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

class BlockArena;

namespace assembly {

class OutputClaims;

class GraphReader {
 public:
  GraphReader(const GraphSpec& spec, const Registry& registry, const BuildOptions& options)
      : spec_(spec), file_(spec.file), registry_(registry), options_(options) {}

  /// The top level: an object of known keys, of format kGraphFormat, whose description is text.
  void read_document() const;

  struct Simulation {
    std::unique_ptr<Solver> solver;  ///< fixed step; nullptr for a variable-step one
    SolverSettings settings;
  };
  /// "simulation" into `info` (with the build options' folders and limits), and its solver.
  Simulation read_simulation(BuildInfo& info) const;
  /// "blocks", in the order of their ids, each constructed in `arena` with parameters that see
  /// `info`.
  void read_blocks(Wiring& w, BlockArena& arena, const BuildInfo& info) const;
  void read_connections(Wiring& w) const;
  /// The optional "plots": [{"csv", "out", "columns"?, "title"?}]: their shape and paths here,
  /// their figures claimed as outputs; the CLI checks their columns against their sinks' before
  /// the run and draws them after it.
  std::vector<PlotSpec> read_plots(OutputClaims& claims) const;
  /// Every input has a driver.
  void check_drivers(const Wiring& w) const;

 private:
  [[noreturn]] void fail(const std::string& where, const std::string& message) const {
    throw GraphError(file_, where, message);
  }
  double sim_number(const json& sim, const char* key, const json& fallback) const;
  static bool has_blank(std::string_view s);
  Endpoint endpoint(const Wiring& w, const json& conn, const char* key, std::size_t ci,
                    bool input) const;
  std::string relative_file(const json& plot, const std::string& key,
                            const std::string& where) const;

  const GraphSpec& spec_;
  std::string file_;
  const Registry& registry_;
  const BuildOptions& options_;
};

}  // namespace assembly
}  // namespace blockflow
