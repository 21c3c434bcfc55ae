// What `blockflow run` shows: a progress bar only on a terminal, and `--json` for scripts.
#include <string>

#include "support.hpp"

namespace blockflow::test {
namespace {

std::string paper(const std::string& name) {
  return (source_dir() / "graphs/paper" / name).string();
}

/// Runs blockflow under a pseudo-terminal (util-linux `script`), returning what the terminal got.
CommandResult run_on_terminal(const std::string& args) {
  TempDir tmp;
  const std::string inner = std::string(BLOCKFLOW_EXE) + " " + args;
  const std::string cmd =
      "script -qefc \"" + inner + "\" /dev/null >" + (tmp / "tty").string() + " 2>&1 </dev/null";
  const int raw = std::system(cmd.c_str());
  return {WIFEXITED(raw) ? WEXITSTATUS(raw) : -1, read_file(tmp / "tty"), ""};
}

bool have_script() {
  return std::system("command -v script >/dev/null 2>&1") == 0;
}

// 12 million steps, about 1.4 s on the machines the suite runs on: long enough for the bar to
// appear (it waits 0.3 s) on a machine four times faster.
const std::string kLongRun = " --no-plots --set simulation.t_end=1500 --set sink.every=40000";

TEST(Progress, ShownOnATerminal) {
  if (!have_script()) GTEST_SKIP() << "util-linux script is not installed";
  TempDir out;
  const auto r = run_on_terminal("run " + paper("two_step_fig4-6.json") + kLongRun + " --out " +
                                 out.path().string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_THAT(r.out, testing::HasSubstr("steps/s"));
  EXPECT_THAT(r.out, testing::HasSubstr(" left"));
  EXPECT_THAT(r.out, testing::HasSubstr("t = "));
  EXPECT_THAT(r.out, testing::HasSubstr("\r\033[K")) << "the bar erases itself";
  EXPECT_THAT(r.out, testing::HasSubstr("steps of rk4 to t = 1500")) << "then the summary";
}

TEST(Progress, QuietOnATerminalWithQuiet) {
  if (!have_script()) GTEST_SKIP() << "util-linux script is not installed";
  TempDir out;
  const auto r = run_on_terminal("run " + paper("two_step_fig4-6.json") + kLongRun +
                                 " --quiet --out " + out.path().string());
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST(Progress, NothingWhenNotATerminal) {
  TempDir out;
  const auto r =
      run_cli("run " + paper("two_step_fig4-6.json") + kLongRun + " --out " + out.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  EXPECT_EQ(r.out.find('\r'), std::string::npos);
  EXPECT_EQ(r.out.find("steps/s"), std::string::npos);
}

TEST(JsonSummary, IsAllThatGoesToStdout) {
  TempDir out;
  const auto r =
      run_cli("run " + paper("two_step_fig4-6.json") + " --json --out " + out.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  json j;
  ASSERT_NO_THROW(j = json::parse(r.out)) << r.out;
  EXPECT_EQ(j["status"], "completed");
  EXPECT_EQ(j["graph"], paper("two_step_fig4-6.json"));
  EXPECT_EQ(j["solver"], "rk4");
  EXPECT_EQ(j["steps"], 160000);
  EXPECT_DOUBLE_EQ(j["t_final"].get<double>(), 20.0);
  EXPECT_EQ(j["simulation"]["steps"], 160000);
  for (const char* k : {"build_seconds", "run_seconds", "simulate_seconds", "plot_seconds"})
    EXPECT_TRUE(j["timings"][k].is_number()) << k;
  EXPECT_GT(j["timings"]["steps_per_second"].get<double>(), 0);
  const json& m = j["reports"]["metrics"];
  EXPECT_EQ(m["type"], "metrics");
  EXPECT_LT(m["elements"][0]["max_abs_error"].get<double>(), 0.01);
  const auto files = j["output_files"].get<std::vector<std::string>>();
  EXPECT_THAT(files, testing::Contains((out / "two_step_fig4-6.csv").string()));
  EXPECT_THAT(files, testing::Contains((out / "metrics.json").string()));
  EXPECT_THAT(files, testing::Contains((out / "fig04_two_step_v.png").string()));
  EXPECT_EQ(j["plots"].size(), 3u);
  for (const auto& f : files)
    EXPECT_TRUE(std::filesystem::exists(f)) << f;
}

TEST(JsonSummary, ReportsFailuresAsJsonToo) {
  TempDir dir;
  write_file(dir / "bad.json", R"({"format": "blockflow-graph/1", "simulation": {"t_end": 1}})");
  auto r = run_cli("run " + (dir / "bad.json").string() + " --json --out " + dir.path().string());
  EXPECT_EQ(r.status, 2);
  json j = json::parse(r.out);
  EXPECT_EQ(j["status"], "invalid");
  EXPECT_THAT(j["error"].get<std::string>(), testing::HasSubstr("/simulation"));
  EXPECT_THAT(r.err, testing::HasSubstr("/simulation")) << "stderr keeps the one-line error";
}

TEST(Reports, MetricsJsonHoldsEveryReportingBlockAndGoesWithTheLastOne) {
  // docs/graph-format.md: metrics.json is every report (a Kalman filter's gain without any
  // metrics block), and a completed run with no block that reports removes an earlier one.
  TempDir dir;
  const json kalman = graph(
      {{"t_end", 0.1}, {"dt", 0.001}},
      {{"src", {{"type", "sine"}}},
       {"diff",
        {{"type", "kalman_differentiator"}, {"params", {{"order", 2}, {"q", 1}, {"r", 1e-4}}}}},
       {"sink", {{"type", "memory_sink"}}}},
      json::array({{{"from", "src.y"}, {"to", "diff.u"}}, {{"from", "diff.x"}, {"to", "sink.u"}}}));
  write_file(dir / "k.json", kalman.dump());
  auto r = run_cli("run " + (dir / "k.json").string() + " --quiet --out " + (dir / "o").string());
  ASSERT_EQ(r.status, 0) << r.err;
  const json m = json::parse(read_file(dir / "o" / "metrics.json"));
  EXPECT_EQ(m["diff"]["type"], "kalman_differentiator");
  EXPECT_EQ(m["diff"]["gain"].size(), 2u);
  json plain = kalman;
  plain["blocks"].erase("diff");
  plain["connections"] = json::array({{{"from", "src.y"}, {"to", "sink.u"}}});
  write_file(dir / "p.json", plain.dump());
  r = run_cli("run " + (dir / "p.json").string() + " --quiet --out " + (dir / "o").string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "o" / "metrics.json"));
}

}  // namespace
}  // namespace blockflow::test
