// variable_delay: y(t) = u(t - d(t)), the delay d taken from a second input and clamped to
// [0, max_delay]. Like transport_delay, the runtime records the input at the major steps
// (InputHistory), interpolated (linear or 4-point Lagrange cubic); the history is sized from
// max_delay.
#include <cmath>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class VariableDelay : public Block {
 public:
  explicit VariableDelay(const Params& p)
      : params_(p),
        max_delay_(p.number("max_delay")),
        cubic_(p.is("interpolation", "cubic")),
        initial_(p.numbers("initial")) {}

 protected:
  void do_propagate_widths(std::span<const int> in, std::span<int> out) const override {
    if (out[0] == 0 && in[0] > 0) out[0] = in[0];  // y is as u, whatever the width of delay
  }

  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    w_ = static_cast<std::size_t>(c.input_widths[0]);
    const auto wd = static_cast<std::size_t>(c.input_widths[1]);
    if (wd != 1 && wd != w_)
      c.fail_input(params_.file(), 1,
                   "input delay (" + c.input_sources[1] + ") has width " + std::to_string(wd) +
                       "; it must be 1 or the width of u (" + std::to_string(w_) + ")");
    per_element_ = wd == w_ && w_ > 1;
    initial_ = fit_width(params_, "initial", initial_, w_);
    t0_ = b.t_start;
    inv_dt_ = 1.0 / b.dt;
    // Samples needed: the largest delay span plus the interpolation stencil. Checked before
    // anything is allocated.
    const double need = std::ceil(max_delay_ * inv_dt_) + 4;
    history_.assign(history_capacity(params_, "max_delay", need, max_delay_ * inv_dt_, w_, b), w_);
    if (b.variable_step) {
      // The input sampled every dt on the runtime's clock, a step ending at each sample: a
      // delay shorter than a step reads the newest sample, which the next one changes.
      declare_periodic_update({.period = b.dt, .param = ""});
      return;
    }
    record_input("u", history_);
  }

  // Inside the newest step (d shorter than the time since the newest sample, e.g. d < dt) the
  // newest sample is held: later values are not known yet.
  void do_outputs(double t, ConstVec, Inputs u, Outputs y) override {
    double* out = y[0].data();
    const ConstVec d = u[1];
    if (!per_element_) {  // one delay: one stencil for the whole sample
      history_.interpolate(position(t, d[0]), cubic_, initial_.data(), out);
      return;
    }
    for (std::size_t e = 0; e < w_; ++e)
      history_.interpolate(position(t, d[e]), cubic_, initial_.data(), out, e);
  }

  /// Variable step: the sample of the input at t_start + j dt.
  void do_update(double, ConstVec, Inputs u) override { history_.push(u[0]); }
  /// Variable step: each run samples its input afresh (under a fixed step the runtime empties
  /// the recorded history).
  void do_initialize(double, Vec) override { history_.clear(); }

 private:
  /// Position of u(t - d) in samples since t_start, d clamped to [0, max_delay].
  double position(double t, double d) const {
    return (t - std::clamp(d, 0.0, max_delay_) - t0_) * inv_dt_;
  }

  Params params_;
  double max_delay_;
  bool cubic_;
  std::vector<double> initial_;
  std::size_t w_ = 0;
  bool per_element_ = false;
  double t0_ = 0, inv_dt_ = 0;
  InputHistory history_;  // the input at the major steps, width w_
};

}  // namespace

void register_variable_delay(Registry& r) {
  r.add<VariableDelay>(
      {.name = "variable_delay",
       .doc = "Variable transport delay: y(t) = u(t - d(t)), d from input `delay` clamped to "
              "[0, max_delay]; interpolated; `initial` before t_start + d. A delay shorter "
              "than the time since the newest major step holds the newest sample.",
       .params = {param::number("max_delay", nullptr,
                                "largest delay, s: sizes the history buffer (max_delay/dt "
                                "samples)",
                                kPositive),
                  param::choice("interpolation", "cubic", "4-point Lagrange (cubic) or linear",
                                {"cubic", "linear"}),
                  param::numbers("initial", 0.0,
                                 "output before t_start + d, one per element or one for all")},
       .inputs = {{"u", "inherited", "input (not direct feedthrough)", false},
                  {"delay", "inherited: 1 or as u",
                   "the delay d(t), s (one for all elements or one each; y(t) depends on d(t) "
                   "at the same instant: direct feedthrough)"}},
       .outputs = {{"y", "as u", "the delayed input"}}});
}

}  // namespace blockflow::builtin
