// levant_differentiator: Levant's arbitrary-order robust exact differentiator (A. Levant,
// "Higher-order sliding modes, differentiation and output-feedback control", Int. J. Control
// 76 (2003) 924-941), of differentiation order k = order - 1, for |v^(order)| <= L. In the
// non-recursive form, with e = z_0 - v and the gains lambda~:
//   dz_i/dt = -lambda~_{k-i} L^((i+1)/(k+1)) |e|^((k-i)/(k+1)) sign(e) + z_{i+1},  i < k,
//   dz_k/dt = -lambda~_0 L sign(e).
// `lambda` is the recursive form's sequence lambda_0..lambda_k (default 1.1, 1.5, 2, 3, 5, 7, 10,
// 12, the values of A. Levant and X. Yu, "Sliding-mode-based differentiation and filtering",
// IEEE TAC 63(9) (2018) 3061-3067, valid for k <= 7); the non-recursive gains follow from it by
//   lambda~_k = lambda_k,  lambda~_j = lambda_j lambda~_{j+1}^(j/(j+1)),
// (substituting each recursive stage into the next), which gives the published non-recursive
// tables ({1.1, 2.12, 2}, {1.1, 3.06, 4.16, 3}, ...).
//
// method "continuous": z are states of the diagram, integrated by its solver; the right-hand
// side is discontinuous at e = 0, so the solver's order does not carry over (docs/estimators.md).
// method "discrete": the homogeneous discretisation with Taylor terms of M. Livne and A. Levant,
// "Proper discretization of homogeneous differentiators", Automatica 50 (2014), at
// each sample t_j (every `period`, tau):
//   z_i(t_{j+1}) = sum_{l=0}^{k-i} tau^l / l! z_{i+l}(t_j)
//                  - tau lambda~_{k-i} L^((i+1)/(k+1)) |e_j|^((k-i)/(k+1)) sign(e_j),
// whose errors stay within mu_i L tau^(k+1-i), the accuracy of the continuous differentiator
// sampled at tau; between samples the estimate is the Taylor prediction from z(t_j).
#include <array>
#include <cmath>
#include <vector>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/differentiator/sampling.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::estimators {
namespace {

constexpr int kMax = differentiator::kMaxEstimates;
constexpr std::array<double, kMax> kLambda = {1.1, 1.5, 2, 3, 5, 7, 10, 12};

class Levant : public Block {
 public:
  explicit Levant(const Params& p)
      : params_(p),
        n_(p.count("order")),
        discrete_(p.is("method", "discrete")),
        period_(p.number("period")) {
    std::vector<double> lambda(kLambda.begin(), kLambda.begin() + static_cast<std::ptrdiff_t>(n_));
    if (p.has("lambda")) {
      lambda = p.numbers("lambda");
      if (lambda.size() != n_)
        p.fail("lambda", "must have order = " + std::to_string(n_) + " elements (lambda_0.." +
                             "lambda_" + std::to_string(n_ - 1) + "), got " +
                             std::to_string(lambda.size()));
    }
    if (!discrete_ && period_ > 0) p.fail("period", "applies to method \"discrete\" only");
    // The non-recursive gains, then each equation's constant c_i = lambda~_{k-i} L^((i+1)/n).
    const double L = p.number("L");
    const std::size_t k = n_ - 1;
    std::vector<double> nr(n_);
    nr[k] = lambda[k];
    for (std::size_t j = k; j-- > 0;)
      nr[j] = lambda[j] * std::pow(nr[j + 1], static_cast<double>(j) / static_cast<double>(j + 1));
    if (const std::size_t j = differentiator::first_not_finite(nr.data(), n_); j < n_)
      p.fail("lambda", "gives a non-recursive gain lambda~_" + std::to_string(j) +
                           " that overflows a double: take smaller lambda");
    for (std::size_t i = 0; i < n_; ++i) {
      gain_[i] = nr[k - i] * std::pow(L, static_cast<double>(i + 1) / static_cast<double>(n_));
      power_[i] = static_cast<double>(k - i) / static_cast<double>(n_);
    }
    if (const std::size_t i = differentiator::first_not_finite(gain_.data(), n_); i < n_)
      p.fail("L", "gives a gain lambda~_" + std::to_string(k - i) + " L^(" + std::to_string(i + 1) +
                      "/" + std::to_string(n_) +
                      ") that overflows a double at L = " + Params::show(L) + ": take a smaller L");
    if (!discrete_) {
      declare_states(n_);
      declare_output_states("x", 0);
    }
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (!discrete_) return;
    std::string fixed_only;
    declare_periodic_update(
        clock_.configure(period_, *c.build, fixed_only, /*before_outputs=*/false));
    if (!fixed_only.empty()) require_fixed_step(fixed_only);
    const double tau = clock_.period();
    taylor_ = differentiator::taylor_coefficients(tau, n_);
    std::array<double, kMax> step{};  // the corrections' largest factors, tau lambda~ L^(..)
    for (std::size_t i = 0; i < n_; ++i)
      step[i] = tau * gain_[i];
    if (differentiator::first_not_finite(taylor_.data(), n_) < n_ ||
        differentiator::first_not_finite(step.data(), n_) < n_)
      params_.fail("period",
                   "gives Taylor terms tau^l / l! or corrections tau lambda~ L^(..) "
                   "that overflow a double at period " +
                       Params::show(tau) + ": take a shorter period");
  }

  void do_initialize(double, Vec) override {
    z_.fill(0);
    next_z_.fill(0);
    clock_.restart();
  }

  void do_outputs(double t, ConstVec x, Inputs, Outputs y) override {
    double* out = y[0].data();
    if (!discrete_) {
      std::copy(x.begin(), x.end(), out);
      return;
    }
    // At a sample's time, before its update (the runtime makes it after the outputs): z(t_j),
    // which the update at t_{j-1} computed (zeros before the first). Between samples, the
    // Taylor prediction from the last one.
    if (clock_.due(t)) {
      std::copy(next_z_.begin(), next_z_.begin() + static_cast<std::ptrdiff_t>(n_), out);
      return;
    }
    differentiator::taylor_predict(clock_.since_last(t), z_.data(), out, n_);
  }

  void do_derivatives(double, ConstVec x, Inputs u, Vec dx) override {
    std::array<double, kMax> c;
    corrections(x[0] - u[0][0], c.data());
    for (std::size_t i = 0; i + 1 < n_; ++i)
      dx[i] = x[i + 1] - c[i];
    dx[n_ - 1] = -c[n_ - 1];
  }

  // The sample at t (the runtime's clock): z(t_j), computed at t_{j-1}, and z(t_{j+1}) from it.
  void do_update(double, ConstVec, Inputs u) override {
    if (clock_.next() > 0) z_ = next_z_;  // z(t_j), computed at t_{j-1}
    std::array<double, kMax> c;
    corrections(z_[0] - u[0][0], c.data());
    differentiator::taylor_shift(taylor_.data(), z_.data(), next_z_.data(),
                                 n_);  // the Taylor terms
    const double tau = clock_.period();
    for (std::size_t i = 0; i < n_; ++i)
      next_z_[i] -= tau * c[i];
    clock_.advance();
  }

 private:
  /// The output injections of the error e = z_0 - v: c_i = gain_i |e|^power_i sign(e), the
  /// last without the power (it is 0).
  void corrections(double e, double* c) const {
    const double s = e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0, a = std::abs(e);
    for (std::size_t i = 0; i + 1 < n_; ++i)
      c[i] = gain_[i] * std::pow(a, power_[i]) * s;
    c[n_ - 1] = gain_[n_ - 1] * s;
  }

  Params params_;
  std::size_t n_;
  bool discrete_;
  double period_;
  std::array<double, kMax> gain_{}, power_{};  // lambda~_{k-i} L^((i+1)/n), (k-i)/n
  differentiator::SampleClock clock_;
  std::vector<double> taylor_;               // tau^l / l!
  std::array<double, kMax> z_{}, next_z_{};  // z(t_j) and z(t_{j+1}) (discrete)
};

void register_blocks(Registry& r) {
  r.add<Levant>(
      {.name = "levant_differentiator",
       .doc = "Levant's arbitrary-order robust exact differentiator (2003) for |v^(order)| <= "
              "L: continuous (states of the diagram) or the discretisation with Taylor terms "
              "of Livne and Levant (2014).",
       .params = {differentiator::order_param(3, 2, kMax),
                  param::number("L", 1.0, "the bound on |v^(order)|", kPositive),
                  param::numbers("lambda", param::kOptional,
                                 "the recursive form's gains lambda_0..lambda_(order-1) "
                                 "(default 1.1, 1.5, 2, 3, 5, 7, 10, 12, Levant and Yu 2018)",
                                 kPositive),
                  param::choice("method", "discrete",
                                "discrete (Livne and Levant 2014, updated every period) or "
                                "continuous (integrated by the diagram's solver)",
                                {"continuous", "discrete"}),
                  differentiator::period_param()},
       .inputs = {differentiator::measured_input(false)},
       .outputs = {differentiator::estimates_output("")}});
}

}  // namespace
}  // namespace blockflow::estimators

BLOCKFLOW_PLUGIN(blockflow::estimators::register_blocks)
