// A plugin block: dx/dt = -a x + u, y = x, x(0) = 0. For a constant input c its output is
// c/a (1 - exp(-a t)).
#include <blockflow/plugin.hpp>

namespace {

class LeakyIntegrator : public blockflow::Block {
 public:
  explicit LeakyIntegrator(const blockflow::Params& p) : a_(p.number("a")) {
    declare_states(1);
    declare_output_states("y", 0);  // y = x: no outputs code to write
  }

 protected:
  void do_derivatives(double, blockflow::ConstVec x, blockflow::Inputs u,
                      blockflow::Vec dx) override {
    dx[0] = -a_ * x[0] + u[0][0];
  }

 private:
  double a_;
};

void register_blocks(blockflow::Registry& r) {
  using namespace blockflow;
  r.add<LeakyIntegrator>(
      {.name = "leaky_integrator",
       .doc = "Leaky integrator: dx/dt = -a x + u, y = x.",
       .params = {param::number("a", 1.0, "leak rate, 1/s", kPositive)},
       .inputs = {{.name = "u", .width = "1", .doc = "input", .feedthrough = false}},
       .outputs = {{"y", "1", "the state"}}});
}

}  // namespace

BLOCKFLOW_PLUGIN(register_blocks)
