// rk45: Dormand-Prince 5(4) with step-size control and Shampine's dense output
// (variable_step.hpp says why it is written over the plan). Coefficients: J. R. Dormand and
// P. J. Prince, "A family of embedded Runge-Kutta formulae", J. Comp. Appl. Math. 6 (1980);
// the continuous extension: L. F. Shampine, "Some practical Runge-Kutta formulas", Math.
// Comp. 46 (1986), in the form of E. Hairer, S. P. Norsett and G. Wanner, Solving Ordinary
// Differential Equations I, section II.6.
#include <algorithm>
#include <cmath>
#include <limits>

#include "blockflow/error.hpp"
#include "blockflow/params.hpp"
#include "variable_step.hpp"

namespace blockflow {
namespace {

// Stage times c_i, the tableau a_ij, the fifth-order weights b (also the seventh stage's row:
// first same as last), e = b - b* (the fourth-order embedded weights b*), and the dense
// output's d_i.
constexpr double c2 = 1.0 / 5, c3 = 3.0 / 10, c4 = 4.0 / 5, c5 = 8.0 / 9;
constexpr double a21 = 1.0 / 5;
constexpr double a31 = 3.0 / 40, a32 = 9.0 / 40;
constexpr double a41 = 44.0 / 45, a42 = -56.0 / 15, a43 = 32.0 / 9;
constexpr double a51 = 19372.0 / 6561, a52 = -25360.0 / 2187, a53 = 64448.0 / 6561,
                 a54 = -212.0 / 729;
constexpr double a61 = 9017.0 / 3168, a62 = -355.0 / 33, a63 = 46732.0 / 5247, a64 = 49.0 / 176,
                 a65 = -5103.0 / 18656;
constexpr double b1 = 35.0 / 384, b3 = 500.0 / 1113, b4 = 125.0 / 192, b5 = -2187.0 / 6784,
                 b6 = 11.0 / 84;
constexpr double e1 = 71.0 / 57600, e3 = -71.0 / 16695, e4 = 71.0 / 1920, e5 = -17253.0 / 339200,
                 e6 = 22.0 / 525, e7 = -1.0 / 40;
constexpr double d1 = -12715105075.0 / 11282082432, d3 = 87487479700.0 / 32700410799,
                 d4 = -10690763975.0 / 1880347072, d5 = 701980252875.0 / 199316789632,
                 d6 = -1453857185.0 / 822651844, d7 = 69997945.0 / 29380423;

/// Step-size control: a new step is h times this, for an error norm `err` (order 5 of the
/// error estimate's leading term: the exponent 1/5), within [0.2, 10].
double growth(double err) {
  if (err <= 0) return 10;
  return std::clamp(0.9 * std::pow(err, -0.2), 0.2, 10.0);
}

/// Steps in a row that the error control may refuse before the run stops.
constexpr int kMaxRejections = 60;

class Dopri5 final : public VariableStepSolver {
 public:
  Dopri5(std::size_t n, const Options& o)
      : n_(n),
        o_(o),
        x0_(n),
        x1_(n),
        xs_(n),
        e_(n),
        k1_(n),
        k2_(n),
        k3_(n),
        k4_(n),
        k5_(n),
        k6_(n),
        k7_(n),
        k1_old_(n) {
    if (o_.weights.size() != n) o_.weights.assign(n, 1.0);
    if (o_.floors.size() != n) o_.floors.assign(n, 0.0);
  }

  void start(StageSystem& f, State& x, double t0) override {
    steps_ = rejected_ = evaluations_ = 0;
    worst_norm_ = 0;
    worst_state_ = 0;
    f.stage(StageAt::kStepStart, x, k1_, t0);
    ++evaluations_;
    have_k1_ = true;
    h_ = o_.first_step > 0 ? std::min(o_.first_step, o_.max_step) : first_step(f, x, t0);
  }

  double step(StageSystem& f, State& x, double t, double t_limit, bool changed) override {
    if (changed || !have_k1_) {
      f.stage(StageAt::kStepStart, x, k1_, t);
      ++evaluations_;
    }
    const double* X = x.data();
    for (int refused = 0;; ++refused) {
      double h = std::min(h_, o_.max_step);
      // Land on t_limit when the step reaches it, or nearly (no sliver of a step after it)
      // within max_step.
      const bool lands =
          t + h >= t_limit || (t + 1.01 * h >= t_limit && t_limit - t <= o_.max_step);
      if (lands) h = t_limit - t;
      const double t_new = lands ? t_limit : t + h;
      const double least = 16 * std::numeric_limits<double>::epsilon() * std::max(1.0, std::abs(t));
      if (!(h >= least) && !lands)
        throw StepFailure{
            t, worst_state_,
            "the step fell to " + Params::show(h) + " s, below what the time's precision allows"};
      if (refused > kMaxRejections)
        throw StepFailure{t, worst_state_,
                          std::to_string(kMaxRejections) +
                              " steps in a row were refused, the "
                              "last of " +
                              Params::show(h) + " s"};
      double* s = xs_.data();
      const double *K1 = k1_.data(), *K2 = k2_.data(), *K3 = k3_.data(), *K4 = k4_.data(),
                   *K5 = k5_.data(), *K6 = k6_.data(), *K7 = k7_.data();
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (a21 * K1[i]);
      f.stage(StageAt::kNewTime, xs_, k2_, t + c2 * h);
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (a31 * K1[i] + a32 * K2[i]);
      f.stage(StageAt::kNewTime, xs_, k3_, t + c3 * h);
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (a41 * K1[i] + a42 * K2[i] + a43 * K3[i]);
      f.stage(StageAt::kNewTime, xs_, k4_, t + c4 * h);
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (a51 * K1[i] + a52 * K2[i] + a53 * K3[i] + a54 * K4[i]);
      f.stage(StageAt::kNewTime, xs_, k5_, t + c5 * h);
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (a61 * K1[i] + a62 * K2[i] + a63 * K3[i] + a64 * K4[i] + a65 * K5[i]);
      f.stage(StageAt::kNewTime, xs_, k6_, t_new);
      for (std::size_t i = 0; i < n_; ++i)
        s[i] = X[i] + h * (b1 * K1[i] + b3 * K3[i] + b4 * K4[i] + b5 * K5[i] + b6 * K6[i]);
      f.stage(StageAt::kSameTime, xs_, k7_, t_new);  // the new state's derivative
      f.stages_done(t_new);
      evaluations_ += 6;
      for (std::size_t i = 0; i < n_; ++i)
        e_[i] = h * (e1 * K1[i] + e3 * K3[i] + e4 * K4[i] + e5 * K5[i] + e6 * K6[i] + e7 * K7[i]);
      std::size_t worst = 0;
      const double err = error_norm(e_.data(), X, s, o_, n_, worst);
      if (!(err <= 1)) {  // refused (a NaN too: the next, smaller step may be finite)
        ++rejected_;
        worst_state_ = worst;
        h_ = h * (std::isfinite(err) ? growth(err) : 0.2);
        continue;
      }
      ++steps_;
      if (err > worst_norm_) worst_norm_ = err, worst_state_ = worst;
      // The dense output's data, then the step: x and the first stage of the next (FSAL).
      t0_ = t;
      h_dense_ = h;
      std::copy(X, X + n_, x0_.begin());
      std::copy(s, s + n_, x1_.begin());
      k1_old_.swap(k1_);
      std::copy(k7_.begin(), k7_.end(), k1_.begin());
      std::copy(s, s + n_, x.begin());
      have_k1_ = true;
      // The next step: grown no more than 1x after a refusal; a step cut short to land on
      // t_limit says nothing about the step size, which stays the one proposed.
      const double proposed = h * (refused > 0 ? std::min(1.0, growth(err)) : growth(err));
      h_ = lands && h < h_ ? std::max(h_, proposed) : proposed;
      return t_new;
    }
  }

  void dense(double t, double* x) const override {
    const double h = h_dense_, th = (t - t0_) / h, th1 = 1 - th;
    const double *K1 = k1_old_.data(), *K3 = k3_.data(), *K4 = k4_.data(), *K5 = k5_.data(),
                 *K6 = k6_.data(), *K7 = k7_.data();
    for (std::size_t i = 0; i < n_; ++i) {
      const double r2 = x1_[i] - x0_[i];
      const double r3 = h * K1[i] - r2;
      const double r4 = r2 - h * K7[i] - r3;
      const double r5 =
          h * (d1 * K1[i] + d3 * K3[i] + d4 * K4[i] + d5 * K5[i] + d6 * K6[i] + d7 * K7[i]);
      x[i] = x0_[i] + th * (r2 + th1 * (r3 + th * (r4 + th1 * r5)));
    }
  }

  void report(SolverReport& r) const override {
    r.steps = steps_;
    r.rejected = rejected_;
    r.evaluations = evaluations_;
    r.error_estimate = worst_norm_;
  }
  std::size_t worst_state() const override { return worst_state_; }

 private:
  /// The first step: Hairer, Norsett and Wanner's rule (section II.4), from the derivative at
  /// t0 and one more evaluation at t0 + h0.
  double first_step(StageSystem& f, State& x, double t0) {
    std::size_t worst = 0;
    const double d0 = error_norm(x.data(), x.data(), x.data(), o_, n_, worst);
    const double d1n = error_norm(k1_.data(), x.data(), x.data(), o_, n_, worst);
    double h0 = d0 < 1e-5 || d1n < 1e-5 ? 1e-6 : 0.01 * d0 / d1n;
    h0 = std::min(h0, o_.max_step);
    for (std::size_t i = 0; i < n_; ++i)
      xs_[i] = x[i] + h0 * k1_[i];
    f.stage(StageAt::kNewTime, xs_, k2_, t0 + h0);
    f.stages_done(t0 + h0);
    ++evaluations_;
    for (std::size_t i = 0; i < n_; ++i)
      e_[i] = (k2_[i] - k1_[i]) / h0;
    const double d2 = error_norm(e_.data(), x.data(), x.data(), o_, n_, worst);
    const double big = std::max(d1n, d2);
    const double h1 = big <= 1e-15 ? std::max(1e-6, h0 * 1e-3) : std::pow(0.01 / big, 0.2);
    return std::min({100 * h0, h1, o_.max_step});
  }

  std::size_t n_;
  Options o_;
  State x0_, x1_, xs_, e_, k1_, k2_, k3_, k4_, k5_, k6_, k7_, k1_old_;
  bool have_k1_ = false;
  double h_ = 0, t0_ = 0, h_dense_ = 0;
  std::int64_t steps_ = 0, rejected_ = 0, evaluations_ = 0;
  double worst_norm_ = 0;
  std::size_t worst_state_ = 0;
};

}  // namespace

double error_norm(const double* e, const double* x, const double* y,
                  const VariableStepSolver::Options& o, std::size_t n, std::size_t& worst) {
  if (n == 0) return 0;
  double sum = 0, largest = -1;
  for (std::size_t i = 0; i < n; ++i) {
    const double w = error_weight(o, i, std::max(std::abs(x[i]), std::abs(y[i])));
    const double q = e[i] / w;
    sum += q * q;
    if (!(std::abs(q) <= largest)) largest = std::abs(q), worst = i;
  }
  return std::sqrt(sum / static_cast<double>(n));
}

std::unique_ptr<VariableStepSolver> make_cvode_bdf(std::size_t n,
                                                   const VariableStepSolver::Options& o);

std::unique_ptr<VariableStepSolver> make_variable_step_solver(
    const std::string& name, std::size_t n, const VariableStepSolver::Options& options) {
  if (name == "rk45") return std::make_unique<Dopri5>(n, options);
  if (name == "bdf") return make_cvode_bdf(n, options);
  throw Error("unknown variable-step solver '" + name + "'");
}

}  // namespace blockflow
