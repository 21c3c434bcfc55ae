// Continuous blocks: integrator.
#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// dx/dt = u, y = x, x(t_start) = x0. No direct feedthrough: it breaks algebraic loops.
class Integrator : public Block {
 public:
  explicit Integrator(const Params& p) : params_(p), x0_(p.numbers("x0")) {
    // An array x0 fixes the width (even [x] fixes width 1, which closes a source-free loop); a
    // number takes the width from u.
    if (p.raw("x0").is_array()) set_output_width("y", static_cast<int>(x0_.size()));
  }

 protected:
  void do_propagate_widths(std::span<const int> in, std::span<int> out) const override {
    if (out[0] == 0) out[0] = in[0];
  }
  void do_configure(const Configuration& c) override {
    const auto w = static_cast<std::size_t>(c.output_widths[0]);
    if (c.input_widths[0] != c.output_widths[0])
      params_.fail("x0", "has " + std::to_string(w) + " elements but input u has width " +
                             std::to_string(c.input_widths[0]));
    x0_ = fit_width(params_, "x0", x0_, w);
    declare_states(w);
    declare_output_states("y", 0);
  }
  void do_initialize(double, Vec x0) override { std::copy(x0_.begin(), x0_.end(), x0.begin()); }
  // A width-1 copy inline: std::copy of a span is a call to memmove.
  void do_outputs(double, ConstVec x, Inputs, Outputs y) override {
    if (x.size() == 1)
      y[0][0] = x[0];
    else
      std::copy(x.begin(), x.end(), y[0].begin());
  }
  void do_derivatives(double, ConstVec, Inputs u, Vec dx) override {
    if (dx.size() == 1)
      dx[0] = u[0][0];
    else
      std::copy(u[0].begin(), u[0].end(), dx.begin());
  }

 private:
  Params params_;
  std::vector<double> x0_;
};

}  // namespace

void register_continuous(Registry& r) {
  r.add<Integrator>(
      {.name = "integrator",
       .doc = "Integrator: dx/dt = u, y = x, x(t_start) = x0 (a continuous state per element).",
       .params = {param::numbers("x0", 0.0, "initial state, one per element or one for all")},
       .inputs = {{"u", "inherited", "the derivative (not direct feedthrough)", false}},
       .outputs = {{"y", "as u (or len(x0))", "the integral"}}});
}

}  // namespace blockflow::builtin
