// transport_delay: y(t) = u(t - delay), from a ring buffer of the input at the major steps,
// interpolated (linear or 4-point Lagrange cubic) at any stage time and any delay.
#include <bit>
#include <cmath>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class TransportDelay final : public Block {
 public:
  explicit TransportDelay(const Params& p)
      : params_(p),
        delay_(p.positive("delay")),
        cubic_(p.choice("interpolation", {"cubic", "linear"}) == "cubic"),
        initial_(p.numbers("initial")) {
    declare_input("u", kInherit, /*feedthrough=*/false);
    declare_output("y");
    declare_update();
  }

 protected:
  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    w_ = static_cast<std::size_t>(c.output_widths[0]);
    initial_ = fit_width(params_, "initial", initial_, w_);
    // A stage inside step [t_k, t_k+1] needs u(t - delay) with t up to t_k+1; only the samples up
    // to t_k are known then.
    if (delay_ < b.dt * (1 - 1e-9))
      params_.fail("delay", "must be >= dt (" + Params::show(b.dt) + "), got " +
                                Params::show(delay_) +
                                ": a shorter delay needs input values not yet computed");
    t0_ = b.t_start;
    inv_dt_ = 1.0 / b.dt;
    // Samples needed: the delay span plus the interpolation stencil.
    const double need = std::ceil(delay_ * inv_dt_) + 4;
    const double bytes = std::bit_ceil(static_cast<std::uint64_t>(need)) * 8.0 * w_;
    if (bytes > static_cast<double>(b.max_buffer_bytes))
      params_.fail("delay", "needs a history buffer of " + std::to_string(bytes / 1048576.0) +
                                " MiB (delay/dt = " + Params::show(delay_ * inv_dt_) +
                                " samples x width " + std::to_string(w_) + "), more than the " +
                                std::to_string(b.max_buffer_bytes / 1048576.0) + " MiB limit");
    capacity_ = std::bit_ceil(static_cast<std::uint64_t>(need));
    mask_ = capacity_ - 1;
    history_.assign(capacity_ * w_, 0.0);
  }

  void do_initialize(double, Vec) override { count_ = 0; }

  void do_update(double, ConstVec, Inputs u) override {
    double* slot = &history_[(count_ & mask_) * w_];
    std::copy(u[0].begin(), u[0].end(), slot);
    ++count_;
  }

  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    double* out = y[0].data();
    const double s = (t - delay_ - t0_) * inv_dt_;  // position in samples since t_start
    if (cubic_ && s >= 1) {
      // The common case: the stencil i-1..i+2 lies inside the history, so no clamping and no
      // special case applies (the general code below computes the same).
      const auto i = static_cast<std::int64_t>(s);
      if (i + 2 < static_cast<std::int64_t>(count_)) [[likely]] {
        cubic(s, i - 1, out);
        return;
      }
    }
    if (s < -1e-9 || count_ == 0) {
      std::copy(initial_.begin(), initial_.end(), out);
      return;
    }
    const auto last = static_cast<std::int64_t>(count_) - 1;
    auto i = static_cast<std::int64_t>(s);  // s >= 0 up to rounding: truncation is floor
    if (i >= last) {                        // at the newest sample (delay == dt), up to rounding
      copy_sample(last, out);
      return;
    }
    if (cubic_ && last >= 3) {
      // 4-point Lagrange on samples j0..j0+3, centred on [i, i+1] where the history allows.
      cubic(s, std::clamp<std::int64_t>(i - 1, 0, last - 3), out);
      return;
    }
    const double f = s - static_cast<double>(i);
    const double* h0 = sample(i);
    const double* h1 = sample(i + 1);
    for (std::size_t e = 0; e < w_; ++e)
      out[e] = h0[e] + f * (h1[e] - h0[e]);
  }

 private:
  /// 4-point Lagrange interpolation at position s on samples j0..j0+3.
  void cubic(double s, std::int64_t j0, double* out) const {
    const double x = s - static_cast<double>(j0);
    const double a = x, b = x - 1, c = x - 2, d = x - 3;
    const double w0 = -(b * c * d) * (1.0 / 6), w1 = a * c * d * 0.5, w2 = -(a * b * d) * 0.5,
                 w3 = a * b * c * (1.0 / 6);
    const double* h0 = sample(j0);
    const double* h1 = sample(j0 + 1);
    const double* h2 = sample(j0 + 2);
    const double* h3 = sample(j0 + 3);
    for (std::size_t e = 0; e < w_; ++e)
      out[e] = w0 * h0[e] + w1 * h1[e] + w2 * h2[e] + w3 * h3[e];
  }
  const double* sample(std::int64_t k) const {
    return &history_[(static_cast<std::uint64_t>(k) & mask_) * w_];
  }
  void copy_sample(std::int64_t k, double* out) const {
    const double* h = sample(k);
    std::copy(h, h + w_, out);
  }

  Params params_;
  double delay_;
  bool cubic_;
  std::vector<double> initial_;
  std::size_t w_ = 0;
  double t0_ = 0, inv_dt_ = 0;
  std::uint64_t capacity_ = 0, mask_ = 0, count_ = 0;
  std::vector<double> history_;  // capacity_ samples of width w_, sample k at slot k & mask_
};

}  // namespace

void register_delay(Registry& r) {
  r.add({.name = "transport_delay",
         .doc = "Transport delay: y(t) = u(t - delay), interpolated; `initial` until t_start + "
                "delay.",
         .params = {{"delay", nullptr, "the delay, s (> 0 and >= dt)"},
                    {"interpolation", "cubic", "\"cubic\" (4-point Lagrange) or \"linear\""},
                    {"initial", 0.0, "output before t_start + delay: a number or one per element"}},
         .inputs = {{"u", "inherited", "input (not direct feedthrough: breaks loops)"}},
         .outputs = {{"y", "as u", "the delayed input"}},
         .factory = [](const Params& p) { return make_block<TransportDelay>(p); }});
}

}  // namespace blockflow::builtin
