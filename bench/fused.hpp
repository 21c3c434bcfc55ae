// The hand-fused baseline of the paper's section 4.2 diagram: no runtime, no blocks, no virtual
// calls, the order n known at compile time. One tight loop with
//   - the measurement v(t) = sin t, sampled at every major step into a ring buffer,
//   - v(t - Delta) by 4-point Lagrange (cubic) interpolation of that buffer, exactly as
//     transport_delay does it (same stencil choice and arithmetic, so the results agree),
//   - the high-gain chain (eq. 20) with R(t) = R0 t^p up to t_max (eq. 16), gains recomputed
//     only when R changes, and for the two-step differentiator its stage 2 at every step as the
//     block computes it, exp(Delta A) x_1 (eq. 4's exact solution),
//   - the classic RK4 step as odeint's runge_kutta4_classic computes it (the same coefficients
//     and summation order), from grid point to grid point (t_k = k dt, step t_{k+1} - t_k) as
//     the runtime steps.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

namespace blockflow::bench {

struct FusedSetup {
  double dt = 0.000125;
  std::int64_t steps = 160000;
  double delay = 0.5;  ///< the transport delay, and the two-step differentiator's Delta
  double R0 = 100, p = 7, t_max = 1;
  bool scheduled = true;
};

template <int N, bool TwoStep>
class FusedPaper {
 public:
  static constexpr int S = N;                      // states
  static constexpr int Out = TwoStep ? 2 * N : N;  // stage 1 (and stage 2)

  explicit FusedPaper(const FusedSetup& s) : s_(s) {
    // k = binomial coefficients of (s + 1)^n, the differentiators' default.
    double c = 1;
    std::array<double, N> k{};
    for (int i = 1; i <= N; ++i) {
      c = c * (N - i + 1) / i;
      k[static_cast<std::size_t>(i - 1)] = c;
    }
    shifted(k, 0.0, a1_);
    double term = 1;  // Delta^m / m!
    for (int m = 0; m < N; ++m) {
      c_[m] = term;
      term *= s.delay / static_cast<double>(m + 1);
    }
    inv_dt_ = 1.0 / s.dt;
    const double need = std::ceil(s.delay * inv_dt_) + 4;
    mask_ = std::bit_ceil(static_cast<std::uint64_t>(need)) - 1;
    hist_.assign(mask_ + 1, 0.0);
  }

  /// Runs from t = 0 over all steps; returns the final estimates (stage 1, then stage 2).
  std::array<double, Out> run() {
    std::array<double, S> x{}, k1, k2, k3, k4, xt;
    std::array<double, Out> y{};
    count_ = 0;
    R_ = std::nan("");
    hist_[0] = std::sin(0.0);
    count_ = 1;
    for (std::int64_t step = 0; step < s_.steps; ++step) {
      // From grid point to grid point, as the runtime steps.
      const double t = static_cast<double>(step) * s_.dt;
      const double t1 = static_cast<double>(step + 1) * s_.dt;
      const double h = t1 - t, h2 = h / 2, c1 = h / 6, c2 = h / 3;
      f(t, x, k1);
      for (int i = 0; i < S; ++i)
        xt[i] = x[i] + h2 * k1[i];
      f(t + h2, xt, k2);
      for (int i = 0; i < S; ++i)
        xt[i] = x[i] + h2 * k2[i];
      f(t + h2, xt, k3);
      for (int i = 0; i < S; ++i)
        xt[i] = x[i] + h * k3[i];
      f(t + h, xt, k4);
      for (int i = 0; i < S; ++i)
        x[i] = x[i] + c1 * k1[i] + c2 * k2[i] + c2 * k3[i] + c1 * k4[i];
      hist_[count_ & mask_] = std::sin(t1);
      ++count_;
      std::copy(x.begin(), x.end(), y.begin());
      if constexpr (TwoStep)
        for (int i = 0; i < N; ++i) {
          double sum = 0;
          for (int j = N; j-- > i;)
            sum += c_[j - i] * x[j];
          y[N + i] = sum;
        }
    }
    return y;
  }

 private:
  using Coeff = std::array<double, N * N>;

  static void shifted(const std::array<double, N>& k, double D, Coeff& a) {
    a.fill(0);
    for (int i = 0; i < N; ++i) {
      double term = 1;
      for (int j = i; j < N; ++j) {
        a[i * N + j] = k[j] * term;
        term *= D / static_cast<double>(j - i + 1);
      }
    }
  }
  static void gains(const Coeff& a, double R, double* g) {
    double Ri = 1;
    for (int i = 0; i < N; ++i) {
      Ri *= R;
      double hsum = 0;
      for (int j = N; j-- > i;)
        hsum = hsum * R + a[i * N + j];
      g[i] = Ri * hsum;
    }
  }

  /// v(t - Delta), the transport delay's cubic interpolation (w = 1).
  double delayed(double t) const {
    const double s = (t - s_.delay) * inv_dt_;
    if (s < -1e-9) return 0;
    const auto last = static_cast<std::int64_t>(count_) - 1;
    const auto i = static_cast<std::int64_t>(s);
    if (i >= last) return hist_[static_cast<std::uint64_t>(last) & mask_];
    if (last >= 3) {
      const std::int64_t j0 = std::clamp<std::int64_t>(i - 1, 0, last - 3);
      const double x = s - static_cast<double>(j0);
      const double a = x, b = x - 1, c = x - 2, d = x - 3;
      const double w0 = -(b * c * d) * (1.0 / 6), w1 = a * c * d * 0.5, w2 = -(a * b * d) * 0.5,
                   w3 = a * b * c * (1.0 / 6);
      const auto j = static_cast<std::uint64_t>(j0);
      return w0 * hist_[j & mask_] + w1 * hist_[(j + 1) & mask_] + w2 * hist_[(j + 2) & mask_] +
             w3 * hist_[(j + 3) & mask_];
    }
    const double fr = s - static_cast<double>(i);
    const double h0 = hist_[static_cast<std::uint64_t>(i) & mask_];
    const double h1 = hist_[static_cast<std::uint64_t>(i + 1) & mask_];
    return h0 + fr * (h1 - h0);
  }

  void f(double t, const std::array<double, S>& x, std::array<double, S>& dx) {
    const double R =
        !s_.scheduled || t > s_.t_max ? s_.R0 : s_.R0 * std::pow(std::max(t, 0.0), s_.p);
    if (R != R_) {
      gains(a1_, R, g_.data());
      R_ = R;
    }
    const double e = delayed(t) - x[0];
    for (int i = 0; i + 1 < N; ++i)
      dx[i] = x[i + 1] + g_[i] * e;
    dx[N - 1] = g_[N - 1] * e;
  }

  FusedSetup s_;
  Coeff a1_{};
  std::array<double, N> c_{};  // Delta^m / m!
  std::array<double, N> g_{};
  double R_ = 0, inv_dt_ = 0;
  std::uint64_t mask_ = 0, count_ = 0;
  std::vector<double> hist_;
};

}  // namespace blockflow::bench
