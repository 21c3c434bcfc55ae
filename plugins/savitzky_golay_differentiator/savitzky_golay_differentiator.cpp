// savitzky_golay_differentiator: a causal least-squares polynomial fit of `degree` over the last
// `window` samples of v, taken every `period`, whose derivatives at the newest sample are the
// estimates of v, v', ..., v^(order-1) there (Savitzky and Golay 1964, the fit evaluated at the
// end of the window instead of its centre).
//
// Each estimate is a fixed weighted sum of the window, sum_i K_ri u_i (u_0 the newest sample),
// with the weights K computed once from the window's discrete orthonormal (Gram) polynomials
// (differentiator/savitzky_golay.hpp), in O(window) memory beside K. The runtime's clock calls
// the update at each sample, before the outputs there: it keeps the sample (the input itself,
// direct feedthrough) and computes the estimates, which hold until the next sample. Exact for a
// polynomial of degree <= `degree` once the window is full; on white noise of variance sigma^2
// estimate r has variance sigma^2 sum_i K_ri^2.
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
        order_(p.count("order")),
        degree_(p.count("degree")),
        window_(p.count("window")),
        period_(p.number("period")) {
    if (degree_ + 1 < order_)
      p.fail("degree", "must be at least order - 1 = " + std::to_string(order_ - 1) +
                           " (the fit's derivatives above its degree are 0), got " +
                           std::to_string(degree_));
    if (window_ < degree_ + 1)
      p.fail("window", "must hold at least degree + 1 = " + std::to_string(degree_ + 1) +
                           " samples for a fit of degree " + std::to_string(degree_) + ", got " +
                           std::to_string(window_));
  }

 protected:
  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    std::string fixed_only;
    declare_periodic_update(clock_.configure(period_, b, fixed_only, /*before_outputs=*/true));
    if (!fixed_only.empty()) require_fixed_step(fixed_only);
    // The window's samples, the weights and the columns that computing them takes: charged to
    // the run's budget first.
    const auto ring = std::bit_ceil(static_cast<std::uint64_t>(window_));
    const double bytes = 8.0 * (static_cast<double>(ring) + static_cast<double>(order_ * window_)) +
                         differentiator::savitzky_golay_workspace_bytes(window_);
    if (const std::string why = b.buffer_refusal(bytes); !why.empty())
      params_.fail("window", "needs " + mebibytes(bytes) +
                                 " for its samples, its weights and the columns that make them, " +
                                 why);
    b.charge_buffer(bytes);
    samples_.assign(ring, 0.0);
    weights();
  }

  void do_initialize(double, Vec) override {
    taken_ = 0;
    std::fill(held_y_.begin(), held_y_.end(), 0.0);
  }

  // A sample (the runtime's clock), and the estimates at it.
  void do_update(double, ConstVec, Inputs u) override {
    const std::uint64_t mask = samples_.size() - 1;
    const double newest = u[0][0];
    samples_[taken_ & mask] = newest;
    double* out = held_y_.data();
    if (taken_ + 1 < window_) {  // the window is not full yet: the newest sample, no derivatives
      std::fill(out, out + order_, 0.0);
      out[0] = newest;
    } else {
      for (std::size_t r = 0; r < order_; ++r) {
        const double* k = &k_[r * window_];
        double sum = k[0] * newest;
        for (std::size_t i = 1; i < window_; ++i)
          sum += k[i] * samples_[(taken_ - i) & mask];
        out[r] = sum;
      }
    }
    ++taken_;
  }

  void do_outputs(double, ConstVec, Inputs, Outputs y) override {
    std::copy(held_y_.begin(), held_y_.end(), y[0].data());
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
  std::vector<double> samples_;  // the last window's samples: sample j at j mod its size
  std::vector<double> k_;        // the weights
  std::uint64_t taken_ = 0;      // samples taken in this run
  std::vector<double> held_y_;   // the estimates at the last sample
};

void register_blocks(Registry& r) {
  r.add<SavitzkyGolay>(
      {.name = "savitzky_golay_differentiator",
       .doc = "Savitzky-Golay differentiator: the derivatives, at the newest sample, of the "
              "least-squares polynomial of `degree` through the last `window` samples taken "
              "every `period`; exact on polynomials of that degree once the window is full.",
       .params = {differentiator::order_param(3, 1, differentiator::kMaxEstimates),
                  param::integer("degree", 2, "the fitted polynomial's degree (>= order - 1)", 0,
                                 16),
                  param::integer("window", 21, "samples in the fit (>= degree + 1)", 1, 1 << 20),
                  differentiator::period_param()},
       .inputs = {differentiator::measured_input(true)},
       .outputs = {differentiator::estimates_output(" at the newest sample")}});
}

}  // namespace
}  // namespace blockflow::estimators

BLOCKFLOW_PLUGIN(blockflow::estimators::register_blocks)
