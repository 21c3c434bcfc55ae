// Delta + Delta_g (Remark 2, eqs. 17-18): the two-step differentiator's delta_g read from a
// filter's group delay or tuned at build time, and the graphs/compensation/ examples, whose
// metrics must show the improvement predicted by the transfer functions.
#include <cmath>
#include <complex>
#include <numbers>

#include "blockflow/differentiator/chain.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

using cplx = std::complex<double>;
using differentiator::chain_response;
using differentiator::ShiftedGains;

// The graphs' set-up: k = 4,6,4,1, R = 20, Delta = 0.5, omega = 1, filter 1/(0.1 s + 1)^2.
const std::vector<double> kK = {4, 6, 4, 1};
constexpr double kR = 20, kDelta = 0.5, kTau = 0.1;
constexpr int kM = 2;

/// Steady-state error amplitude of the filtered estimate of v^(i) against the present truth
/// (unit sine, omega = 1), from the transfer functions of the proof of Theorem 1.
double closed_form_error(double delta_g, std::size_t i) {
  const cplx s(0, 1);
  const auto l = ShiftedGains(kK, 0).evaluate(kR);
  const auto g = ShiftedGains(kK, kDelta + delta_g).evaluate(kR);
  const cplx filter = std::pow(1.0 + kTau * s, -kM);
  return std::abs(chain_response(g, l, i, s) * std::exp(-s * kDelta) * filter -
                  std::pow(s, static_cast<int>(i)));
}

/// The minimiser of closed_form_error(., 0), by a fine scan refined by bisection of the slope:
/// independent of the block's nested scans.
double best_delta_g() {
  double best = 0, err = 1e300;
  for (double d = -kDelta; d < 1.5; d += 1e-4)
    if (closed_form_error(d, 0) < err) best = d, err = closed_form_error(d, 0);
  double a = best - 1e-4, b = best + 1e-4;
  for (int it = 0; it < 60; ++it) {
    const double m = 0.5 * (a + b), h = 1e-9;
    (closed_form_error(m + h, 0) > closed_form_error(m - h, 0) ? b : a) = m;
  }
  return 0.5 * (a + b);
}

std::filesystem::path graph_file(const std::string& name) {
  return source_dir() / "graphs" / "compensation" / (name + ".json");
}

/// Runs a compensation graph by the real CLI; returns metrics.json.
json run_graph(const std::string& name, const std::string& extra = "") {
  TempDir out;
  auto r = run_cli("run " + graph_file(name).string() + " --quiet --out " + out.path().string() +
                   " " + extra);
  EXPECT_EQ(r.status, 0) << r.err;
  return json::parse(read_file(out / "metrics.json"));
}

double element(const json& m, std::size_t i, const std::string& key) {
  return m["metrics"]["elements"][i][key].get<double>();
}

TEST(Compensation, NoiselessGraphsMatchTheTransferFunctions) {
  const double tuned = best_delta_g();
  const std::vector<std::pair<std::string, double>> cases = {
      {"a_uncorrected", 0.0}, {"b_group_delay", kM * kTau}, {"c_tuned", tuned}};
  for (const auto& [name, dg] : cases) {
    json m = run_graph(name, "--set noise.sigma=0");
    if (name != "a_uncorrected") {
      EXPECT_NEAR(m["diff"]["delta_g"].get<double>(), dg, 1e-6) << name;
    }
    for (std::size_t i = 0; i < 4; ++i) {
      const double want = closed_form_error(dg, i);
      EXPECT_NEAR(element(m, i, "max_abs_error"), want, 2e-4 * want) << name << " element " << i;
    }
  }
  // What the transfer functions predict for v: correcting by the group delay cuts the error
  // more than fivefold, tuning cuts it further; for v' the correction helps too.
  EXPECT_GT(closed_form_error(0, 0), 5 * closed_form_error(kM * kTau, 0));
  EXPECT_LT(closed_form_error(tuned, 0), closed_form_error(kM * kTau, 0));
  EXPECT_GT(closed_form_error(0, 1), closed_form_error(kM * kTau, 1));
}

TEST(Compensation, NoisyGraphsShowTheImprovement) {
  const json a = run_graph("a_uncorrected"), b = run_graph("b_group_delay"),
             c = run_graph("c_tuned");
  // Noise adds the same floor to all three; the steady-state error of v is what changes:
  // closed form 0.193 -> 0.033 -> 0.027 in amplitude.
  EXPECT_GT(element(a, 0, "rmse"), 4 * element(b, 0, "rmse"));
  EXPECT_LT(element(c, 0, "rmse"), element(b, 0, "rmse"));
  EXPECT_GT(element(a, 1, "rmse"), element(b, 1, "rmse"));
  EXPECT_LT(element(c, 1, "rmse"), element(b, 1, "rmse"));
  // The filtered estimate of v runs late without the correction (lag near the filter's delay,
  // less the two-step's own lead at R = 20), and is aligned with it.
  EXPECT_GT(element(a, 0, "lag"), 0.15);
  EXPECT_LT(std::abs(element(b, 0, "lag")), 0.03);
  EXPECT_LT(std::abs(element(c, 0, "lag")), 0.01);
  // The run summary says what tune chose and what it predicts.
  EXPECT_NEAR(c["diff"]["steady_state_error"].get<double>(), closed_form_error(best_delta_g(), 0),
              1e-9);
  EXPECT_NEAR(c["diff"]["steady_state_error_uncorrected"].get<double>(), closed_form_error(0, 0),
              1e-12);
}

// ---- delta_g forms and their errors ----------------------------------------------------------

/// The b graph's document with diff's delta_g replaced and extra blocks.
json with_delta_g(json delta_g, json extra_blocks = json::object()) {
  json doc = json::parse(read_file(graph_file("b_group_delay")));
  doc["blocks"]["diff"]["params"]["delta_g"] = std::move(delta_g);
  doc["blocks"].erase("sink");
  doc["blocks"].erase("metrics");
  for (auto it = doc["connections"].begin(); it != doc["connections"].end();)
    it = (*it)["to"].get<std::string>().rfind("sink.", 0) == 0 ||
                 (*it)["to"].get<std::string>().rfind("metrics.", 0) == 0
             ? doc["connections"].erase(it)
             : it + 1;
  for (auto& [k, v] : extra_blocks.items()) {
    doc["blocks"][k] = v;
    doc["connections"].push_back({{"from", "diff.stage2"}, {"to", k + ".u"}});
  }
  doc["simulation"]["t_end"] = 0.01;
  return doc;
}

json summary_of(const json& doc) {
  auto d = build(doc, {}, with_plugins());
  for (const auto& [id, r] : d->run().reports)
    if (id == "diff") return r;
  return nullptr;
}

TEST(Compensation, GroupDelayOfAListIsTheSum) {
  json extra = {
      {"f2", {{"type", "lowpass"}, {"params", {{"tau", 0.05}, {"order", 3}}}}},
      {"f3",
       {{"type", "transfer_function"}, {"params", {{"numerator", 1}, {"denominator", {0.3, 1}}}}}}};
  json r = summary_of(with_delta_g({{"group_delay_of", {"filter", "f2", "f3"}}}, extra));
  EXPECT_NEAR(r["delta_g"].get<double>(), 0.2 + 0.15 + 0.3, 1e-12);
  EXPECT_EQ(r["delta_g_from"], "group_delay_of");
  // A plain number reports nothing (as before).
  EXPECT_TRUE(summary_of(with_delta_g(0.1)).is_null());
}

TEST(Compensation, TuneWithoutAFilterOptimisesTheStage2Estimate) {
  json r = summary_of(with_delta_g({{"tune", {{"omega", 1}}}}));
  // Without a filter the optimum is a small correction of the two-step's own phase error.
  const double dg = r["delta_g"].get<double>();
  EXPECT_LT(std::abs(dg), 0.1);
  EXPECT_LE(r["steady_state_error"].get<double>(),
            r["steady_state_error_uncorrected"].get<double>());
  json e = summary_of(with_delta_g(
      {{"tune", {{"omega", 1}, {"filter", "filter"}, {"element", 1}, {"range", {0, 0.5}}}}}));
  EXPECT_GE(e["delta_g"].get<double>(), 0.0);
  EXPECT_LE(e["delta_g"].get<double>(), 0.5);
  EXPECT_EQ(e["element"], 1);
}

TEST(Compensation, TuneFindsTheOptimumOverAnyRangeThatHoldsIt) {
  // The same minimum from the default range, from a wide one and from [-0.5, 1e308], where the
  // error overflows at all but the first points of the first scan.
  for (const double omega : {1.0, 3.0}) {
    SCOPED_TRACE(omega);
    const json tuned = summary_of(with_delta_g({{"tune", {{"omega", omega}}}}));
    const double dg = tuned["delta_g"].get<double>();
    const double err = tuned["steady_state_error"].get<double>();
    for (const json& range : {json{-0.5, 3000 / omega}, json{-0.5, 1e308}, json{dg - 1e-3, 50}}) {
      SCOPED_TRACE(range.dump());
      const json r = summary_of(with_delta_g({{"tune", {{"omega", omega}, {"range", range}}}}));
      // The minimum is quadratic: its place is defined to about the square root of the
      // error's rounding, its value to the rounding.
      EXPECT_NEAR(r["delta_g"].get<double>(), dg, 1e-7);
      EXPECT_NEAR(r["steady_state_error"].get<double>(), err, 1e-12);
    }
    // Ranges that stop short of it end at their edge, with a larger error: it is a minimum.
    for (const double edge : {dg - 1e-3, dg + 1e-3}) {
      const json range = edge < dg ? json{-0.5, edge} : json{edge, dg + 1};
      const json r = summary_of(with_delta_g({{"tune", {{"omega", omega}, {"range", range}}}}));
      EXPECT_NEAR(r["delta_g"].get<double>(), edge, 1e-12);
      EXPECT_GT(r["steady_state_error"].get<double>(), err);
    }
  }
}

TEST(Compensation, TuneFindsANarrowMinimumBesideAnEdgeMinimumOverAnyRange) {
  // R = 100, Delta = 0.05, omega = 30 through the filter: the error has a minimum at the range's
  // low end and a narrower one at about 0.03, which a scan of 2000 points over [-0.05, 100]
  // (steps of 0.05) stepped over. The scan's spacing now follows the default window, not the
  // range.
  auto tuned = [](json range) {
    json tune = {{"omega", 30}, {"filter", "filter"}};
    if (!range.is_null()) tune["range"] = std::move(range);
    json doc = with_delta_g({{"tune", tune}});
    doc["blocks"]["diff"]["params"]["R"] = 100;
    doc["blocks"]["diff"]["params"]["delta"] = 0.05;
    return summary_of(doc);
  };
  const json window = tuned(nullptr);
  const double dg = window["delta_g"].get<double>();
  EXPECT_GT(dg, 0.0);
  EXPECT_LT(window["steady_state_error"].get<double>(),
            window["steady_state_error_uncorrected"].get<double>());
  for (const json& range : {json{-0.05, 10}, json{-0.05, 100}, json{-0.05, 1e8}}) {
    SCOPED_TRACE(range.dump());
    const json r = tuned(range);
    EXPECT_NEAR(r["delta_g"].get<double>(), dg, 1e-7);
    EXPECT_NEAR(r["steady_state_error"].get<double>(), window["steady_state_error"].get<double>(),
                1e-12);
  }
}

TEST(Compensation, DeltaGErrors) {
  const std::string at = "/blocks/diff/params/delta_g";
  const auto err = [](json dg, json extra = json::object()) {
    return error_of(with_delta_g(std::move(dg), std::move(extra)), with_plugins());
  };
  expect_error(err({{"group_delay_of", "filtr"}}), at + "/group_delay_of",
               "no block 'filtr' in the graph");
  expect_error(err({{"group_delay_of", {"filter", "nope"}}}), at + "/group_delay_of/1",
               "no block 'nope'");
  expect_error(err({{"group_delay_of", "noise"}}), at + "/group_delay_of",
               "block 'noise' is not a linear filter: it reports no group delay");
  expect_error(err({{"group_delay_of", "diff"}}), at + "/group_delay_of",
               "this differentiator itself");
  expect_error(err({{"group_delay_of", 3}}), at + "/group_delay_of",
               "must be a block id or a non-empty list");
  expect_error(err({{"group_delay_of", {"filter", 2}}}), at + "/group_delay_of/1",
               "must be a block id (a string)");
  expect_error(err({{"tune", {{"filter", "filter"}}}}), at + "/tune/omega", "is required");
  expect_error(err({{"tune", {{"omega", -1}}}}), at + "/tune/omega", "must be > 0");
  expect_error(err({{"tune", {{"omega", 1e308}}}}), at + "/tune/omega",
               "gives no finite steady-state error");
  expect_error(err({{"tune", {{"omega", 1}, {"filter", "delay"}}}}), at + "/tune/filter",
               "block 'delay' is not a linear filter: it reports no frequency response");
  expect_error(err({{"tune", {{"omega", 1}, {"gain", 2}}}}), at + "/tune/gain",
               "unknown key 'gain'");
  expect_error(err({{"tune", {{"omega", 1}, {"element", 4}}}}), at + "/tune/element",
               "must be in [0, 3]");
  expect_error(err({{"tune", {{"omega", 1}, {"range", {-1, 1}}}}}), at + "/tune/range/0",
               "must be >= -delta");
  expect_error(err({{"tune", {{"omega", 1}, {"range", {1, 0}}}}}), at + "/tune/range", "lo < hi");
  expect_error(err({{"tune", 1}}), at + "/tune", "must be an object");
  expect_error(err({{"group_delay", "filter"}}), at + "/group_delay", "unknown key 'group_delay'");
  expect_error(err("0.2"), at, "must be a number, {\"group_delay_of\"");
  expect_error(err({{"tune", {{"omega", 1}}}, {"group_delay_of", "filter"}}), at,
               "must be a number");
  // A linear block with a phase lead larger than delta: (s + 1)/(0.1 s + 1), group delay -0.9.
  json lead = {{"lead",
                {{"type", "transfer_function"},
                 {"params", {{"numerator", {1, 1}}, {"denominator", {0.1, 1}}}}}}};
  expect_error(err({{"group_delay_of", "lead"}}, lead), at + "/group_delay_of",
               "delta + delta_g must be >= 0, got -0.4");
  expect_error(err(-0.6), at, "delta + delta_g must be >= 0");
}

}  // namespace
}  // namespace blockflow::test
