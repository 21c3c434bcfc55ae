// taylor_shift: delay compensation for any estimator of v, v', ..., v^(n-1). Given those
// estimates at t - Delta, the Taylor shift by Delta,
//   y_i = sum_{j >= i} Delta^(j-i)/(j-i)! u_j,   i = 1..n   (y = exp(Delta A) u),
// estimates them at t; exact for a polynomial of degree < n. Stage 2 of the two-step
// differentiator, eq. (4), is exactly this shift of its stage 1, eq. (3): along a whole run, the
// gain schedule R0 t^p of eq. (16) included, x_{i,2}(t) = sum_{j>=i} Delta^(j-i)/(j-i)! x_{j,1}(t)
// (chain.hpp), so high_gain_differentiator -> taylor_shift is the two-step differentiator, and
// the shift makes a predictor of any other estimator. With delta = Delta + Delta_g, or
// {"group_delay_of": ...}, it also takes back the lag of a following filter, as eq. (18) does.
#include <vector>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/differentiator/delay_spec.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::differentiator {
namespace {

/// The shift for n = N, its loops unrolled.
template <std::size_t N>
void shift_of_width(const double* c, const double* u, double* y) {
  taylor_shift(c, u, y, Order<N>{});
}

class TaylorShift : public Block, public Reporter {
 public:
  explicit TaylorShift(const Params& p) : params_(p) {
    if (!delta_.parse(p, "delta"))
      p.fail("delta",
             "must be a number (s) or {\"group_delay_of\": \"<block id>\" or [ids]}, got " +
                 p.raw("delta").dump());
  }

  json summary() const override {
    if (!delta_.from_blocks()) return nullptr;
    return {{"type", "taylor_shift"},
            {"delta", delta_.value()},
            {"delta_from", "group_delay_of"},
            {"blocks", delta_.blocks()}};
  }

 protected:
  void do_configure(const Configuration& c) override {
    n_ = static_cast<std::size_t>(c.input_widths[0]);
    if (n_ > static_cast<std::size_t>(kMaxOrder))
      c.fail_input(params_.file(), 0,
                   "input u (" + c.input_sources[0] + ") has width " + std::to_string(n_) +
                       ": taylor_shift takes at most " + std::to_string(kMaxOrder) +
                       " estimates (v .. v^(" + std::to_string(kMaxOrder - 1) + "))");
    if (delta_.from_blocks()) delta_.resolve(c, params_, this, "taylor_shift");
    if (!std::isfinite(delta_.value()))
      params_.fail("delta", "must be finite, got " + Params::show(delta_.value()));
    c_ = taylor_coefficients(delta_.value(), n_);
    if (const std::size_t m = first_not_finite(c_.data(), n_); m < n_)
      params_.fail("delta",
                   "gives a coefficient delta^" + std::to_string(m) + "/" + std::to_string(m) +
                       "! that overflows a double at delta = " + Params::show(delta_.value()) +
                       " for " + std::to_string(n_) + " estimates: take a smaller delta");
    shift_ = with_order(n_, []<std::size_t N>() { return &shift_of_width<N>; });
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    shift_(c_.data(), u[0].data(), y[0].data());
  }

 private:
  Params params_;
  DelaySpec delta_;
  std::size_t n_ = 0;
  std::vector<double> c_;                                           // Delta^m / m!, m = 0..n-1
  void (*shift_)(const double*, const double*, double*) = nullptr;  // for width n_
};

void register_blocks(Registry& r) {
  r.add<TaylorShift>(
      {.name = "taylor_shift",
       .doc = "Taylor shift by delta: y_i = sum_{j>=i} delta^(j-i)/(j-i)! u_j, the estimates "
              "v, v', ... at t - delta (u) carried to t; high_gain_differentiator -> "
              "taylor_shift is the two-step differentiator's stage 2.",
       .params = {param::any("delta", nullptr,
                             "the shift, s: a number (the measurement delay Delta, plus a "
                             "following filter's Delta_g), or {\"group_delay_of\": \"<id>\"} "
                             "(or a list of ids) for the sum of those linear blocks' group "
                             "delays")},
       .inputs = {{"u", "inherited", "estimates of v, v', ..., v^(n-1) at t - delta"}},
       .outputs = {{"y", "as u", "the same at t"}}});
}

}  // namespace
}  // namespace blockflow::differentiator

BLOCKFLOW_PLUGIN(blockflow::differentiator::register_blocks)
