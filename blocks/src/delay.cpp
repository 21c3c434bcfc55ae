// transport_delay: y(t) = u(t - delay), from the input at the major steps, which the runtime
// records (InputHistory), interpolated (linear or 4-point Lagrange cubic) at any stage time.
// Under a variable-step solver the input is sampled every dt instead (a periodic update on the
// runtime's clock, served from the solver's dense output between steps): the history is the same
// grid of dt, however long the solver's steps.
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
        delay_(p.number("delay")),
        cubic_(p.is("interpolation", "cubic")),
        initial_(p.numbers("initial")) {}

 protected:
  void do_configure(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    w_ = static_cast<std::size_t>(c.output_widths[0]);
    initial_ = fit_width(params_, "initial", initial_, w_);
    t0_ = b.t_start;
    inv_dt_ = 1.0 / b.dt;
    if (b.variable_step) {
      // The input is sampled every dt, on the runtime's clock (from the solver's dense output
      // between its steps), so the history is the same grid of dt as under a fixed step,
      // whatever steps the solver takes. A step of at most delay - 2 dt keeps every stage's
      // read behind the two newest samples: a new sample changes no read.
      if (delay_ < 3 * b.dt * (1 - 1e-9))
        params_.fail("delay", "must be >= 3 dt (" + Params::show(3 * b.dt) +
                                  ") under a variable-step solver, whose dt is the resolution of "
                                  "the delay's history; got " +
                                  Params::show(delay_) + ": take a smaller simulation.dt");
      declare_periodic_update({.period = b.dt, .samples_only = true, .param = ""});
      declare_max_step(delay_ - 2 * b.dt);
      history_.assign(history_capacity(params_, "delay", std::ceil(delay_ * inv_dt_) + 4,
                                       delay_ * inv_dt_, w_, b),
                      w_);
      return;
    }
    // A stage inside step [t_k, t_k+1] needs u(t - delay) with t up to t_k+1; only the samples up
    // to t_k are known then.
    if (delay_ < b.dt * (1 - 1e-9))
      params_.fail("delay", "must be >= dt (" + Params::show(b.dt) + "), got " +
                                Params::show(delay_) +
                                ": a shorter delay needs input values not yet computed");
    // Samples needed: the delay span plus the interpolation stencil.
    history_.assign(history_capacity(params_, "delay", std::ceil(delay_ * inv_dt_) + 4,
                                     delay_ * inv_dt_, w_, b),
                    w_);
    record_input("u", history_);
  }

  /// Variable step: the sample of the input at t_start + j dt.
  void do_update(double, ConstVec, Inputs u) override { history_.push(u[0]); }
  /// Variable step: each run samples its input afresh (under a fixed step the runtime empties
  /// the recorded history).
  void do_initialize(double, Vec) override { history_.clear(); }

  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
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
  InputHistory history_;  // the input at the major steps, width w_
};

}  // namespace

void register_delay(Registry& r) {
  r.add<TransportDelay>(
      {.name = "transport_delay",
       .doc = "Transport delay: y(t) = u(t - delay), interpolated; `initial` until t_start + "
              "delay.",
       .params = {param::number("delay", nullptr,
                                "the delay, s (at least dt; 3 dt under a variable-step solver)",
                                kPositive),
                  param::choice("interpolation", "cubic", "4-point Lagrange (cubic) or linear",
                                {"cubic", "linear"}),
                  param::numbers("initial", 0.0,
                                 "output before t_start + delay, one per element or one for all")},
       .inputs = {{"u", "inherited", "input (not direct feedthrough: breaks loops)", false}},
       .outputs = {{"y", "as u", "the delayed input"}}});
}

}  // namespace blockflow::builtin
