// Sources: constant, and sine (an AnalyticSource, as the sources of signals.cpp are).
#include <cmath>

#include "analytic_source.hpp"
#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class Constant : public Block {
 public:
  explicit Constant(const Params& p) : value_(p.numbers("value")) {}

 protected:
  void do_outputs(double, ConstVec, Inputs, Outputs y) override {
    std::copy(value_.begin(), value_.end(), y[0].begin());
  }

 private:
  std::vector<double> value_;
};

/// y = amplitude * sin(omega * t + phase) + bias, elementwise for vector parameters; dy holds the
/// exact time derivatives 1..m (AnalyticSource).
class Sine : public AnalyticSource {
 public:
  explicit Sine(const Params& p) : AnalyticSource(p) {
    const std::size_t w = common_length(p, {"amplitude", "omega", "phase", "bias"});
    a_ = fit_width(p, "amplitude", p.numbers("amplitude"), w);
    omega_ = fit_width(p, "omega", p.numbers("omega"), w);
    phase_ = fit_width(p, "phase", p.numbers("phase"), w);
    bias_ = fit_width(p, "bias", p.numbers("bias"), w);
    declare_ports(w);
    scalar_ = w == 1 && m_ == 0;
    if (scalar_) one_ = {a_[0], omega_[0], phase_[0], bias_[0]};
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    if (scalar_) {  // one wave, no derivatives: its parameters kept in the block, no loop
      y[0][0] = one_.a * std::sin(one_.omega * t + one_.phase) + one_.bias;
      return;
    }
    Vec out = y[0];
    if (m_ == 0) {  // no cosine to compute
      for (std::size_t i = 0; i < w_; ++i)
        out[i] = a_[i] * std::sin(omega_[i] * t + phase_[i]) + bias_[i];
      return;
    }
    for (std::size_t i = 0; i < w_; ++i) {
      const double arg = omega_[i] * t + phase_[i];
      const double s = std::sin(arg);
      out[i] = a_[i] * s + bias_[i];
      // d^d/dt^d sin(arg) cycles through cos, -sin, -cos, sin, scaled by omega^d.
      const double c = std::cos(arg);
      const double cycle[4] = {c, -s, -c, s};
      double scale = a_[i];
      for (int d = 1; d <= m_; ++d) {
        scale *= omega_[i];
        dy(y, d, i) = scale * cycle[(d - 1) % 4];
      }
    }
  }

 private:
  bool scalar_ = false;
  struct {
    double a, omega, phase, bias;
  } one_{};
  std::vector<double> a_, omega_, phase_, bias_;
};

}  // namespace

void register_sources(Registry& r) {
  r.add<Constant>({.name = "constant",
                   .doc = "Constant output: y = value (a number or an array).",
                   .params = {param::numbers("value", nullptr,
                                             "the output value; an array gives a vector signal")},
                   .inputs = {},
                   .outputs = {{"y", "len(value)", "the value"}}});
  r.add<Sine>(
      {.name = "sine",
       .doc = "Sine wave: y = amplitude*sin(omega*t + phase) + bias (arrays give a vector).",
       .params = {param::numbers("amplitude", 1.0, "peak amplitude"),
                  param::numbers("omega", 1.0, "angular frequency, rad/s"),
                  param::numbers("phase", 0.0, "phase at t = 0, rad"),
                  param::numbers("bias", 0.0, "offset added to the wave"), derivatives_param()},
       .inputs = {},
       .outputs = {{"y", "longest parameter (w)", "the wave"},
                   {"dy", "m*w", "exact derivatives, dy[(d-1)*w + i] = d^d y_i/dt^d (m > 0)"}}});
}

}  // namespace blockflow::builtin
