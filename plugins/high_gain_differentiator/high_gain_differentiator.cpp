// high_gain_differentiator: the classic high-gain differentiator, eq. (1) / (19). Its estimates
// x_i converge to v^(i-1)(t - Delta): the derivatives at the measurement's (delayed) time.
#include <array>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::differentiator {
namespace {

template <std::size_t N>
class HighGainDifferentiator : public Block, public KnownModes {
 public:
  explicit HighGainDifferentiator(const Params& p) : cfg_(parse_chain(p)), gains_(cfg_.k, 0.0) {
    check_gains_finite(p, gains_, cfg_.R);
    declare_states(static_cast<std::size_t>(cfg_.order));
    declare_output_states("x", 0);
    declare_state_scales(chain_state_scales(cfg_));
  }

  std::vector<std::complex<double>> eigenvalues() const override { return chain_eigenvalues(cfg_); }

 protected:
  void do_derivatives(double t, ConstVec x, Inputs u, Vec dx) override {
    // Once R is R0 for good, its gains are in g_: the common case tests that and calls nothing
    // (so it saves no registers); the rest (pow, the gains) is out of line.
    if (!(cfg_.R.constant_at(t) && R_ == cfg_.R.R0)) [[unlikely]]
      return ramp_step(t, x.data(), u[0][0], dx.data());
    chain_derivatives(x.data(), g_.data(), u[0][0] - x[0], dx.data(), Order<N>{});  // eq. (1)
  }

 private:
  [[gnu::noinline]] void ramp_step(double t, const double* x, double u, double* dx) {
    if (const double R = cfg_.R(t); R != R_) {
      gains_.evaluate(R, g_.data(), Order<N>{});
      R_ = R;
    }
    chain_derivatives(x, g_.data(), u - x[0], dx, Order<N>{});  // eq. (1)
  }

  ChainConfig cfg_;
  ShiftedGains gains_;  // D = 0: g_i = k_i R^i
  std::array<double, N> g_{};
  double R_ = std::nan("");
};

void register_blocks(Registry& r) {
  r.add({.name = "high_gain_differentiator",
         .doc = "High-gain differentiator, eq. (1): x_i -> v^(i-1)(t - Delta), the derivatives "
                "of the measurement at its own (delayed) time.",
         .params = chain_param_specs(),
         .inputs = {measured_input(false)},
         .outputs = {estimates_output(" at t - Delta")},
         .factory = [](const Params& p) {
           return with_order(chain_order(p), [&]<std::size_t N>() {
             return make_block<HighGainDifferentiator<N>>(p);
           });
         }});
}

}  // namespace
}  // namespace blockflow::differentiator

BLOCKFLOW_PLUGIN(blockflow::differentiator::register_blocks)
