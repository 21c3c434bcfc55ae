// two_step_differentiator: eqs. (3)-(4), with the Delta + Delta_g correction of eqs. (17)-(18).
// Stage 1 is the high-gain chain (D = 0); stage 2 is the same chain with gains shifted by
// D = Delta + Delta_g and driven by stage 1's error, so x_{i,2} -> v^(i-1)(t), the present.
#include "blockflow/differentiator/chain.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::differentiator {
namespace {

class TwoStepDifferentiator final : public Block {
 public:
  explicit TwoStepDifferentiator(const Params& p) : cfg_(parse_chain(p)) {
    const double delta = p.positive("delta");
    const double delta_g = p.number("delta_g");
    if (!(delta + delta_g >= 0))
      p.fail("delta_g", "delta + delta_g must be >= 0, got " + Params::show(delta + delta_g));
    n_ = static_cast<std::size_t>(cfg_.order);
    stage1_ = ShiftedGains(cfg_.k, 0.0);              // eq. (3) / (17)
    stage2_ = ShiftedGains(cfg_.k, delta + delta_g);  // eq. (4) / (18)
    g_.assign(2 * n_, 0.0);
    declare_input("u", 1, /*feedthrough=*/false);
    declare_output("stage1", cfg_.order);
    declare_output("stage2", cfg_.order);
    declare_states(2 * n_);
  }

 protected:
  void do_outputs(double, ConstVec x, Inputs, Outputs y) override {
    std::copy(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(n_), y[0].begin());
    std::copy(x.begin() + static_cast<std::ptrdiff_t>(n_), x.end(), y[1].begin());
  }
  void do_derivatives(double t, ConstVec x, Inputs u, Vec dx) override {
    const double R = cfg_.R(t);
    if (R != R_) {
      stage1_.evaluate(R, g_.data());
      stage2_.evaluate(R, g_.data() + n_);
      R_ = R;
    }
    const double e = u[0][0] - x[0];  // v(t - Delta) - x_{1,1}: drives both stages
    chain_derivatives(x.data(), g_.data(), e, dx.data(), n_);
    chain_derivatives(x.data() + n_, g_.data() + n_, e, dx.data() + n_, n_);
  }

 private:
  ChainConfig cfg_;
  std::size_t n_ = 0;
  ShiftedGains stage1_, stage2_;
  std::vector<double> g_;  // stage-1 gains, then stage-2 gains
  double R_ = std::nan("");
};

void register_blocks(Registry& r) {
  std::vector<ParamSpec> params = chain_param_specs();
  params.push_back({"delta", nullptr, "the measurement delay Delta, s (> 0)"});
  params.push_back({"delta_g", 0.0, "extra delay Delta_g of a following filter, s (eq. 18)"});
  r.add({.name = "two_step_differentiator",
         .doc = "Two-step differentiator, eqs. (3)-(4) and (17)-(18): estimates the present "
                "v, v', ... from the delayed measurement v(t - Delta).",
         .params = std::move(params),
         .inputs = {{"u", "1", "the measured signal v(t - Delta)"}},
         .outputs = {{"stage1", "order", "step 1: v, v', ... at t - Delta (high-gain)"},
                     {"stage2", "order", "step 2: estimates of the present v(t), v'(t), ..."}},
         .factory = [](const Params& p) { return make_block<TwoStepDifferentiator>(p); }});
}

}  // namespace
}  // namespace blockflow::differentiator

BLOCKFLOW_PLUGIN(blockflow::differentiator::register_blocks)
