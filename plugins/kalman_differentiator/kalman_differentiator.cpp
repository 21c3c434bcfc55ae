// kalman_differentiator: the discrete Kalman filter for v and its derivatives modelled as an
// integrator chain of `order` states driven by white noise of intensity q in the highest
// derivative, measured with variance r every `period` h:
//   x_{k+1} = A x_k + w_k,  A = exp(h J) (A_ij = h^(j-i)/(j-i)!, J the chain's shift),
//   Q_ij = q h^(2n-1-i-j) / ((n-1-i)! (n-1-j)! (2n-1-i-j))   (0-based, the exact discretisation),
//   u_k = C x_k + e_k,  C = (1, 0, ..., 0),  var e_k = r.
// At each sample the filter updates x = x_prior + K (u - C x_prior) with the gain of the
// prior covariance P: steady_state: true takes the P of the discrete algebraic Riccati equation
//   P = A P A^T - A P C^T (C P C^T + r)^-1 C P A^T + Q,
// found from the stable invariant subspace of its symplectic matrix (Eigen's eigen-solver, the
// method of Pappas, Laub and Sandell 1980); steady_state: false runs the covariance recursion
// from P_0 = p0 I. Between samples the estimate is the model's prediction exp((t - t_k) J) x_k.
// Its estimates are of v(t - Delta) and its derivatives; taylor_shift of them is the Kalman
// predictor of the present.
#include <Eigen/Dense>
#include <array>
#include <cmath>
#include <complex>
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

/// The prior covariance P of the filter DARE for (A, C = e_1, Q, r): the control DARE of
/// (A^T, C^T), X = U2 U1^-1 from the eigenvectors [U1; U2] of the n stable eigenvalues of
///   Z = [[F + G F^-T Q, -G F^-T], [-F^-T Q, F^-T]],  F = A^T, G = C^T C / r.
/// Empty when there are not n stable eigenvalues or U1 is singular.
Eigen::MatrixXd filter_dare(const Eigen::MatrixXd& A, const Eigen::MatrixXd& Q, double r) {
  const Eigen::Index n = A.rows();
  const Eigen::MatrixXd F = A.transpose();
  const Eigen::MatrixXd Fit = F.inverse().transpose();  // F^-T
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(n, n);
  G(0, 0) = 1 / r;
  Eigen::MatrixXd Z(2 * n, 2 * n);
  Z << F + G * Fit * Q, -G * Fit, -Fit * Q, Fit;
  const Eigen::EigenSolver<Eigen::MatrixXd> es(Z);
  if (es.info() != Eigen::Success) return {};
  Eigen::MatrixXcd U(2 * n, n);
  Eigen::Index found = 0;
  for (Eigen::Index k = 0; k < 2 * n && found <= n; ++k)
    if (std::abs(es.eigenvalues()(k)) < 1) {
      if (found == n) return {};
      U.col(found++) = es.eigenvectors().col(k);
    }
  if (found != n) return {};
  const Eigen::MatrixXcd U1 = U.topRows(n), U2 = U.bottomRows(n);
  const Eigen::PartialPivLU<Eigen::MatrixXcd> lu(U1.transpose());
  const Eigen::MatrixXd X = lu.solve(U2.transpose()).transpose().real();  // U2 U1^-1
  if (!X.allFinite()) return {};
  return (X + X.transpose()) / 2;
}

class KalmanDifferentiator : public Block {
 public:
  explicit KalmanDifferentiator(const Params& p)
      : params_(p),
        n_(static_cast<std::size_t>(p.integer("order", 1, kMax))),
        q_(p.positive("q")),
        r_(p.positive("r")),
        period_(p.non_negative("period")),
        steady_(p.boolean("steady_state")),
        p0_(p.positive("p0")) {
    set_output_width(0, static_cast<int>(n_));
    declare_update();
  }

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
            {"gain", std::vector<double>(K_.data(), K_.data() + K_.size())},
            {"prior_covariance", P}};
  }

 protected:
  void do_configure(const Configuration& c) override {
    clock_.configure(params_, period_, *c.build);
    const double h = clock_.period();
    const auto n = static_cast<Eigen::Index>(n_);
    A_ = transition(n_, h);
    Q_ = process_noise(n_, q_, h);
    if (steady_) {
      const Eigen::MatrixXd P = filter_dare(A_, Q_, r_);
      if (P.size() == 0)
        params_.fail("q", "gives no stabilising solution of the Riccati equation at q / r = " +
                              Params::show(q_ / r_) + " and period " + Params::show(h) +
                              " (try a q / r nearer 1 / period^(2 order - 1))");
      P_ = P;
      set_gain();
    }
    x_ = Col::Zero(n);
    prior_ = Col::Zero(n);
    y_ = Col::Zero(n);
  }

  void do_initialize(double, Vec) override {
    const auto n = static_cast<Eigen::Index>(n_);
    x_.setZero();
    clock_.restart();
    if (!steady_) {
      P_ = p0_ * Mat::Identity(n, n);  // the prior covariance of the first sample
      set_gain();
    }
  }

  void do_outputs(double t, ConstVec, Inputs u, Outputs y) override {
    double* out = y[0].data();
    if (clock_.due(t)) {  // this sample's measurement update, from the input (feedthrough)
      measure(u[0][0]);
      std::copy(y_.data(), y_.data() + n_, out);
      return;
    }
    // Between samples: the model's prediction from the last one, exp((t - t_k) J) x_k.
    differentiator::taylor_predict(clock_.since_last(t), x_.data(), out, n_);
  }

  void do_update(double t, ConstVec, Inputs u) override {
    if (!clock_.due(t)) return;
    measure(u[0][0]);
    x_ = y_;
    clock_.advance();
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
  double p0_;
  differentiator::SampleClock clock_;
  Mat A_, Q_, P_;  // the transition, the noise, the prior covariance of the next sample
  Col K_;          // the gain of the next sample
  Col x_, prior_, y_;
};

void register_blocks(Registry& r) {
  r.add({.name = "kalman_differentiator",
         .doc = "Kalman filter for v, v', ..., v^(order-1) as an integrator chain driven by white "
                "noise of intensity q in the highest derivative, measured with variance r every "
                "`period`; steady_state: the gain of the discrete Riccati equation.",
         .params = {{"order", 3, "the number of states and estimates (1..8)"},
                    {"q", 1.0,
                     "intensity of the white noise in v^(order), (unit of v)^2 s^(1-2 order)"},
                    {"r", 1e-6, "variance of the measurement noise, (unit of v)^2"},
                    differentiator::period_param(),
                    {"steady_state", true,
                     "true: the constant gain of the DARE; false: the time-varying gain from p0"},
                    {"p0", 1e6, "with steady_state false: the first prior covariance, p0 I"}},
         .inputs = {{"u", "1", "the measured signal v (at t - Delta)"}},
         .outputs = {{"x", "order", "estimates of v, v', ..., v^(order-1)"}},
         .factory = [](const Params& p) { return make_block<KalmanDifferentiator>(p); }});
}

}  // namespace
}  // namespace blockflow::estimators

BLOCKFLOW_PLUGIN(blockflow::estimators::register_blocks)
