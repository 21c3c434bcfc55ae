// Linear filters: lowpass, 1/(tau s + 1)^m per element (the "high-order integral chain" of the
// paper's Remark 2, whose delay Delta_g eq. (18) corrects), and transfer_function, a general
// proper N(s)/D(s) realised in state space. Both report their low-frequency group delay and
// frequency response, so a differentiator can read Delta_g from them (eqs. 17-18).
#include <cmath>
#include <complex>
#include <span>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/linear.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

using cplx = std::complex<double>;

/// y = u / (tau s + 1)^m per element: a cascade of m first-order lags,
///   dx_1/dt = (u - x_1)/tau,  dx_k/dt = (x_{k-1} - x_k)/tau,  y = x_m,
/// every state starting at `initial` (the steady state for a constant input = initial).
class Lowpass : public Block, public LinearFilter, public KnownModes {
 public:
  explicit Lowpass(const Params& p)
      : params_(p), tau_(p.number("tau")), m_(p.count("order")), initial_(p.numbers("initial")) {}
  /// arg H(j omega) = -m atan(omega tau), so -d arg H/d omega = m tau / (1 + omega^2 tau^2),
  /// m tau at omega -> 0 (also the first moment of the impulse response).
  double group_delay() const override { return static_cast<double>(m_) * tau_; }
  /// -1/tau, m-fold.
  std::vector<cplx> eigenvalues() const override { return {cplx(-1 / tau_)}; }
  cplx frequency_response(double omega) const override {
    return std::pow(cplx(1, omega * tau_), -static_cast<int>(m_));
  }

 protected:
  void do_configure(const Configuration& c) override {
    w_ = static_cast<std::size_t>(c.output_widths[0]);
    initial_ = fit_width(params_, "initial", initial_, w_);
    inv_tau_ = 1 / tau_;
    scalar_ = w_ == 1 && m_ == 1;
    declare_states(w_ * m_);
    if (m_ == 1) declare_output_states("y", 0);  // y = x; of order m, every m-th state
  }
  void do_initialize(double, Vec x0) override {
    for (std::size_t i = 0; i < w_; ++i)
      std::fill_n(x0.begin() + static_cast<std::ptrdiff_t>(i * m_), m_, initial_[i]);
  }
  // First order on a scalar signal, the usual case, inline; the loops over width and order out
  // of line, so that the common path saves no registers.
  void do_outputs(double, ConstVec x, Inputs, Outputs y) override {
    if (scalar_)
      y[0][0] = x[0];
    else
      outputs_of_chains(x, y[0]);
  }
  void do_derivatives(double, ConstVec x, Inputs u, Vec dx) override {
    if (scalar_)
      dx[0] = (u[0][0] - x[0]) * inv_tau_;
    else
      derivatives_of_chains(x, u[0], dx);
  }

 private:
  [[gnu::noinline]] void outputs_of_chains(ConstVec x, Vec y) const {
    for (std::size_t i = 0; i < w_; ++i)
      y[i] = x[i * m_ + m_ - 1];
  }
  [[gnu::noinline]] void derivatives_of_chains(ConstVec x, ConstVec u, Vec dx) const {
    for (std::size_t i = 0; i < w_; ++i) {
      const double* xi = x.data() + i * m_;
      double* di = dx.data() + i * m_;
      di[0] = (u[i] - xi[0]) * inv_tau_;
      for (std::size_t k = 1; k < m_; ++k)
        di[k] = (xi[k - 1] - xi[k]) * inv_tau_;
    }
  }

  bool scalar_ = false;
  double inv_tau_ = 1;
  std::size_t w_ = 0;
  Params params_;
  double tau_;
  std::size_t m_;
  std::vector<double> initial_;
};

/// p(s) for coefficients highest power first.
cplx polyval(const std::vector<double>& c, cplx s) {
  cplx v = 0;
  for (double k : c)
    v = v * s + k;
  return v;
}

/// d/d omega of arg p(j omega) at omega -> 0+ for real coefficients (highest power first):
/// with p(s) = s^k (a_k + a_{k+1} s + ...), a_k the lowest non-zero coefficient, it is
/// a_{k+1} / a_k (s^k only adds the constant k pi/2).
double phase_slope_at_zero(const std::vector<double>& c) {
  const std::size_t n = c.size();
  for (std::size_t k = 0; k < n; ++k) {
    const double ak = c[n - 1 - k];
    if (ak == 0) continue;
    return k + 1 < n ? c[n - 2 - k] / ak : 0.0;
  }
  return 0;
}

/// H(s) = N(s)/D(s), proper, per element; controllable canonical form (as MATLAB's tf2ss):
///   D(s) = s^n + a_1 s^(n-1) + ... + a_n (normalised), N(s) = b_0 s^n + ... + b_n,
///   A = [-a_1 ... -a_n; I 0], B = e_1, C_i = b_i - a_i b_0, D = b_0,
/// zero initial state.
class TransferFunction : public Block, public LinearFilter, public KnownModes {
 public:
  /// The largest order (degree of D): the poles come from an n x n eigenvalue problem,
  /// O(n^3), and roots of polynomials of higher degree are lost to rounding anyway.
  static constexpr std::size_t kMaxOrder = 64;

  explicit TransferFunction(const Params& p) : num_(p.numbers("numerator")) {
    den_ = p.numbers("denominator");
    if (den_.size() - 1 > kMaxOrder)
      p.fail("denominator", "has " + std::to_string(den_.size()) +
                                " coefficients: the order (its length minus 1) must be in [0, " +
                                std::to_string(kMaxOrder) + "], got " +
                                std::to_string(den_.size() - 1));
    if (den_[0] == 0)
      p.fail_at(p.raw("denominator").is_array() ? "denominator/0" : "denominator",
                "leading coefficient must be non-zero (the denominator's degree is its length "
                "minus 1)");
    // Leading zeros of the numerator do not change H.
    std::size_t z = 0;
    while (z + 1 < num_.size() && num_[z] == 0)
      ++z;
    num_.erase(num_.begin(), num_.begin() + static_cast<std::ptrdiff_t>(z));
    const std::size_t n = den_.size() - 1;
    if (num_.size() - 1 > n)
      p.fail("numerator", "is improper: numerator degree " + std::to_string(num_.size() - 1) +
                              " > denominator degree " + std::to_string(n) +
                              " (H(s) must be proper to be realised)");
    n_ = n;
    // The realisation's vectors and the eigenvalue solver's: the companion matrix, its Hessenberg
    // and Schur forms and their transformations (n x n each), and some vectors of n.
    const double order = static_cast<double>(n);
    const double bytes = 8.0 * (6 * order * order + 16 * order);
    charge_buffer(p, "denominator", bytes,
                  "its realisation (order " + std::to_string(n) + ") needs " + mebibytes(bytes));
    const double a0 = den_[0];
    std::vector<double> a(n + 1), b(n + 1, 0.0);
    for (std::size_t i = 0; i <= n; ++i)
      a[i] = den_[i] / a0;
    for (std::size_t i = 0; i < num_.size(); ++i)
      b[n + 1 - num_.size() + i] = num_[i] / a0;
    // The companion matrix A has the row -a[1..n] on top and ones below its diagonal, B = e_1:
    // kept as that row (n numbers, not n x n), and applied in O(n).
    top_.resize(n);
    C_.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      top_[i] = -a[i + 1];
      C_[i] = b[i + 1] - a[i + 1] * b[0];
    }
    D_ = b[0];
    poles_ = polynomial_roots(std::span(a).subspan(1));
    feedthrough_ = num_.size() == den_.size();
    set_feedthrough("u", feedthrough_);
    group_delay_ = phase_slope_at_zero(den_) - phase_slope_at_zero(num_);
  }
  /// -d arg H(j omega)/d omega at omega -> 0: d_{k+1}/d_k - n_{j+1}/n_j from the lowest
  /// non-zero coefficients (for N(0), D(0) != 0: D'(0)/D(0) - N'(0)/N(0), the first moment of
  /// the impulse response divided by its area). May be negative (phase lead).
  double group_delay() const override { return group_delay_; }
  /// The poles: the roots of the denominator.
  std::vector<cplx> eigenvalues() const override { return poles_; }
  cplx frequency_response(double omega) const override {
    const cplx s(0, omega);
    return polyval(num_, s) / polyval(den_, s);
  }

 protected:
  void do_configure(const Configuration& c) override {
    w_ = static_cast<std::size_t>(c.output_widths[0]);
    declare_states(w_ * n_);
  }
  void do_initialize(double, Vec x0) override { std::fill(x0.begin(), x0.end(), 0.0); }
  void do_outputs(double, ConstVec x, Inputs u, Outputs y) override {
    for (std::size_t e = 0; e < w_; ++e) {
      const double* xe = x.data() + e * n_;
      double v = feedthrough_ ? D_ * u[0][e] : 0.0;
      for (std::size_t k = 0; k < n_; ++k)
        v += C_[k] * xe[k];
      y[0][e] = v;
    }
  }
  void do_derivatives(double, ConstVec x, Inputs u, Vec dx) override {
    for (std::size_t e = 0; e < w_; ++e) {
      const double* xe = x.data() + e * n_;
      double* de = dx.data() + e * n_;
      const double ue = u[0][e];
      if (n_ == 0) continue;
      double v = ue;  // dx_1 = -a_1 x_1 - ... - a_n x_n + u
      for (std::size_t k = 0; k < n_; ++k)
        v += top_[k] * xe[k];
      for (std::size_t r = n_; r-- > 1;)  // dx_r = x_(r-1)
        de[r] = xe[r - 1];
      de[0] = v;
    }
  }

 private:
  std::vector<double> num_, den_;
  std::size_t n_ = 0, w_ = 0;
  std::vector<double> top_, C_;  // the first row of A; C
  double D_ = 0;
  bool feedthrough_ = false;
  double group_delay_ = 0;
  std::vector<cplx> poles_;
};

}  // namespace

void register_filters(Registry& r) {
  r.add<Lowpass>(
      {.name = "lowpass",
       .doc = "Low-pass filter 1/(tau s + 1)^m per element (the high-order integral chain of "
              "Remark 2); group delay m*tau, usable as Delta_g (eq. 18).",
       .params = {param::number("tau", nullptr, "time constant tau of each stage, s", kPositive),
                  param::integer("order", 1, "m, the number of stages", 1, 64),
                  param::numbers("initial", 0.0,
                                 "initial output (every stage starts there), one per element "
                                 "or one for all")},
       .inputs = {{"u", "inherited", "input (not direct feedthrough)", false}},
       .outputs = {{"y", "as u", "the filtered input"}}});
  r.add<TransferFunction>(
      {.name = "transfer_function",
       .doc = "Linear filter H(s) = N(s)/D(s) per element, coefficients highest power first; "
              "must be proper (deg N <= deg D); direct feedthrough only when deg N = deg D. "
              "Group delay: -d arg H/d omega at omega -> 0, from the coefficients.",
       .params = {param::numbers("numerator", nullptr, "coefficients of N(s), highest power first"),
                  param::numbers("denominator", nullptr,
                                 "coefficients of D(s), highest power first (leading one "
                                 "non-zero); at most 65: order 64")},
       .inputs = {{"u", "inherited",
                   "input (direct feedthrough when num and den have one length)"}},
       .outputs = {{"y", "as u", "the filtered input (zero initial state)"}}});
}

}  // namespace blockflow::builtin
