// Math blocks: gain and sum.
#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// y = k .* u (k a number or one factor per element).
class Gain final : public Block {
 public:
  explicit Gain(const Params& p) : params_(p), k_(p.numbers("k")) {
    declare_input("u");
    declare_output("y");
  }

 protected:
  void do_configure(const Configuration& c) override {
    k_ = fit_width(params_, "k", k_, static_cast<std::size_t>(c.output_widths[0]));
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    const double* in = u[0].data();
    double* out = y[0].data();
    const double* k = k_.data();
    for (std::size_t i = 0, n = k_.size(); i < n; ++i)
      out[i] = k[i] * in[i];
  }

 private:
  Params params_;
  std::vector<double> k_;
};

/// y = sum of +-u_i, one input u0, u1, ... per character of `signs`.
class Sum final : public Block {
 public:
  explicit Sum(const Params& p) : params_(p) {
    const std::string s = p.string("signs");
    if (s.empty() || s.find_first_not_of("+-") != std::string::npos)
      p.fail("signs", "must be a non-empty string of '+' and '-', got '" + s + "'");
    for (std::size_t i = 0; i < s.size(); ++i) {
      declare_input(std::string("u").append(std::to_string(i)));
      sign_.push_back(s[i] == '+' ? 1.0 : -1.0);
    }
    declare_output("y");
  }

 protected:
  void do_configure(const Configuration& c) override {
    // Compare with u0, not with y: y took the width of whichever input was resolved first.
    for (std::size_t i = 1; i < c.input_widths.size(); ++i)
      if (c.input_widths[i] != c.input_widths[0])
        params_.fail("signs", "every input of a sum must have the same width: u0 has " +
                                  std::to_string(c.input_widths[0]) + ", u" + std::to_string(i) +
                                  " has " + std::to_string(c.input_widths[i]));
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    Vec out = y[0];
    for (std::size_t i = 0; i < out.size(); ++i)
      out[i] = sign_[0] * u[0][i];
    for (std::size_t j = 1; j < sign_.size(); ++j) {
      const double s = sign_[j];
      const double* in = u[j].data();
      for (std::size_t i = 0; i < out.size(); ++i)
        out[i] += s * in[i];
    }
  }

 private:
  Params params_;
  std::vector<double> sign_;
};

/// y = [u0; u1; ...]: stacks its inputs into one vector.
class Mux final : public Block {
 public:
  explicit Mux(const Params& p) {
    const auto n = p.integer("inputs", 1, 1024);
    for (std::int64_t i = 0; i < n; ++i)
      declare_input(std::string("u").append(std::to_string(i)));
    declare_output("y");
  }

 protected:
  void do_propagate_widths(std::span<const int> in, std::span<int> out) const override {
    int w = 0;
    for (int v : in) {
      if (v <= 0) return;
      w += v;
    }
    out[0] = w;
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    double* out = y[0].data();
    for (std::size_t k = 0; k < u.size(); ++k)
      out = std::copy(u[k].begin(), u[k].end(), out);
  }
};

}  // namespace

void register_math(Registry& r) {
  r.add({.name = "gain",
         .doc = "Elementwise gain: y = k .* u.",
         .params = {{"k", 1.0, "factor: a number, or one per element"}},
         .inputs = {{"u", "inherited", "input"}},
         .outputs = {{"y", "as u", "k .* u"}},
         .factory = [](const Params& p) { return make_block<Gain>(p); }});
  r.add({.name = "sum",
         .doc = "Sum of inputs with signs: y = (+-)u0 (+-)u1 ...",
         .params = {{"signs", "++", "one '+' or '-' per input u0, u1, ..."}},
         .inputs = {{"u0, u1, ...", "inherited, all equal", "one input per sign"}},
         .outputs = {{"y", "as the inputs", "the signed sum"}},
         .factory = [](const Params& p) { return make_block<Sum>(p); }});
  r.add({.name = "mux",
         .doc = "Stacks its inputs into one vector: y = [u0; u1; ...].",
         .params = {{"inputs", 2, "number of inputs u0, u1, ..."}},
         .inputs = {{"u0, u1, ...", "inherited", "the parts, in order"}},
         .outputs = {{"y", "sum of the inputs' widths", "the stacked vector"}},
         .factory = [](const Params& p) { return make_block<Mux>(p); }});
}

}  // namespace blockflow::builtin
