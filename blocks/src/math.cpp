// Math blocks: gain, sum, mux, product, saturation and select.
#include <limits>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// Sets the output width to the fold of the input widths by `combine` (from 0) once every input
/// width is known; leaves it unresolved until then.
template <class Combine>
void propagate_when_all_known(std::span<const int> in, std::span<int> out, Combine combine) {
  int w = 0;
  for (int v : in) {
    if (v <= 0) return;
    w = combine(w, v);
  }
  out[0] = w;
}

/// y = k .* u (k a number or one factor per element).
class Gain : public Block {
 public:
  explicit Gain(const Params& p) : params_(p), k_(p.numbers("k")) {}

 protected:
  void do_configure(const Configuration& c) override {
    k_ = fit_width(params_, "k", k_, static_cast<std::size_t>(c.output_widths[0]));
    scalar_ = k_.size() == 1;
    k0_ = k_[0];
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    const double* in = u[0].data();
    double* out = y[0].data();
    if (scalar_) {  // the usual case: no loop
      *out = k0_ * *in;
      return;
    }
    const double* k = k_.data();
    for (std::size_t i = 0, n = k_.size(); i < n; ++i)
      out[i] = k[i] * in[i];
  }

 private:
  bool scalar_ = false;
  double k0_ = 0;
  Params params_;
  std::vector<double> k_;
};

/// y = sum of +-u_i, one input u0, u1, ... per character of `signs`.
class Sum : public Block {
 public:
  explicit Sum(const Params& p) : params_(p) {
    const std::string s = p.string("signs");
    if (s.empty() || s.find_first_not_of("+-") != std::string::npos)
      p.fail("signs", "must be a non-empty string of '+' and '-', got '" + s + "'");
    if (s.size() > 1024)
      p.fail("signs", "has " + std::to_string(s.size()) + " inputs (limit 1024)");
    for (std::size_t i = 0; i < s.size(); ++i) {
      declare_input(std::string("u").append(std::to_string(i)));
      sign_.push_back(s[i] == '+' ? 1.0 : -1.0);
    }
  }

 protected:
  void do_configure(const Configuration& c) override {
    // Compare with u0, not with y: y took the width of whichever input was resolved first.
    for (std::size_t i = 1; i < c.input_widths.size(); ++i)
      if (c.input_widths[i] != c.input_widths[0])
        c.fail_input(params_.file(), i,
                     "every input of a sum must have the same width: u0 has " +
                         std::to_string(c.input_widths[0]) + ", u" + std::to_string(i) + " has " +
                         std::to_string(c.input_widths[i]));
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
class Mux : public Block {
 public:
  explicit Mux(const Params& p) {
    const auto n = p.integer("inputs");
    for (std::int64_t i = 0; i < n; ++i)
      declare_input(std::string("u").append(std::to_string(i)));
  }

 protected:
  void do_propagate_widths(std::span<const int> in, std::span<int> out) const override {
    propagate_when_all_known(in, out, [](int w, int v) {  // the total
      if (w > std::numeric_limits<int>::max() - v)
        throw Error("the inputs' widths add up to more than the largest width, " +
                    std::to_string(std::numeric_limits<int>::max()));
      return w + v;
    });
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    double* out = y[0].data();
    for (std::size_t k = 0; k < u.size(); ++k)
      out = std::copy(u[k].begin(), u[k].end(), out);
  }
};

/// y = u0 .* u1 .* ... elementwise, or with `inputs` a string of '*' and '/' (Simulink's
/// Product): y = u0^(+-1) .* u1^(+-1) ...; an input of width 1 multiplies every element.
class Product : public Block {
 public:
  explicit Product(const Params& p) : params_(p) {
    std::string ops;
    const json& j = p.raw("inputs");
    if (j.is_string()) {
      ops = j.get<std::string>();
      if (ops.empty() || ops.find_first_not_of("*/") != std::string::npos)
        p.fail("inputs", "must be a number of inputs or a non-empty string of '*' and '/', got '" +
                             ops + "'");
    } else {
      ops.assign(static_cast<std::size_t>(p.integer("inputs", 1, 1024)), '*');
    }
    for (std::size_t i = 0; i < ops.size(); ++i) {
      declare_input(std::string("u").append(std::to_string(i)));
      divide_.push_back(ops[i] == '/');
    }
  }

 protected:
  void do_propagate_widths(std::span<const int> in, std::span<int> out) const override {
    propagate_when_all_known(in, out, [](int w, int v) { return std::max(w, v); });  // the widest
  }
  void do_configure(const Configuration& c) override {
    const int w = c.output_widths[0];
    for (std::size_t i = 0; i < c.input_widths.size(); ++i)
      if (c.input_widths[i] != 1 && c.input_widths[i] != w)
        params_.fail("inputs", "input u" + std::to_string(i) + " (" + c.input_sources[i] +
                                   ") has width " + std::to_string(c.input_widths[i]) +
                                   "; every input must have width 1 or " + std::to_string(w));
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    Vec out = y[0];
    std::fill(out.begin(), out.end(), 1.0);
    for (std::size_t j = 0; j < divide_.size(); ++j) {
      const ConstVec in = u[j];
      const bool scalar = in.size() == 1;
      for (std::size_t i = 0; i < out.size(); ++i) {
        const double v = in[scalar ? 0 : i];
        out[i] = divide_[j] ? out[i] / v : out[i] * v;
      }
    }
  }

 private:
  Params params_;
  std::vector<bool> divide_;
};

/// y = min(max(u, lower), upper) elementwise.
class Saturation : public Block {
 public:
  explicit Saturation(const Params& p)
      : params_(p), lower_(p.numbers("lower")), upper_(p.numbers("upper")) {}

 protected:
  void do_configure(const Configuration& c) override {
    const auto w = static_cast<std::size_t>(c.output_widths[0]);
    lower_ = fit_width(params_, "lower", lower_, w);
    upper_ = fit_width(params_, "upper", upper_, w);
    for (std::size_t i = 0; i < w; ++i)
      if (!(lower_[i] <= upper_[i]))
        params_.fail("upper", "must be >= lower (element " + std::to_string(i) + ": lower " +
                                  Params::show(lower_[i]) + ", upper " + Params::show(upper_[i]) +
                                  ")");
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    const double* in = u[0].data();
    double* out = y[0].data();
    for (std::size_t i = 0, n = lower_.size(); i < n; ++i)
      out[i] = std::min(std::max(in[i], lower_[i]), upper_[i]);
  }

 private:
  Params params_;
  std::vector<double> lower_, upper_;
};

/// y = [u[i_0], u[i_1], ...] for the 0-based index list `indices` (repeats allowed).
class Select : public Block {
 public:
  explicit Select(const Params& p) : params_(p) {
    const json& j = p.raw("indices");
    const std::size_t n = j.is_array() ? j.size() : 1;
    if (j.is_array() && j.empty()) p.fail("indices", "must not be an empty array");
    for (std::size_t i = 0; i < n; ++i) {
      const json& v = j.is_array() ? j[i] : j;
      const std::string at = j.is_array() ? "indices/" + std::to_string(i) : "indices";
      if (!v.is_number_integer() || v.get<std::int64_t>() < 0)
        p.fail_at(at, "must be an index >= 0, got " + v.dump());
      index_.push_back(v.get<std::size_t>());
    }
  }

 protected:
  void do_configure(const Configuration& c) override {
    const auto w = static_cast<std::size_t>(c.input_widths[0]);
    for (std::size_t i = 0; i < index_.size(); ++i)
      if (index_[i] >= w)
        params_.fail_at(
            params_.raw("indices").is_array() ? "indices/" + std::to_string(i) : "indices",
            "index " + std::to_string(index_[i]) + " is out of range: input u (" +
                c.input_sources[0] + ") has width " + std::to_string(w) + " (indices are 0-based)");
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    const double* in = u[0].data();
    double* out = y[0].data();
    for (std::size_t i = 0, n = index_.size(); i < n; ++i)
      out[i] = in[index_[i]];
  }

 private:
  Params params_;
  std::vector<std::size_t> index_;
};

}  // namespace

void register_math(Registry& r) {
  r.add<Gain>({.name = "gain",
               .doc = "Elementwise gain: y = k .* u.",
               .params = {param::numbers("k", 1.0, "factor, one per element or one for all")},
               .inputs = {{"u", "inherited", "input"}},
               .outputs = {{"y", "as u", "k .* u"}}});
  r.add<Sum>({.name = "sum",
              .doc = "Sum of inputs with signs: y = (+-)u0 (+-)u1 ...",
              .params = {param::string("signs", "++", "one '+' or '-' per input u0, u1, ...")},
              .inputs = {{"u0, u1, ...", "inherited, all equal", "one input per sign"}},
              .outputs = {{"y", "as the inputs", "the signed sum"}},
              .variable_ports = "signs"});
  r.add<Mux>({.name = "mux",
              .doc = "Stacks its inputs into one vector: y = [u0; u1; ...].",
              .params = {param::integer("inputs", 2, "number of inputs u0, u1, ...", 1, 1024)},
              .inputs = {{"u0, u1, ...", "inherited", "the parts, in order"}},
              .outputs = {{"y", "inherited: the sum of the inputs' widths", "the stacked vector"}},
              .variable_ports = "inputs"});
  r.add<Product>(
      {.name = "product",
       .doc = "Elementwise product: y = u0 .* u1 .* ...; with `inputs` a string such as "
              "\"*/\" an input marked '/' divides. Width-1 inputs multiply every element.",
       .params = {param::any("inputs", 2,
                             "number of inputs u0, u1, ... (1 to 1024), or a string of one "
                             "'*' or '/' per input")},
       .inputs = {{"u0, u1, ...", "inherited: 1 or w", "the factors"}},
       .outputs = {{"y", "inherited: w, the widest input", "the product"}},
       .variable_ports = "inputs"});
  r.add<Saturation>(
      {.name = "saturation",
       .doc = "Saturation: y = min(max(u, lower), upper) elementwise.",
       .params = {param::numbers("lower", -1.0, "lower limit, one per element or one for all"),
                  param::numbers("upper", 1.0,
                                 "upper limit (>= lower), one per element or one for all")},
       .inputs = {{"u", "inherited", "input"}},
       .outputs = {{"y", "as u", "u clamped to [lower, upper]"}}});
  r.add<Select>(
      {.name = "select",
       .doc = "Selects elements of a vector: y = [u[i_0], u[i_1], ...], 0-based indices.",
       .params = {param::any("indices", nullptr,
                             "0-based index or list of indices into u (repeats allowed)")},
       .inputs = {{"u", "inherited", "the vector"}},
       .outputs = {{"y", "len(indices)", "the selected elements"}}});
}

}  // namespace blockflow::builtin
