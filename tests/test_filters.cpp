// lowpass and transfer_function against their transfer functions: the steady-state gain and phase
// of a sine through them (fitted phasor vs H(j omega)), their reported group delay and frequency
// response, direct feedthrough, and the parameter errors.
#include <cmath>
#include <complex>
#include <limits>

#include "support.hpp"

namespace blockflow::test {
namespace {

/// The block as the linear filter it is (fails the test when it is not one).
const LinearFilter& linear(const Block& b) {
  const auto* f = capability<LinearFilter>(b);
  EXPECT_NE(f, nullptr) << "not a LinearFilter";
  return *f;
}

using cplx = std::complex<double>;

/// sine(omega) -> filter "f" with `params`; returns the diagram, recording f.y.
std::unique_ptr<Diagram> sine_through(const std::string& type, json params, double omega,
                                      double t_end, double dt = 0.001, int width = 1) {
  json amp =
      width == 1 ? json(1.0) : json(std::vector<double>(static_cast<std::size_t>(width), 1.0));
  json blocks = {{"src", {{"type", "sine"}, {"params", {{"omega", omega}, {"amplitude", amp}}}}},
                 {"f", {{"type", type}, {"params", std::move(params)}}}};
  return run_probe({{"t_end", t_end}, {"dt", dt}, {"solver", "rk4"}}, blocks,
                   json::array({{{"from", "src.y"}, {"to", "f.u"}}}), {{"y", "f.y"}});
}

json one(const std::string& type, json params) {
  return graph({{"t_end", 1}, {"dt", 0.01}},
               {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                {"f", {{"type", type}, {"params", std::move(params)}}}},
               json::array({{{"from", "src.y"}, {"to", "f.u"}}}));
}

TEST(Lowpass, SteadyStateGainAndPhaseOfASine) {
  const double tau = 0.2, omega = 3;
  for (int m : {1, 2, 5}) {
    auto d = sine_through("lowpass", {{"tau", tau}, {"order", m}}, omega, 12, 0.001, 2);
    const cplx want = std::pow(cplx(1, omega * tau), -m);
    for (std::size_t col : {1u, 2u}) {
      const cplx got = fit_phasor(d->recording("sink"), col, omega, 8);
      EXPECT_LT(std::abs(got - want), 1e-6) << "m = " << m << ": got " << got << ", want " << want;
    }
    EXPECT_DOUBLE_EQ(linear(d->block("f")).group_delay(), m * tau);
    EXPECT_LT(std::abs(linear(d->block("f")).frequency_response(omega) - want), 1e-15);
  }
}

TEST(Lowpass, StartsAtInitialAndHasNoFeedthrough) {
  auto d = build(one("lowpass", {{"tau", 0.5}, {"order", 3}, {"initial", 2}}));
  EXPECT_FALSE(d->block("f").input_ports()[0].feedthrough);
  EXPECT_EQ(d->block("f").num_states(), 3u);
  auto r = run_probe({{"t_end", 1}, {"dt", 0.01}},
                     {{"src", {{"type", "constant"}, {"params", {{"value", 2}}}}},
                      {"f", {{"type", "lowpass"}, {"params", {{"tau", 0.5}, {"initial", 2}}}}}},
                     json::array({{{"from", "src.y"}, {"to", "f.u"}}}), {{"y", "f.y"}});
  for (std::size_t i = 0; i < r->recording("sink").rows(); ++i)
    EXPECT_DOUBLE_EQ(r->recording("sink").at(i, 1), 2.0);
}

TEST(TransferFunction, SteadyStateMatchesHOfJOmega) {
  // H(s) = (s + 2) / (s^2 + 1.5 s + 4), strictly proper, and a scaled denominator.
  const double omega = 1.7;
  for (double scale : {1.0, 3.0}) {
    auto d = sine_through(
        "transfer_function",
        {{"numerator", {scale, 2 * scale}}, {"denominator", {scale, 1.5 * scale, 4 * scale}}},
        omega, 30);
    const cplx s(0, omega), want = (s + 2.0) / (s * s + 1.5 * s + 4.0);
    const cplx got = fit_phasor(d->recording("sink"), 1, omega, 24);
    EXPECT_LT(std::abs(got - want), 1e-6) << got << " vs " << want;
    EXPECT_LT(std::abs(linear(d->block("f")).frequency_response(omega) - want), 1e-14);
    EXPECT_FALSE(d->block("f").input_ports()[0].feedthrough);
    // -d arg H/d omega at 0: D'(0)/D(0) - N'(0)/N(0) = 1.5/4 - 1/2.
    EXPECT_NEAR(linear(d->block("f")).group_delay(), 1.5 / 4 - 0.5, 1e-15);
  }
}

TEST(TransferFunction, GroupDelayIsTheLowFrequencyPhaseSlope) {
  // Numerically: -(arg H(j h) - arg H(0)) / h for small h, with zeros and poles at the origin.
  for (const auto& [num, den] : std::vector<std::pair<json, json>>{{{1}, {0.1, 1}},
                                                                   {{1, 0}, {1, 3, 2}},
                                                                   {{2, 1}, {1, 0.5, 0}},
                                                                   {{1, 3, 2}, {1, 4, 6, 4}}}) {
    auto d = build(one("transfer_function", {{"numerator", num}, {"denominator", den}}));
    const LinearFilter& b = linear(d->block("f"));
    const double h = 1e-6;
    const double slope =
        -(std::arg(b.frequency_response(2 * h)) - std::arg(b.frequency_response(h))) / h;
    EXPECT_NEAR(b.group_delay(), slope, 1e-5) << num << " / " << den;
  }
}

TEST(TransferFunction, BiproperHasDirectFeedthrough) {
  // H = (2 s + 1) / (s + 4): y(0) = 2 u(0) with zero state; its step response is
  // 1/4 + (2 - 1/4) e^{-4 t}.
  auto d = run_probe({{"t_end", 1}, {"dt", 0.001}, {"solver", "rk4"}},
                     {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                      {"f",
                       {{"type", "transfer_function"},
                        {"params", {{"numerator", {2, 1}}, {"denominator", {1, 4}}}}}}},
                     json::array({{{"from", "src.y"}, {"to", "f.u"}}}), {{"y", "f.y"}});
  EXPECT_TRUE(d->block("f").input_ports()[0].feedthrough);
  const Recording& r = d->recording("sink");
  for (std::size_t i = 0; i < r.rows(); i += 100)
    EXPECT_NEAR(r.at(i, 1), 0.25 + 1.75 * std::exp(-4 * r.at(i, 0)), 1e-9);
  // A static gain: no states.
  auto g = build(one("transfer_function", {{"numerator", 3}, {"denominator", 2}}));
  EXPECT_EQ(g->num_states(), 0u);
}

TEST(Filters, ParameterErrors) {
  const std::string at = "/blocks/f/params/";
  expect_error(error_of(one("lowpass", {{"tau", 0}})), at + "tau", "must be > 0");
  expect_error(error_of(one("lowpass", json::object())), "/blocks/f/params",
               "parameter 'tau' of lowpass is required");
  expect_error(error_of(one("lowpass", {{"tau", 1}, {"order", 0}})), at + "order",
               "must be in [1, 64]");
  expect_error(error_of(one("lowpass", {{"tau", 1}, {"initial", {1, 2}}})), at + "initial",
               "has 2 elements");
  expect_error(
      error_of(one("transfer_function", {{"numerator", {1, 0, 0}}, {"denominator", {1, 1}}})),
      at + "numerator", "is improper: numerator degree 2 > denominator degree 1");
  expect_error(error_of(one("transfer_function", {{"numerator", {1}}, {"denominator", {0, 1}}})),
               at + "denominator/0", "leading coefficient must be non-zero");
  expect_error(error_of(one("transfer_function",
                            {{"numerator", {1, std::numeric_limits<double>::infinity()}},
                             {"denominator", {1, 1}}})),
               at + "numerator/1", "must be finite");
  expect_error(
      error_of(one("transfer_function", {{"numerator", 1}, {"denominator", {1, std::nan("")}}})),
      at + "denominator/1", "must be finite");
  expect_error(
      error_of(one("transfer_function", {{"numerator", 1}, {"denominator", json::array()}})),
      at + "denominator", "must not be an empty array");
  expect_error(error_of(one("transfer_function", {{"numerator", "s"}, {"denominator", 1}})),
               at + "numerator", "must be a number");
}

}  // namespace
}  // namespace blockflow::test
