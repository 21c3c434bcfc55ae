// transport_delay: y(t) = u(t - delay), from the input at the major steps, which the runtime
// records (InputHistory), interpolated (linear or 4-point Lagrange cubic) at any stage time.
#include <cmath>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class TransportDelay : public Block {
 public:
  explicit TransportDelay(const Params& p)
      : params_(p),
        delay_(p.positive("delay")),
        cubic_(p.choice("interpolation", {"cubic", "linear"}) == "cubic"),
        initial_(p.numbers("initial")) {}

 protected:
  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    w_ = static_cast<std::size_t>(c.output_widths[0]);
    initial_ = fit_width(params_, "initial", initial_, w_);
    t0_ = b.t_start;
    if (b.variable_step) {
      // Samples at the solver's steps, read by time; a stage inside a step reads no later than
      // its start when steps are at most the delay.
      timed_ = true;
      declare_max_step(delay_);
      history_.assign(history_capacity(params_, "delay", 4 * std::ceil(delay_ / b.dt) + 8,
                                       4 * delay_ / b.dt, w_, b),
                      w_, delay_);
      record_input(0, history_);
      return;
    }
    // A stage inside step [t_k, t_k+1] needs u(t - delay) with t up to t_k+1; only the samples up
    // to t_k are known then.
    if (delay_ < b.dt * (1 - 1e-9))
      params_.fail("delay", "must be >= dt (" + Params::show(b.dt) + "), got " +
                                Params::show(delay_) +
                                ": a shorter delay needs input values not yet computed");
    inv_dt_ = 1.0 / b.dt;
    // Samples needed: the delay span plus the interpolation stencil.
    history_.assign(history_capacity(params_, "delay", std::ceil(delay_ * inv_dt_) + 4,
                                     delay_ * inv_dt_, w_, b),
                    w_);
    record_input(0, history_);
  }

  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    if (timed_) [[unlikely]] {
      history_.interpolate_time(t - delay_, cubic_, initial_.data(), y[0].data());
      return;
    }
    // Position in samples since t_start.
    history_.interpolate((t - delay_ - t0_) * inv_dt_, cubic_, initial_.data(), y[0].data());
  }

 private:
  Params params_;
  double delay_;
  bool cubic_;
  std::vector<double> initial_;
  std::size_t w_ = 0;
  double t0_ = 0, inv_dt_ = 0;
  bool timed_ = false;    // a variable-step run: the history is read by time
  InputHistory history_;  // the input at the major steps, width w_
};

}  // namespace

void register_delay(Registry& r) {
  r.add({.name = "transport_delay",
         .doc = "Transport delay: y(t) = u(t - delay), interpolated; `initial` until t_start + "
                "delay.",
         .params = {{"delay", nullptr, "the delay, s (> 0; >= dt under a fixed step)"},
                    {"interpolation", "cubic", "\"cubic\" (4-point Lagrange) or \"linear\""},
                    {"initial", 0.0, "output before t_start + delay: a number or one per element"}},
         .inputs = {{"u", "inherited", "input (not direct feedthrough: breaks loops)", false}},
         .outputs = {{"y", "as u", "the delayed input"}},
         .factory = [](const Params& p) { return make_block<TransportDelay>(p); }});
}

}  // namespace blockflow::builtin
