// The weights of the causal Savitzky-Golay differentiator: the least-squares polynomial of a
// degree through `window` equally spaced samples, differentiated at the newest, as fixed weighted
// sums of the samples, computed in O(window x degree x order) time and O(window) memory beside the
// weights themselves, from the discrete orthonormal (Gram) polynomials of the window.
//
// The samples u_i are at tau_i = -i h, i = 0 (newest) .. W-1. In y = (i - c) / s, c = (W - 1)/2,
// s = W / 2 (y in [-1, 1)), the polynomials p_0..p_{W-1} orthonormal for sum_i p_m(y_i) p_l(y_i)
// satisfy the three-term recurrence of the discrete Chebyshev (Gram) polynomials,
//   b_{m+1} p_{m+1}(y) = y p_m(y) - b_m p_{m-1}(y),  p_0 = 1/sqrt(W),
//   b_m^2 = m^2 (1 - m^2 / W^2) / (4 m^2 - 1)
// (the uniform measure on W points: its monic recurrence's beta_m = m^2 (W^2 - m^2) /
// (4 (4 m^2 - 1)), scaled by 1 / s^2). The fit of degree D is sum_{m<=D} p_m(y) sum_i p_m(y_i)
// u_i, so its r-th derivative in tau at tau = 0 (y_0 = -c / s, dy/dtau = -1 / (h s)) is
//   sum_i K_ri u_i,  K_ri = (-1 / (h s))^r sum_{m<=D} p_m^(r)(y_0) p_m(y_i),
// with p_m^(r)(y_0) from the recurrence differentiated r times:
//   b_{m+1} p_{m+1}^(r) = y p_m^(r) + r p_m^(r-1) - b_m p_{m-1}^(r).
// No Vandermonde matrix is formed; the recurrence is evaluated on the polynomials' own support.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace blockflow::differentiator {

/// The bytes savitzky_golay_weights takes beside the weights: two columns of the window.
inline double savitzky_golay_workspace_bytes(std::size_t window) {
  return 2.0 * 8.0 * static_cast<double>(window);
}

/// K (order x window, row-major, k[r * window + i]): estimate r of the fit of `degree` through
/// `window` samples spaced h, u_0 the newest, is sum_i K_ri u_i. Requires order <= degree + 1 <=
/// window. Exact on polynomials of degree <= `degree` up to rounding; a weight may overflow a
/// double (h tiny, order high): the caller checks.
inline void savitzky_golay_weights(std::size_t order, std::size_t degree, std::size_t window,
                                   double h, double* k) {
  const std::size_t W = window, D = degree;
  const double w = static_cast<double>(W);
  const double c = (w - 1) / 2, s = w / 2, y0 = -c / s;
  auto b = [&](std::size_t m) {  // b_m, m >= 1
    const double mm = static_cast<double>(m);
    return std::sqrt(mm * mm * (1 - (mm / w) * (mm / w)) / (4 * mm * mm - 1));
  };
  std::fill(k, k + order * W, 0.0);
  std::vector<double> previous(W, 0.0), current(W, 1 / std::sqrt(w));  // p_{m-1}, p_m at y_i
  // p_m^(r)(y_0) and p_{m-1}^(r)(y_0), r = 0..order-1.
  std::vector<double> d(order, 0.0), d_previous(order, 0.0);
  d[0] = 1 / std::sqrt(w);
  for (std::size_t m = 0;; ++m) {
    for (std::size_t r = 0; r < order; ++r) {
      double* kr = k + r * W;
      for (std::size_t i = 0; i < W; ++i)
        kr[i] += d[r] * current[i];
    }
    if (m == D) break;
    const double b_next = b(m + 1), b_this = m > 0 ? b(m) : 0.0;
    for (std::size_t i = 0; i < W; ++i) {
      const double y = (static_cast<double>(i) - c) / s;
      const double next = (y * current[i] - b_this * previous[i]) / b_next;
      previous[i] = current[i];
      current[i] = next;
    }
    for (std::size_t r = order; r-- > 0;) {  // r descending: d[r - 1] is still p_m's
      const double next =
          (y0 * d[r] + (r > 0 ? static_cast<double>(r) * d[r - 1] : 0.0) - b_this * d_previous[r]) /
          b_next;
      d_previous[r] = d[r];
      d[r] = next;
    }
  }
  double scale = 1;  // (-1 / (h s))^r
  for (std::size_t r = 0; r < order; ++r) {
    double* kr = k + r * W;
    for (std::size_t i = 0; i < W; ++i)
      kr[i] *= scale;
    scale *= -1 / (h * s);
  }
}

}  // namespace blockflow::differentiator
