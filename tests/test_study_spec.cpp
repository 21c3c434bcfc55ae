// What a study file may ask for, and nothing silently wrong in its numbers: run counts that
// would overflow, keys of blocks a study leaves out, searches over integers and at the ends of
// log intervals, a search that reaches max_evaluations, statistics of values near the largest
// double, the order of columns, and graphs named by a study that are not regular files. Real
// files and real `blockflow` runs; the metrics are known in closed form.
#include <sys/stat.h>

#include <cmath>
#include <regex>
#include <sstream>

#include "blockflow/study.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

/// A folder holding a graph (g.json) and a study of it (s.json, its format and graph added).
struct Files {
  TempDir dir;
  Files(const json& g, json study) {
    write_file(dir / "g.json", g.dump());
    study["format"] = study::kStudyFormat;
    if (!study.contains("graph")) study["graph"] = "g.json";
    write_file(dir / "s.json", study.dump());
  }
  /// The same with the study's text as written (its keys in that order).
  Files(const json& g, const std::string& study_text) {
    write_file(dir / "g.json", g.dump());
    write_file(dir / "s.json", study_text);
  }
  std::filesystem::path study() const { return dir / "s.json"; }
  std::filesystem::path out() const { return dir / "out"; }
  CommandResult run(const std::string& options = "-q") const {
    return run_cli("study " + study().string() + " " + options + " --out " + out().string());
  }
  std::string file(const std::string& name) const { return read_file(out() / name); }
};

/// A CSV without quoted fields: its header, and its cells by column.
struct Table {
  std::vector<std::string> header;
  std::map<std::string, std::vector<std::string>> cells;
  explicit Table(const std::string& csv) {
    std::istringstream in(csv);
    std::string line, cell;
    std::getline(in, line);
    for (std::istringstream h(line); std::getline(h, cell, ',');)
      header.push_back(cell);
    while (std::getline(in, line)) {
      std::istringstream row(line);
      for (const std::string& name : header) {
        if (!std::getline(row, cell, ',')) cell.clear();
        cells[name].push_back(cell);
      }
    }
  }
  std::vector<double> numbers(const std::string& name) const {
    std::vector<double> out;
    for (const std::string& c : cells.at(name))
      out.push_back(c.empty() ? std::nan("") : std::strtod(c.c_str(), nullptr));
    return out;
  }
};

/// y = k sin(pi t) against sin(pi t) over one period: the RMSE of y is |k - 1| rms(sin), least
/// at k = 1.
json gain_graph() {
  return graph({{"t_end", 2}, {"dt", 0.01}},
               {{"src", {{"type", "sine"}, {"params", {{"omega", 3.141592653589793}}}}},
                {"g", {{"type", "gain"}, {"params", {{"k", 2}}}}},
                {"metrics", {{"type", "metrics"}}}},
               json::array({{{"from", "src.y"}, {"to", "g.u"}},
                            {{"from", "g.y"}, {"to", "metrics.estimate"}},
                            {{"from", "src.y"}, {"to", "metrics.reference"}}}));
}

TEST(StudyCount, RunsThatWouldOverflowAreRefusedWhereTheyPassTheLimit) {
  // 64 gains in a chain, each k varied over 2 values: 2^64 points, which a 64-bit count wraps
  // to 0 ("0 of 0 runs", exit 0). The count passes 10^8 at the 27th key (2^27 > 10^8 > 2^26).
  json blocks = {{"src", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"metrics", {{"type", "metrics"}}}};
  json connections = json::array();
  std::ostringstream grid;
  grid << "{\"format\": \"blockflow-study/1\", \"graph\": \"g.json\", \"grid\": {";
  std::string from = "src.y";
  for (int i = 0; i < 64; ++i) {
    char id[8];
    std::snprintf(id, sizeof id, "g%02d", i);
    blocks[id] = {{"type", "gain"}, {"params", {{"k", 1}}}};
    connections.push_back({{"from", from}, {"to", std::string(id) + ".u"}});
    from = std::string(id) + ".y";
    grid << (i ? ", " : "") << "\"" << id << ".k\": [1, 2]";
  }
  connections.push_back({{"from", from}, {"to", "metrics.estimate"}});
  connections.push_back({{"from", "src.y"}, {"to", "metrics.reference"}});
  grid << "}}";
  const Files f(graph({{"t_end", 0.1}, {"dt", 0.01}}, blocks, connections), grid.str());
  const CommandResult r = f.run();
  EXPECT_EQ(r.status, 2) << r.out << r.err;
  EXPECT_EQ(r.err, f.study().string() +
                       ": /grid/g26.k: makes the study 1.84e+19 runs (1.84e+19 points x 1 "
                       "replicates), more than the limit of 10^8\n");
  EXPECT_FALSE(std::filesystem::exists(f.out()));
  // Replicates and a tuning's evaluations count too, each where it passes the limit.
  const Files reps(gain_graph(),
                   json{{"grid", {{"g.k", {{"linspace", {1, 2, 101}}}}}}, {"replicates", 1000000}});
  EXPECT_THAT(reps.run().err, testing::HasSubstr(": /replicates: makes the study 101000000 runs "
                                                 "(101 points x 1000000 replicates)"));
  const Files tuning(
      gain_graph(),
      json{{"grid", {{"src.amplitude", {{"linspace", {1, 2, 1001}}}}}},
           {"replicates", 1000},
           {"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}}}});
  EXPECT_THAT(tuning.run().err,
              testing::HasSubstr(": /minimize/max_evaluations: makes the study 100100000 runs "
                                 "(1001 points x 1000 replicates x 100 evaluations)"));
}

TEST(StudyKeys, AKeyOfABlockTheStudyLeavesOutIsRefusedBeforeAnyRun) {
  // The sink is left out of every run: a key of it would fail them all.
  json g = gain_graph();
  g["blocks"]["sink"] = {{"type", "csv_sink"}, {"params", {{"path", "g.csv"}, {"inputs", {"y"}}}}};
  g["connections"].push_back({{"from", "g.y"}, {"to", "sink.y"}});
  const std::string left_out =
      "'sink.every' is a parameter of 'sink', a block that records, which the study leaves out "
      "of its runs";
  for (const json& study :
       {json{{"grid", {{"sink.every", {1, 2}}}}},
        json{{"zip", {{{"g.k", {1, 2}}, {"sink.every", {1, 2}}}}}}, json{{"seeds", {"sink.every"}}},
        json{{"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"sink.every", {1, 9}}}}}}}}) {
    SCOPED_TRACE(study.dump());
    const Files f(g, study);
    const CommandResult r = f.run();
    EXPECT_EQ(r.status, 2);
    EXPECT_THAT(r.err, testing::HasSubstr(left_out));
  }
  // With keep_outputs the sink runs, and so may be varied.
  const Files kept(g, json{{"grid", {{"sink.every", {1, 2}}}}, {"keep_outputs", true}});
  const CommandResult r = kept.run();
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(Table(kept.file("runs.csv")).cells.at("status"),
            (std::vector<std::string>{"ok", "ok"}));
}

/// The mean of the metric at each value of `key` that summary.csv lists.
std::map<double, double> means(const std::string& summary, const std::string& key,
                               const std::string& metric) {
  const Table t(summary);
  std::map<double, double> m;
  const auto x = t.numbers(key), y = t.numbers(metric + ".mean");
  for (std::size_t i = 0; i < x.size(); ++i)
    m[x[i]] = y[i];
  return m;
}

TEST(StudyMinimize, ReachingMaxEvaluationsGivesTheBestPointFoundMarkedNotConverged) {
  // tol 1e-9 cannot be met in 4 evaluations: the search stops there with what it found.
  const Files f(gain_graph(), json{{"minimize",
                                    {{"metric", "metrics.g.y.rmse"},
                                     {"over", {{"g.k", {0, 3}}}},
                                     {"tol", 1e-9},
                                     {"max_evaluations", 4}}}});
  const CommandResult r = f.run();
  ASSERT_EQ(r.status, 0) << r.err;
  const Table m(f.file("minimize.csv"));
  EXPECT_EQ(m.header, (std::vector<std::string>{"g.k.argmin", "metrics.g.y.rmse.minimum",
                                                "evaluations", "converged"}));
  EXPECT_EQ(m.cells.at("evaluations"), std::vector<std::string>{"4"});
  EXPECT_EQ(m.cells.at("converged"), std::vector<std::string>{"false"});
  // The best of the 4 values tried, whose mean summary.csv lists.
  const auto tried = means(f.file("summary.csv"), "g.k", "metrics.g.y.rmse");
  ASSERT_EQ(tried.size(), 4u);
  const auto best = std::min_element(tried.begin(), tried.end(),
                                     [](auto& a, auto& b) { return a.second < b.second; });
  EXPECT_EQ(m.numbers("g.k.argmin")[0], best->first);
  EXPECT_EQ(m.numbers("metrics.g.y.rmse.minimum")[0], best->second);
  const json report = json::parse(f.file("study.json"))["minimize"];
  EXPECT_EQ(report["not_converged"], 1);
  EXPECT_EQ(report["points"][0]["converged"], false);
  // A search that meets its tolerance says so.
  const Files ok(gain_graph(),
                 json{{"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}}}});
  ASSERT_EQ(ok.run().status, 0);
  EXPECT_EQ(Table(ok.file("minimize.csv")).cells.at("converged"), std::vector<std::string>{"true"});
}

TEST(StudyMinimize, ALogScaleSearchTriesOnlyValuesWithinItsBounds) {
  // log10(2000) and back is 2000 + 1 ulp: the values tried are clamped to the bounds.
  const Files f(
      gain_graph(),
      json{{"minimize",
            {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {1, 2000}}}}, {"scale", "log"}}}});
  ASSERT_EQ(f.run().status, 0);
  const auto k = Table(f.file("runs.csv")).numbers("g.k");
  ASSERT_FALSE(k.empty());
  for (const double v : k) {
    EXPECT_GE(v, 1.0);
    EXPECT_LE(v, 2000.0);
  }
  EXPECT_EQ(*std::max_element(k.begin(), k.end()), 2000.0) << "Boost's Brent starts at the top";
}

/// A ramp's Savitzky-Golay mean over its last `window` samples (degree 0) against the ramp
/// delayed by c = 0.1815 s: the estimate is t - (window - 1) dt / 2, so the error is the
/// constant c - (window - 1) dt / 2 and its RMSE |0.1815 - (window - 1) 0.005|, least over the
/// integers at window = 37 (0.0015; 38 gives 0.0035).
json window_graph() {
  return graph({{"t_end", 5}, {"dt", 0.01}},
               {{"ramp", {{"type", "ramp"}}},
                {"late", {{"type", "ramp"}, {"params", {{"initial", -0.1815}}}}},
                {"sg",
                 {{"type", "savitzky_golay_differentiator"},
                  {"params", {{"order", 1}, {"degree", 0}, {"window", 21}}}}},
                {"metrics", {{"type", "metrics"}, {"params", {{"t_from", 4.5}}}}}},
               json::array({{{"from", "ramp.y"}, {"to", "sg.u"}},
                            {{"from", "sg.x"}, {"to", "metrics.estimate"}},
                            {{"from", "late.y"}, {"to", "metrics.reference"}}}));
}

TEST(StudyMinimize, AnIntegerParameterIsSearchedOverTheIntegers) {
  for (const char* scale : {"linear", "log"}) {
    SCOPED_TRACE(scale);
    const Files f(window_graph(), json{{"minimize",
                                        {{"metric", "metrics.sg.x.rmse"},
                                         {"over", {{"sg.window", {1, 400}}}},
                                         {"scale", scale}}}});
    const CommandResult r = f.run();
    ASSERT_EQ(r.status, 0) << r.err;
    const Table runs(f.file("runs.csv"));
    for (std::size_t i = 0; i < runs.cells.at("status").size(); ++i) {
      EXPECT_EQ(runs.cells.at("status")[i], "ok") << runs.cells.at("error")[i];
      EXPECT_THAT(runs.cells.at("sg.window")[i], testing::MatchesRegex("[0-9]+"));
    }
    const Table m(f.file("minimize.csv"));
    EXPECT_EQ(m.cells.at("sg.window.argmin"), std::vector<std::string>{"37"});
    EXPECT_NEAR(m.numbers("metrics.sg.x.rmse.minimum")[0], 0.0015, 1e-9);
    EXPECT_EQ(m.cells.at("converged"), std::vector<std::string>{"true"});
    // Its neighbours were tried, each worse by 0.005 or 0.002 (the closed form).
    const auto tried = means(f.file("summary.csv"), "sg.window", "metrics.sg.x.rmse");
    ASSERT_TRUE(tried.contains(36) && tried.contains(38));
    EXPECT_NEAR(tried.at(36), 0.0065, 1e-9);
    EXPECT_NEAR(tried.at(38), 0.0035, 1e-9);
    EXPECT_EQ(json::parse(f.file("study.json"))["minimize"]["points"][0]["argmin"], 37);
  }
}

TEST(StudyMinimize, BoundsWhoseWidthOverflowsAreRefused) {
  const Files f(
      gain_graph(),
      json{{"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {-1e308, 1e308}}}}}}});
  const CommandResult r = f.run();
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("/minimize/over/g.k: must be [low, high] with high - low "
                                        "a finite number, got 1e+308 - -1e+308 = Inf"));
}

TEST(Statistics, ValuesNearTheLargestDoubleHaveAFiniteMeanAndSpread) {
  // 40 values of 5.8e306: their sum, 2.3e308, is beyond the largest double; the mean is not.
  const study::Statistics same = study::statistics(std::vector<double>(40, 5.8e306));
  EXPECT_DOUBLE_EQ(same.mean, 5.8e306);
  EXPECT_EQ(same.std, 0);
  EXPECT_DOUBLE_EQ(same.ci95_low, 5.8e306);
  // +-1.5e308 twice each: mean 0, s^2 = 4 (1.5e308)^2 / 3.
  const study::Statistics spread = study::statistics({1.5e308, -1.5e308, 1.5e308, -1.5e308});
  EXPECT_EQ(spread.mean, 0);
  EXPECT_DOUBLE_EQ(spread.std, 1.5e308 * std::sqrt(4.0 / 3));
  // Ordinary values: the plain sums, to the last bit (the scaling is by powers of two).
  const std::vector<double> v = {0.1, 0.7, 1e-3, 250.5, 3.25};
  double sum = 0, d1 = 0, d2 = 0;
  for (const double x : v) {
    sum += x;
    d1 += x - v[0];
    d2 += (x - v[0]) * (x - v[0]);
  }
  const study::Statistics plain = study::statistics(v);
  EXPECT_EQ(plain.mean, sum / 5);
  EXPECT_EQ(plain.std, std::sqrt((d2 - d1 * d1 / 5) / 4));
}

TEST(StudySummary, TheMeanOfValuesNearTheLargestDoubleIsThatValue) {
  // Every run's max |error| is 5.8e306 exactly: 40 replicates' mean is too, not inf.
  const Files f(graph({{"t_end", 0.05}, {"dt", 0.01}},
                      {{"big", {{"type", "constant"}, {"params", {{"value", 5.8e306}}}}},
                       {"zero", {{"type", "constant"}, {"params", {{"value", 0}}}}},
                       {"metrics", {{"type", "metrics"}}}},
                      json::array({{{"from", "big.y"}, {"to", "metrics.estimate"}},
                                   {{"from", "zero.y"}, {"to", "metrics.reference"}}})),
                json{{"replicates", 40}});
  ASSERT_EQ(f.run().status, 0);
  const Table s(f.file("summary.csv"));
  EXPECT_DOUBLE_EQ(s.numbers("metrics.big.y.max_abs_error.mean")[0], 5.8e306);
  EXPECT_EQ(s.numbers("metrics.big.y.max_abs_error.std")[0], 0);
}

TEST(StudyColumns, MetricsBlocksInTheGraphsOrderAndKeysInTheStudysOrder) {
  // Two metrics blocks that nothing orders (evaluation gives them in reverse), and keys written
  // out of alphabetical order.
  json g = gain_graph();
  g["blocks"]["metrics_b"] = {{"type", "metrics"}};
  g["connections"].push_back({{"from", "g.y"}, {"to", "metrics_b.estimate"}});
  g["connections"].push_back({{"from", "src.y"}, {"to", "metrics_b.reference"}});
  const Files f(g, std::string(R"({"format": "blockflow-study/1", "graph": "g.json",
                                   "grid": {"src.omega": [3, 4], "g.k": [1, 2]},
                                   "zip": [{"src.phase": [0, 1], "src.amplitude": [1, 2]}]})"));
  ASSERT_EQ(f.run().status, 0);
  const Table runs(f.file("runs.csv"));
  std::vector<std::string> keys(runs.header.begin() + 3, runs.header.begin() + 7);
  EXPECT_EQ(keys, (std::vector<std::string>{"src.omega", "g.k", "src.phase", "src.amplitude"}));
  std::vector<std::string> blocks;
  for (const std::string& c : runs.header)
    if (c.starts_with("metrics")) {
      const std::string id = c.substr(0, c.find('.'));
      if (blocks.empty() || blocks.back() != id) blocks.push_back(id);
    }
  EXPECT_EQ(blocks, (std::vector<std::string>{"metrics", "metrics_b"}));
  // The last key varies fastest: run 1 is src.omega 3, g.k 1, the zip's second step.
  EXPECT_EQ(runs.cells.at("src.phase")[1], "1");
  EXPECT_EQ(runs.cells.at("g.k")[1], "1");
  // `blockflow run` prints its tables in the graph's order too.
  const CommandResult r = run_cli("run " + (f.dir / "g.json").string() + " --no-plots --out " +
                                  (f.dir / "run").string());
  ASSERT_EQ(r.status, 0) << r.err;
  ASSERT_NE(r.out.find("metrics 'metrics_b'"), std::string::npos) << r.out;
  EXPECT_LT(r.out.find("metrics 'metrics'"), r.out.find("metrics 'metrics_b'")) << r.out;
}

TEST(StudyColumns, ReportsFollowTheOrderTheGraphFileWritesItsBlocks) {
  // "zeta" written before "alpha": the file's order, not the ids' (a json object's), for the
  // study's columns, the run's tables and metrics.json.
  TempDir dir;
  write_file(dir / "g.json", R"({"format": "blockflow-graph/1",
    "simulation": {"t_end": 1, "dt": 0.01},
    "blocks": {"src": {"type": "sine"},
               "zeta": {"type": "metrics"},
               "g": {"type": "gain", "params": {"k": 2}},
               "alpha": {"type": "metrics"}},
    "connections": [{"from": "src.y", "to": "g.u"},
                    {"from": "g.y", "to": "zeta.estimate"}, {"from": "src.y", "to": "zeta.reference"},
                    {"from": "g.y", "to": "alpha.estimate"}, {"from": "src.y", "to": "alpha.reference"}]})");
  write_file(dir / "s.json",
             R"({"format": "blockflow-study/1", "graph": "g.json", "grid": {"g.k": [1, 3]}})");
  auto r = run_cli("study " + (dir / "s.json").string() + " -q --out " + (dir / "out").string());
  ASSERT_EQ(r.status, 0) << r.err;
  const Table runs(read_file(dir / "out" / "runs.csv"));
  std::vector<std::string> blocks;
  for (const std::string& c : runs.header)
    if (c.starts_with("zeta.") || c.starts_with("alpha.")) {
      const std::string id = c.substr(0, c.find('.'));
      if (blocks.empty() || blocks.back() != id) blocks.push_back(id);
    }
  EXPECT_EQ(blocks, (std::vector<std::string>{"zeta", "alpha"}));
  r = run_cli("run " + (dir / "g.json").string() + " --out " + (dir / "run").string());
  ASSERT_EQ(r.status, 0) << r.err;
  ASSERT_NE(r.out.find("metrics 'alpha'"), std::string::npos) << r.out;
  EXPECT_LT(r.out.find("metrics 'zeta'"), r.out.find("metrics 'alpha'")) << r.out;
  const std::string m = read_file(dir / "run" / "metrics.json");
  EXPECT_LT(m.find("\"zeta\""), m.find("\"alpha\"")) << m;
}

TEST(StudyFile, TheGraphItNamesIsReadOnlyIfARegularFileOfBoundedSize) {
  // A FIFO would wait for a writer, /dev/zero and a sparse file past the limit fill memory: a
  // study naming one is refused at once, as a study file of that kind is (read_document).
  // (`timeout` only ends a hang, should one come back.)
  const Files f(gain_graph(), json::object());
  const auto fifo = f.dir / "fifo.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const auto sparse = f.dir / "sparse.json";
  write_file(sparse, " ");
  std::filesystem::resize_file(sparse, kMaxDocumentBytes + 1);
  for (const std::string& graph : {std::string("/dev/zero"), fifo.string(), sparse.string()}) {
    SCOPED_TRACE(graph);
    write_file(f.study(), json{{"format", study::kStudyFormat}, {"graph", graph}}.dump());
    const CommandResult r = run_command("timeout 60 " + std::string(BLOCKFLOW_EXE) + " study " +
                                        f.study().string() + " --out " + f.out().string());
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_THAT(r.err, testing::StartsWith(f.study().string() +
                                           ": /graph: cannot read the graph: " + graph + ": "));
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
}

}  // namespace
}  // namespace blockflow::test
