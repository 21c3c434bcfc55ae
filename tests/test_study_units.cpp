// The units the study runner is made of (studies/src/): the run index, which maps a run number
// to its point, evaluation and replicate and back; the keys set in a run's graph by JSON
// pointer, the same graph as apply_override's text gives; the pool that runs a search's
// replicates; and the CSV text of the rows.
#include <atomic>
#include <cstdlib>
#include <limits>
#include <thread>

#include "blockflow/csv.hpp"
#include "graph_keys.hpp"
#include "replicate_pool.hpp"
#include "run_index.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

using study::RunIndex;

TEST(RunIndex, AGridStudyHasOneRunATaskAndItsSeedsAreItsOwn) {
  const RunIndex index(/*points=*/3, /*replicates=*/4, /*evaluations=*/0);
  EXPECT_FALSE(index.tuning());
  EXPECT_EQ(index.runs(), 12u);
  EXPECT_EQ(index.tasks(), 12u);
  for (std::size_t run = 0; run < index.runs(); ++run) {
    const RunIndex::Place at = index.place(run);
    EXPECT_EQ(at, (RunIndex::Place{.point = run / 4, .evaluation = 0, .replicate = run % 4}));
    EXPECT_EQ(index.run(at), run);
    EXPECT_EQ(index.seed_run(at.point, at.replicate), run);
    EXPECT_EQ(index.task_of(run), run);
    EXPECT_EQ(index.runs_of(run), std::make_pair(run, run + 1));
  }
}

TEST(RunIndex, ATuningStudyHasOnePointATaskAndTheSameSeedsForEveryValueTried) {
  const RunIndex index(/*points=*/2, /*replicates=*/3, /*evaluations=*/5);
  EXPECT_TRUE(index.tuning());
  EXPECT_EQ(index.runs(), 30u);
  EXPECT_EQ(index.tasks(), 2u);
  EXPECT_EQ(index.progress_total(), 6u);
  EXPECT_EQ(index.runs_of(1), std::make_pair(std::size_t{15}, std::size_t{30}));
  for (std::size_t run = 0; run < index.runs(); ++run) {
    const RunIndex::Place at = index.place(run);
    EXPECT_EQ(run, (at.point * 5 + at.evaluation) * 3 + at.replicate);
    EXPECT_EQ(index.run(at), run);
    EXPECT_EQ(index.task_of(run), at.point);
    EXPECT_EQ(index.seed_run(at.point, at.replicate), at.point * 3 + at.replicate);
  }
}

/// A graph of a constant into a gain, its simulation without a step given.
GraphSpec gain_graph() {
  GraphSpec g;
  g.file = "g.json";
  g.doc = graph(
      {{"t_end", 1}},
      {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}}, {"k/~", {{"type", "gain"}}}},
      json::array({{{"from", "c.y"}, {"to", "k/~.u"}}}));
  return g;
}

TEST(GraphKeys, SetTheGraphThatApplyOverridesTextGives) {
  const std::vector<std::string> keys = {"c.value", "k/~.k", "simulation.dt"};
  const std::vector<json> values = {json(-2), json(std::int64_t{3}), json(0.001)};
  GraphSpec base = gain_graph();
  const study::GraphKeys set(base, keys, builtins());
  GraphSpec typed = base, text = gain_graph();
  for (std::size_t k = 0; k < keys.size(); ++k) {
    set.set(typed, k, values[k]);
    apply_override(text, keys[k] + "=" + values[k].dump(), &builtins());
  }
  EXPECT_EQ(typed.doc, text.doc);
  // A signed integer is set as the parser reads its text: unsigned.
  EXPECT_TRUE(typed.doc["blocks"]["k/~"]["params"]["k"].is_number_unsigned());
}

TEST(GraphKeys, AKeyThatDoesNotResolveFailsWithApplyOverridesMessage) {
  GraphSpec base = gain_graph();
  const study::GraphKeys set(base, {"c.nothing"}, builtins());
  GraphSpec g = base, text = gain_graph();
  std::string expected;
  try {
    apply_override(text, "c.nothing=4", &builtins());
  } catch (const GraphError& e) {
    expected = e.what();
  }
  ASSERT_FALSE(expected.empty());
  try {
    set.set(g, 0, json(4));
    FAIL() << "no error";
  } catch (const GraphError& e) {
    EXPECT_EQ(e.what(), expected);
  }
}

TEST(Csv, FieldsAreQuotedWhereTheyMustBeAndReadBack) {
  const std::vector<std::string> fields = {"a", "b,c", "say \"x\"", "line\nbreak", ""};
  std::vector<std::string> quoted;
  for (const std::string& f : fields)
    quoted.push_back(csv::field(f));
  const std::string line = csv::line(quoted);
  EXPECT_EQ(line, "a,\"b,c\",\"say \"\"x\"\"\",\"line\nbreak\",\n");
  std::string record = line.substr(0, line.size() - 1);
  std::vector<std::string_view> split;
  EXPECT_EQ(csv::split_fields(record, split), "");
  EXPECT_EQ(std::vector<std::string>(split.begin(), split.end()), fields);
  EXPECT_EQ(std::strtod(csv::number(0.1).c_str(), nullptr), 0.1);  // the shortest digits
  EXPECT_EQ(csv::number(-std::numeric_limits<double>::infinity()), "-inf");
  EXPECT_EQ(csv::number(study::kRunNaN), "");
  EXPECT_EQ(csv::value_field(json("x,y")), "\"x,y\"");
}

TEST(ReplicatePool, ABatchIsRunByTheFreeThreadsAndItsResultsComeInItsOrder) {
  std::atomic<bool> stopped{false};
  std::atomic<int> stop_at{-1};  // the run the study stops at, or none
  study::ReplicatePool pool(
      [&](const study::Plan& plan, study::RunResult& r) {
        r.run = plan.run;
        r.replicate = plan.replicate;
        return static_cast<int>(plan.run) != stop_at;
      },
      stopped);
  pool.begin_search();
  // Threads without a task of their own help until no search is under way.
  std::vector<std::thread> helpers;
  std::atomic<int> helped{0};
  for (int t = 0; t < 2; ++t)
    helpers.emplace_back([&] {
      for (;;) {
        if (pool.help_once()) {
          ++helped;
          continue;
        }
        if (!pool.wait_for_batch()) return;
      }
    });
  for (int batch = 0; batch < 20; ++batch) {
    std::vector<study::Plan> plans;
    for (std::size_t r = 0; r < 8; ++r)
      plans.push_back({.run = 100 * static_cast<std::size_t>(batch) + r, .replicate = r});
    if (batch == 19) stop_at = 1903;
    const auto [results, complete] = pool.run_batch(plans);
    ASSERT_EQ(results.size(), 8u);
    for (std::size_t r = 0; r < 8; ++r)
      EXPECT_EQ(results[r].run, plans[r].run);
    EXPECT_EQ(complete, batch != 19);
  }
  pool.end_search();
  for (std::thread& t : helpers)
    t.join();
  EXPECT_LE(helped, 20 * 8);
}

}  // namespace
}  // namespace blockflow::test
