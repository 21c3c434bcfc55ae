// What `blockflow run` shows: a progress bar only on a terminal, and `--json` for scripts.
#include <atomic>
#include <string>
#include <thread>

#include "support.hpp"

namespace blockflow::test {
namespace {

std::string paper(const std::string& name) {
  return (source_dir() / "graphs/paper" / name).string();
}

bool have_script() {
  return std::system("command -v script >/dev/null 2>&1") == 0;
}

/// `blockflow run` of the paper's section 4.2 graph (160 000 steps) with `args`, its standard
/// error a pseudo-terminal (util-linux `script`) or not; what the terminal got, or its standard
/// output and error. The run holds at t = 1 until the bar's quiet time (0.3 s from its start,
/// cli/progress.cpp) has surely passed, so that a bar is due at the next of its 1000 updates
/// whatever the machine's speed.
CommandResult run_held(const std::string& args, bool on_terminal) {
  TempDir tmp;
  const Hold hold;
  json g = json::parse(read_file(paper("two_step_fig4-6.json")));
  g["blocks"]["hold"] = hold.block(1);
  g["connections"].push_back({{"from", "source.y"}, {"to", "hold.u"}});
  write_file(tmp / "two_step.json", g.dump());
  const std::string run = std::string(BLOCKFLOW_EXE) + " run " + (tmp / "two_step.json").string() +
                          " --no-plots --plugin-path " + Hold::plugin_dir().string() + " " + args;
  const std::string cmd =
      on_terminal
          ? "script -qefc \"" + run + "\" /dev/null >" + (tmp / "tty").string() + " 2>&1 </dev/null"
          : run + " >" + (tmp / "out").string() + " 2>" + (tmp / "err").string() + " </dev/null";
  std::atomic<bool> ended{false};
  int raw = -1;
  std::thread command([&] {
    raw = std::system(cmd.c_str());
    ended = true;
  });
  if (hold.wait(1, [&] { return ended.load(); })) {
    // Waits out a rule of the bar's, which is in wall-clock time; no test measures it.
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
  }
  hold.release();
  command.join();
  const int status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  if (on_terminal) return {status, read_file(tmp / "tty"), ""};
  return {status, read_file(tmp / "out"), read_file(tmp / "err")};
}

TEST(Progress, ShownOnATerminal) {
  if (!have_script()) GTEST_SKIP() << "util-linux script is not installed";
  TempDir out;
  const auto r = run_held("--out " + out.path().string(), true);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_THAT(r.out, testing::HasSubstr("steps/s"));
  EXPECT_THAT(r.out, testing::HasSubstr(" left"));
  EXPECT_THAT(r.out, testing::HasSubstr("t = "));
  EXPECT_THAT(r.out, testing::HasSubstr("\r\033[K")) << "the bar erases itself";
  EXPECT_THAT(r.out, testing::HasSubstr("steps of rk4 to t = 20")) << "then the summary";
}

TEST(Progress, QuietOnATerminalWithQuiet) {
  if (!have_script()) GTEST_SKIP() << "util-linux script is not installed";
  TempDir out;
  const auto r = run_held("--quiet --out " + out.path().string(), true);
  ASSERT_EQ(r.status, 0) << r.out;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST(Progress, NothingWhenNotATerminal) {
  TempDir out;
  const auto r = run_held("--out " + out.path().string(), false);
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
