// kalman_differentiator against its mathematics: the Riccati equation's solution and the
// covariance recursion agree, a delayed polynomial of degree < order followed by taylor_shift
// gives the present v and its derivatives after the transient, the output covariance on white
// noise is the Lyapunov equation's, and on a sine the output is the filter's transfer function
// at z = e^{j omega h}; its steady-state gain and covariance are those of the Riccati equation
// solved in 50 digits, element by element.
#include <Eigen/Dense>
#include <algorithm>
#include <boost/multiprecision/cpp_bin_float.hpp>
#include <boost/multiprecision/eigen.hpp>
#include <cmath>
#include <complex>

#include "support.hpp"

namespace blockflow::test {
namespace {

constexpr double kDt = 0.01;

/// src -> (delay) -> kalman (params) -> memory_sink "sink" (and taylor_shift "shift" by delta).
std::unique_ptr<Diagram> kalman_graph(json src, json params, double t_end, double delta = 0) {
  json blocks = {{"src", src},
                 {"kf", {{"type", "kalman_differentiator"}, {"params", params}}},
                 {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"x", "present"}}}}}}};
  json conns = json::array({{{"from", "kf.x"}, {"to", "sink.x"}}});
  if (delta > 0) {
    blocks["delay"] = {{"type", "transport_delay"}, {"params", {{"delay", delta}}}};
    conns.push_back({{"from", "src.y"}, {"to", "delay.u"}});
    conns.push_back({{"from", "delay.y"}, {"to", "kf.u"}});
  } else {
    conns.push_back({{"from", "src.y"}, {"to", "kf.u"}});
  }
  blocks["shift"] = {{"type", "taylor_shift"}, {"params", {{"delta", delta}}}};
  conns.push_back({{"from", "kf.x"}, {"to", "shift.u"}});
  conns.push_back({{"from", "shift.y"}, {"to", "sink.present"}});
  return build(graph({{"t_end", t_end}, {"dt", kDt}}, blocks, conns), {}, with_plugins());
}

/// The steady-state filter a run reports: K and P.
struct Filter {
  Eigen::VectorXd K;
  Eigen::MatrixXd P;
};
Filter reported(const RunSummary& s) {
  const auto it = std::find_if(s.reports.begin(), s.reports.end(),
                               [](const auto& r) { return r.first == "kf"; });
  EXPECT_NE(it, s.reports.end());
  const json& j = it->second;
  const auto n = static_cast<Eigen::Index>(j["gain"].size());
  Filter f{Eigen::VectorXd(n), Eigen::MatrixXd(n, n)};
  for (Eigen::Index i = 0; i < n; ++i) {
    f.K(i) = j["gain"][static_cast<std::size_t>(i)];
    for (Eigen::Index k = 0; k < n; ++k)
      f.P(i, k) = j["prior_covariance"][static_cast<std::size_t>(i)][static_cast<std::size_t>(k)];
  }
  return f;
}

Eigen::MatrixXd transition(Eigen::Index n, double h) {
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = i; j < n; ++j)
      A(i, j) =
          std::pow(h, static_cast<double>(j - i)) / std::tgamma(static_cast<double>(j - i + 1));
  return A;
}

const json kSine = {{"type", "sine"}, {"params", {{"omega", 2.0}}}};

TEST(Kalman, TheRiccatiSolutionIsWhereTheCovarianceRecursionConverges) {
  // The DARE's P (the eigenvector solution) satisfies its equation, and the filter with the
  // time-varying gain from P_0 = p0 I ends with the steady-state filter's estimates.
  for (const int n : {2, 3, 4}) {
    SCOPED_TRACE(n);
    const json params = {{"order", n}, {"q", 10.0}, {"r", 1e-4}};
    auto steady = kalman_graph(kSine, params, 20);
    json varying_params = params;
    varying_params["steady_state"] = false;
    auto varying = kalman_graph(kSine, varying_params, 20);
    const Filter f = reported(steady->run());
    varying->run();
    const auto N = static_cast<Eigen::Index>(n);
    const Eigen::MatrixXd A = transition(N, kDt);
    Eigen::MatrixXd Q(N, N);
    for (Eigen::Index i = 0; i < N; ++i)
      for (Eigen::Index j = 0; j < N; ++j) {
        const double a = static_cast<double>(N - 1 - i), b = static_cast<double>(N - 1 - j);
        Q(i, j) = 10.0 * std::pow(kDt, a + b + 1) /
                  (std::tgamma(a + 1) * std::tgamma(b + 1) * (a + b + 1));
      }
    const Eigen::MatrixXd& P = f.P;
    const Eigen::VectorXd c = Eigen::VectorXd::Unit(N, 0);
    const Eigen::MatrixXd residual =
        A * P * A.transpose() -
        (A * P * c) * (c.transpose() * P * A.transpose()) / (P(0, 0) + 1e-4) + Q - P;
    EXPECT_LT(residual.norm(), 1e-9 * P.norm());
    EXPECT_NEAR((f.K - P.col(0) / (P(0, 0) + 1e-4)).norm(), 0, 1e-12 * f.K.norm());
    const Recording &a = steady->recording("sink"), &b = varying->recording("sink");
    for (std::size_t i = 0; i < static_cast<std::size_t>(n); ++i)
      EXPECT_NEAR(a.at(a.rows() - 1, 1 + i), b.at(b.rows() - 1, 1 + i),
                  1e-9 * (1 + std::abs(a.at(a.rows() - 1, 1 + i))));
  }
}

TEST(Kalman, FollowedByTheShiftItGivesThePresentOfADelayedPolynomial) {
  // A polynomial of degree < order is the model's noise-free motion (exp(h J) is exact on it),
  // so the filter's error decays to 0: after the transient the estimates of v(t - Delta),
  // shifted by Delta, are the present p, p', p''.
  const double delta = 0.5, c0 = 0.3, c1 = -1, c2 = 2;
  auto d = kalman_graph({{"type", "polynomial"}, {"params", {{"coefficients", {c0, c1, c2}}}}},
                        {{"order", 3}, {"q", 1e4}, {"r", 1e-6}}, 6, delta);
  d->run();
  const Recording& r = d->recording("sink");
  std::size_t checked = 0;
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    if (t < 3) continue;
    const double p[] = {(c0 * t + c1) * t + c2, 2 * c0 * t + c1, 2 * c0};
    for (std::size_t i = 0; i < 3; ++i)
      EXPECT_NEAR(r.at(row, 4 + i), p[i], 1e-8 * (1 + std::abs(p[i]))) << "t " << t;
    ++checked;
  }
  EXPECT_GT(checked, 200u);
}

TEST(Kalman, OnASineTheOutputIsTheTransferFunction) {
  // x_k = F x_{k-1} + K u_k with F = (I - K C) A: X(z) = (I - F/z)^-1 K U(z), so for u = sin(w t)
  // the steady state is Im(H e^{j w t}), H = (I - F e^{-j w h})^-1 K.
  const double w = 2.0;
  auto d = kalman_graph(kSine, {{"order", 3}, {"q", 10.0}, {"r", 1e-4}}, 20);
  const Filter f = reported(d->run());
  const Eigen::MatrixXd A = transition(3, kDt);
  const Eigen::MatrixXd F =
      (Eigen::MatrixXd::Identity(3, 3) - f.K * Eigen::RowVectorXd::Unit(3, 0)) * A;
  const std::complex<double> z_inv = std::exp(std::complex<double>(0, -w * kDt));
  const Eigen::VectorXcd H =
      (Eigen::MatrixXcd::Identity(3, 3) - F.cast<std::complex<double>>() * z_inv)
          .lu()
          .solve(f.K.cast<std::complex<double>>());
  const Recording& r = d->recording("sink");
  for (std::size_t row = r.rows() - 200; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    for (Eigen::Index i = 0; i < 3; ++i) {
      const double expected = (H(i) * std::exp(std::complex<double>(0, w * t))).imag();
      EXPECT_NEAR(r.at(row, 1 + static_cast<std::size_t>(i)), expected,
                  1e-9 * (1 + std::abs(expected)));
    }
  }
}

TEST(Kalman, OnWhiteNoiseTheOutputCovarianceIsTheLyapunovEquations) {
  // u_k white with variance s^2: Sigma = F Sigma F^T + s^2 K K^T, solved by vectorising,
  // (I - F (x) F) vec(Sigma) = s^2 vec(K K^T). The estimates are correlated over about
  // tau = 1 / (1 - rho) samples (rho the spectral radius of F): the sample variances must lie
  // within 5 standard deviations of a variance estimate from N / tau independent samples.
  const double sigma = 0.1;
  const double steps = 300000;
  json blocks = {
      {"zero", {{"type", "constant"}, {"params", {{"value", 0}}}}},
      {"noise", {{"type", "gaussian_noise"}, {"params", {{"sigma", sigma}, {"seed", 9}}}}},
      {"kf",
       {{"type", "kalman_differentiator"}, {"params", {{"order", 2}, {"q", 100.0}, {"r", 1e-2}}}}},
      {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", steps * kDt}, {"dt", kDt}}, blocks,
                       json::array({{{"from", "zero.y"}, {"to", "noise.u"}},
                                    {{"from", "noise.y"}, {"to", "kf.u"}},
                                    {{"from", "kf.x"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  const Filter f = reported(d->run());
  const Eigen::MatrixXd A = transition(2, kDt);
  const Eigen::MatrixXd F =
      (Eigen::MatrixXd::Identity(2, 2) - f.K * Eigen::RowVectorXd::Unit(2, 0)) * A;
  Eigen::MatrixXd FF(4, 4);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j)
      FF.block(2 * i, 2 * j, 2, 2) = F(i, j) * F;  // F (x) F
  const Eigen::MatrixXd KK = sigma * sigma * f.K * f.K.transpose();
  const Eigen::VectorXd vec_sigma = (Eigen::MatrixXd::Identity(4, 4) - FF)
                                        .lu()
                                        .solve(Eigen::Map<const Eigen::VectorXd>(KK.data(), 4));
  const Eigen::Map<const Eigen::MatrixXd> Sigma(vec_sigma.data(), 2, 2);
  const double rho = F.eigenvalues().cwiseAbs().maxCoeff();
  const Recording& r = d->recording("sink");
  const std::size_t skip = 2000;
  const auto n = static_cast<double>(r.rows() - skip);
  const double tol = 5 * std::sqrt(2.0 / (n * (1 - rho)));
  for (std::size_t i = 0; i < 2; ++i) {
    double sum = 0, sq = 0;
    for (std::size_t row = skip; row < r.rows(); ++row) {
      sum += r.at(row, 1 + i);
      sq += r.at(row, 1 + i) * r.at(row, 1 + i);
    }
    const double mean = sum / n, var = sq / n - mean * mean;
    EXPECT_NEAR(var / Sigma(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i)), 1.0, tol)
        << "estimate " << i << ", tolerance " << tol;
  }
}

using Big = boost::multiprecision::number<boost::multiprecision::cpp_bin_float<50>,
                                          boost::multiprecision::et_off>;
using BigMat = Eigen::Matrix<Big, Eigen::Dynamic, Eigen::Dynamic>;

/// The filter DARE's P for the chain of n states sampled every h (q, r), in 50 digits and in
/// the model's own coordinates: the doubling iteration for the control DARE of (A^T, e_1):
///   W = I + G H,  A <- A W^-1 A,  G <- G + A W^-1 G A^T,  H <- H + A^T H W^-1 A,
/// from A = exp(h J)^T, G = e_1 e_1^T / r, H = Q, until H no longer changes in 45 digits.
/// Also returns the Riccati equation's residual relative to P, for the reference's own check.
BigMat reference_dare(Eigen::Index n, double h_, double q_, double r_, Big* residual) {
  const Big h = h_, q = q_, r = r_;
  auto factorial = [](Eigen::Index k) {
    Big f = 1;
    for (Eigen::Index m = 2; m <= k; ++m)
      f *= m;
    return f;
  };
  BigMat A = BigMat::Zero(n, n), Q(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) {
      if (j >= i) A(i, j) = pow(h, static_cast<int>(j - i)) / factorial(j - i);
      const Eigen::Index a = n - 1 - i, b = n - 1 - j;
      Q(i, j) =
          q * pow(h, static_cast<int>(a + b + 1)) / (factorial(a) * factorial(b) * (a + b + 1));
    }
  BigMat Ak = A.transpose(), G = BigMat::Zero(n, n), H = Q;
  G(0, 0) = 1 / r;
  const BigMat I = BigMat::Identity(n, n);
  for (int k = 0; k < 200; ++k) {
    const Eigen::PartialPivLU<BigMat> lu(I + G * H);
    const BigMat WiA = lu.solve(Ak), WiG = lu.solve(G);
    const BigMat dH = Ak.transpose() * H * WiA;
    G += Ak * WiG * Ak.transpose();
    Ak = Ak * WiA;
    H += dH;
    if ((dH.array().abs() <= Big("1e-45") * H.array().abs()).all()) break;
  }
  const BigMat c = BigMat::Identity(n, 1);
  const BigMat PAt = H * A.transpose();
  const BigMat R = A * PAt - (PAt.transpose() * c) * (c.transpose() * PAt) / (H(0, 0) + r) + Q - H;
  *residual = 0;
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j)
      *residual = std::max(*residual, Big(abs(R(i, j)) / abs(H(i, j))));
  return H;
}

TEST(Kalman, TheSteadyStateFilterIsTheRiccatiSolutionToEveryElement) {
  // Orders 2-8, sample periods 1e-5 .. 1, q / r 1e-8 .. 1e8 (and the case of the issue: period
  // 1e-4, q = 0.01, r = 1e-8): every element of K and P within 1e-8 relative of the solution in
  // 50 digits. Short periods and small q / r put the closed-loop poles within 1e-5 of 1 and
  // spread P's elements over h^(2 order - 2).
  struct Case {
    int n;
    double h, q, r;
  };
  std::vector<Case> cases = {{4, 1e-4, 0.01, 1e-8}, {6, 1e-4, 0.01, 1e-8}, {8, 1e-4, 0.01, 1e-8}};
  for (int n = 2; n <= 8; ++n)
    for (const double h : {1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0})
      for (const double ratio : {1e-8, 1e-4, 1.0, 1e4, 1e8})
        cases.push_back({n, h, ratio * 1e-3, 1e-3});
  double worst = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE("order " + std::to_string(c.n) + ", period " + Params::show(c.h) + ", q " +
                 Params::show(c.q) + ", r " + Params::show(c.r));
    json blocks = {
        {"src", kSine},
        {"kf",
         {{"type", "kalman_differentiator"}, {"params", {{"order", c.n}, {"q", c.q}, {"r", c.r}}}}},
        {"sink", {{"type", "memory_sink"}}}};
    auto d = build(graph({{"t_end", 2 * c.h}, {"dt", c.h}}, blocks,
                         json::array({{{"from", "src.y"}, {"to", "kf.u"}},
                                      {{"from", "kf.x"}, {"to", "sink.u"}}})),
                   {}, with_plugins());
    const Filter f = reported(d->run());
    const auto n = static_cast<Eigen::Index>(c.n);
    Big residual;
    const BigMat P = reference_dare(n, c.h, c.q, c.r, &residual);
    ASSERT_LT(residual, Big("1e-40")) << "the reference solves its equation";
    for (Eigen::Index i = 0; i < n; ++i) {
      const Big K = P(i, 0) / (P(0, 0) + Big(c.r));
      const double eK = static_cast<double>(abs(Big(f.K(i)) - K) / K);
      EXPECT_LT(eK, 1e-8) << "K_" << i;
      worst = std::max(worst, eK);
      for (Eigen::Index j = 0; j < n; ++j) {
        const double eP = static_cast<double>(abs(Big(f.P(i, j)) - P(i, j)) / abs(P(i, j)));
        EXPECT_LT(eP, 1e-8) << "P_" << i << j;
        EXPECT_EQ(f.P(i, j), f.P(j, i)) << "P is symmetric";
        worst = std::max(worst, eP);
      }
    }
  }
  RecordProperty("worst_relative_error", Params::show(worst));
  std::printf("worst relative error of K and P: %.3g\n", worst);
}

TEST(Kalman, BadParametersAreOneLineNamingThem) {
  auto error = [](json params, double dt = 0.01) {
    json blocks = {{"src", {{"type", "sine"}}},
                   {"kf", {{"type", "kalman_differentiator"}, {"params", params}}},
                   {"sink", {{"type", "memory_sink"}}}};
    return error_of(graph({{"t_end", 10 * dt}, {"dt", dt}}, blocks,
                          json::array({{{"from", "src.y"}, {"to", "kf.u"}},
                                       {{"from", "kf.x"}, {"to", "sink.u"}}})),
                    with_plugins());
  };
  expect_error(error({{"r", 0}}), "/blocks/kf/params/r", "must be > 0");
  expect_error(error({{"order", 9}}), "/blocks/kf/params/order", "");
  expect_error(error({{"period", 0.015}}), "/blocks/kf/params/period",
               "is not a whole number of steps of dt (0.01)");
  // Coefficients that overflow a double: the run would be NaN from its first sample.
  expect_error(error({{"q", 1e300}, {"period", 1e4}, {"steady_state", false}}),
               "/blocks/kf/params/q", "gives a process noise covariance that overflows a double");
  expect_error(error({{"order", 8}}, 1e50), "/blocks/kf/params/period",
               "gives a transition exp(period J) that overflows a double");
}

}  // namespace
}  // namespace blockflow::test
