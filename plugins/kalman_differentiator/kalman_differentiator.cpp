// kalman_differentiator: the discrete Kalman filter for v and its derivatives modelled as an
// integrator chain of `order` states driven by white noise of intensity q in the highest
// derivative, measured with variance r every `period` h:
//   x_{k+1} = A x_k + w_k,  A = exp(h J) (A_ij = h^(j-i)/(j-i)!, J the chain's shift),
//   Q_ij = q h^(2n-1-i-j) / ((n-1-i)! (n-1-j)! (2n-1-i-j))   (0-based, the exact discretisation),
//   u_k = C x_k + e_k,  C = (1, 0, ..., 0),  var e_k = r.
// At each sample the filter updates x = x_prior + K (u - C x_prior) with the gain of the
// prior covariance P: steady_state: true takes the P of the discrete algebraic Riccati equation
//   P = A P A^T - A P C^T (C P C^T + r)^-1 C P A^T + Q,
// found by a structured doubling algorithm in the coordinates that make it well conditioned
// (steady_state below); steady_state: false runs the covariance recursion
// from P_0 = p0 I. Between samples the estimate is the model's prediction exp((t - t_k) J) x_k.
// Its estimates are of v(t - Delta) and its derivatives; taylor_shift of them is the Kalman
// predictor of the present.
#include <Eigen/Dense>
#include <array>
#include <cmath>
#include <optional>
#include <vector>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/differentiator/sampling.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::estimators {
namespace {

constexpr int kMax = differentiator::kMaxEstimates;
using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMax, kMax>;
using Col = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMax, 1>;

/// A = exp(h J): upper triangular Toeplitz with h^m / m!.
Mat transition(std::size_t n, double h) {
  const std::vector<double> c = differentiator::taylor_coefficients(h, n);
  Mat A = Mat::Zero(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i; j < n; ++j)
      A(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = c[j - i];
  return A;
}

/// The covariance over one period of white noise of intensity q in the chain's last state.
Mat process_noise(std::size_t n, double q, double h) {
  Mat Q(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      const auto a = static_cast<double>(n - 1 - i), b = static_cast<double>(n - 1 - j);
      Q(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
          q * std::pow(h, a + b + 1) / (std::tgamma(a + 1) * std::tgamma(b + 1) * (a + b + 1));
    }
  return Q;
}

/// The steady-state filter: the prior covariance P of the filter DARE for (A, C = e_1, Q, r)
/// and its gain K = P C^T / (C P C^T + r).
struct SteadyState {
  Mat P;
  Col K;
};

/// The steady-state filter of the chain of n states sampled every h, or nothing when the
/// doubling does not converge. Made in scaled coordinates, where it is well conditioned:
/// with w = (q h^(2n-1) / r)^(1/(2n)), the filter's bandwidth times h, and z = M x,
/// M = diag((h / w)^i), the problem is
///   A' = M A M^-1 = exp(w J),  Q' = M Q M / r: Q'_ij = w^(2n-i-j) / ((n-1-i)! (n-1-j)!
///   (2n-1-i-j)), r' = 1,  C' = C M^-1 = C,
/// whose solution P' has entries of one size and closed-loop poles at distance ~ w from 1, and
///   P_ij = r (w / h)^(i+j) P'_ij,  K_i = (w / h)^i P'_i0 / (P'_00 + 1).
/// (Unscaled, the entries of P span h^(2n-2) and the poles cluster at 1: an eigenvector method
/// loses up to half the digits.) P' is found by the structured doubling algorithm for the
/// control DARE of (A'^T, C'^T), in long double:
///   W = I + G_k H_k,  A_k+1 = A_k W^-1 A_k,  G_k+1 = G_k + A_k W^-1 G_k A_k^T,
///   H_k+1 = H_k + A_k^T H_k W^-1 A_k,  A_0 = A'^T, G_0 = C'^T C' / r', H_0 = Q',
/// H_k -> P' quadratically (the error after k steps is of the order of rho^(2^(k+1)), rho the
/// closed-loop spectral radius), each step a sum of positive semidefinite terms.
std::optional<SteadyState> steady_state(std::size_t n, double q, double r, double h) {
  using Real = long double;
  using RMat = Eigen::Matrix<Real, Eigen::Dynamic, Eigen::Dynamic, 0, kMax, kMax>;
  const auto N = static_cast<Eigen::Index>(n);
  const Real nn = static_cast<Real>(n);
  const Real w = std::exp((std::log(static_cast<Real>(q)) - std::log(static_cast<Real>(r)) +
                           (2 * nn - 1) * std::log(static_cast<Real>(h))) /
                          (2 * nn));
  if (!(w > 0) || !std::isfinite(w)) return std::nullopt;
  std::array<Real, 2 * kMax> factorial{1};
  for (std::size_t m = 1; m < factorial.size(); ++m)
    factorial[m] = factorial[m - 1] * static_cast<Real>(m);
  RMat Ak = RMat::Zero(N, N), G = RMat::Zero(N, N), H(N, N);
  for (Eigen::Index i = 0; i < N; ++i)
    for (Eigen::Index j = 0; j < N; ++j) {
      const Eigen::Index a = N - 1 - i, b = N - 1 - j;
      if (j <= i) Ak(i, j) = std::pow(w, static_cast<Real>(i - j)) / factorial[i - j];  // A'^T
      H(i, j) = std::pow(w, static_cast<Real>(a + b + 2)) /
                (factorial[a] * factorial[b] * static_cast<Real>(a + b + 1));
    }
  G(0, 0) = 1;
  const RMat I = RMat::Identity(N, N);
  bool converged = false;
  for (int k = 0; k < 100 && !converged; ++k) {
    const Eigen::PartialPivLU<RMat> lu(I + G * H);
    const RMat WiA = lu.solve(Ak);  // W^-1 A_k
    const RMat WiG = lu.solve(G);   // W^-1 G_k
    const RMat dH = Ak.transpose() * H * WiA;
    G += Ak * WiG * Ak.transpose();
    Ak = Ak * WiA;
    converged = (dH.array().abs() <= 8 * Eigen::NumTraits<Real>::epsilon() * H.array().abs()).all();
    H += dH;
    if (!H.allFinite()) return std::nullopt;
  }
  if (!converged) return std::nullopt;
  const RMat P = (H + H.transpose()) / 2;  // symmetric to rounding; exactly, from here
  SteadyState s{Mat(N, N), Col(N)};
  const Real bandwidth = w / static_cast<Real>(h);  // w / h, 1/s
  for (Eigen::Index i = 0; i < N; ++i) {
    s.K(i) =
        static_cast<double>(std::pow(bandwidth, static_cast<Real>(i)) * P(i, 0) / (P(0, 0) + 1));
    for (Eigen::Index j = 0; j < N; ++j)
      s.P(i, j) = static_cast<double>(static_cast<Real>(r) *
                                      std::pow(bandwidth, static_cast<Real>(i + j)) * P(i, j));
  }
  if (!s.P.allFinite() || !s.K.allFinite()) return std::nullopt;
  return s;
}

class KalmanDifferentiator : public Block, public Reporter {
 public:
  explicit KalmanDifferentiator(const Params& p)
      : params_(p),
        n_(p.count("order")),
        q_(p.number("q")),
        r_(p.number("r")),
        period_(p.number("period")),
        steady_(p.boolean("steady_state")),
        p0_(p.number("p0")) {}

  /// The steady-state filter, for the run's summary: its gain K and prior covariance P.
  json summary() const override {
    if (!steady_) return nullptr;
    json P = json::array();
    for (Eigen::Index i = 0; i < P_.rows(); ++i) {
      json row = json::array();
      for (Eigen::Index j = 0; j < P_.cols(); ++j)
        row.push_back(P_(i, j));
      P.push_back(row);
    }
    return {{"type", "kalman_differentiator"},
            {"period", clock_.period()},
            {"measurements", measurements_},  // one per sample: the runtime's clock
            {"gain", std::vector<double>(K_.data(), K_.data() + K_.size())},
            {"prior_covariance", P}};
  }

 protected:
  void do_configure(const Configuration& c) override {
    std::string fixed_only;
    declare_periodic_update(
        clock_.configure(period_, *c.build, fixed_only, /*before_outputs=*/true));
    if (!fixed_only.empty()) require_fixed_step(fixed_only);
    const double h = clock_.period();
    const auto n = static_cast<Eigen::Index>(n_);
    A_ = transition(n_, h);
    Q_ = process_noise(n_, q_, h);
    if (!A_.allFinite())
      params_.fail("period",
                   "gives a transition exp(period J) that overflows a double at "
                   "period " +
                       Params::show(h) + " and order " + std::to_string(n_));
    if (!Q_.allFinite())
      params_.fail("q", "gives a process noise covariance that overflows a double at q = " +
                            Params::show(q_) + " and period " + Params::show(h));
    if (steady_) {
      const std::optional<SteadyState> s = steady_state(n_, q_, r_, h);
      if (!s)
        params_.fail("q", "gives a steady-state filter that overflows a double at q / r = " +
                              Params::show(q_ / r_) + " and period " + Params::show(h) +
                              " (try a q / r nearer 1 / period^(2 order - 1))");
      P_ = s->P;
      K_ = s->K;
    }
    x_ = Col::Zero(n);
    prior_ = Col::Zero(n);
    y_ = Col::Zero(n);
  }

  void do_initialize(double, Vec) override {
    const auto n = static_cast<Eigen::Index>(n_);
    x_.setZero();
    clock_.restart();
    measurements_ = 0;
    if (!steady_) {
      P_ = p0_ * Mat::Identity(n, n);  // the prior covariance of the first sample
      set_gain();
    }
  }

  // At a sample the runtime has made the update (the measurement) just before: the estimate
  // there is x_. Between samples: the model's prediction from the last one, exp((t - t_k) J) x_k.
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    double* out = y[0].data();
    if (clock_.at_last(t)) {
      std::copy(x_.data(), x_.data() + n_, out);
      return;
    }
    differentiator::taylor_predict(clock_.since_last(t), x_.data(), out, n_);
  }

  // The measurement update of the sample at t, once per sample (the runtime's clock).
  void do_update(double, ConstVec, Inputs u) override {
    measure(u[0][0]);
    x_ = y_;
    clock_.advance();
    ++measurements_;
    if (!steady_) {  // the covariance after this measurement, then the next sample's prior
      const auto n = static_cast<Eigen::Index>(n_);
      const Mat after = (Mat::Identity(n, n) - K_ * Col::Unit(n, 0).transpose()) * P_;
      P_ = A_ * after * A_.transpose() + Q_;
      set_gain();
    }
  }

 private:
  /// y_ = the estimate after measuring u at the next sample.
  void measure(double u) {
    prior_ = clock_.next() == 0 ? x_ : Col(A_ * x_);  // the first sample has no model step
    y_ = prior_ + K_ * (u - prior_(0));
  }
  /// The gain of the next sample from its prior covariance P_.
  void set_gain() { K_ = P_.col(0) / (P_(0, 0) + r_); }

  Params params_;
  std::size_t n_;
  double q_, r_, period_;
  bool steady_;
  std::int64_t measurements_ = 0;  // measurement updates in this run
  double p0_;
  differentiator::SampleClock clock_;
  Mat A_, Q_, P_;  // the transition, the noise, the prior covariance of the next sample
  Col K_;          // the gain of the next sample
  Col x_, prior_, y_;
};

void register_blocks(Registry& r) {
  r.add<KalmanDifferentiator>(
      {.name = "kalman_differentiator",
       .doc = "Kalman filter for v, v', ..., v^(order-1) as an integrator chain driven by white "
              "noise of intensity q in the highest derivative, measured with variance r every "
              "`period`; steady_state: the gain of the discrete Riccati equation.",
       .params = {differentiator::order_param(3, 1, kMax, "the number of states and estimates"),
                  param::number("q", 1.0,
                                "intensity of the white noise in v^(order), (unit of v)^2 "
                                "s^(1-2 order)",
                                kPositive),
                  param::number("r", 1e-6, "variance of the measurement noise, (unit of v)^2",
                                kPositive),
                  differentiator::period_param(),
                  param::boolean("steady_state", true,
                                 "true: the constant gain of the DARE; false: the time-varying "
                                 "gain from p0"),
                  param::number("p0", 1e6,
                                "with steady_state false: the first prior covariance, p0 I",
                                kPositive)},
       .inputs = {differentiator::measured_input(true)},
       .outputs = {differentiator::estimates_output("")}});
}

}  // namespace
}  // namespace blockflow::estimators

BLOCKFLOW_PLUGIN(blockflow::estimators::register_blocks)
