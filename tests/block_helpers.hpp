// Helpers for the tests of single blocks: running a small graph into a memory_sink, catching the
// GraphError of a bad graph, and fitting the phasor of a steady-state sine.
#pragma once

#include <complex>
#include <string>

#include <Eigen/Dense>

#include "support.hpp"

namespace blockflow::test {

/// The GraphError that f throws; a failure (and an empty error) when it throws none or another.
template <class F>
GraphError graph_error_of(F&& f) {
  try {
    f();
  } catch (const GraphError& e) {
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected a GraphError, got: " << e.what();
    return GraphError("", "", "");
  }
  ADD_FAILURE() << "expected a GraphError, nothing was thrown";
  return GraphError("", "", "");
}

/// The GraphError that building `doc` (as "test.json") throws (a test failure when it throws none).
inline GraphError error_of(const json& doc, const Registry& reg = builtins(),
                           const BuildOptions& opts = {}) {
  return graph_error_of([&] { build(doc, opts, reg); });
}

/// Expects the error's pointer to be `pointer` and its message to contain `part`.
inline void expect_error(const GraphError& e, const std::string& pointer, const std::string& part) {
  EXPECT_EQ(e.pointer(), pointer) << e.what();
  EXPECT_NE(e.message().find(part), std::string::npos)
      << "'" << e.message() << "' does not contain '" << part << "'";
}

/// Runs `blocks` + a memory_sink "sink" whose inputs are fed by `probes` ({port name, source
/// "<block>.<port>"}) and returns the diagram (the recording is d->recording("sink")).
inline std::unique_ptr<Diagram> run_probe(
    json simulation, json blocks, json connections,
    const std::vector<std::pair<std::string, std::string>>& probes,
    const Registry& reg = builtins(), const BuildOptions& opts = {}) {
  json names = json::array();
  for (const auto& [name, from] : probes) {
    names.push_back(name);
    connections.push_back({{"from", from}, {"to", "sink." + name}});
  }
  blocks["sink"] = {{"type", "memory_sink"}, {"params", {{"inputs", names}}}};
  auto d =
      build(graph(std::move(simulation), std::move(blocks), std::move(connections)), opts, reg);
  d->run();
  return d;
}

/// Complex amplitude A of column `col` over t >= t_from, by least squares on
/// x(t) = Re(A) sin(omega t) + Im(A) cos(omega t), i.e. x = Im(A e^{j omega t}).
inline std::complex<double> fit_phasor(const Recording& rec, std::size_t col, double omega,
                                       double t_from) {
  Eigen::Matrix2d M = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b = Eigen::Vector2d::Zero();
  for (std::size_t r = 0; r < rec.rows(); ++r) {
    const double t = rec.at(r, 0);
    if (t < t_from) continue;
    const Eigen::Vector2d phi(std::sin(omega * t), std::cos(omega * t));
    M += phi * phi.transpose();
    b += phi * rec.at(r, col);
  }
  const Eigen::Vector2d ab = M.ldlt().solve(b);
  return {ab(0), ab(1)};
}

}  // namespace blockflow::test
