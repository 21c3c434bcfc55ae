// savitzky_golay_differentiator against its mathematics: exact on a polynomial of degree <=
// `degree` once its window is full (and, delayed and followed by taylor_shift, the present v and
// its derivatives); on white noise, the variances of the linear fit's closed forms.
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

/// p(t) = c0 t^2 + c1 t + c2 and its derivatives.
struct Quadratic {
  double c0 = 0.4, c1 = -1.5, c2 = 2;
  double at(double t, std::size_t r) const {
    return r == 0 ? (c0 * t + c1) * t + c2 : r == 1 ? 2 * c0 * t + c1 : r == 2 ? 2 * c0 : 0;
  }
};

TEST(SavitzkyGolay, IsExactOnAPolynomialOfItsDegreeAndTheShiftMakesItThePresent) {
  // v(t) = p(t - Delta) into the fit (degree 2, window 15, every `period`), then taylor_shift by
  // Delta: at every major step once the window is full, the fit's estimates are p's derivatives
  // at the newest sample time, t - Delta rounded down to the period, and the shifted ones at the
  // present when that is t itself (period dt).
  const Quadratic p;
  const double dt = 0.01, delta = 0.3;
  for (const int stride : {1, 4}) {
    SCOPED_TRACE("period " + std::to_string(stride) + " dt");
    json blocks = {
        {"src", {{"type", "polynomial"}, {"params", {{"coefficients", {p.c0, p.c1, p.c2}}}}}},
        {"delay", {{"type", "transport_delay"}, {"params", {{"delay", delta}}}}},
        {"sg",
         {{"type", "savitzky_golay_differentiator"},
          {"params", {{"order", 3}, {"degree", 2}, {"window", 15}, {"period", stride * dt}}}}},
        {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}}},
        {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"fit", "present"}}}}}}};
    auto d = build(graph({{"t_end", 3}, {"dt", dt}}, blocks,
                         json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                                      {{"from", "delay.y"}, {"to", "sg.u"}},
                                      {{"from", "sg.x"}, {"to", "shift.u"}},
                                      {{"from", "sg.x"}, {"to", "sink.fit"}},
                                      {{"from", "shift.y"}, {"to", "sink.present"}}})),
                   {}, with_plugins());
    d->run();
    const Recording& r = d->recording("sink");
    std::size_t checked = 0;
    for (std::size_t row = 0; row < r.rows(); ++row) {
      const double t = r.at(row, 0);
      // Full once the delay's output is the polynomial (after Delta and its first samples) over
      // the whole window.
      if (t < delta + 0.05 + 15 * stride * dt) continue;
      const double sample = std::floor(static_cast<double>(row) / stride + 1e-9) * stride * dt;
      for (std::size_t i = 0; i < 3; ++i) {
        EXPECT_NEAR(r.at(row, 1 + i), p.at(sample - delta, i), 1e-9) << "t " << t;
        if (stride == 1) {
          EXPECT_NEAR(r.at(row, 4 + i), p.at(t, i), 1e-9) << "t " << t;
        }
      }
      ++checked;
    }
    EXPECT_GT(checked, 200u);
  }
}

TEST(SavitzkyGolay, OnWhiteNoiseTheVariancesAreTheLinearFitsClosedForms) {
  // A line through W samples of white noise of variance s^2, spacing h, evaluated at the newest:
  // var(v) = s^2 2 (2W - 1) / (W (W + 1)), var(v') = 12 s^2 / (h^2 W (W^2 - 1)). The estimates
  // of neighbouring steps share W - 1 samples, so N steps hold about N / W independent ones:
  // the tolerance is 5 standard deviations of a variance estimate from that many.
  const std::size_t W = 21;
  const double dt = 1e-3, sigma = 0.5, steps = 400000;
  json blocks = {
      {"zero", {{"type", "constant"}, {"params", {{"value", 0}}}}},
      {"noise", {{"type", "gaussian_noise"}, {"params", {{"sigma", sigma}, {"seed", 3}}}}},
      {"sg",
       {{"type", "savitzky_golay_differentiator"},
        {"params", {{"order", 2}, {"degree", 1}, {"window", W}}}}},
      {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", steps * dt}, {"dt", dt}}, blocks,
                       json::array({{{"from", "zero.y"}, {"to", "noise.u"}},
                                    {{"from", "noise.y"}, {"to", "sg.u"}},
                                    {{"from", "sg.x"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  double sum[2] = {0, 0}, sq[2] = {0, 0};
  std::size_t n = 0;
  for (std::size_t row = 10 * W; row < r.rows(); ++row, ++n)
    for (std::size_t i = 0; i < 2; ++i) {
      sum[i] += r.at(row, 1 + i);
      sq[i] += r.at(row, 1 + i) * r.at(row, 1 + i);
    }
  const double w = static_cast<double>(W), s2 = sigma * sigma;
  const double expected[2] = {s2 * 2 * (2 * w - 1) / (w * (w + 1)),
                              12 * s2 / (dt * dt * w * (w * w - 1))};
  const double tol = 5 * std::sqrt(2.0 * w / static_cast<double>(n));
  for (std::size_t i = 0; i < 2; ++i) {
    const double mean = sum[i] / static_cast<double>(n);
    const double var = sq[i] / static_cast<double>(n) - mean * mean;
    EXPECT_NEAR(var / expected[i], 1.0, tol) << "estimate " << i;
  }
}

TEST(SavitzkyGolay, BadParametersAreOneLineNamingThem) {
  auto error = [](json params, std::size_t max_buffer_bytes = std::size_t{1} << 30) {
    json blocks = {{"src", {{"type", "sine"}}},
                   {"sg", {{"type", "savitzky_golay_differentiator"}, {"params", params}}},
                   {"sink", {{"type", "memory_sink"}}}};
    return error_of(graph({{"t_end", 0.1}, {"dt", 0.01}}, blocks,
                          json::array({{{"from", "src.y"}, {"to", "sg.u"}},
                                       {{"from", "sg.x"}, {"to", "sink.u"}}})),
                    with_plugins(), {.max_buffer_bytes = max_buffer_bytes});
  };
  expect_error(error({{"order", 3}, {"degree", 1}}), "/blocks/sg/params/degree",
               "must be at least order - 1 = 2");
  expect_error(error({{"degree", 4}, {"window", 4}}), "/blocks/sg/params/window",
               "must hold at least degree + 1 = 5 samples");
  expect_error(error({{"period", 0.025}}), "/blocks/sg/params/period",
               "must be a whole multiple of dt (0.01)");
  expect_error(error({{"window", 100000}}, 1 << 20), "/blocks/sg/params/window",
               "needs 3.29 MiB for its samples and weights");
}

}  // namespace
}  // namespace blockflow::test
