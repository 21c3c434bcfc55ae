// A diagram's recordings, second runs, progress reports and stop requests.
#include <atomic>
#include <cmath>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

TEST(Recording, UnknownColumnAndNonRecordingBlockThrow) {
  auto d = build(graph(
      sim(1, 0.5),
      {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}}, {"rec", memory_sink({"u"})}},
      {{{"from", "c.y"}, {"to", "rec.u"}}}));
  d->run();
  EXPECT_TRUE(contains(what_of([&] { d->recording("rec").column("c.z"); }),
                       "no column 'c.z' (columns: t, c.y)"));
  EXPECT_TRUE(contains(what_of([&] { d->recording("c"); }),
                       "block 'c' (constant) keeps no recording in memory"));
  EXPECT_TRUE(
      contains(what_of([&] { d->recording("recc"); }), "no block 'recc' (did you mean 'rec'?)"));
}

TEST(Diagram, RunningTwiceGivesTheSameRecording) {
  auto d = build(graph(sim(2, 0.01),
                       {{"s", {{"type", "sine"}}},
                        {"i", {{"type", "integrator"}, {"params", {{"x0", 1}}}}},
                        {"dl", {{"type", "transport_delay"}, {"params", {{"delay", 0.3}}}}},
                        {"n", {{"type", "gaussian_noise"}, {"params", {{"seed", 3}}}}},
                        {"rec", memory_sink({"a", "b"})}},
                       {{{"from", "s.y"}, {"to", "n.u"}},
                        {{"from", "n.y"}, {"to", "i.u"}},
                        {{"from", "i.y"}, {"to", "dl.u"}},
                        {{"from", "dl.y"}, {"to", "rec.a"}},
                        {{"from", "n.y"}, {"to", "rec.b"}}}));
  d->run();
  const std::vector<double> first = d->recording("rec").data;
  const RunSummary s = d->run();
  EXPECT_EQ(s.status, RunStatus::kCompleted);
  EXPECT_EQ(s.steps, 200);
  EXPECT_DOUBLE_EQ(s.t_final, 2.0);
  EXPECT_EQ(d->recording("rec").data, first);
}

TEST(Diagram, ProgressAndStop) {
  TempDir dir;
  auto d = sine_into_csv(dir);
  std::vector<std::pair<double, double>> calls;
  RunOptions progress;
  progress.progress = [&](double t, double f) { calls.emplace_back(t, f); };
  progress.progress_every = 25;
  EXPECT_EQ(d->run(progress).status, RunStatus::kCompleted);
  ASSERT_EQ(calls.size(), 4u);  // after steps 25, 50, 75, 100
  for (std::size_t i = 0; i < calls.size(); ++i) {
    EXPECT_NEAR(calls[i].first, 0.25 * static_cast<double>(i + 1), 1e-12);
    EXPECT_DOUBLE_EQ(calls[i].second, 0.25 * static_cast<double>(i + 1));
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "p.csv"));
  // A stop request is honoured after the step in progress; the output stays partial, and the
  // completed run's file is gone (the sink removes it as the run starts).
  const std::atomic<bool> stop{true};
  RunOptions stopping;
  stopping.stop = &stop;
  const RunSummary s = d->run(stopping);
  EXPECT_EQ(s.status, RunStatus::kInterrupted);
  EXPECT_EQ(s.steps, 1);
  EXPECT_NEAR(s.t_final, 0.01, 1e-15);
  EXPECT_FALSE(std::filesystem::exists(dir / "p.csv"));
  // ... with every row recorded: t = 0 and t = 0.01.
  EXPECT_EQ(csv_numbers(read_file(dir / "p.csv.partial")),
            (std::vector<double>{0, 0, 0.01, std::sin(0.01)}));
}

}  // namespace
}  // namespace blockflow::test
