#include "step_stability.hpp"

#include "blockflow/capabilities.hpp"

#include <cmath>
#include <complex>
#include <cstdio>

namespace blockflow::assembly {

void check_step_stability(const std::string& file, const Solver& solver,
                          const std::string& solver_name, double dt,
                          const std::vector<DiagramAssembler::Node>& nodes) {
  const auto growth = [&](std::complex<double> lambda, double h) {
    return std::abs(solver.amplification(lambda * h).value_or(1.0));
  };
  struct Worst {
    const DiagramAssembler::Node* node = nullptr;
    std::complex<double> lambda;
    double stable = 0;  // the largest stable step for lambda
  } worst;
  for (const auto& node : nodes)
    for (const auto lambda : eigenvalues_of(*node.block)) {
      if (!std::isfinite(std::abs(lambda)))
        fail(file, "/blocks/" + json_pointer_token(node.id),
             "has a mode whose eigenvalue is not a finite number (" + Params::show(lambda.real()) +
                 " 1/s): no step is small enough");
      // Decaying modes only; a real part within rounding of 0 (undamped oscillators, whose
      // computed roots scatter across the axis) is the model's, as is growth.
      if (!(lambda.real() < -1e-8 * std::abs(lambda))) continue;
      // A factor of 1 + 1e-9 a step is rounding at the edge of the stable region.
      if (!(growth(lambda, dt) > 1 + 1e-9)) continue;
      // Halve to a stable step (a fast mode may need many halvings), then bisect.
      double unstable = dt, stable = dt / 2;
      while (stable > 0 && growth(lambda, stable) > 1)
        unstable = stable, stable /= 2;
      for (int i = 0; i < 60; ++i) {
        const double h = 0.5 * (stable + unstable);
        (growth(lambda, h) <= 1 ? stable : unstable) = h;
      }
      if (!worst.node || stable < worst.stable) worst = {&node, lambda, stable};
    }
  if (!worst.node) return;
  if (!(worst.stable > 0))
    fail(file, "/blocks/" + json_pointer_token(worst.node->id),
         "has a mode of eigenvalue " + Params::show(worst.lambda.real()) +
             " 1/s, too fast for any step a double can hold");
  const auto g3 = [](double v) {  // 3 significant digits
    char text[32];
    std::snprintf(text, sizeof text, "%.3g", v);
    return std::string(text);
  };
  const double digit = std::pow(10.0, std::floor(std::log10(worst.stable)) - 2);
  // Down to 3 digits: the bisection ends just below the bound.
  const double stable = std::floor(worst.stable * (1 + 1e-12) / digit) * digit;
  std::complex<double> lambda = worst.lambda;
  // Multiple roots come out of the eigenvalue solver split by about 1% (8-fold) and more.
  if (std::abs(lambda.imag()) < 1e-2 * std::abs(lambda)) lambda.imag(0);
  const std::string eigenvalue = lambda.imag() == 0
                                     ? g3(lambda.real())
                                     : g3(lambda.real()) + (lambda.imag() < 0 ? " - " : " + ") +
                                           g3(std::abs(lambda.imag())) + "i";
  fail(file, "/blocks/" + json_pointer_token(worst.node->id),
       "has a mode of eigenvalue " + eigenvalue + " 1/s, which " + solver_name +
           " at dt = " + Params::show(dt) + " makes grow " + g3(growth(worst.lambda, dt)) +
           "-fold a step instead of decay: the run would diverge. Take dt <= " + g3(stable) +
           ", or slower dynamics");
}

void check_variable_step(const std::string& file, const std::string& solver_name,
                         const std::vector<DiagramAssembler::Node>& nodes) {
  for (const auto& node : nodes) {
    const Block& b = *node.block;
    const std::string at = "/blocks/" + json_pointer_token(node.id);
    const std::string needs =
        "needs a fixed-step solver (\"solver\": \"rk4\" or \"euler\" with a dt), "
        "not " +
        solver_name + ": ";
    if (!b.fixed_step_only().empty()) fail(file, at, needs + b.fixed_step_only());
    if (b.has_update() && !b.periodic_update())
      fail(file, at,
           needs + "its type (" + node.type +
               ") updates at every major step, and a variable-step run has no grid of steps");
  }
}

}  // namespace blockflow::assembly
