// The mathematics both differentiator plugins share: an integrator chain driven by the
// measurement error, its gains as functions of R = 1/eps, the gain schedule of eq. (16), and the
// closed-form steady-state response from the proof of Theorem 1.
//
//   dx_i/dt = x_{i+1} + g_i(R) e,  i = 1..n-1;   dx_n/dt = g_n(R) e;   e = v(t - Delta) - x_{1,1}
//
// with the shifted gains  g_i(R) = sum_{j=i}^{n} k_j R^j D^{j-i} / (j-i)!.
//   D = 0:                 g_i = k_i R^i, the high-gain differentiator, eqs. (1), (3), (19), (20);
//   D = Delta:             the second step of the two-step differentiator, eqs. (4), (21);
//   D = Delta + Delta_g:   the corrected second step, eq. (18).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <boost/multiprecision/cpp_int.hpp>

#include "blockflow/capabilities.hpp"
#include "blockflow/differentiator/declarations.hpp"
#include "blockflow/linear.hpp"
#include "blockflow/params.hpp"
#include "blockflow/registry.hpp"

namespace blockflow::differentiator {

inline constexpr int kMaxOrder = 12;

/// R(t) = 1/eps: a constant, or eq. (16): R0 t^p for t <= t_max, R0 after.
struct GainSchedule {
  double R0 = 1;
  double p = 0;
  double t_max = 0;
  bool scheduled = false;
  /// The run's span, for largest(): unbounded unless the graph's simulation is known.
  double t_first = -HUGE_VAL, t_last = HUGE_VAL;

  double operator()(double t) const {
    if (constant_at(t)) return R0;
    return R0 * std::pow(std::max(t, 0.0), p);
  }
  /// R is R0 at t and after.
  bool constant_at(double t) const { return !scheduled || t > t_max; }
  /// The largest R over the run's span [t_first, t_last]: R0 t^p grows up to t_max (p >= 1),
  /// then R0 holds; a run that ends before t_max never reaches R0 t_max^p, nor R0.
  double largest() const {
    if (!scheduled) return R0;
    double R = 0;
    if (t_first <= t_max) R = R0 * std::pow(std::max(std::min(t_last, t_max), 0.0), p);
    if (t_last > t_max) R = std::max(R, R0);
    return R;
  }
};

/// The order as a compile-time constant: the loops below take either a std::size_t or this, so
/// one implementation serves the generic code and the per-order kernels the blocks run.
template <std::size_t N>
using Order = std::integral_constant<std::size_t, N>;

/// g[0..n) at R from the coefficients a (n x n, upper triangle, row-major), without division:
/// g_i = R^(i+1) sum_{j>=i} a_ij R^(j-i), by Horner in R.
template <class Size>
inline void shifted_gains(const double* a, Size n, double R, double* g) {
  double Ri = 1;  // R^(i+1)
  for (std::size_t i = 0; i < n; ++i) {
    Ri *= R;
    double h = 0;  // Horner in R over j = n-1 .. i
    for (std::size_t j = n; j-- > i;)
      h = h * R + a[i * n + j];
    g[i] = Ri * h;
  }
}

/// dx = chain derivatives for states x (n of them), gains g and error e.
template <class Size>
inline void chain_derivatives(const double* __restrict x, const double* __restrict g, double e,
                              double* __restrict dx, Size n) {
  for (std::size_t i = 0; i + 1 < n; ++i)
    dx[i] = x[i + 1] + g[i] * e;
  dx[n - 1] = g[n - 1] * e;
}

/// The Taylor coefficients c_m = D^m / m!, m = 0..n-1: the shift matrix exp(D A) of the
/// integrator chain (A the shift, A x = (x_2, ..., x_n, 0)) is upper triangular Toeplitz with
/// c_{j-i} at (i, j).
inline void taylor_coefficients(double D, std::size_t n, double* c) {
  double term = 1;
  for (std::size_t m = 0; m < n; ++m) {
    c[m] = term;
    term *= D / static_cast<double>(m + 1);
  }
}
inline std::vector<double> taylor_coefficients(double D, std::size_t n) {
  std::vector<double> c(n);
  taylor_coefficients(D, n, c.data());
  return c;
}

/// The index of the first of c[0..n) that is not finite (an overflow), or n when all are: the
/// blocks refuse coefficients that would make every run NaN from its first step.
inline std::size_t first_not_finite(const double* c, std::size_t n) {
  std::size_t i = 0;
  while (i < n && std::isfinite(c[i]))
    ++i;
  return i;
}

/// y = exp(D A) u, the Taylor shift of u = (v, v', ..., v^(n-1)) at t by D:
///   y_i = sum_{j >= i} D^(j-i)/(j-i)! u_j,
/// exact for a polynomial of degree < n. The second step of the two-step differentiator is this
/// shift of its first step (its gains are the shifted gains, g(D) = exp(D A) g(0), and exp(D A)
/// commutes with the chain): x_{.,2}(t) = exp(D A) x_{.,1}(t) along a whole run.
template <class Size>
inline void taylor_shift(const double* __restrict c, const double* __restrict u,
                         double* __restrict y, Size n) {
  for (std::size_t i = 0; i < n; ++i) {
    double s = 0;
    for (std::size_t j = n; j-- > i;)  // the small terms first
      s += c[j - i] * u[j];
    y[i] = s;
  }
}

/// The prediction of an integrator chain's state z (n <= kMaxOrder) a time D ahead:
/// exp(D A) z, as the sampled estimators give it between their samples.
inline void taylor_predict(double D, const double* z, double* out, std::size_t n) {
  std::array<double, kMaxOrder> c;
  taylor_coefficients(D, n, c.data());
  taylor_shift(c.data(), z, out, n);
}

/// g(R) for a given k and shift D, evaluated without division: g_i = R^i sum_j a_ij R^(j-i),
/// a_ij = k_j D^(j-i)/(j-i)! (taylor_coefficients), so g(D) = exp(D A) g(0).
class ShiftedGains {
 public:
  ShiftedGains() = default;
  ShiftedGains(const std::vector<double>& k, double shift) : n_(k.size()), a_(n_ * n_, 0.0) {
    const std::vector<double> c = taylor_coefficients(shift, n_);
    for (std::size_t i = 0; i < n_; ++i)
      for (std::size_t j = i; j < n_; ++j)
        a_[i * n_ + j] = k[j] * c[j - i];
  }
  std::size_t order() const { return n_; }

  /// g[0..n) at R.
  void evaluate(double R, double* g) const { shifted_gains(a_.data(), n_, R, g); }
  /// The same with the order known at compile time (N == order()).
  template <std::size_t N>
  void evaluate(double R, double* g, Order<N> n) const {
    shifted_gains(a_.data(), n, R, g);
  }
  std::vector<double> evaluate(double R) const {
    std::vector<double> g(n_);
    evaluate(R, g.data());
    return g;
  }

 private:
  std::size_t n_ = 0;
  std::vector<double> a_;  // a_ij = k_j D^(j-i) / (j-i)!, upper triangle
};

/// Refuses, at the parameter R, gains that overflow a double at the schedule's largest R: the
/// run would be NaN from its first step. The gains grow with R (their coefficients are positive
/// for Hurwitz k and a shift D >= 0), so the largest R decides.
/// `shift`: D, for gains shifted by D > 0, whose overflow is refused at `shift_key`.
inline void check_gains_finite(const Params& p, const ShiftedGains& gains, const GainSchedule& R,
                               double shift = 0, const std::string& shift_key = "") {
  const double largest = R.largest();
  const std::vector<double> g = gains.evaluate(largest);
  for (std::size_t i = 0; i < g.size(); ++i)
    if (!std::isfinite(g[i])) {
      const std::string gain =
          "gain g_" + std::to_string(i + 1) + " overflows a double at R = " + Params::show(largest);
      if (shift > 0)
        p.fail(shift_key, gain + " shifted by D = " + Params::show(shift) +
                              " (it grows as R^n D^(n-" + std::to_string(i + 1) +
                              ")): take a smaller shift, R or order");
      p.fail("R", gain + " (it grows as R^" + std::to_string(i + 1) +
                      "): take a smaller R or a lower order");
    }
}

/// f.template operator()<N>() for N = n, 1 <= n <= kMaxOrder: how a block picks, once, the
/// kernel specialised on its order.
template <class F>
auto with_order(std::size_t n, F&& f) {
  using Result = decltype(f.template operator()<1>());
  return [&]<std::size_t... I>(std::index_sequence<I...>) {
    Result r{};
    const bool found = ((n == I + 1 && (r = f.template operator()<I + 1>(), true)) || ...);
    if (!found)
      throw Error("order " + std::to_string(n) + " is not in 1.." + std::to_string(kMaxOrder));
    return r;
  }
  (std::make_index_sequence<kMaxOrder>{});
}

/// Steady-state response of chain state i (0-based) to the measurement u at s (constant R):
///   X_i(s) / U(s) = sum_{m=i}^{n-1} g_m s^(n-1-m+i) / P(s),  P(s) = s^n + l_0 s^(n-1) + ... +
///   l_{n-1},
/// where l are the first-stage gains (they set the error e) and g the gains of the chain observed
/// (g = l for the first stage). Eqs. (8), (11), (12) of the proof of Theorem 1.
inline std::complex<double> chain_response(const std::vector<double>& g,
                                           const std::vector<double>& l, std::size_t i,
                                           std::complex<double> s) {
  const std::size_t n = l.size();
  std::complex<double> P = 1;
  for (std::size_t m = 0; m < n; ++m)
    P = P * s + l[m];
  std::complex<double> num = 0;
  for (std::size_t m = i; m < n; ++m)
    num += g[m] * std::pow(s, static_cast<int>(n - 1 - m + i));
  return num / P;
}

/// Whether s^n + k_1 s^(n-1) + ... + k_n is strictly Hurwitz (every root has Re < 0), decided
/// exactly: the Routh array over the rationals that the doubles k are, all of its first column
/// positive. A root on the imaginary axis (s^3 + s^2 + s + 1) is refused, and a stable cluster of
/// roots that the companion matrix's eigenvalues scatter across the axis ((s + 0.01)^12) is not.
inline bool is_hurwitz(const std::vector<double>& k) {
  using Rational = boost::multiprecision::cpp_rational;
  for (double v : k)
    if (!std::isfinite(v)) return false;
  // Rows of the Routh array: [a0, a2, a4, ...] and [a1, a3, ...] for a = (1, k_1, ..., k_n).
  const std::size_t n = k.size();
  std::vector<Rational> upper, lower;
  for (std::size_t i = 0; i <= n; ++i)
    (i % 2 == 0 ? upper : lower).push_back(i == 0 ? Rational(1) : Rational(k[i - 1]));
  for (std::size_t row = 1; row <= n; ++row) {
    if (lower.empty() || lower[0] <= 0) return false;
    std::vector<Rational> next;
    for (std::size_t j = 0; j + 1 < upper.size(); ++j) {
      const Rational b = j + 1 < lower.size() ? lower[j + 1] : Rational(0);
      next.push_back(upper[j + 1] - upper[0] * b / lower[0]);
    }
    upper = std::move(lower);
    lower = std::move(next);
  }
  return true;
}

/// Binomial coefficients of (s + 1)^n without the leading 1: all roots at -1.
inline std::vector<double> binomial_gains(int n) {
  std::vector<double> k;
  double c = 1;
  for (int i = 1; i <= n; ++i) {
    c = c * (n - i + 1) / i;
    k.push_back(c);
  }
  return k;
}

/// The parameters both differentiators take: order, k, R.
struct ChainConfig {
  int order = 0;
  std::vector<double> k;
  GainSchedule R;
};

/// Eigenvalues of a chain driven by its own error (the high-gain differentiator, the first stage
/// of the two-step one) at the schedule's largest R: its characteristic polynomial is s^n +
/// g_1 s^(n-1) + ... + g_n with g_i = k_i R^i, whose roots are R times those of s^n + k_1 s^(n-1)
/// + ... + k_n. A second stage, integrators driven by the first stage's error, adds n zeros.
inline std::vector<std::complex<double>> chain_eigenvalues(const ChainConfig& c) {
  std::vector<std::complex<double>> roots = polynomial_roots(c.k);
  const double R = c.R.largest();
  for (auto& r : roots)
    r *= R;
  return roots;
}

/// The chain's states before the error control (Block::declare_state_scales), at the schedule's
/// largest R. In the scaled errors eps_i = (x_i - v^(i-1)) / R^(i-1) the chain is
/// eps' = R (A - k e_1') eps = R M eps, whose entries are all of order R. So a rounding of x_1
/// reaches x_i times R^(i-1) (rounding R^(i-1)); and a local error tau_j in x_j, which the chain
/// carries to the global error -J^-1 tau, reaches x_i times R^(i-j-1) (M^-1)_ij, most of all
/// x_n: x_j's tolerance is R^(j+1-n) times the outputs' (weight), so that rtol and atol bound
/// the error of every output, x_n's included, rather than of x_1 alone (the stiff case of
/// docs/graph-format.md, "Choosing a solver": at rtol 1e-8, 2.1 times eq. (12)'s error without
/// the weights, within 0.4% of it with them).
inline std::vector<StateScale> chain_state_scales(const ChainConfig& c, std::size_t copies = 1) {
  const double R = std::max(c.R.largest(), 1.0);
  const int n = c.order;
  std::vector<StateScale> s;
  for (std::size_t copy = 0; copy < copies; ++copy)
    for (int i = 0; i < n; ++i)
      s.push_back({.rounding = std::pow(R, i), .weight = std::pow(R, i + 2 - n)});
  return s;
}

inline std::vector<ParamSpec> chain_param_specs() {
  return {order_param(4, 1, kMaxOrder, "n, the number of estimated derivatives incl. the signal"),
          param::numbers("k", param::kOptional,
                         "gains k_1..k_n; s^n + k_1 s^(n-1) + ... + k_n must be Hurwitz "
                         "(default: binomial coefficients of (s+1)^n)"),
          param::any("R", 100.0,
                     "R = 1/eps: a number > 0, or the schedule of eq. (16) "
                     "{\"R0\": 100, \"p\": 7, \"t_max\": 1}")};
}

inline std::string format_root(std::complex<double> r) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g%+.6gi", r.real() + 0.0, r.imag() + 0.0);  // no -0
  return buf;
}

/// The order parameter (declared 1..kMaxOrder by chain_param_specs).
inline std::size_t chain_order(const Params& p) {
  return p.count("order");
}

/// Reads and checks order, k and R. @throws GraphError at the offending parameter.
inline ChainConfig parse_chain(const Params& p) {
  ChainConfig c;
  c.order = static_cast<int>(chain_order(p));
  if (p.has("k")) {
    c.k = p.numbers("k");
    if (c.k.size() != static_cast<std::size_t>(c.order))
      p.fail("k", "must have order = " + std::to_string(c.order) + " elements, got " +
                      std::to_string(c.k.size()));
  } else {
    c.k = binomial_gains(c.order);
  }
  if (!is_hurwitz(c.k)) {
    // The decision is exact; the roots named are the eigenvalues nearest the right half-plane,
    // with a real part within rounding of 0 shown as 0.
    std::vector<std::string> bad;
    for (auto r : polynomial_roots(c.k)) {
      const double tiny = 1e-9 * std::max(1.0, std::abs(r));
      if (std::abs(r.real()) < tiny) r.real(0);
      if (!(r.real() < 0)) bad.push_back(format_root(r));
    }
    p.fail("k", "s^n + k_1 s^(n-1) + ... + k_n is not Hurwitz: roots with Re >= 0: " +
                    (bad.empty() ? std::string("(none found numerically)") : join(bad)));
  }
  const json& R = p.raw("R");
  if (R.is_object()) {
    for (const auto& [key, v] : R.items())
      if (key != "R0" && key != "p" && key != "t_max")
        p.fail_at("R/" + json_pointer_token(key),
                  "unknown key '" + key + "' (expected R0, p, t_max)");
    Params s(R, p.file(), p.pointer() + "/R");
    c.R.scheduled = true;
    c.R.R0 = s.positive("R0");
    c.R.p = s.number("p");
    if (c.R.p < 1) s.fail("p", "must be >= 1 (eq. 16), got " + Params::show(c.R.p));
    c.R.t_max = s.positive("t_max");
    if (const BuildInfo* b = p.build()) {
      c.R.t_first = b->t_start;
      c.R.t_last = b->t_end;
    }
  } else {
    c.R.R0 = p.positive("R");
  }
  return c;
}

}  // namespace blockflow::differentiator
