// The paper's section-4 graphs, run by the real CLI: their metrics against the closed-form
// steady state, and the step-size criterion (halving dt changes no estimate at t >= 10 s by more
// than 1e-6).
#include <charconv>
#include <cmath>
#include <complex>
#include <map>

#include "blockflow/differentiator/chain.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

using cplx = std::complex<double>;
using differentiator::chain_response;
using differentiator::ShiftedGains;

const std::vector<double> kPaperK = {4, 6, 4, 1};
constexpr double kDelta = 0.5;

std::filesystem::path paper(const std::string& name) {
  return source_dir() / "graphs" / "paper" / name;
}

json run_metrics(const std::string& graph, const TempDir& out, const std::string& extra = "") {
  auto r = run_cli("run " + paper(graph).string() + " --quiet --out " + out.path().string() + " " +
                   extra);
  EXPECT_EQ(r.status, 0) << r.err;
  return json::parse(read_file(out / "metrics.json"));
}

/// Amplitude of the steady-state error of chain state i against (j omega)^i times `truth_lag`
/// (1: the present truth; e^{-j omega Delta}: the delayed one), at omega = 1.
double error_amplitude(const std::vector<double>& g, const std::vector<double>& l, std::size_t i,
                       cplx truth_lag) {
  const cplx s(0, 1);
  const cplx est = chain_response(g, l, i, s) * std::exp(-s * kDelta);
  return std::abs(est - std::pow(s, static_cast<int>(i)) * truth_lag);
}

void expect_metrics(const json& m, const std::vector<double>& g, const std::vector<double>& l,
                    cplx truth_lag) {
  ASSERT_EQ(m["elements"].size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    const double want = error_amplitude(g, l, i, truth_lag);
    const double got = m["elements"][i]["max_abs_error"].get<double>();
    EXPECT_NEAR(got, want, 1e-4 * want + 1e-9) << "element " << i;
  }
}

TEST(PaperGraphs, TwoStepFig4to6MatchesTheClosedFormSteadyState) {
  TempDir out;
  json m = run_metrics("two_step_fig4-6.json", out);
  const auto l = ShiftedGains(kPaperK, 0).evaluate(100);
  const auto c = ShiftedGains(kPaperK, kDelta).evaluate(100);
  expect_metrics(m["metrics"], c, l, 1.0);
  // The estimates of v, v', v'' are close to the present truth.
  EXPECT_LT(m["metrics"]["elements"][0]["max_abs_error"].get<double>(), 5e-3);
  EXPECT_LT(m["metrics"]["elements"][1]["max_abs_error"].get<double>(), 5e-2);
  EXPECT_LT(m["metrics"]["elements"][2]["max_abs_error"].get<double>(), 0.2);
}

TEST(PaperGraphs, HighGainFig1to3TracksTheDelayedTruthNotThePresent) {
  TempDir out;
  json m = run_metrics("high_gain_fig1-3.json", out);
  const auto l = ShiftedGains(kPaperK, 0).evaluate(100);
  expect_metrics(m["metrics_delayed"], l, l, std::exp(cplx(0, -kDelta)));
  expect_metrics(m["metrics_present"], l, l, 1.0);
  // The delay shows: |e^{-j Delta} - 1| = 2 sin(Delta/2) at every order.
  EXPECT_NEAR(m["metrics_present"]["elements"][0]["max_abs_error"].get<double>(),
              2 * std::sin(kDelta / 2), 1e-3);
}

TEST(PaperGraphs, NoiseFig7to10WithoutNoiseMatchesTheClosedForm) {
  TempDir out;
  json m = run_metrics("two_step_noise_fig7-10.json", out, "--set noise.sigma=0");
  const auto l = ShiftedGains(kPaperK, 0).evaluate(6);
  const auto c = ShiftedGains(kPaperK, kDelta).evaluate(6);
  expect_metrics(m["metrics"], c, l, 1.0);
}

/// Rows of a run's CSV keyed by time in units of 1e-7 s.
std::map<long long, std::vector<double>> read_rows(const std::filesystem::path& csv,
                                                   std::vector<std::string>& header) {
  std::istringstream in(read_file(csv));
  std::string line;
  std::getline(in, line);
  header.clear();
  for (std::size_t a = 0, b; a <= line.size(); a = b + 1) {
    b = std::min(line.find(',', a), line.size());
    header.push_back(line.substr(a, b - a));
  }
  std::map<long long, std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> v;
    const char* p = line.data();
    const char* end = p + line.size();
    while (p < end) {
      double x;
      p = std::from_chars(p, end, x).ptr;
      v.push_back(x);
      if (p < end && *p == ',') ++p;
    }
    rows[std::llround(v[0] * 1e7)] = v;
  }
  return rows;
}

/// Section 4.3's graph, its noise held for 0.01 s, under both variable-step solvers: each hit of
/// the noise ends a step (its samples land on exactly k 0.01 s, since the input jumps there), and
/// the metrics equal those of rk4 at dt = 1.25e-5 to 1e-6 relative.
TEST(PaperGraphs, NoiseFig7to10UnderVariableStepsMatchesAFineRk4) {
  const std::string sample =
      "--set sink.every=null --set sink.period=0.01 --set metrics.period=0.001 ";
  TempDir fine_out;
  const json fine = run_metrics("two_step_noise_fig7-10.json", fine_out,
                                sample + "--set simulation.dt=1.25e-5")["metrics"];
  for (const char* solver : {"rk45", "bdf"}) {
    TempDir out;
    const json m = run_metrics("two_step_noise_fig7-10.json", out,
                               sample + "--set simulation.solver=" + solver +
                                   " --set simulation.rtol=1e-10 --set simulation.atol=1e-10");
    const json& metrics = m["metrics"];
    ASSERT_EQ(metrics["elements"].size(), 4u);
    for (std::size_t i = 0; i < 4; ++i)
      for (const char* key : {"max_abs_error", "rmse", "bias"}) {
        const double want = fine["elements"][i][key].get<double>();
        EXPECT_NEAR(metrics["elements"][i][key].get<double>(), want, 1e-6 * std::abs(want))
            << solver << " element " << i << " " << key;
      }
    // Every sink row at its exact time, the noise's hits among them.
    std::vector<std::string> header;
    const auto rows = read_rows(out / "two_step_noise_fig7-10.csv", header);
    ASSERT_EQ(rows.size(), 2001u) << solver;
    long long j = 0;
    for (const auto& [key, row] : rows)
      EXPECT_EQ(row[0], static_cast<double>(j++) * 0.01) << solver;
  }
}

class StepSize : public testing::TestWithParam<std::string> {};

TEST_P(StepSize, HalvingDtChangesNoSteadyStateEstimateByMoreThan1e6) {
  const std::string name = GetParam();
  const json g = load_graph(paper(name)).doc;
  const double dt = g["simulation"]["dt"].get<double>();
  const std::string csv = g["blocks"]["sink"]["params"]["path"].get<std::string>();
  TempDir a, b;
  const std::string base = "run " + paper(name).string() + " --quiet ";
  ASSERT_EQ(run_cli(base + "--out " + a.path().string()).status, 0);
  ASSERT_EQ(run_cli(base + "--out " + b.path().string() +
                    " --set simulation.dt=" + json(dt / 2).dump() + " --set sink.every=1")
                .status,
            0);
  std::vector<std::string> ha, hb;
  auto ra = read_rows(a / csv, ha);
  auto rb = read_rows(b / csv, hb);
  ASSERT_EQ(ha, hb);
  double worst = 0;
  std::size_t compared = 0;
  for (const auto& [key, row] : ra) {
    if (row[0] < 10) continue;
    auto it = rb.find(key);
    ASSERT_NE(it, rb.end()) << "t = " << row[0];
    for (std::size_t c = 1; c < ha.size(); ++c)
      if (ha[c].rfind("diff.", 0) == 0) worst = std::max(worst, std::abs(row[c] - it->second[c]));
    ++compared;
  }
  EXPECT_GT(compared, 100u);
  EXPECT_LT(worst, 1e-6) << name << " at dt = " << dt;
}

INSTANTIATE_TEST_SUITE_P(Paper, StepSize,
                         testing::Values("high_gain_fig1-3.json", "two_step_fig4-6.json",
                                         "two_step_noise_fig7-10.json"),
                         [](const auto& info) {
                           std::string s = info.param.substr(0, info.param.find('.'));
                           for (char& ch : s)
                             if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
                           return s;
                         });

}  // namespace
}  // namespace blockflow::test
