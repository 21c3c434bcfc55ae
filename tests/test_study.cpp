// Studies (studies/): the study file's grid, zip, replicates and seeds, checked against the
// graph before any run; the statistics against hand computations; every run the same as one
// `blockflow run --set` of its values; files byte-identical whatever the number of threads.
#include <cmath>
#include <functional>
#include <sstream>

#include "blockflow/study.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

using study::StudySpec;

/// A small graph: sin(t - 0.1) plus noise into the high-gain differentiator, compared with the
/// delayed truth; a csv_sink the study leaves out.
json small_graph() {
  return graph(
      {{"t_end", 2}, {"dt", 0.01}},
      {{"src", {{"type", "sine"}, {"params", {{"derivatives", 1}}}}},
       {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.1}}}}},
       {"noise", {{"type", "gaussian_noise"}, {"params", {{"sigma", 0.01}, {"seed", 1}}}}},
       {"diff",
        {{"type", "high_gain_differentiator"},
         {"params", {{"order", 2}, {"k", {2, 1}}, {"R", 10}}}}},
       {"truth", {{"type", "mux"}, {"params", {{"inputs", 2}}}}},
       {"tdelay", {{"type", "transport_delay"}, {"params", {{"delay", 0.1}}}}},
       {"sink", {{"type", "csv_sink"}, {"params", {{"path", "g.csv"}, {"inputs", {"x"}}}}}},
       {"metrics", {{"type", "metrics"}, {"params", {{"t_from", 1}}}}}},
      json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                   {{"from", "delay.y"}, {"to", "noise.u"}},
                   {{"from", "noise.y"}, {"to", "diff.u"}},
                   {{"from", "src.y"}, {"to", "truth.u0"}},
                   {{"from", "src.dy"}, {"to", "truth.u1"}},
                   {{"from", "truth.y"}, {"to", "tdelay.u"}},
                   {{"from", "diff.x"}, {"to", "sink.x"}},
                   {{"from", "diff.x"}, {"to", "metrics.estimate"}},
                   {{"from", "tdelay.y"}, {"to", "metrics.reference"}}}));
}

/// A folder with g.json (small_graph) and the study `doc` as s.json.
struct StudyDir {
  TempDir dir;
  explicit StudyDir(json doc) {
    write_file(dir / "g.json", small_graph().dump());
    doc["format"] = study::kStudyFormat;
    if (!doc.contains("graph")) doc["graph"] = "g.json";
    write_file(dir / "s.json", doc.dump());
  }
  std::filesystem::path file() const { return dir / "s.json"; }
  StudySpec load() const { return study::load_study(file(), with_plugins()); }
};

TEST(Statistics, MeanStdAndTheStudentTInterval) {
  // 1, 2, 3, 4: mean 2.5, s^2 = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3; t_{0.975, 3} =
  // 3.182446305284263 (tables), so the half width is t s / sqrt(4).
  const study::Statistics s = study::statistics({1, 2, 3, 4});
  EXPECT_EQ(s.n, 4u);
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(5.0 / 3));
  const double half = 3.182446305284263 * std::sqrt(5.0 / 3) / 2;
  EXPECT_NEAR(s.ci95_low, 2.5 - half, 1e-12);
  EXPECT_NEAR(s.ci95_high, 2.5 + half, 1e-12);
  // Two values: t_{0.975, 1} = 12.706204736174707.
  const study::Statistics two = study::statistics({1, 3});
  EXPECT_NEAR(two.ci95_high - two.mean, 12.706204736174707 * std::sqrt(2.0) / std::sqrt(2.0), 1e-9);
  const study::Statistics one = study::statistics({7});
  EXPECT_EQ(one.n, 1u);
  EXPECT_EQ(one.mean, 7);
  EXPECT_TRUE(std::isnan(one.std));
}

TEST(StudyFile, GridLinspaceLogspaceAndZipMakeThePoints) {
  const StudyDir d(
      {{"grid",
        {{"diff.R", {{"linspace", {10, 20, 3}}}}, {"noise.sigma", {{"logspace", {-3, -1, 2}}}}}},
       {"zip", {{{"delay.delay", {0.1, 0.2}}, {"tdelay.delay", {0.1, 0.2}}}}},
       {"replicates", 3}});
  const StudySpec s = d.load();
  EXPECT_EQ(s.points(), 3u * 2 * 2);
  EXPECT_EQ(s.runs(), 36u);
  EXPECT_EQ(s.varied_keys(),
            (std::vector<std::string>{"diff.R", "noise.sigma", "delay.delay", "tdelay.delay"}));
  // The last axis varies fastest; a zip group's keys together.
  const auto p = s.point(5);  // R index 1, sigma index 0, zip index 1
  EXPECT_EQ(p[0].second.get<double>(), 15);
  EXPECT_EQ(p[1].second.get<double>(), std::pow(10.0, -3));
  EXPECT_EQ(p[2].second.get<double>(), 0.2);
  EXPECT_EQ(p[3].second.get<double>(), 0.2);
  EXPECT_EQ(s.point(11)[0].second.get<double>(), 20);  // linspace ends exactly at stop
  EXPECT_EQ(s.sinks, std::vector<std::string>{"sink"});
  ASSERT_FALSE(s.metric_columns.empty());
  EXPECT_EQ(s.metric_columns.front(), "metrics.diff.x[0].bias");
}

TEST(StudyFile, SeedsDependOnTheRunAndTheKeyOnly) {
  const StudyDir d({{"replicates", 4}, {"seeds", {"noise.seed"}}, {"seed", 5}});
  const StudySpec s = d.load();
  std::set<std::uint64_t> seen;
  for (std::size_t run = 0; run < 4; ++run) {
    const std::uint64_t v = s.run_seed(run, 0);
    EXPECT_LT(v, std::uint64_t{1} << 53);
    seen.insert(v);
    EXPECT_EQ(v, d.load().run_seed(run, 0));
  }
  EXPECT_EQ(seen.size(), 4u);
}

TEST(StudyFile, TheShippedStudiesLoad) {
  // graphs/studies/: every key and value checked against its graph (a metrics block with
  // max_lag is asked for its columns before any run).
  for (const char* name : {"noise_vs_gain.json", "delta_g.json"}) {
    SCOPED_TRACE(name);
    const StudySpec s = study::load_study(source_dir() / "graphs/studies" / name, with_plugins());
    EXPECT_GT(s.runs(), 1u);
    EXPECT_FALSE(s.metric_columns.empty());
    EXPECT_EQ(s.seeds, std::vector<std::string>{"noise.seed"});
  }
}

TEST(StudyFile, TheShippedStudiesReferenceAndMeetTheStudySchema) {
  const auto schema = source_dir() / "docs/schema/blockflow-study-1.schema.json";
  std::string files;
  for (const char* name : {"noise_vs_gain.json", "delta_g.json"}) {
    const auto f = source_dir() / "graphs/studies" / name;
    const json doc = json::parse(read_file(f));
    ASSERT_TRUE(doc.contains("$schema")) << f;
    EXPECT_TRUE(
        std::filesystem::equivalent(f.parent_path() / doc["$schema"].get<std::string>(), schema));
    files += " '" + f.string() + "'";
  }
  const CommandResult r =
      run_command(std::string(kPython) + " " + (source_dir() / "tests/validate_json.py").string() +
                  " " + schema.string() + files);
  EXPECT_EQ(r.status, 0) << r.out << r.err;
  // The schema's keys are the ones the reader takes: an unknown key is refused by both.
  const json properties = json::parse(read_file(schema))["properties"];
  for (const auto& [key, v] : properties.items()) {
    if (key == "format" || key == "graph") continue;
    json doc = {{"graph", "g.json"}};
    doc[key] = key == "set" || key == "grid"                      ? json::object()
               : key == "zip" || key == "seeds" || key == "plots" ? json::array()
               : key == "replicates"                              ? json(1)
               : key == "seed"                                    ? json(0)
               : key == "keep_outputs"                            ? json(false)
               : key == "minimize"
                   ? json{{"metric", "metrics.diff.x[0].rmse"}, {"over", {{"diff.R", {5, 50}}}}}
                   : json("text");
    SCOPED_TRACE(key);
    EXPECT_NO_THROW(StudyDir(doc).load());
  }
}

/// The error line of `blockflow study` for the study `doc`, and its exit status.
CommandResult study_cli(const json& doc) {
  const StudyDir d(doc);
  return run_cli("study " + d.file().string() + " --out " + (d.dir / "out").string());
}

/// Cell `column` of every row of a CSV without quoted fields.
std::vector<std::string> column(const std::string& csv, const std::string& name) {
  std::istringstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  for (std::istringstream h(line); std::getline(h, line, ',');)
    header.push_back(line);
  const auto at =
      static_cast<std::size_t>(std::find(header.begin(), header.end(), name) - header.begin());
  std::vector<std::string> out;
  while (std::getline(in, line)) {
    std::istringstream row(line);
    std::string cell;
    for (std::size_t i = 0; i <= at && std::getline(row, cell, ','); ++i) {
    }
    out.push_back(cell);
  }
  return out;
}

/// The lines of `text`, each with its line break.
std::vector<std::string> lines_of(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);)
    lines.push_back(line + "\n");
  return lines;
}

/// Writes `rows` as `out`/runs.csv.partial, as an interrupted study of the one that wrote
/// `whole` leaves it: with its record of the study (the identity in `whole`/study.json).
void write_partial(const std::filesystem::path& out, const std::filesystem::path& whole,
                   const std::string& rows) {
  write_file(out / "runs.csv.partial", rows);
  write_file(out / "runs.csv.partial.json",
             json::parse(read_file(whole / "study.json"))["identity"].dump());
}

TEST(Study, EveryRunIsTheRunOfItsOverridesAndThreadsDoNotChangeTheFiles) {
  const StudyDir d({{"grid", {{"diff.R", {10, 30}}, {"noise.sigma", {0.001, 0.01}}}},
                    {"replicates", 3},
                    {"seeds", {"noise.seed"}},
                    {"seed", 11}});
  const auto one = d.dir / "one", two = d.dir / "two";
  const CommandResult r1 =
      run_cli("study " + d.file().string() + " --jobs 1 -q --out " + one.string());
  ASSERT_EQ(r1.status, 0) << r1.err;
  const CommandResult r2 =
      run_cli("study " + d.file().string() + " --jobs 2 -q --out " + two.string());
  ASSERT_EQ(r2.status, 0) << r2.err;
  const std::string runs = read_file(one / "runs.csv");
  EXPECT_EQ(runs, read_file(two / "runs.csv"));
  EXPECT_EQ(read_file(one / "summary.csv"), read_file(two / "summary.csv"));
  EXPECT_FALSE(std::filesystem::exists(one / "g.csv")) << "the sinks are left out";
  EXPECT_FALSE(std::filesystem::exists(one / "runs.csv.partial"));
  // Run 7 (point 2: R = 30, sigma = 0.001; replicate 1) as one `blockflow run --set`.
  const StudySpec s = d.load();
  const std::string seed = std::to_string(s.run_seed(7, 0));
  EXPECT_EQ(column(runs, "noise.seed")[7], seed);
  EXPECT_EQ(column(runs, "diff.R")[7], "30");
  const auto single = d.dir / "single";
  const CommandResult r =
      run_cli("run " + (d.dir / "g.json").string() +
              " --set diff.R=30 --set noise.sigma=0.001 --set noise.seed=" + seed + " -q --out " +
              single.string());
  ASSERT_EQ(r.status, 0) << r.err;
  const json metrics = json::parse(read_file(single / "metrics.json"))["metrics"]["elements"];
  for (std::size_t e = 0; e < 2; ++e)
    for (const char* stat : {"rmse", "max_abs_error", "bias"}) {
      const std::string name = "metrics.diff.x[" + std::to_string(e) + "]." + stat;
      SCOPED_TRACE(name);
      EXPECT_EQ(std::strtod(column(runs, name)[7].c_str(), nullptr),
                metrics[e][stat].get<double>());
    }
  // summary.csv: point 2's mean over its 3 replicates, by hand.
  const std::string summary = read_file(one / "summary.csv");
  double sum = 0;
  for (std::size_t i = 6; i < 9; ++i)
    sum += std::strtod(column(runs, "metrics.diff.x[1].rmse")[i].c_str(), nullptr);
  EXPECT_NEAR(std::strtod(column(summary, "metrics.diff.x[1].rmse.mean")[2].c_str(), nullptr),
              sum / 3, 1e-15);
  EXPECT_EQ(column(summary, "n")[2], "3");
  const json report = json::parse(read_file(one / "study.json"));
  EXPECT_EQ(report["runs"], 12);
  EXPECT_EQ(report["run_seconds"].size(), 12u);
}

TEST(Study, AFailingRunIsRecordedAndTheStudyGoesOn) {
  // R = 2000 alone builds at dt = 0.01 ... no: each value builds with the other axis at its
  // first value; together R = 2000 and dt = 0.01 make the step unstable, refused at build.
  const StudyDir d({{"grid", {{"diff.R", {10, 2000}}, {"simulation.dt", {0.0001, 0.01}}}},
                    {"set", {{"simulation.t_end", 0.2}, {"metrics.t_from", 0.15}}}});
  const CommandResult r =
      run_cli("study " + d.file().string() + " -q --out " + (d.dir / "out").string());
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("blockflow: 1 of 4 runs failed"));
  const std::string runs = read_file(d.dir / "out" / "runs.csv");
  EXPECT_EQ(column(runs, "status"), (std::vector<std::string>{"ok", "ok", "ok", "failed"}));
  const json report = json::parse(read_file(d.dir / "out" / "study.json"));
  ASSERT_EQ(report["failures"].size(), 1u);
  EXPECT_EQ(report["failures"][0]["run"], 3);
  EXPECT_THAT(report["failures"][0]["error"].get<std::string>(), testing::HasSubstr("step"));
}

TEST(Study, ResumeKeepsTheFinishedRunsAndGivesTheSameFiles) {
  const StudyDir d(
      {{"grid", {{"diff.R", {10, 30}}}}, {"replicates", 5}, {"seeds", {"noise.seed"}}});
  const auto whole = d.dir / "whole", cut = d.dir / "cut";
  ASSERT_EQ(run_cli("study " + d.file().string() + " -q --out " + whole.string()).status, 0);
  const std::string runs = read_file(whole / "runs.csv");
  // As a kill leaves it: the header, runs 0-3 and 8 finished, run 9 cut short mid-row.
  const std::vector<std::string> lines = lines_of(runs);
  write_partial(
      cut, whole,
      lines[0] + lines[1] + lines[2] + lines[3] + lines[4] + lines[9] + lines[10].substr(0, 10));
  const CommandResult r = run_cli("study " + d.file().string() + " --resume --out " + cut.string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("10 of 10 runs (2 points x 5)"));
  EXPECT_THAT(r.out, testing::HasSubstr("5 kept from before"));
  EXPECT_EQ(read_file(cut / "runs.csv"), runs);
  EXPECT_EQ(read_file(cut / "summary.csv"), read_file(whole / "summary.csv"));
  // A partial file of another study is refused, not mixed in.
  write_partial(cut, whole, "run,point,other\n");
  const CommandResult other =
      run_cli("study " + d.file().string() + " --resume --out " + cut.string());
  EXPECT_EQ(other.status, 2);
  EXPECT_THAT(other.err, testing::HasSubstr("runs.csv.partial: is not from this study"));
}

TEST(Study, AnInterruptedStudyKeepsItsRunsAndResumes) {
  // SIGINT while the study runs: exit 1, the finished runs in runs.csv.partial; --resume then
  // gives the files of a study that was never interrupted. Runs 0-3 (hold.at beyond t_end) run
  // through; runs 4 and 5, one on each of the 2 threads, hold at t = 1 until the signal has
  // come, so runs 0-3 are exactly the finished ones.
  const Hold hold;
  const StudyDir d(
      {{"grid", {{"hold.at", {1000, 1}}}}, {"replicates", 4}, {"seeds", {"noise.seed"}}});
  json g = small_graph();
  g["blocks"]["hold"] = hold.block(1);
  g["connections"].push_back({{"from", "src.y"}, {"to", "hold.u"}});
  write_file(d.dir / "g.json", g.dump());
  const auto out = d.dir / "out", whole = d.dir / "whole";
  const std::string study = "study " + d.file().string() + " -q --jobs 2 --plugin-path " +
                            Hold::plugin_dir().string() + " --out ";
  const pid_t pid = spawn_cli({"study", d.file().string(), "-q", "--jobs", "2", "--plugin-path",
                               Hold::plugin_dir().string(), "--out", out.string()},
                              "/dev/null", d.dir / "err");
  ASSERT_TRUE(hold.wait(2, pid));
  ASSERT_TRUE(send_signal(pid, SIGINT));
  hold.release();
  EXPECT_EQ(wait_for(pid), 1) << read_file(d.dir / "err");
  EXPECT_THAT(read_file(d.dir / "err"), testing::HasSubstr("study interrupted after 4 runs"));
  ASSERT_TRUE(std::filesystem::exists(out / "runs.csv.partial"));
  EXPECT_FALSE(std::filesystem::exists(out / "runs.csv"));
  const std::string kept = read_file(out / "runs.csv.partial");
  EXPECT_EQ(std::count(kept.begin(), kept.end(), '\n'), 5) << "the header and runs 0-3:\n" << kept;
  const CommandResult resumed = run_cli(study + out.string() + " --resume");
  ASSERT_EQ(resumed.status, 0) << resumed.err;
  ASSERT_EQ(run_cli(study + whole.string()).status, 0);
  EXPECT_EQ(read_file(out / "runs.csv"), read_file(whole / "runs.csv"));
  EXPECT_EQ(read_file(out / "summary.csv"), read_file(whole / "summary.csv"));
}

/// A folder with a graph whose metric is known in closed form: y = k sin(t) against sin(t), so
/// the RMSE of y is |k - 1| rms(sin) and its minimum is at k = 1 (one period, t in [0, 2]).
struct GainStudy {
  TempDir dir;
  explicit GainStudy(json study) {
    write_file(dir / "g.json",
               graph({{"t_end", 2}, {"dt", 0.01}},
                     {{"src", {{"type", "sine"}, {"params", {{"omega", 3.141592653589793}}}}},
                      {"g", {{"type", "gain"}, {"params", {{"k", 2}}}}},
                      {"metrics", {{"type", "metrics"}}}},
                     json::array({{{"from", "src.y"}, {"to", "g.u"}},
                                  {{"from", "g.y"}, {"to", "metrics.estimate"}},
                                  {{"from", "src.y"}, {"to", "metrics.reference"}}}))
                   .dump());
    study["format"] = study::kStudyFormat;
    study["graph"] = "g.json";
    write_file(dir / "s.json", study.dump());
  }
};

TEST(StudyMinimize, FindsTheArgminOfAKnownMetricOnBothScales) {
  for (const char* scale : {"linear", "log"}) {
    SCOPED_TRACE(scale);
    const GainStudy d(
        json{{"minimize",
              {{"metric", "metrics.g.y.rmse"},
               {"over", {{"g.k", scale == std::string("log") ? json{0.1, 10} : json{0, 3}}}},
               {"scale", scale},
               {"tol", 0.001}}}});
    const auto out = d.dir / "out";
    const CommandResult r =
        run_cli("study " + (d.dir / "s.json").string() + " --out " + out.string());
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_THAT(r.out, testing::HasSubstr("minimised metrics.g.y.rmse over g.k at 1 points"));
    const json result = json::parse(read_file(out / "study.json"))["minimize"]["points"][0];
    EXPECT_NEAR(result["argmin"].get<double>(), 1.0, 0.01);
    // rms(sin) over a whole period is about 1/sqrt(2) (0.7053 over the 201 samples): the
    // minimum is |k - 1| rms(sin) at the argmin.
    EXPECT_NEAR(result["minimum"].get<double>(),
                std::abs(result["argmin"].get<double>() - 1) / std::sqrt(2.0), 1e-4);
    EXPECT_LE(result["evaluations"].get<std::size_t>(), 100u);
    const std::string table = read_file(out / "minimize.csv");
    EXPECT_THAT(table,
                testing::HasSubstr("g.k.argmin,metrics.g.y.rmse.minimum,evaluations,converged\n"));
    EXPECT_EQ(column(read_file(out / "runs.csv"), "status").size(),
              result["evaluations"].get<std::size_t>());
  }
}

TEST(StudyMinimize, EachPointOfTheGridAndThreadsDoNotChangeTheFiles) {
  // The amplitude a scales the reference too (both are src.y): y - reference = (k - 1) a sin(t),
  // so at every point the argmin is k = 1, and the files are the same on 1 and 2 threads.
  const GainStudy d(
      json{{"grid", {{"src.amplitude", {0.5, 1, 2}}}},
           {"minimize",
            {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0.1, 4}}}}, {"tol", 1e-4}}}});
  const auto one = d.dir / "one", two = d.dir / "two";
  const std::string study = "study " + (d.dir / "s.json").string() + " -q ";
  ASSERT_EQ(run_cli(study + "--jobs 1 --out " + one.string()).status, 0);
  ASSERT_EQ(run_cli(study + "--jobs 2 --out " + two.string()).status, 0);
  for (const char* f : {"runs.csv", "summary.csv", "minimize.csv"})
    EXPECT_EQ(read_file(one / f), read_file(two / f)) << f;
  const auto argmin = column(read_file(one / "minimize.csv"), "g.k.argmin");
  ASSERT_EQ(argmin.size(), 3u);
  for (const std::string& v : argmin)
    EXPECT_NEAR(std::strtod(v.c_str(), nullptr), 1.0, 1e-3);
}

TEST(StudyMinimize, OnePointsReplicatesRunOnEveryThreadWithTheSameFiles) {
  // One point: its search is one task, and the replicates of each value it tries are what the
  // other threads take. The files are those of one thread; a study cut short resumes to them.
  const StudyDir d({{"grid", {{"noise.sigma", {0.01}}}},
                    {"minimize",
                     {{"metric", "metrics.diff.x[1].rmse"},
                      {"over", {{"diff.R", {2, 50}}}},
                      {"scale", "log"},
                      {"tol", 0.02}}},
                    {"replicates", 5},
                    {"seeds", {"noise.seed"}},
                    {"seed", 3}});
  const auto one = d.dir / "one", three = d.dir / "three";
  const std::string study = "study " + d.file().string() + " -q ";
  ASSERT_EQ(run_cli(study + "--jobs 1 --out " + one.string()).status, 0);
  const CommandResult r = run_cli(study + "--jobs 3 --out " + three.string());
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* f : {"runs.csv", "summary.csv", "minimize.csv"})
    EXPECT_EQ(read_file(one / f), read_file(three / f)) << f;
  EXPECT_EQ(json::parse(read_file(three / "study.json"))["jobs"], 3);
  EXPECT_EQ(json::parse(read_file(one / "study.json"))["jobs"], 1);

  const std::vector<std::string> lines = lines_of(read_file(one / "runs.csv"));
  ASSERT_GT(lines.size(), 12u);
  const auto cut = d.dir / "cut";
  write_partial(cut, one, lines[0] + lines[1] + lines[2] + lines[4] + lines[11]);
  const CommandResult resumed = run_cli(study + "--jobs 3 --resume --out " + cut.string());
  ASSERT_EQ(resumed.status, 0) << resumed.err;
  for (const char* f : {"runs.csv", "summary.csv", "minimize.csv"})
    EXPECT_EQ(read_file(one / f), read_file(cut / f)) << f;
}

/// `mpirun -n 2` (with what it needs to run as root, and more ranks than cores) before
/// `blockflow args`; "" when blockflow was built without MPI.
std::string mpirun(int ranks) {
  const std::string mpiexec = BLOCKFLOW_MPIEXEC;
  if (mpiexec.empty()) return "";
  // ASan's leak check would report what OpenMPI keeps until exit.
  return "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 "
         "OMPI_MCA_rmaps_base_oversubscribe=1 "
         "ASAN_OPTIONS=detect_leaks=0 " +
         mpiexec + " -n " + std::to_string(ranks) + " ";
}

TEST(StudyMpi, TwoRanksWriteTheFilesOfOneThread) {
  if (mpirun(2).empty()) GTEST_SKIP() << "blockflow was built without MPI";
  // Runs of 200 000 steps (tens of ms each), so that rank 1 is up before rank 0's threads have
  // taken every run.
  const StudyDir d({{"set", {{"simulation.dt", 1e-5}}},
                    {"grid", {{"diff.R", {10, 30}}, {"noise.sigma", {0.001, 0.01}}}},
                    {"replicates", 4},
                    {"seeds", {"noise.seed"}},
                    {"seed", 5}});
  const auto one = d.dir / "one", two = d.dir / "two";
  const std::string study = "study " + d.file().string() + " -q ";
  const CommandResult r1 = run_cli(study + "--jobs 1 --out " + one.string());
  ASSERT_EQ(r1.status, 0) << r1.err;
  const CommandResult r2 =
      run_command(mpirun(2) + BLOCKFLOW_EXE + " " + study + "--jobs 2 --out " + two.string());
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_EQ(r2.out, "") << "only rank 0 prints, and -q: nothing";
  EXPECT_EQ(read_file(one / "runs.csv"), read_file(two / "runs.csv"));
  EXPECT_EQ(read_file(one / "summary.csv"), read_file(two / "summary.csv"));
  const json report = json::parse(read_file(two / "study.json"));
  EXPECT_EQ(report["ranks"], 2);
  ASSERT_EQ(report["runs_by_rank"].size(), 2u);
  EXPECT_EQ(report["runs_by_rank"][0].get<int>() + report["runs_by_rank"][1].get<int>(), 16);
  EXPECT_GT(report["runs_by_rank"][1].get<int>(), 0) << "rank 1 made runs";
}

TEST(StudyMpi, TuningAndResumeAcrossRanks) {
  if (mpirun(2).empty()) GTEST_SKIP() << "blockflow was built without MPI";
  // Tuning: each point's search on some rank, the files those of one thread.
  const GainStudy g(
      json{{"grid", {{"src.amplitude", {0.5, 1, 2, 3}}}},
           {"minimize",
            {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0.1, 4}}}}, {"tol", 1e-3}}}});
  const auto one = g.dir / "one", two = g.dir / "two";
  const std::string study = "study " + (g.dir / "s.json").string() + " -q ";
  ASSERT_EQ(run_cli(study + "--jobs 1 --out " + one.string()).status, 0);
  const CommandResult r =
      run_command(mpirun(2) + BLOCKFLOW_EXE + " " + study + "--jobs 1 --out " + two.string());
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* f : {"runs.csv", "summary.csv", "minimize.csv"})
    EXPECT_EQ(read_file(one / f), read_file(two / f)) << f;

  // Resume: rank 0 hands each task the rows of it that an earlier study finished.
  const StudyDir d(
      {{"grid", {{"diff.R", {10, 30}}}}, {"replicates", 5}, {"seeds", {"noise.seed"}}});
  const auto whole = d.dir / "whole", cut = d.dir / "cut";
  ASSERT_EQ(run_cli("study " + d.file().string() + " -q --out " + whole.string()).status, 0);
  const std::vector<std::string> lines = lines_of(read_file(whole / "runs.csv"));
  write_partial(cut, whole, lines[0] + lines[2] + lines[3] + lines[7] + lines[10]);
  const CommandResult resumed = run_command(mpirun(2) + BLOCKFLOW_EXE + " study " +
                                            d.file().string() + " --resume --out " + cut.string());
  ASSERT_EQ(resumed.status, 0) << resumed.err;
  EXPECT_THAT(resumed.out, testing::HasSubstr("4 kept from before"));
  EXPECT_EQ(read_file(cut / "runs.csv"), read_file(whole / "runs.csv"));
  EXPECT_EQ(read_file(cut / "summary.csv"), read_file(whole / "summary.csv"));
}

TEST(StudyMpi, AStudyThatCannotStartIsReportedOnceNotByEveryRank) {
  if (mpirun(2).empty()) GTEST_SKIP() << "blockflow was built without MPI";
  // Every rank reads the study and finds the same fault: one line says so, with status 2.
  const StudyDir bad(json{{"grid", {{"diff.nope", {1, 2}}}}});
  const CommandResult r =
      run_command(mpirun(2) + BLOCKFLOW_EXE + " study " + bad.file().string() + " -q");
  EXPECT_EQ(r.status, 2) << r.err;
  // (mpirun adds its own lines about the abort.)
  auto lines_with = [](const std::string& text, const std::string& part) {
    std::istringstream in(text);
    int n = 0;
    for (std::string line; std::getline(in, line);)
      n += line.find(part) != std::string::npos;
    return n;
  };
  EXPECT_EQ(lines_with(r.err, "/grid/diff.nope"), 1) << r.err;
  EXPECT_THAT(r.err, testing::Not(testing::HasSubstr("rank 1")));
  // Only rank 0 fails (its output folder is a file, which it alone checks): it alone says so,
  // with status 2 as `blockflow run` would.
  const StudyDir d(json{{"grid", {{"diff.R", {10, 30}}}}});
  write_file(d.dir / "taken", "a file");
  const CommandResult f = run_command(mpirun(2) + BLOCKFLOW_EXE + " study " + d.file().string() +
                                      " -q --out " + (d.dir / "taken").string());
  EXPECT_EQ(f.status, 2) << f.err;
  EXPECT_EQ(lines_with(f.err, "is a file"), 1) << f.err;
  EXPECT_THAT(f.err, testing::Not(testing::HasSubstr("rank 1")));
}

TEST(StudyMinimize, BadTuningIsRefusedNamingItsPointer) {
  struct Case {
    json minimize;
    std::string expected;
  };
  for (const Case& c : std::vector<Case>{
           {{{"metric", "metrics.g.y.rmsee"}, {"over", {{"g.k", {0, 3}}}}},
            "/minimize/metric: no metric 'metrics.g.y.rmsee'"},
           {{{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {3, 0}}}}},
            "/minimize/over/g.k: must be [low, high]"},
           {{{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}, {"scale", "log"}},
            "/minimize/over/g.k/0: must be > 0"},
           {{{"metric", "metrics.g.y.rmse"}, {"over", {{"g.nope", {0, 3}}}}},
            "/minimize/over/g.nope/0: 'g.nope':"},
           {{{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}, {"tol", 0}},
            "/minimize/tol:"},
       }) {
    SCOPED_TRACE(c.minimize.dump());
    const GainStudy d(json{{"minimize", c.minimize}});
    const CommandResult r =
        run_cli("study " + (d.dir / "s.json").string() + " --out " + (d.dir / "o").string());
    EXPECT_EQ(r.status, 2);
    EXPECT_THAT(r.err, testing::HasSubstr(c.expected));
  }
  const GainStudy twice(
      json{{"grid", {{"g.k", {1, 2}}}},
           {"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}}}});
  const CommandResult r =
      run_cli("study " + (twice.dir / "s.json").string() + " --out " + (twice.dir / "o").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("/minimize/over/g.k: 'g.k' is varied twice"));
}

TEST(StudyPlots, DrawTheMeanWithItsIntervalPerSeries) {
  const StudyDir d({{"grid", {{"noise.sigma", {0.001, 0.01}}, {"diff.R", {10, 30}}}},
                    {"replicates", 3},
                    {"seeds", {"noise.seed"}},
                    {"plots",
                     {{{"x", "noise.sigma"},
                       {"y", "metrics.diff.x[1].rmse"},
                       {"series", "diff.R"},
                       {"log", "xy"},
                       {"out", "rmse.png"}},
                      {{"x", "diff.R"},
                       {"y", "metrics.diff.x[0].bias"},
                       {"series", "noise.sigma"},
                       {"out", "bias.svg"}}}}});
  const auto out = d.dir / "out";
  const CommandResult r = run_cli("study " + d.file().string() + " --out " + out.string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("wrote " + (out / "rmse.png").string()));
  EXPECT_EQ(read_file(out / "rmse.png").substr(1, 3), "PNG");
  const std::string svg = read_file(out / "bias.svg");
  EXPECT_THAT(svg, testing::HasSubstr("<svg"));
  EXPECT_THAT(svg, testing::HasSubstr("noise.sigma = 0.01")) << "one line per series value";
  // The lines hold each point's mean and interval, from the runs by hand.
  const StudySpec s = d.load();
  const std::string runs = read_file(out / "runs.csv");
  const auto rmse = column(runs, "metrics.diff.x[1].rmse");
  const study::StudyResult result =
      study::run_study(s, with_plugins(), {.jobs = 1, .out_dir = d.dir / "again"});
  ASSERT_EQ(result.points.size(), 4u);
  EXPECT_EQ(read_file(d.dir / "again" / "runs.csv"), runs);
  const auto lines = study::plot_lines(s, result, s.plots[0]);
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0].label, "diff.R = 10");
  ASSERT_EQ(lines[0].points.size(), 2u);
  // Point 0 (sigma 0.001, R 10) is runs 0-2.
  const study::Statistics st = study::statistics({std::strtod(rmse[0].c_str(), nullptr),
                                                  std::strtod(rmse[1].c_str(), nullptr),
                                                  std::strtod(rmse[2].c_str(), nullptr)});
  EXPECT_EQ(lines[0].points[0], (std::array<double, 4>{0.001, st.mean, st.ci95_low, st.ci95_high}));
}

TEST(StudyPlots, BadFiguresAreRefusedBeforeAnyRun) {
  const json grid = {{"noise.sigma", {0.001, 0.01}}, {"diff.R", {10, 30}}};
  struct Case {
    json plot;
    std::string expected;
  };
  for (const Case& c : std::vector<Case>{
           {{{"x", "noise.sigma"}, {"y", "metrics.diff.x[1].rmse"}, {"out", "a.png"}},
            "/plots/0: the study also varies 'diff.R': name it as \"series\""},
           {{{"x", "noise.sigmaa"},
             {"y", "metrics.diff.x[1].rmse"},
             {"series", "diff.R"},
             {"out", "a.png"}},
            "/plots/0/x: must be a key the study varies"},
           {{{"x", "noise.sigma"},
             {"y", "metrics.diff.x[1].rms"},
             {"series", "diff.R"},
             {"out", "a.png"}},
            "/plots/0/y: no metric 'metrics.diff.x[1].rms'"},
           {{{"x", "noise.sigma"},
             {"y", "metrics.diff.x[1].rmse"},
             {"series", "diff.R"},
             {"out", "../a.png"}},
            "/plots/0/out: must be a file name ending in .png or .svg"},
           {{{"x", "noise.sigma"},
             {"y", "metrics.diff.x[1].rmse"},
             {"series", "diff.R"},
             {"out", "a.png"},
             {"log", "z"}},
            "/plots/0/log:"},
           {{{"x", "noise.sigma"},
             {"y", "metrics.diff.x[1].rmse"},
             {"series", "noise.sigma"},
             {"out", "a.png"}},
            "/plots/0/series: varies with x"},
       }) {
    SCOPED_TRACE(c.plot.dump());
    const CommandResult r = study_cli({{"grid", grid}, {"plots", {c.plot}}});
    EXPECT_EQ(r.status, 2);
    EXPECT_THAT(r.err, testing::HasSubstr(c.expected));
  }
}

// ---- --resume: the same study, and no finished row ever lost ---------------------------------

/// A study cut short: `whole` is the complete study, `cut` holds a runs.csv.partial of some of
/// its rows (with its record), as an interruption leaves it.
struct CutStudy {
  StudyDir d;
  std::filesystem::path whole, cut;
  std::vector<std::string> lines;  // whole/runs.csv's
  explicit CutStudy(json doc, const std::vector<std::size_t>& kept = {1, 2, 5})
      : d(std::move(doc)), whole(d.dir / "whole"), cut(d.dir / "cut") {
    const CommandResult r = run_cli("study " + d.file().string() + " -q --out " + whole.string());
    EXPECT_EQ(r.status, 0) << r.err;
    lines = lines_of(read_file(whole / "runs.csv"));
    std::string rows = lines.at(0);
    for (const std::size_t i : kept)
      rows += lines.at(i);
    write_partial(cut, whole, rows);
  }
  /// Writes the study file again, changed by `change`.
  void change(const std::function<void(json&)>& f) const {
    json doc = json::parse(read_file(d.file()));
    f(doc);
    write_file(d.file(), doc.dump());
  }
  CommandResult resume(const std::string& more = "") const {
    return run_cli("study " + d.file().string() + " --resume --out " + cut.string() + more);
  }
};

json resume_study() {
  return {{"grid", {{"diff.R", {10, 30}}}},
          {"set", {{"noise.sigma", 0.01}}},
          {"replicates", 4},
          {"seeds", {"noise.seed"}}};
}

TEST(StudyResume, AChangedStudyIsRefusedNamingWhatChanged) {
  struct Case {
    std::function<void(json&)> change;
    std::string expected;
  };
  for (const Case& c : std::vector<Case>{
           {[](json& s) { s["set"]["noise.sigma"] = 0.5; },
            "s.json: /set/noise.sigma: is 0.5, but the study of '"},
           {[](json& s) { s["grid"]["diff.R"][1] = 29; }, "s.json: /grid/diff.R/1: is 29, but"},
           {[](json& s) { s["replicates"] = 2; }, "s.json: /replicates: is 2, but"},
           {[](json& s) { s["seed"] = 3; }, "s.json: /seed: is 3, but"},
           // The solver's keys are keys like any other: another solver is another study.
           {[](json& s) { s["set"]["simulation.solver"] = "euler"; },
            "s.json: /set/simulation.solver: is "},
       }) {
    const CutStudy c0(resume_study());
    c0.change(c.change);
    const CommandResult r = c0.resume();
    SCOPED_TRACE(c.expected);
    EXPECT_EQ(r.status, 2) << r.out;
    EXPECT_THAT(r.err, testing::HasSubstr(c.expected));
    EXPECT_THAT(r.err, testing::HasSubstr("runs.csv.partial' has "));
    EXPECT_THAT(r.err, testing::HasSubstr(": remove it, or run without --resume"));
    EXPECT_FALSE(std::filesystem::exists(c0.cut / "runs.csv")) << "nothing was run";
  }
  // The graph's content, with the study the same.
  const CutStudy g(resume_study());
  json graph_doc = json::parse(read_file(g.d.dir / "g.json"));
  graph_doc["blocks"]["diff"]["params"]["R"] = 11;
  write_file(g.d.dir / "g.json", graph_doc.dump());
  const CommandResult r = g.resume();
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("s.json: /graph: 'g.json' differs from the graph of the "
                                        "study of '"));
  // Only the description and the figures may change: they change no run.
  const CutStudy same(resume_study());
  same.change([](json& s) { s["description"] = "the same runs"; });
  const CommandResult ok = same.resume(" -q");
  EXPECT_EQ(ok.status, 0) << ok.err;
  EXPECT_EQ(read_file(same.cut / "runs.csv"), read_file(same.whole / "runs.csv"));
}

TEST(StudyResume, APartialFileWithoutItsRecordIsRefused) {
  const CutStudy c(resume_study());
  std::filesystem::remove(c.cut / "runs.csv.partial.json");
  const CommandResult r = c.resume();
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("runs.csv.partial' recorded no identity"));
  // A record that is a FIFO is none either: it is not waited for.
  ASSERT_EQ(run_command("mkfifo " + (c.cut / "runs.csv.partial.json").string()).status, 0);
  const CommandResult fifo = run_command("timeout 60 " + std::string(BLOCKFLOW_EXE) + " study " +
                                         c.d.file().string() + " --resume --out " + c.cut.string());
  EXPECT_EQ(fifo.status, 2);
  EXPECT_THAT(fifo.err, testing::HasSubstr("runs.csv.partial' recorded no identity"));
}

TEST(StudyResume, AKeptRowMustBeItsRunsPointReplicateAndSeeds) {
  // Run 5 (point 1, replicate 1) written as run 1's row: a row that this study would write
  // for its own point and replicate, but not for run 1 (point 0, replicate 1).
  CutStudy c(resume_study(), {});
  const std::string moved = "1" + c.lines[6].substr(c.lines[6].find(','));
  write_file(c.cut / "runs.csv.partial", c.lines[0] + moved + c.lines[3]);
  const CommandResult r = c.resume();
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("1 kept from before"));
  EXPECT_EQ(read_file(c.cut / "runs.csv"), read_file(c.whole / "runs.csv"));
  EXPECT_EQ(read_file(c.cut / "summary.csv"), read_file(c.whole / "summary.csv"));
}

TEST(StudyResume, AResumeThatIsKilledKeepsTheRowsItWasGiven) {
  // 384 runs; the partial file holds runs 300-383. The resume (one thread) makes runs 0-191,
  // whose hold.at is beyond t_end, and holds in run 192 (hold.at 1): killed (SIGKILL) there,
  // it must leave every row it was given and every row it made.
  const Hold hold;
  const StudyDir d({{"grid", {{"hold.at", {1000, 1}}}},
                    {"replicates", 192},
                    {"seeds", {"noise.seed"}},
                    {"set", {{"simulation.t_end", 2}, {"simulation.dt", 0.01}}}});
  json g = small_graph();
  g["blocks"]["hold"] = hold.block(1);
  g["connections"].push_back({{"from", "src.y"}, {"to", "hold.u"}});
  write_file(d.dir / "g.json", g.dump());
  const std::string plugins = " --plugin-path " + Hold::plugin_dir().string();
  const auto whole = d.dir / "whole", cut = d.dir / "cut";
  hold.release();  // the study never interrupted runs through
  ASSERT_EQ(
      run_cli("study " + d.file().string() + " -q" + plugins + " --out " + whole.string()).status,
      0);
  const std::vector<std::string> lines = lines_of(read_file(whole / "runs.csv"));
  ASSERT_EQ(lines.size(), 385u);
  std::string rows = lines[0];
  for (std::size_t i = 301; i <= 384; ++i)
    rows += lines[i];
  write_partial(cut, whole, rows);
  std::filesystem::remove(hold.release_file());
  std::filesystem::remove(hold.signal());
  const pid_t pid =
      spawn_cli({"study", d.file().string(), "-q", "--jobs", "1", "--resume", "--plugin-path",
                 Hold::plugin_dir().string(), "--out", cut.string()});
  ASSERT_TRUE(hold.wait(1, pid));
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status));
  const std::string left = read_file(cut / "runs.csv.partial");
  for (std::size_t i = 1; i <= 192; ++i)
    EXPECT_THAT(left, testing::HasSubstr(lines[i])) << "run " << i - 1 << ", made by the resume";
  for (std::size_t i = 301; i <= 384; ++i)
    EXPECT_THAT(left, testing::HasSubstr(lines[i])) << "run " << i - 1 << " was lost";
  EXPECT_EQ(std::count(left.begin(), left.end(), '\n'), 1 + 192 + 84) << "whole rows only";
  // And the next resume gives the files of the study never interrupted.
  hold.release();
  const CommandResult r = run_cli("study " + d.file().string() + " -q --jobs 2 --resume" + plugins +
                                  " --out " + cut.string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(read_file(cut / "runs.csv"), read_file(whole / "runs.csv"));
  EXPECT_EQ(read_file(cut / "summary.csv"), read_file(whole / "summary.csv"));
  EXPECT_FALSE(std::filesystem::exists(cut / "runs.csv.partial"));
  EXPECT_FALSE(std::filesystem::exists(cut / "runs.csv.partial.json"));
}

TEST(StudyResume, TheSameKeysWrittenInAnotherOrderAreAnotherStudy) {
  // The axes' order maps run indices to points: {"diff.R", "noise.sigma"} makes run 1 R 10,
  // sigma 0.02; written the other way round, R 30, sigma 0.01. Their json documents are equal
  // (sorted keys); the record keeps the order, and the resume is refused.
  const CutStudy c({{"grid", {{"diff.R", {10, 30}}, {"noise.sigma", {0.01, 0.02}}}},
                    {"replicates", 2},
                    {"seeds", {"noise.seed"}}});
  const std::string text = read_file(c.d.file());
  const auto r_at = text.find("\"diff.R\""), sigma_at = text.find("\"noise.sigma\"");
  ASSERT_LT(r_at, sigma_at);
  write_file(c.d.file(),
             R"({"format": "blockflow-study/1", "graph": "g.json", "replicates": 2,
                 "seeds": ["noise.seed"],
                 "grid": {"noise.sigma": [0.01, 0.02], "diff.R": [10, 30]}})");
  const CommandResult r = c.resume(" -q");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("its keys are written in another order"));
}

TEST(StudyResume, ACompleteStudyIsNotMadeAgain) {
  const StudyDir d(resume_study());
  const auto out = d.dir / "out";
  ASSERT_EQ(run_cli("study " + d.file().string() + " -q --out " + out.string()).status, 0);
  const std::string report = read_file(out / "study.json");  // its timings: made once
  const CommandResult r = run_cli("study " + d.file().string() + " --resume --out " + out.string());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("is complete (8 runs, 0 failed): nothing to resume"));
  EXPECT_EQ(read_file(out / "study.json"), report);
  // A complete folder of another study is not taken for this one.
  json doc = json::parse(read_file(d.file()));
  doc["replicates"] = 2;
  write_file(d.file(), doc.dump());
  const CommandResult other =
      run_cli("study " + d.file().string() + " --resume --out " + out.string());
  EXPECT_EQ(other.status, 2);
  EXPECT_THAT(other.err, testing::HasSubstr("/replicates: is 2, but the study of '"));
  EXPECT_THAT(other.err, testing::HasSubstr("run without --resume to make it again"));
}

TEST(StudyResume, OnlyARegularFileIsResumedFrom) {
  const StudyDir d(resume_study());
  const auto out = d.dir / "out";
  const std::string partial = (out / "runs.csv.partial").string();
  std::filesystem::create_directories(out);
  struct Case {
    std::string make, expected;
  };
  const std::string not_rows = ", not the regular file of a study's rows";
  for (const Case& c : std::vector<Case>{
           {"mkfifo " + partial, "runs.csv.partial: is a FIFO" + not_rows},
           {"ln -s /dev/zero " + partial, "runs.csv.partial: is a symbolic link" + not_rows},
           // (a folder is refused before, as a folder where any of the study's files goes)
           {"mkdir " + partial, "runs.csv.partial' is a folder, so the study's runs.csv"}}) {
    SCOPED_TRACE(c.expected);
    std::filesystem::remove_all(partial);
    ASSERT_EQ(run_command(c.make).status, 0);
    // (timeout: today's blockflow waits on the FIFO forever)
    const CommandResult r = run_command("timeout 60 " + std::string(BLOCKFLOW_EXE) + " study " +
                                        d.file().string() + " --resume --out " + out.string());
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_THAT(r.err, testing::HasSubstr(c.expected));
  }
}

// ---- the output folder: run's rules, and never the study's own inputs ------------------------

TEST(StudyOutput, FollowsTheRulesOfRunsOutputFolder) {
  const StudyDir d(resume_study());
  const std::string study = std::string(BLOCKFLOW_EXE) + " study " + d.file().string();
  // A file: refused before anything, as `run` refuses it (status 2, not 1).
  write_file(d.dir / "taken", "a file");
  const CommandResult file =
      run_cli("study " + d.file().string() + " --out " + (d.dir / "taken").string());
  EXPECT_EQ(file.status, 2) << file.err;
  EXPECT_THAT(file.err, testing::HasSubstr("the output folder '" + (d.dir / "taken").string() +
                                           "' is a file"));
  // A folder where runs.csv goes: refused before any run, not found after every one.
  std::filesystem::create_directories(d.dir / "o1" / "runs.csv");
  const CommandResult folder =
      run_cli("study " + d.file().string() + " --out " + (d.dir / "o1").string());
  EXPECT_EQ(folder.status, 2) << folder.err;
  EXPECT_THAT(folder.err, testing::HasSubstr("runs.csv' is a folder, so the study's runs.csv"));
  EXPECT_FALSE(std::filesystem::exists(d.dir / "o1" / "runs.csv.partial"));
  // Spelled inside the working folder, a link takes it out of it: refused, as by `run`, unless
  // --allow-outside-paths.
  std::filesystem::create_directories(d.dir / "work");
  std::filesystem::create_directories(d.dir / "elsewhere");
  std::filesystem::create_directory_symlink(d.dir / "elsewhere", d.dir / "work" / "link");
  const std::string cd = "cd " + (d.dir / "work").string() + " && ";
  const CommandResult link = run_command(cd + study + " --out link/o");
  EXPECT_EQ(link.status, 2) << link.err;
  EXPECT_THAT(link.err, testing::HasSubstr("the output folder 'link/o' leads through a symbolic "
                                           "link to '"));
  EXPECT_FALSE(std::filesystem::exists(d.dir / "elsewhere" / "o"));
  const CommandResult allowed = run_command(cd + study + " -q --allow-outside-paths --out link/o");
  EXPECT_EQ(allowed.status, 0) << allowed.err;
  EXPECT_TRUE(std::filesystem::exists(d.dir / "elsewhere" / "o" / "runs.csv"));
}

TEST(StudyOutput, NeverReplacesTheStudyOrItsGraph) {
  // `--out .` beside a study file named study.json.
  TempDir dir;
  write_file(dir / "g.json", small_graph().dump());
  const std::string text =
      json{{"format", study::kStudyFormat}, {"graph", "g.json"}, {"replicates", 2}}.dump();
  write_file(dir / "study.json", text);
  const CommandResult r = run_command("cd " + dir.path().string() + " && " + BLOCKFLOW_EXE +
                                      " study study.json --out .");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("study.json: is the study's own file, and the study's "
                                        "study.json would replace it"));
  EXPECT_EQ(read_file(dir / "study.json"), text);
  // A graph named runs.csv in the output folder.
  write_file(dir / "out" / "runs.csv", small_graph().dump());
  write_file(dir / "s.json",
             json{{"format", study::kStudyFormat}, {"graph", "out/runs.csv"}}.dump());
  const CommandResult g =
      run_cli("study " + (dir / "s.json").string() + " --out " + (dir / "out").string());
  EXPECT_EQ(g.status, 2) << g.err;
  EXPECT_THAT(g.err, testing::HasSubstr("is the graph's own file, and the study's runs.csv would "
                                        "replace it"));
  EXPECT_EQ(read_file(dir / "out" / "runs.csv"), small_graph().dump());
}

TEST(StudyOutput, KeepOutputsWritesOnlyInsideTheOutputFolder) {
  json doc = resume_study();
  doc["keep_outputs"] = true;
  doc["replicates"] = 1;
  const StudyDir d(doc);
  const auto out = d.dir / "out";
  std::filesystem::create_directories(out);
  std::filesystem::create_directories(d.dir / "other");
  std::filesystem::create_directory_symlink(d.dir / "other", out / "runs");
  const CommandResult r = run_cli("study " + d.file().string() + " --out " + out.string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("s.json: /keep_outputs: '" + (out / "runs").string() +
                                        "' must be a folder of the output folder"));
  EXPECT_TRUE(std::filesystem::is_empty(d.dir / "other"));
  // Without the link, each run's sinks write in runs/<run>/.
  std::filesystem::remove(out / "runs");
  const CommandResult ok = run_cli("study " + d.file().string() + " -q --out " + out.string());
  ASSERT_EQ(ok.status, 0) << ok.err;
  EXPECT_TRUE(std::filesystem::exists(out / "runs" / "1" / "g.csv"));
}

TEST(StudyOutput, TheChecksBeforeAnyRunUseNoSharedFolder) {
  // Anyone may make a folder in /tmp: one named as a sink's file must not refuse a study.
  const StudyDir d(resume_study());
  std::filesystem::create_directories(d.dir / "tmp" / "g.csv");
  const CommandResult r =
      run_cli("study " + d.file().string() + " -q --out " + (d.dir / "out").string(),
              "TMPDIR=" + (d.dir / "tmp").string());
  EXPECT_EQ(r.status, 0) << r.err;
}

TEST(StudyOutput, TheChecksBeforeAnyRunUseTheRunsBufferLimit) {
  // A transport delay of 20 s at dt = 1e-4 keeps 200 001 samples, 1.5 MiB: more than 1 MiB.
  const StudyDir d({{"set", {{"delay.delay", 20}, {"simulation.dt", 0.0001}}},
                    {"grid", {{"diff.R", {10, 30}}}}});
  const CommandResult r = run_cli("study " + d.file().string() + " --max-buffer-mb 1 --out " +
                                  (d.dir / "out").string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("limit (--max-buffer-mb)"));
  EXPECT_FALSE(std::filesystem::exists(d.dir / "out" / "runs.csv.partial"));
}

TEST(StudyThreads, ThreadsThatCannotStartAreAnErrorNotACrash) {
  // Under a limit of 1 GiB of address space, 1000 threads of 8 MiB stacks cannot all start.
  const StudyDir d(
      {{"replicates", 1000}, {"set", {{"simulation.t_end", 0.05}, {"metrics.t_from", 0}}}});
  const std::string limit = "ulimit -s 8192 && ulimit -v 1048576 && ";
  if (run_command(limit + BLOCKFLOW_EXE + " --version").status != 0)
    GTEST_SKIP() << "blockflow does not start under the limit (a sanitizer's build?)";
  const auto out = d.dir / "out";
  const CommandResult r = run_command(limit + BLOCKFLOW_EXE + " study " + d.file().string() +
                                      " --jobs 1000 --out " + out.string());
  if (r.status == 0) GTEST_SKIP() << "every thread started";
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("blockflow: cannot start the study's 1000 threads"));
  for (const auto& f : std::filesystem::directory_iterator(out))
    EXPECT_NE(f.path().extension(), ".partial") << f.path() << " was left";
}

// ---- --json ----------------------------------------------------------------------------------

TEST(StudyJson, PrintsTheSummaryAndTheRunsThatRan) {
  const StudyDir d(resume_study());
  const auto out = d.dir / "out";
  const CommandResult r = run_cli("study " + d.file().string() + " --json --out " + out.string());
  ASSERT_EQ(r.status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["runs"], 8);
  const json& points = j["summary"]["points"];
  ASSERT_EQ(points.size(), 2u);
  const std::string summary = read_file(out / "summary.csv");
  const std::string m = "metrics.diff.x[1].rmse";
  for (std::size_t p = 0; p < 2; ++p) {
    EXPECT_EQ(points[p]["keys"]["diff.R"], p ? 30 : 10);
    EXPECT_EQ(points[p]["n"], 4);
    EXPECT_EQ(points[p]["metrics"][m]["mean"].get<double>(),
              std::strtod(column(summary, m + ".mean")[p].c_str(), nullptr));
  }
  // A tuning study: the runs it made, not the most it could have made.
  const GainStudy g(json{
      {"minimize", {{"metric", "metrics.g.y.rmse"}, {"over", {{"g.k", {0, 3}}}}, {"tol", 0.01}}}});
  const auto tuned = g.dir / "out";
  const CommandResult t =
      run_cli("study " + (g.dir / "s.json").string() + " --json --out " + tuned.string());
  ASSERT_EQ(t.status, 0) << t.err;
  const json tj = json::parse(t.out);
  const std::size_t rows = lines_of(read_file(tuned / "runs.csv")).size() - 1;
  EXPECT_EQ(tj["runs"].get<std::size_t>(), rows);
  EXPECT_EQ(tj["summary"]["minimize"][0]["argmin"].get<double>(),
            json::parse(read_file(tuned / "study.json"))["minimize"]["points"][0]["argmin"]
                .get<double>());
}

TEST(StudyMpi, RanksThatReadDifferentStudiesAreRefused) {
  if (mpirun(2).empty()) GTEST_SKIP() << "blockflow was built without MPI";
  // Rank 0 reads a/s.json, rank 1 b/s.json, a stale copy with another noise level.
  const StudyDir a(resume_study());
  json changed = resume_study();
  changed["set"]["noise.sigma"] = 0.5;
  const StudyDir b(changed);
  const std::string mpiexec = mpirun(1);  // with its environment, then one rank of each
  const CommandResult r =
      run_command(mpiexec + BLOCKFLOW_EXE + " study " + a.file().string() + " -q --out " +
                  (a.dir / "out").string() + " : -n 1 " + BLOCKFLOW_EXE + " study " +
                  b.file().string() + " -q --out " + (a.dir / "out").string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("blockflow: rank 1: " + b.file().string() +
                                        ": /set/noise.sigma: is 0.5, but the study that rank 0 "
                                        "read has 0.01: every rank must read the same study"));
  EXPECT_FALSE(std::filesystem::exists(a.dir / "out" / "runs.csv"));
}

}  // namespace
}  // namespace blockflow::test
