// savitzky_golay_differentiator: a causal least-squares polynomial fit of `degree` over the last
// `window` samples of v, taken every `period`, whose derivatives at the newest sample are the
// estimates of v, v', ..., v^(order-1) there (Savitzky and Golay 1964, the fit evaluated at the
// end of the window instead of its centre).
//
// Each estimate is a fixed weighted sum of the window, sum_i K_ri u_i (u_0 the newest sample),
// with the weights K computed once from the window's discrete orthonormal (Gram) polynomials
// (differentiator/savitzky_golay.hpp), in O(window) memory beside K. The samples are the
// runtime's record of the input (InputHistory); at the major step that takes a sample, its newest
// one is the input itself (direct feedthrough), and between samples the estimates of the last one
// hold. Exact for a polynomial of degree <= `degree` once the window is full; on white noise of
// variance sigma^2 estimate r has variance sigma^2 sum_i K_ri^2.
#include <bit>
#include <cmath>
#include <vector>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/differentiator/sampling.hpp"
#include "blockflow/differentiator/savitzky_golay.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::estimators {
namespace {

class SavitzkyGolay : public Block {
 public:
  explicit SavitzkyGolay(const Params& p)
      : params_(p),
        order_(static_cast<std::size_t>(p.integer("order", 1, differentiator::kMaxEstimates))),
        degree_(static_cast<std::size_t>(p.integer("degree", 0, 16))),
        window_(static_cast<std::size_t>(p.integer("window", 1, 1 << 20))),
        period_(p.non_negative("period")) {
    if (degree_ + 1 < order_)
      p.fail("degree", "must be at least order - 1 = " + std::to_string(order_ - 1) +
                           " (the fit's derivatives above its degree are 0), got " +
                           std::to_string(degree_));
    if (window_ < degree_ + 1)
      p.fail("window", "must hold at least degree + 1 = " + std::to_string(degree_ + 1) +
                           " samples for a fit of degree " + std::to_string(degree_) + ", got " +
                           std::to_string(window_));
    set_output_width(0, static_cast<int>(order_));
  }

 protected:
  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    clock_.configure(params_, period_, b);
    const std::size_t stride = clock_.stride();
    // The samples a window spans, the weights and the columns that computing them takes:
    // charged to the run's budget first. (A stage or a major step between samples reads up to
    // stride - 1 samples behind the newest.)
    const double span = static_cast<double>((window_ - 1) * stride + stride + 2);
    const double bytes = 8.0 * (std::bit_ceil(static_cast<std::uint64_t>(span)) +
                                static_cast<double>(order_ * window_)) +
                         differentiator::savitzky_golay_workspace_bytes(window_);
    if (const std::string why = b.buffer_refusal(bytes); !why.empty())
      params_.fail("window", "needs " + mebibytes(bytes) +
                                 " for its samples, its weights and the columns that make them, " +
                                 why);
    b.charge_buffer(bytes);
    history_.assign(std::bit_ceil(static_cast<std::uint64_t>(span)), 1);
    record_input(0, history_);
    weights();
  }

  void do_initialize(double, Vec) override { held_ = -1; }

  void do_outputs(double t, ConstVec, Inputs u, Outputs y) override {
    // The sample time at or before t (up to rounding), and its sample's index.
    const std::size_t stride = clock_.stride();
    const auto s = clock_.last_at(t) * static_cast<std::int64_t>(stride);
    const auto count = static_cast<std::int64_t>(history_.count());
    double* out = y[0].data();
    if (s < count && s == held_) {  // between samples: the estimates of the last one hold
      std::copy(held_y_.begin(), held_y_.end(), out);
      return;
    }
    // The newest sample is the input itself at the major step that takes it.
    const double newest = s >= count ? u[0][0] : *history_.sample(s);
    const auto back = static_cast<std::int64_t>((window_ - 1) * stride);
    if (s < back) {  // the window is not full yet: the newest sample, no derivatives
      std::fill(out, out + order_, 0.0);
      out[0] = newest;
    } else {
      for (std::size_t r = 0; r < order_; ++r) {
        const double* k = &k_[r * window_];
        double sum = k[0] * newest;
        for (std::size_t i = 1; i < window_; ++i)
          sum += k[i] * *history_.sample(s - static_cast<std::int64_t>(i * stride));
        out[r] = sum;
      }
    }
    if (s < count) {
      held_ = s;
      std::copy(out, out + order_, held_y_.begin());
    }
  }

 private:
  /// K (order x window, row-major): estimate r = sum_i K_ri u_i, u_0 the newest sample.
  /// @throws GraphError at "period" when a weight overflows a double (r! / period^r).
  void weights() {
    k_.assign(order_ * window_, 0.0);
    differentiator::savitzky_golay_weights(order_, degree_, window_, clock_.period(), k_.data());
    if (differentiator::first_not_finite(k_.data(), k_.size()) < k_.size())
      params_.fail("period", "gives weights that overflow a double at period " +
                                 Params::show(clock_.period()) + " for derivatives up to order " +
                                 std::to_string(order_ - 1) +
                                 " (they grow as 1 / period^(order-1)): take a longer period");
    held_y_.assign(order_, 0.0);
  }

  Params params_;
  std::size_t order_, degree_, window_;
  double period_;
  differentiator::SampleClock clock_;
  InputHistory history_;    // v at every major step
  std::vector<double> k_;   // the weights
  std::int64_t held_ = -1;  // the sample whose estimates held_y_ are
  std::vector<double> held_y_;
};

void register_blocks(Registry& r) {
  r.add({.name = "savitzky_golay_differentiator",
         .doc = "Savitzky-Golay differentiator: the derivatives, at the newest sample, of the "
                "least-squares polynomial of `degree` through the last `window` samples taken "
                "every `period`; exact on polynomials of that degree once the window is full.",
         .params = {{"order", 3, "the number of estimates: v, v', ..., v^(order-1) (1..8)"},
                    {"degree", 2, "the fitted polynomial's degree (>= order - 1)"},
                    {"window", 21, "samples in the fit (>= degree + 1)"},
                    differentiator::period_param()},
         .inputs = {{"u", "1", "the measured signal v (at t - Delta)"}},
         .outputs = {{"x", "order", "estimates of v, v', ..., v^(order-1) at the newest sample"}},
         .factory = [](const Params& p) { return make_block<SavitzkyGolay>(p); }});
}

}  // namespace
}  // namespace blockflow::estimators

BLOCKFLOW_PLUGIN(blockflow::estimators::register_blocks)
