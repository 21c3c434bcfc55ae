// savitzky_golay_differentiator against its mathematics: exact on a polynomial of degree <=
// `degree` once its window is full (and, delayed and followed by taylor_shift, the present v and
// its derivatives); on white noise, the variances of the linear fit's closed forms; its weights
// those of the quadratic fit's closed forms and exact on every power up to the degree, over
// windows up to 2^20 samples, made in the memory that the run's budget is charged.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>

#include "blockflow/differentiator/savitzky_golay.hpp"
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

std::vector<double> weights(std::size_t order, std::size_t degree, std::size_t window, double h) {
  std::vector<double> k(order * window);
  differentiator::savitzky_golay_weights(order, degree, window, h, k.data());
  return k;
}

TEST(SavitzkyGolay, TheQuadraticFitsWeightsAreTheClosedFormsOfItsGramPolynomials) {
  // Degree 2 through N samples at x = 0 (newest) .. N-1, tau = -x h: with c = (N - 1)/2 the
  // orthogonal polynomials are 1, x - c, (x - c)^2 - (N^2 - 1)/12, of squared norms N,
  // N (N^2 - 1)/12, N (N^2 - 1)(N^2 - 4)/180, and the fit's r-th derivative at x = 0 weighs
  // sample i by sum_m P_m^(r)(0) P_m(x_i) / |P_m|^2, times (-1/h)^r in tau.
  const double h = 0.01;
  for (const std::size_t N : {3u, 4u, 5u, 21u, 1000u, 100001u}) {
    SCOPED_TRACE("window " + std::to_string(N));
    const std::vector<double> k = weights(3, 2, N, h);
    const long double n = N, c = (n - 1) / 2;
    const long double n1 = n * (n * n - 1) / 12, n2 = n * (n * n - 1) * (n * n - 4) / 180;
    auto P2 = [&](long double x) { return (x - c) * (x - c) - (n * n - 1) / 12; };
    for (std::size_t r = 0; r < 3; ++r) {
      std::vector<long double> expected(N);
      long double largest = 0;
      for (std::size_t i = 0; i < N; ++i) {
        const long double x = i;
        const long double e[] = {1 / n + (-c) * (x - c) / n1 + P2(0) * P2(x) / n2,
                                 -((x - c) / n1 + (-2 * c) * P2(x) / n2) / h,
                                 2 * P2(x) / n2 / (h * h)};
        expected[i] = e[r];
        largest = std::max(largest, std::abs(e[r]));
      }
      for (std::size_t i = 0; i < N; ++i)
        ASSERT_NEAR(k[r * N + i], static_cast<double>(expected[i]),
                    static_cast<double>(1e-12 * largest))
            << "K_" << r << "," << i;
    }
  }
}

TEST(SavitzkyGolay, TheWeightsDifferentiateEveryPowerUpToTheDegreeExactly) {
  // sum_i K_ri (tau_i / L)^m = r! / L^r if m = r, else 0, for every m <= degree (L = (W - 1) h):
  // to 1e-12 of sum_i |K_ri| L^r / r!, the size of the sum's terms; degrees 0-16, windows from
  // degree + 1 (interpolation) to 2^20 samples.
  struct Case {
    std::size_t degree, window;
  };
  for (const Case c :
       {Case{0, 1}, Case{0, 7}, Case{1, 2}, Case{3, 4}, Case{4, 50}, Case{7, 8}, Case{8, 1001},
        Case{12, 13}, Case{16, 17}, Case{16, 40}, Case{16, 5000}, Case{16, std::size_t{1} << 20}}) {
    SCOPED_TRACE("degree " + std::to_string(c.degree) + ", window " + std::to_string(c.window));
    const std::size_t order = std::min<std::size_t>(c.degree + 1, 8), W = c.window;
    const double h = 1e-3;
    const std::vector<double> k = weights(order, c.degree, W, h);
    const long double L = W > 1 ? static_cast<long double>(W - 1) * h : h;
    long double unit = 1;  // r! / L^r
    for (std::size_t r = 0; r < order; ++r) {
      if (r > 0) unit *= static_cast<long double>(r) / L;
      long double size = 0;
      std::vector<long double> sums(c.degree + 1, 0.0L);  // sum_i K_ri (tau_i / L)^m
      for (std::size_t i = 0; i < W; ++i) {
        const long double x = -static_cast<long double>(i) * h / L, kri = k[r * W + i];
        size += std::abs(kri);
        long double power = 1;
        for (long double& sum : sums) {
          sum += kri * power;
          power *= x;
        }
      }
      for (std::size_t m = 0; m <= c.degree; ++m) {
        const long double sum = sums[m];
        EXPECT_NEAR(static_cast<double>(sum / unit), m == r ? 1.0 : 0.0,
                    static_cast<double>(1e-12 * size / unit))
            << "derivative " << r << " of x^" << m;
      }
    }
  }
}

/// The peak resident memory (bytes) and exit status of the real CLI run with `args`.
std::pair<long, int> peak_memory_of_cli(const std::vector<std::string>& args) {
  const pid_t pid = fork();
  if (pid == 0) {
    const int null = open("/dev/null", O_WRONLY);
    dup2(null, 1);
    dup2(null, 2);
    std::vector<char*> argv = {const_cast<char*>(BLOCKFLOW_EXE)};
    for (const std::string& a : args)
      argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(BLOCKFLOW_EXE, argv.data());
    _exit(127);
  }
  int status = 0;
  rusage usage{};
  wait4(pid, &status, 0, &usage);
  return {usage.ru_maxrss * 1024L, WIFEXITED(status) ? WEXITSTATUS(status) : -1};
}

TEST(SavitzkyGolay, ItsWeightsAreMadeInTheMemoryItIsCharged) {
  // window 2^20, degree 16, order 1: its samples (2^20 doubles, 8 MiB), weights (8 MiB) and the
  // two columns that make them (16 MiB) are charged, 32 MiB: refused under 25 MiB, and under a
  // larger budget `validate` (which makes the weights) takes no more than that beyond what it
  // takes for a window of 21.
  const TempDir dir;
  auto graph_file = [&](std::size_t window) {
    json blocks = {{"src", {{"type", "sine"}}},
                   {"sg",
                    {{"type", "savitzky_golay_differentiator"},
                     {"params", {{"order", 1}, {"degree", 16}, {"window", window}}}}},
                   {"sink", {{"type", "memory_sink"}}}};
    const auto path = dir / ("window_" + std::to_string(window) + ".json");
    write_file(path, graph({{"t_end", 0.01}, {"dt", 1e-3}}, blocks,
                           json::array({{{"from", "src.y"}, {"to", "sg.u"}},
                                        {{"from", "sg.x"}, {"to", "sink.u"}}}))
                         .dump());
    return path.string();
  };
  const std::string large = graph_file(std::size_t{1} << 20), small = graph_file(21);
  const CommandResult refused = run_cli("validate " + large + " --max-buffer-mb 25");
  EXPECT_EQ(refused.status, 2) << refused.err;
  EXPECT_TRUE(contains(refused.err, large + ": /blocks/sg/params/window: needs 32 MiB"))
      << refused.err;
  const auto [base, base_status] = peak_memory_of_cli({"validate", small});
  const auto [peak, status] = peak_memory_of_cli({"validate", large, "--max-buffer-mb", "64"});
  ASSERT_EQ(base_status, 0);
  ASSERT_EQ(status, 0);
  const double charged = 40.0 * (1 << 20), slack = 8.0 * (1 << 20);
  EXPECT_LT(static_cast<double>(peak - base), charged + slack)
      << "validate peaked at " << peak / (1 << 20) << " MiB, " << base / (1 << 20)
      << " MiB for a window of 21";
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
               "is not a whole number of steps of dt (0.01)");
  expect_error(error({{"window", 100000}}, 1 << 20), "/blocks/sg/params/window",
               "needs 4.81 MiB for its samples, its weights and the columns that make them");
  // Derivative weights grow as 1 / period^r: at a period of 1e-50 that of v^(7) overflows.
  json blocks = {{"src", {{"type", "sine"}}},
                 {"sg",
                  {{"type", "savitzky_golay_differentiator"},
                   {"params", {{"order", 8}, {"degree", 7}, {"window", 8}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  expect_error(error_of(graph({{"t_end", 1e-49}, {"dt", 1e-50}}, blocks,
                              json::array({{{"from", "src.y"}, {"to", "sg.u"}},
                                           {{"from", "sg.x"}, {"to", "sink.u"}}})),
                        with_plugins()),
               "/blocks/sg/params/period", "gives weights that overflow a double at period 1e-50");
}

}  // namespace
}  // namespace blockflow::test
