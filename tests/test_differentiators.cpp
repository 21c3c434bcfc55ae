// The two differentiator plugins against the mathematics of the paper: the gains of eq. (21),
// the closed-form steady-state responses of the proof of Theorem 1 (eqs. 8, 11-12 at s = j*omega)
// across orders, delays and frequencies, and exact invariants between the two blocks.
#include <cmath>
#include <complex>
#include <numbers>
#include <random>

#include "blockflow/differentiator/chain.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

using differentiator::chain_response;
using differentiator::ShiftedGains;
using cplx = std::complex<double>;

json sine_into(const std::string& type, json diff_params, double delta, double omega, double t_end,
               double dt) {
  const std::string out = type == "two_step_differentiator" ? "stage2" : "x";
  json blocks = {{"src", {{"type", "sine"}, {"params", {{"omega", omega}}}}},
                 {"delay", {{"type", "transport_delay"}, {"params", {{"delay", delta}}}}},
                 {"diff", {{"type", type}, {"params", diff_params}}},
                 {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"est"}}}}}}};
  return graph({{"t_end", t_end}, {"dt", dt}}, blocks,
               json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                            {{"from", "delay.y"}, {"to", "diff.u"}},
                            {{"from", "diff." + out}, {"to", "sink.est"}}}));
}

// ---- gains -------------------------------------------------------------------------------------

TEST(Gains, ShiftedGainsAreEquation21ForOrder4) {
  const std::vector<double> k = {4, 6, 4, 1};
  const double R = 7.5, D = 0.5;
  const auto g = ShiftedGains(k, D).evaluate(R);
  const double e1 = R, e2 = R * R, e3 = e2 * R, e4 = e3 * R;  // 1/eps^i
  EXPECT_NEAR(g[0], k[0] * e1 + k[1] * e2 * D + k[2] * e3 * D * D / 2 + k[3] * e4 * D * D * D / 6,
              1e-9 * g[0]);
  EXPECT_NEAR(g[1], k[1] * e2 + k[2] * e3 * D + k[3] * e4 * D * D / 2, 1e-9 * g[1]);
  EXPECT_NEAR(g[2], k[2] * e3 + k[3] * e4 * D, 1e-9 * g[2]);
  EXPECT_NEAR(g[3], k[3] * e4, 1e-9 * g[3]);
}

TEST(Gains, ZeroShiftGivesTheHighGainGainsOfEquation1) {
  const std::vector<double> k = {5, 10, 10, 5, 1};
  const auto g = ShiftedGains(k, 0.0).evaluate(3.0);
  for (std::size_t i = 0; i < k.size(); ++i)
    EXPECT_DOUBLE_EQ(g[i], k[i] * std::pow(3.0, static_cast<double>(i + 1)));
}

TEST(Gains, ZeroRIsAllowedAndGivesZeroGains) {
  for (double g : ShiftedGains({4, 6, 4, 1}, 0.5).evaluate(0.0))
    EXPECT_EQ(g, 0.0);
}

TEST(Gains, ScheduleIsEquation16) {
  differentiator::GainSchedule R{.R0 = 100, .p = 7, .t_max = 1, .scheduled = true};
  EXPECT_EQ(R(0.0), 0.0);
  EXPECT_DOUBLE_EQ(R(0.5), 100 * std::pow(0.5, 7));
  EXPECT_DOUBLE_EQ(R(1.0), 100.0);
  EXPECT_DOUBLE_EQ(R(3.0), 100.0);
}

TEST(Gains, DefaultKIsBinomial) {
  EXPECT_EQ(differentiator::binomial_gains(4), (std::vector<double>{4, 6, 4, 1}));
  EXPECT_EQ(differentiator::binomial_gains(1), (std::vector<double>{1}));
  for (auto r : polynomial_roots(differentiator::binomial_gains(6)))
    EXPECT_NEAR(std::abs(r + 1.0), 0.0, 0.1);  // a 6-fold root at -1, perturbed by round-off
}

/// s^n + k_1 s^(n-1) + ... + k_n with the given roots, multiplied out in doubles.
std::vector<double> monic_with_roots(const std::vector<std::complex<double>>& roots) {
  std::vector<std::complex<double>> c = {1.0};
  for (auto r : roots) {
    c.push_back(0.0);
    for (std::size_t i = c.size() - 1; i > 0; --i)
      c[i] -= r * c[i - 1];
  }
  std::vector<double> k;
  for (std::size_t i = 1; i < c.size(); ++i)
    k.push_back(c[i].real());
  return k;
}

// The Hurwitz test is exact: roots on the imaginary axis are refused however the eigenvalues
// round, and a tight stable cluster, whose computed eigenvalues cross the axis, is accepted.
TEST(Gains, HurwitzTestIsExact) {
  using differentiator::is_hurwitz;
  for (int n = 1; n <= differentiator::kMaxOrder; ++n)
    EXPECT_TRUE(is_hurwitz(differentiator::binomial_gains(n))) << n;
  EXPECT_TRUE(is_hurwitz({2, 1}));      // (s + 1)^2
  EXPECT_FALSE(is_hurwitz({1, 1, 1}));  // (s + 1)(s^2 + 1): roots +-i
  EXPECT_FALSE(is_hurwitz({1, 9, 9}));  // (s + 1)(s^2 + 9): roots +-3i
  EXPECT_FALSE(is_hurwitz({0, 1}));     // s^2 + 1
  EXPECT_FALSE(is_hurwitz({1, 0}));     // a root at 0
  EXPECT_FALSE(is_hurwitz({1, -2}));    // a root at 1
  EXPECT_FALSE(is_hurwitz({1, 1, 1, 0.5}));
  EXPECT_FALSE(is_hurwitz({std::nan(""), 1}));
  // (s + 0.01)^12: the companion matrix's eigenvalues scatter to Re = +0.0015.
  std::vector<double> cluster = differentiator::binomial_gains(12);
  for (std::size_t i = 0; i < cluster.size(); ++i)
    cluster[i] *= std::pow(0.01, static_cast<double>(i + 1));
  EXPECT_TRUE(is_hurwitz(cluster));
  // Against the roots themselves, over orders: roots at least 0.05 from the axis on either
  // side, so that rounding the coefficients cannot move one across it.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> re(0.05, 2), im(0.05, 2);
  for (int trial = 0; trial < 400; ++trial) {
    const int n = 1 + trial % 8;
    const bool stable = trial % 3 != 0;
    std::vector<std::complex<double>> roots;
    while (static_cast<int>(roots.size()) < n) {
      if (n - roots.size() >= 2 && rng() % 2 == 0) {  // a complex pair
        const std::complex<double> r(-re(rng), im(rng));
        roots.push_back(r);
        roots.push_back(std::conj(r));
      } else {
        roots.push_back(-re(rng));
      }
    }
    if (!stable) {  // the last root (with its conjugate) into the right half-plane
      roots.back() = {-roots.back().real(), roots.back().imag()};
      if (roots.back().imag() != 0) roots[n - 2] = std::conj(roots.back());
    }
    EXPECT_EQ(is_hurwitz(monic_with_roots(roots)), stable) << "trial " << trial;
  }
}

// ---- closed-form steady state ------------------------------------------------------------------

struct Case {
  int order;
  double delta, omega;
};

class SteadyState : public testing::TestWithParam<Case> {};

TEST_P(SteadyState, MatchesTheTransferFunctions) {
  const auto [n, delta, omega] = GetParam();
  // The error e = v(t - Delta) - x_1 has size (omega/R)^n and is a difference of O(1) numbers:
  // R = 10 omega keeps it far above round-off up to n = 8. Poles at -R: after R t = 60 the
  // transient is below 1e-15. At R dt = 0.005 the RK4 error and the round-off in e are each a
  // few 1e-6 of the estimate at n = 8 (both measured by refining dt), hence the 1e-5 tolerance.
  const double R = 10 * omega;
  const double period = 2 * std::numbers::pi / omega;
  const double dt = 0.005 / R, t_from = 60 / R;
  const double t_end = std::ceil((t_from + 2 * period) / dt) * dt;
  const std::vector<double> k = differentiator::binomial_gains(n);
  const std::vector<double> l = ShiftedGains(k, 0.0).evaluate(R);
  const std::vector<double> c = ShiftedGains(k, delta).evaluate(R);
  const cplx s(0, omega), lag = std::exp(-s * delta);

  for (const std::string type : {"high_gain_differentiator", "two_step_differentiator"}) {
    json p = {{"order", n}, {"R", R}};
    if (type == "two_step_differentiator") p["delta"] = delta;
    auto d = build(sine_into(type, p, delta, omega, t_end, dt), {}, with_plugins());
    d->run();
    const Recording& rec = d->recording("sink");
    const auto& g = type == "two_step_differentiator" ? c : l;
    for (int i = 0; i < n; ++i) {
      const cplx want = chain_response(g, l, static_cast<std::size_t>(i), s) * lag;
      const cplx got = fit_phasor(rec, static_cast<std::size_t>(i) + 1, omega, t_from);
      EXPECT_LT(std::abs(got - want), 1e-5 * std::max(1.0, std::abs(want)))
          << type << " x" << i + 1 << ": got " << got << ", closed form " << want;
    }
  }
}

std::vector<Case> cases() {
  std::vector<Case> out;
  for (int n : {1, 2, 3, 4, 6, 8})
    for (double delta : {0.1, 0.5})
      for (double omega : {0.5, 2.0})
        out.push_back({n, delta, omega});
  return out;
}

INSTANTIATE_TEST_SUITE_P(OrdersDelaysFrequencies, SteadyState, testing::ValuesIn(cases()),
                         [](const auto& info) {
                           const Case& c = info.param;
                           return "n" + std::to_string(c.order) + "_delta" +
                                  std::to_string(static_cast<int>(c.delta * 10)) + "_omega" +
                                  std::to_string(static_cast<int>(c.omega * 10));
                         });

/// rk4 at the paper's dt on a chain its steps cannot follow (order 6, R = 1000: the error of x_6
/// grows as R^6 dt^4) says so, naming the block, the state and a step that would do; at the
/// paper's own setting (order 4, R = 100) it says nothing.
TEST(StiffChain, Rk4WarnsWhereItsStepIsTooLongAndOnlyThere) {
  json bad = sine_into("two_step_differentiator", {{"order", 6}, {"R", 1000}, {"delta", 0.5}}, 0.5,
                       1, 20, 1.25e-4);
  bad["blocks"]["sink"]["params"]["every"] = 80;
  const RunSummary warned = build(bad, {}, with_plugins())->run();
  EXPECT_GT(warned.accuracy.error_estimate, 1e-3);
  EXPECT_EQ(warned.accuracy.worst_block, "diff");
  EXPECT_EQ(warned.accuracy.worst_state, 5u);
  EXPECT_THAT(warned.accuracy_warning,
              testing::HasSubstr("block 'diff' (two_step_differentiator) state 5"));
  EXPECT_LT(warned.accuracy.suggested_dt, 1.25e-4);
  // Order 8 at R = 100: x_8 settles at an amplitude of 21 where it should be 1, after a peak of
  // far more at the start; the estimate is relative to the state's size at each check, so that
  // peak does not hide the error.
  json high = sine_into("two_step_differentiator", {{"order", 8}, {"R", 100}, {"delta", 0.5}}, 0.5,
                        1, 20, 1.25e-4);
  high["blocks"]["sink"]["params"]["every"] = 80;
  const RunSummary eight = build(high, {}, with_plugins())->run();
  EXPECT_GT(eight.accuracy.error_estimate, 1e-3);
  EXPECT_EQ(eight.accuracy.worst_state, 7u);
  EXPECT_NE(eight.accuracy_warning, "");
  json good =
      sine_into("two_step_differentiator",
                {{"order", 4}, {"R", {{"R0", 100}, {"p", 7}, {"t_max", 1}}}, {"delta", 0.5}}, 0.5,
                1, 20, 1.25e-4);
  good["blocks"]["sink"]["params"]["every"] = 80;
  const RunSummary quiet = build(good, {}, with_plugins())->run();
  EXPECT_LT(quiet.accuracy.error_estimate, 1e-6);
  EXPECT_EQ(quiet.accuracy_warning, "");
}

/// A stiff chain: order 4 at a constant R = 1e4 (Jacobian entries up to R^4 = 1e16), delta 0.5,
/// under bdf at rtol = atol = 1e-8. Its error-control weights (chain_state_scales) make that
/// tolerance bound x_4's error too: stage 2's errors of v, v', v'' (the distance of its phasor
/// from (j omega)^i, eq. (12)) within 1% of the closed form's, with 20 times fewer evaluations
/// than rk4 would take at its largest stable step (|h lambda| < 2.78, lambda = -R four times).
/// The sink samples at 0.01 s from the dense output.
TEST(StiffChain, BdfGivesEquation12sErrorsAtAFractionOfRk4sEvaluations) {
  const int n = 4;
  const double R = 1e4, delta = 0.5, omega = 1, t_end = 20, t_from = 10;
  const std::vector<double> k = differentiator::binomial_gains(n);
  const std::vector<double> l = ShiftedGains(k, 0.0).evaluate(R);
  const std::vector<double> c = ShiftedGains(k, delta).evaluate(R);
  const cplx s(0, omega), lag = std::exp(-s * delta);
  json g = sine_into("two_step_differentiator", {{"order", n}, {"R", R}, {"delta", delta}}, delta,
                     omega, t_end, 1.25e-4);
  g["simulation"].update({{"solver", "bdf"}, {"rtol", 1e-8}, {"atol", 1e-8}});
  g["blocks"]["sink"]["params"]["period"] = 0.01;
  auto d = build(g, {}, with_plugins());
  const RunSummary summary = d->run();
  const Recording& rec = d->recording("sink");
  for (int i = 0; i < 3; ++i) {
    const cplx want = chain_response(c, l, static_cast<std::size_t>(i), s) * lag;
    const cplx got = fit_phasor(rec, static_cast<std::size_t>(i) + 1, omega, t_from);
    const double error = std::abs(want - std::pow(s, i));  // eq. (12)'s steady-state error
    EXPECT_GT(error, 1e-3);
    EXPECT_LT(std::abs(std::abs(got - std::pow(s, i)) - error), 0.01 * error)
        << "v^(" << i << "): error " << std::abs(got - std::pow(s, i)) << ", eq. (12) " << error;
  }
  const double rk4_evaluations = 4 * t_end / (2.78 / R);
  EXPECT_LT(static_cast<double>(summary.accuracy.evaluations) * 20, rk4_evaluations)
      << summary.accuracy.evaluations << " evaluations";
}

/// Order n, R = 10 omega, delta 0.1, to t_end >= t_long: the two-step stage 2's phasors over its
/// last two periods against the closed form, to the tolerance of MatchesTheTransferFunctions.
/// The exact relation x_2 = exp(D A) x_1 has an undamped difference (A nilpotent): integrated as
/// written, the rounding of 10^6 steps grows in it as t^(n-1) and takes the estimates far from
/// the closed form at high orders, where the steady-state errors are smallest.
void expect_long_run_steady_state(int n, double t_long, const std::string& stage2) {
  const double omega = 1, R = 10 * omega, delta = 0.1;
  const double period = 2 * std::numbers::pi / omega, dt = 0.005 / R;
  const double t_end = std::ceil(t_long / dt) * dt;
  const std::vector<double> k = differentiator::binomial_gains(n);
  const std::vector<double> l = ShiftedGains(k, 0.0).evaluate(R);
  const std::vector<double> c = ShiftedGains(k, delta).evaluate(R);
  const cplx s(0, omega), lag = std::exp(-s * delta);
  json g = sine_into("two_step_differentiator",
                     {{"order", n}, {"R", R}, {"delta", delta}, {"stage2", stage2}}, delta, omega,
                     t_end, dt);
  g["blocks"]["sink"]["params"]["every"] = 20;
  auto d = build(g, {}, with_plugins());
  d->run();
  const Recording& rec = d->recording("sink");
  EXPECT_GE(rec.rows() * 20, 1'000'000u);
  for (int i = 0; i < n; ++i) {
    const cplx want = chain_response(c, l, static_cast<std::size_t>(i), s) * lag;
    const cplx got = fit_phasor(rec, static_cast<std::size_t>(i) + 1, omega, t_end - 2 * period);
    EXPECT_LT(std::abs(got - want), 1e-5 * std::max(1.0, std::abs(want)))
        << "x" << i + 1 << ",2 at t = " << t_end << ": got " << got << ", closed form " << want;
  }
}

TEST(SteadyState, TwoStepStageTwoDoesNotDriftOverMillionsOfSteps) {
  for (int n = 2; n <= 8; ++n) {
    SCOPED_TRACE("order " + std::to_string(n));
    expect_long_run_steady_state(n, 500, "shift");
  }
}

TEST(SteadyState, TwoStepStageTwoIntegratedAsWrittenAgreesWhereItsDriftIsSmall) {
  // The paper's literal eq. (4), kept for studying it: at low orders its t^(n-1) drift stays
  // below the tolerance over the same long run.
  for (int n = 2; n <= 3; ++n) {
    SCOPED_TRACE("order " + std::to_string(n));
    expect_long_run_steady_state(n, 500, "integrate");
  }
}

TEST(SteadyState, TwoStepBeatsHighGainAtThePresentAndImprovesWithOrder) {
  // Theorem 1: x_{i,2} - v^(i-1)(t) = o(Delta^(n-i+1)) as eps -> 0. Closed-form check of the
  // claim itself: for Delta < 1 the present-time error of x_{1,2} shrinks as n grows.
  const double R = 1000, delta = 0.5, omega = 1;
  const cplx s(0, omega), lag = std::exp(-s * delta);
  double previous = 1e9;
  for (int n = 2; n <= 8; ++n) {
    const auto k = differentiator::binomial_gains(n);
    const auto l = ShiftedGains(k, 0.0).evaluate(R);
    const auto c = ShiftedGains(k, delta).evaluate(R);
    const double two_step = std::abs(chain_response(c, l, 0, s) * lag - 1.0);
    const double high_gain = std::abs(chain_response(l, l, 0, s) * lag - 1.0);
    EXPECT_LT(two_step, high_gain);
    EXPECT_LT(two_step, previous);
    EXPECT_LT(two_step, 2 * std::pow(delta, n) / std::tgamma(n + 1.0));  // the Taylor remainder
    previous = two_step;
  }
}

// ---- invariants between the blocks -------------------------------------------------------------

json both_blocks(json two_step_params) {
  json blocks = {{"src", {{"type", "sine"}, {"params", {{"omega", 1.3}}}}},
                 {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.4}}}}},
                 {"hg",
                  {{"type", "high_gain_differentiator"},
                   {"params", {{"order", 4}, {"R", {{"R0", 50}, {"p", 3}, {"t_max", 1}}}}}}},
                 {"ts", {{"type", "two_step_differentiator"}, {"params", two_step_params}}},
                 {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"hg", "s1", "s2"}}}}}}};
  return graph({{"t_end", 5}, {"dt", 1e-3}}, blocks,
               json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                            {{"from", "delay.y"}, {"to", "hg.u"}},
                            {{"from", "delay.y"}, {"to", "ts.u"}},
                            {{"from", "hg.x"}, {"to", "sink.hg"}},
                            {{"from", "ts.stage1"}, {"to", "sink.s1"}},
                            {{"from", "ts.stage2"}, {"to", "sink.s2"}}}));
}

const json kSchedule = {{"R0", 50}, {"p", 3}, {"t_max", 1}};

TEST(Invariants, StageOneIsExactlyTheHighGainDifferentiator) {
  auto d = build(both_blocks({{"order", 4}, {"R", kSchedule}, {"delta", 0.4}}), {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  for (std::size_t row = 0; row < r.rows(); ++row)
    for (std::size_t i = 0; i < 4; ++i)
      ASSERT_EQ(r.at(row, 1 + i), r.at(row, 5 + i)) << row;
}

TEST(Invariants, DeltaGEqualToMinusDeltaMakesStageTwoStageOne) {
  auto d = build(both_blocks({{"order", 4}, {"R", kSchedule}, {"delta", 0.4}, {"delta_g", -0.4}}),
                 {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  for (std::size_t row = 0; row < r.rows(); ++row)
    for (std::size_t i = 0; i < 4; ++i)
      ASSERT_EQ(r.at(row, 5 + i), r.at(row, 9 + i)) << row;
}

TEST(Invariants, StageTwoDependsOnDeltaPlusDeltaGOnly) {
  auto a = build(both_blocks({{"order", 4}, {"R", kSchedule}, {"delta", 0.25}, {"delta_g", 0.5}}),
                 {}, with_plugins());
  auto b =
      build(both_blocks({{"order", 4}, {"R", kSchedule}, {"delta", 0.75}}), {}, with_plugins());
  a->run();
  b->run();
  const Recording &ra = a->recording("sink"), &rb = b->recording("sink");
  ASSERT_EQ(ra.rows(), rb.rows());
  for (std::size_t row = 0; row < ra.rows(); ++row)
    for (std::size_t i = 0; i < 4; ++i)
      ASSERT_NEAR(ra.at(row, 9 + i), rb.at(row, 9 + i), 1e-9 * (1 + std::abs(rb.at(row, 9 + i))));
}

TEST(Invariants, TwoStepStageTwoIsTheShiftOfStageOneWhetherComputedOrIntegrated) {
  // Both ways of computing eq. (4) from rest agree to rounding over a short scheduled run, and
  // the shift adds no states.
  json p = {{"order", 4}, {"R", {{"R0", 50}, {"p", 3}, {"t_max", 1}}}, {"delta", 0.4}};
  json q = p;
  q["stage2"] = "integrate";
  auto a = build(both_blocks(p), {}, with_plugins());
  auto b = build(both_blocks(q), {}, with_plugins());
  a->run();
  b->run();
  const Recording &ra = a->recording("sink"), &rb = b->recording("sink");
  ASSERT_EQ(ra.rows(), rb.rows());
  for (std::size_t row = 0; row < ra.rows(); ++row)
    for (std::size_t i = 0; i < 4; ++i) {
      ASSERT_EQ(ra.at(row, 5 + i), rb.at(row, 5 + i)) << row;  // stage 1: the same states
      ASSERT_NEAR(ra.at(row, 9 + i), rb.at(row, 9 + i), 1e-9 * (1 + std::abs(rb.at(row, 9 + i))))
          << row;
    }
}

TEST(Invariants, HighGainTracksAPolynomialOfDegreeBelowNExactly) {
  // v = t^2/2 from two integrators; E(s) = s^n U(s) / P(s) vanishes in steady state for
  // polynomials of degree < n, so x -> ((t-D)^2/2, t-D, 1) exactly.
  const double D = 0.3;
  json blocks = {
      {"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
      {"i1", {{"type", "integrator"}}},
      {"i2", {{"type", "integrator"}}},
      {"delay", {{"type", "transport_delay"}, {"params", {{"delay", D}}}}},
      {"diff", {{"type", "high_gain_differentiator"}, {"params", {{"order", 3}, {"R", 10}}}}},
      {"sink", {{"type", "memory_sink"}}}};
  auto d = build(graph({{"t_end", 8}, {"dt", 1e-3}}, blocks,
                       json::array({{{"from", "one.y"}, {"to", "i1.u"}},
                                    {{"from", "i1.y"}, {"to", "i2.u"}},
                                    {{"from", "i2.y"}, {"to", "delay.u"}},
                                    {{"from", "delay.y"}, {"to", "diff.u"}},
                                    {{"from", "diff.x"}, {"to", "sink.u"}}})),
                 {}, with_plugins());
  d->run();
  const Recording& r = d->recording("sink");
  const std::size_t last = r.rows() - 1;
  const double t = r.at(last, 0);
  EXPECT_NEAR(r.at(last, 1), (t - D) * (t - D) / 2, 1e-8);
  EXPECT_NEAR(r.at(last, 2), t - D, 1e-8);
  EXPECT_NEAR(r.at(last, 3), 1.0, 1e-8);
}

// ---- parameter errors --------------------------------------------------------------------------

/// what() of the GraphError that a differentiator `type` with `params` gives (delta 0.5 if unset).
std::string param_error(const std::string& type, json params) {
  json p = std::move(params);
  if (type == "two_step_differentiator" && !p.contains("delta")) p["delta"] = 0.5;
  return error_of(sine_into(type, p, 0.5, 1, 1, 0.01), with_plugins()).what();
}

class ParamErrors : public testing::TestWithParam<std::string> {};

TEST_P(ParamErrors, AreReportedAtTheParameter) {
  const std::string t = GetParam();
  EXPECT_THAT(param_error(t, {{"k", {1, -2}}, {"order", 2}}),
              testing::AllOf(testing::HasSubstr("/blocks/diff/params/k"),
                             testing::HasSubstr("not Hurwitz"), testing::HasSubstr("1+0i")));
  EXPECT_THAT(param_error(t, {{"k", {1, 1, 1}}, {"order", 3}}),
              testing::AllOf(testing::HasSubstr("/blocks/diff/params/k"),
                             testing::HasSubstr("not Hurwitz: roots with Re >= 0: 0+1i, 0-1i")));
  EXPECT_THAT(param_error(t, {{"R", 1e100}}),
              testing::AllOf(testing::HasSubstr("/blocks/diff/params/R"),
                             testing::HasSubstr("overflows a double at R = 1e+100")));
  // The schedule's largest R within the run (to t = 1 here, long before t_max): 1e80 1^7.
  EXPECT_THAT(param_error(t, {{"R", {{"R0", 1e80}, {"p", 7}, {"t_max", 1e12}}}}),
              testing::AllOf(testing::HasSubstr("/blocks/diff/params/R"),
                             testing::HasSubstr("overflows a double at R = 1e+80")));
  EXPECT_THAT(param_error(t, {{"k", {4, 6, 4}}}),
              testing::HasSubstr("must have order = 4 elements, got 3"));
  EXPECT_THAT(param_error(t, {{"order", 0}}), testing::HasSubstr("/blocks/diff/params/order"));
  EXPECT_THAT(param_error(t, {{"order", 13}}), testing::HasSubstr("must be in [1, 12]"));
  EXPECT_THAT(param_error(t, {{"order", 2.5}}), testing::HasSubstr("must be an integer"));
  EXPECT_THAT(param_error(t, {{"R", -1}}), testing::HasSubstr("must be > 0, got -1"));
  EXPECT_THAT(param_error(t, {{"R", {{"R0", 100}, {"p", 0.5}, {"t_max", 1}}}}),
              testing::AllOf(testing::HasSubstr("/blocks/diff/params/R/p"),
                             testing::HasSubstr("must be >= 1")));
  EXPECT_THAT(param_error(t, {{"R", {{"R0", 100}, {"p", 7}, {"tmax", 1}}}}),
              testing::HasSubstr("unknown key 'tmax'"));
  EXPECT_THAT(param_error(t, {{"R", {{"R0", 100}, {"p", 7}, {"t/max", 1}}}}),
              testing::HasSubstr("/blocks/diff/params/R/t~1max: unknown key 't/max'"));
  EXPECT_THAT(param_error(t, {{"R", "fast"}}), testing::HasSubstr("must be a number"));
}

INSTANTIATE_TEST_SUITE_P(BothBlocks, ParamErrors,
                         testing::Values("high_gain_differentiator", "two_step_differentiator"));

TEST(ParamErrors, TwoStepNeedsAPositiveDelta) {
  EXPECT_THAT(param_error("two_step_differentiator", {{"delta", 0}}),
              testing::HasSubstr("/blocks/diff/params/delta: must be > 0, got 0"));
  EXPECT_THAT(param_error("two_step_differentiator", {{"delta", 0.5}, {"delta_g", -1}}),
              testing::HasSubstr("delta + delta_g must be >= 0"));
}

}  // namespace
}  // namespace blockflow::test
