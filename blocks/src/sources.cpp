// Sources: constant and sine.
#include <cmath>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class Constant final : public Block {
 public:
  explicit Constant(const Params& p) : value_(p.numbers("value")) {
    declare_output("y", static_cast<int>(value_.size()));
  }

 protected:
  void do_outputs(double, ConstVec, Inputs, Outputs y) override {
    std::copy(value_.begin(), value_.end(), y[0].begin());
  }

 private:
  std::vector<double> value_;
};

/// y = amplitude * sin(omega * t + phase) + bias, elementwise for vector parameters.
class Sine final : public Block {
 public:
  explicit Sine(const Params& p) {
    const std::size_t w = common_length(p, {"amplitude", "omega", "phase", "bias"});
    a_ = fit_width(p, "amplitude", p.numbers("amplitude"), w);
    omega_ = fit_width(p, "omega", p.numbers("omega"), w);
    phase_ = fit_width(p, "phase", p.numbers("phase"), w);
    bias_ = fit_width(p, "bias", p.numbers("bias"), w);
    declare_output("y", static_cast<int>(w));
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    Vec out = y[0];
    for (std::size_t i = 0; i < out.size(); ++i)
      out[i] = a_[i] * std::sin(omega_[i] * t + phase_[i]) + bias_[i];
  }

 private:
  std::vector<double> a_, omega_, phase_, bias_;
};

}  // namespace

void register_sources(Registry& r) {
  r.add({.name = "constant",
         .doc = "Constant output: y = value (a number or an array).",
         .params = {{"value", nullptr, "the output value; an array gives a vector signal"}},
         .inputs = {},
         .outputs = {{"y", "len(value)", "the value"}},
         .factory = [](const Params& p) { return make_block<Constant>(p); }});
  r.add({.name = "sine",
         .doc = "Sine wave: y = amplitude*sin(omega*t + phase) + bias (arrays give a vector).",
         .params = {{"amplitude", 1.0, "peak amplitude"},
                    {"omega", 1.0, "angular frequency, rad/s"},
                    {"phase", 0.0, "phase at t = 0, rad"},
                    {"bias", 0.0, "offset added to the wave"}},
         .inputs = {},
         .outputs = {{"y", "longest parameter", "the wave"}},
         .factory = [](const Params& p) { return make_block<Sine>(p); }});
}

}  // namespace blockflow::builtin
