// variable_delay: with a constant delay input it is transport_delay; with a known time-varying
// delay it is u(t - d(t)); the buffer limit is refused before allocating; parameter errors.
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

const json kSim = {{"t_end", 4}, {"dt", 0.01}, {"solver", "rk4"}};

TEST(VariableDelay, ConstantDelayIsTransportDelay) {
  for (const std::string interp : {"cubic", "linear"}) {
    auto d =
        run_probe(kSim,
                  {{"src", {{"type", "sine"}, {"params", {{"omega", {2, 3}}}}}},
                   {"d", {{"type", "constant"}, {"params", {{"value", 0.337}}}}},
                   {"vd",
                    {{"type", "variable_delay"},
                     {"params", {{"max_delay", 1}, {"interpolation", interp}, {"initial", 0.5}}}}},
                   {"td",
                    {{"type", "transport_delay"},
                     {"params", {{"delay", 0.337}, {"interpolation", interp}, {"initial", 0.5}}}}},
                   // Integrators see the stage values too, not only the major steps.
                   {"iv", {{"type", "integrator"}}},
                   {"it", {{"type", "integrator"}}}},
                  json::array({{{"from", "src.y"}, {"to", "vd.u"}},
                               {{"from", "d.y"}, {"to", "vd.delay"}},
                               {{"from", "src.y"}, {"to", "td.u"}},
                               {{"from", "vd.y"}, {"to", "iv.u"}},
                               {{"from", "td.y"}, {"to", "it.u"}}}),
                  {{"v", "vd.y"}, {"t", "td.y"}, {"iv", "iv.y"}, {"it", "it.y"}});
    const Recording& r = d->recording("sink");
    for (std::size_t i = 0; i < r.rows(); ++i)
      for (std::size_t e = 0; e < 2; ++e) {
        EXPECT_NEAR(r.at(i, 1 + e), r.at(i, 3 + e), 1e-12) << interp << " row " << i;
        EXPECT_NEAR(r.at(i, 5 + e), r.at(i, 7 + e), 1e-12) << interp << " row " << i;
      }
  }
}

TEST(VariableDelay, TimeVaryingDelayIsUOfTMinusD) {
  // u = sin(t), d(t) = 0.3 + 0.1 sin(2 t): y = sin(t - d(t)) once t - d(t) >= 0.
  auto d = run_probe(
      {{"t_end", 5}, {"dt", 0.001}},
      {{"src", {{"type", "sine"}}},
       {"d", {{"type", "sine"}, {"params", {{"amplitude", 0.1}, {"omega", 2}, {"bias", 0.3}}}}},
       {"vd", {{"type", "variable_delay"}, {"params", {{"max_delay", 0.5}}}}}},
      json::array({{{"from", "src.y"}, {"to", "vd.u"}}, {{"from", "d.y"}, {"to", "vd.delay"}}}),
      {{"y", "vd.y"}});
  const Recording& r = d->recording("sink");
  for (std::size_t i = 0; i < r.rows(); ++i) {
    const double t = r.at(i, 0), lag = 0.3 + 0.1 * std::sin(2 * t);
    const double want = t - lag < 0 ? 0.0 : std::sin(t - lag);
    // Cubic interpolation error ~ dt^4 / 24 away from the start.
    EXPECT_NEAR(r.at(i, 1), want, t - lag < 0.01 ? 1e-3 : 1e-10) << t;
  }
}

TEST(VariableDelay, DelayIsClampedToZeroAndMaxDelayPerElement) {
  // d = [-1, 5] with max_delay 0.5 on a ramp u = t: y = [u(t_k) newest sample, t - 0.5].
  auto d = run_probe(
      {{"t_end", 2}, {"dt", 0.01}},
      {{"src", {{"type", "ramp"}, {"params", {{"slope", {1, 1}}}}}},
       {"d", {{"type", "constant"}, {"params", {{"value", {-1, 5}}}}}},
       {"vd", {{"type", "variable_delay"}, {"params", {{"max_delay", 0.5}}}}}},
      json::array({{{"from", "src.y"}, {"to", "vd.u"}}, {{"from", "d.y"}, {"to", "vd.delay"}}}),
      {{"y", "vd.y"}});
  const Recording& r = d->recording("sink");
  for (std::size_t i = 1; i < r.rows(); ++i) {
    const double t = r.at(i, 0);
    // At a major step the newest recorded sample is the previous step's.
    EXPECT_NEAR(r.at(i, 1), t - 0.01, 1e-12) << t;
    EXPECT_NEAR(r.at(i, 2), std::max(0.0, t - 0.5), 1e-12) << t;
  }
}

json vd_graph(json params, json delay_value = 0.1) {
  return graph(
      {{"t_end", 1}, {"dt", 0.001}},
      {{"src", {{"type", "sine"}, {"params", {{"omega", {1, 2, 3}}}}}},
       {"d", {{"type", "constant"}, {"params", {{"value", std::move(delay_value)}}}}},
       {"vd", {{"type", "variable_delay"}, {"params", std::move(params)}}}},
      json::array({{{"from", "src.y"}, {"to", "vd.u"}}, {{"from", "d.y"}, {"to", "vd.delay"}}}));
}

TEST(VariableDelay, ANaNDelayIsReportedAsDivergenceNotUndefinedBehaviour) {
  // d = (1e308 * 10) * 0 = inf * 0 = NaN. The delay's output is NaN rather than an integer
  // conversion of NaN (undefined behaviour, which the sanitizer build would abort on), and the
  // run stops naming the first non-finite signal, the overflowing gain.
  auto d = build(graph({{"t_end", 1}, {"dt", 0.01}},
                       {{"src", {{"type", "sine"}}},
                        {"ten", {{"type", "constant"}, {"params", {{"value", 10}}}}},
                        {"big", {{"type", "gain"}, {"params", {{"k", 1e308}}}}},
                        {"zero", {{"type", "constant"}, {"params", {{"value", 0}}}}},
                        {"nan", {{"type", "product"}}},
                        {"vd", {{"type", "variable_delay"}, {"params", {{"max_delay", 0.5}}}}},
                        {"sink", {{"type", "memory_sink"}}}},
                       json::array({{{"from", "ten.y"}, {"to", "big.u"}},
                                    {{"from", "big.y"}, {"to", "nan.u0"}},
                                    {{"from", "zero.y"}, {"to", "nan.u1"}},
                                    {{"from", "src.y"}, {"to", "vd.u"}},
                                    {{"from", "nan.y"}, {"to", "vd.delay"}},
                                    {{"from", "vd.y"}, {"to", "sink.u"}}})));
  const std::string error = run_error_of(*d);
  EXPECT_THAT(error, testing::HasSubstr("diverged at t = 0"));
  EXPECT_THAT(error, testing::HasSubstr("'big'"));
}

TEST(VariableDelay, RefusesABufferOverTheLimitSayingHowMuch) {
  // 1000 s / 1 ms = 1e6 samples -> 2^20 x 3 x 8 bytes = 24 MiB.
  GraphError e =
      error_of(vd_graph({{"max_delay", 1000}}), builtins(), {.max_buffer_bytes = 1 << 20});
  expect_error(e, "/blocks/vd/params/max_delay", "needs a history buffer of 24 MiB");
  EXPECT_NE(e.message().find("more than the 1 MiB limit"), std::string::npos) << e.message();
}

TEST(VariableDelay, ParameterErrors) {
  const std::string at = "/blocks/vd/params/";
  expect_error(error_of(vd_graph(json::object())), "/blocks/vd/params",
               "parameter 'max_delay' of variable_delay is required");
  expect_error(error_of(vd_graph({{"max_delay", 0}})), at + "max_delay", "must be > 0");
  expect_error(error_of(vd_graph({{"max_delay", 1}, {"interpolation", "spline"}})),
               at + "interpolation", "must be one of");
  expect_error(error_of(vd_graph({{"max_delay", 1}, {"initial", {1, 2}}})), at + "initial",
               "has 2 elements");
  // At the connection that carries the delay (d.y -> vd.delay).
  expect_error(error_of(vd_graph({{"max_delay", 1}}, {0.1, 0.2})), "/connections/1",
               "input delay (d.y) has width 2; it must be 1 or the width of u (3)");
}

}  // namespace
}  // namespace blockflow::test
