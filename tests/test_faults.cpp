// Faults while running: divergence, interrupts, a full disk, determinism, and memory that stays
// flat over long runs. All through the real CLI where the behaviour is the CLI's.
#include <signal.h>
#include <sys/resource.h>

#include "support.hpp"

namespace blockflow::test {
namespace {

json divergent_graph() {
  // x' = 1000 x + 1: grows by e^1000 per second, overflows a double after about 0.7 s.
  return graph({{"t_end", 2}, {"dt", 1e-3}},
               {{"one", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                {"k", {{"type", "gain"}, {"params", {{"k", 1000}}}}},
                {"add", {{"type", "sum"}}},
                {"x", {{"type", "integrator"}}},
                {"sink", {{"type", "csv_sink"}, {"params", {{"path", "x.csv"}}}}}},
               json::array({{{"from", "one.y"}, {"to", "add.u0"}},
                            {{"from", "k.y"}, {"to", "add.u1"}},
                            {{"from", "add.y"}, {"to", "x.u"}},
                            {{"from", "x.y"}, {"to", "k.u"}},
                            {{"from", "x.y"}, {"to", "sink.u"}}}));
}

TEST(Faults, DivergenceStopsTheRunNamingBlockIndexAndTime) {
  TempDir out;
  auto d = build(divergent_graph(), {.output_dir = out.path()});
  EXPECT_THAT(run_error_of(*d), testing::ContainsRegex("diverged at t = 0\\.[67][0-9]*: block 'x' "
                                                       "\\(integrator\\) state 0 is (Inf|NaN)"));
  // The rows so far are kept, marked partial; no complete-looking file exists.
  EXPECT_TRUE(std::filesystem::exists(out / "x.csv.partial"));
  EXPECT_FALSE(std::filesystem::exists(out / "x.csv"));
}

TEST(Faults, DivergenceIsFoundAtEveryPlaceOfTheStatesAndSignals) {
  // constant (width w, a huge element j) -> gain 1e10 -> integrator (width w, whose output is
  // its states and so is not checked again) -> sink. At t = 0 the gain's element j is Inf. The
  // check reads in pairs and a last single element: the signals here are one range of 2w (the
  // constant's and the gain's outputs), read in pairs at both halves of a pair; the states, w
  // of them, also end in a single element for odd w. Runs of 16 values or more are read as
  // ranges of pairs: widths 16 and 17 take that path, for both. With the gain's overflow out of
  // reach (k = 1), the integrator's state j passes 1.8e308 at t = 2 instead.
  for (const int w : {1, 2, 3, 4, 5, 16, 17})
    for (int j = 0; j < w; ++j)
      for (const bool in_state : {false, true}) {
        SCOPED_TRACE("width " + std::to_string(w) + ", element " + std::to_string(j) +
                     (in_state ? ", state" : ", signal"));
        json value = json::array();
        for (int i = 0; i < w; ++i)
          value.push_back(i == j ? 1e300 : 1.0);
        json k = in_state ? json(1.0) : json(1e10);
        json u = value;
        if (in_state) u[j] = 1.5e308;
        auto d = build(graph({{"t_end", 3}, {"dt", 1}},
                             {{"c", {{"type", "constant"}, {"params", {{"value", u}}}}},
                              {"g", {{"type", "gain"}, {"params", {{"k", k}}}}},
                              {"x", {{"type", "integrator"}}},
                              {"sink", {{"type", "memory_sink"}}}},
                             json::array({{{"from", "c.y"}, {"to", "g.u"}},
                                          {{"from", "g.y"}, {"to", "x.u"}},
                                          {{"from", "x.y"}, {"to", "sink.u"}}})));
        const std::string where =
            in_state ? "at t = 2: block 'x' \\(integrator\\) state " + std::to_string(j)
                     : "at t = 0: block 'g' \\(gain\\) output 'y'\\[" + std::to_string(j) + "\\]";
        EXPECT_THAT(run_error_of(*d), testing::ContainsRegex("diverged " + where + " is Inf"));
      }
}

TEST(Faults, DivergenceExitsWithStatus1) {
  TempDir dir;
  write_file(dir / "g.json", divergent_graph().dump());
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + (dir / "out").string());
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("diverged at t = "));
}

json long_sine_graph(double t_end, double dt, int every) {
  return graph(
      {{"t_end", t_end}, {"dt", dt}},
      {{"src", {{"type", "sine"}}},
       {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.5}}}}},
       {"sink",
        {{"type", "csv_sink"},
         {"params", {{"path", "s.csv"}, {"every", every}, {"inputs", {"a", "b"}}}}}},
       {"sink2", {{"type", "csv_sink"}, {"params", {{"path", "t.csv"}, {"every", every * 10}}}}},
       {"m", {{"type", "metrics"}}}},
      json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                   {{"from", "src.y"}, {"to", "sink.a"}},
                   {{"from", "delay.y"}, {"to", "sink.b"}},
                   {{"from", "delay.y"}, {"to", "sink2.u"}},
                   {{"from", "delay.y"}, {"to", "m.estimate"}},
                   {{"from", "src.y"}, {"to", "m.reference"}}}));
}

class Interrupt : public testing::TestWithParam<int> {};

TEST_P(Interrupt, FlushesRowsToAPartialFileAndExitsWith1) {
  // Held at t = 100 (1e5 rows of some 50 bytes written, past the 2 MiB mark), signalled while
  // it holds, then released: the run stops at the step it held at, whatever the machine's
  // speed.
  TempDir dir;
  const Hold hold;
  json g = long_sine_graph(1e5, 1e-3, 1);  // 1e8 steps: minutes, were the signal lost
  g["blocks"]["hold"] = hold.block(100);
  g["connections"].push_back({{"from", "src.y"}, {"to", "hold.u"}});
  write_file(dir / "g.json", g.dump());
  const auto out = dir / "out";
  write_file(out / "metrics.json", "{\"from\": \"an earlier run\"}\n");
  const pid_t pid = spawn_cli({"run", (dir / "g.json").string(), "--out", out.string(),
                               "--plugin-path", Hold::plugin_dir().string()});
  const auto partial = out / "s.csv.partial";
  ASSERT_TRUE(hold.wait(1, pid));
  ASSERT_TRUE(send_signal(pid, GetParam()));
  hold.release();
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status)) << "killed by a signal instead of stopping cleanly";
  EXPECT_EQ(WEXITSTATUS(status), 1);
  EXPECT_FALSE(std::filesystem::exists(out / "s.csv"));
  ASSERT_TRUE(std::filesystem::exists(partial));
  const std::string text = read_file(partial);
  ASSERT_GT(text.size(), 1u << 21);
  EXPECT_EQ(text.rfind("t,src.y,delay.y\n", 0), 0u);
  EXPECT_EQ(text.back(), '\n');  // whole rows only
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 100002)
      << "the header and the rows of t = 0, 0.001, ..., 100, where it held and stopped";
  EXPECT_EQ(text.rfind("\n1E2,"), text.rfind('\n', text.size() - 2)) << "the last row is t = 100";
  // The metrics cover the rows written, and say so by their name; an earlier run's are gone.
  EXPECT_FALSE(std::filesystem::exists(out / "metrics.json"));
  const json metrics = json::parse(read_file(out / "metrics.json.partial"));
  EXPECT_TRUE(metrics.contains("m")) << metrics.dump();
}

INSTANTIATE_TEST_SUITE_P(Signals, Interrupt, testing::Values(SIGINT, SIGTERM));

// A symbolic link left where the sink's .partial goes is replaced, not written through: it
// could point at any file outside the output folder.
TEST(Faults, ALinkAtThePartialsNameIsReplacedNotFollowed) {
  TempDir dir;
  write_file(dir / "g.json", long_sine_graph(0.05, 1e-3, 1).dump());
  write_file(dir / "precious.txt", "keep me\n");
  const auto out = dir / "out";
  std::filesystem::create_directories(out);
  std::filesystem::create_symlink(dir / "precious.txt", out / "s.csv.partial");
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + out.string());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(read_file(dir / "precious.txt"), "keep me\n");
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "s.csv"));
  EXPECT_FALSE(std::filesystem::is_symlink(out / "s.csv"));
}

// A write that fails after the header, mid-run (200 s of rows overflow the sink's buffer) or at
// the end (a 1 s run's rows are all still in the buffer when it finishes), under a file size
// limit of 4096 bytes (util-linux `prlimit`). blockflow ignores SIGXFSZ itself, so the write fails
// with EFBIG and is reported as any failed write: exit 1, the block and the file named. The
// .partial keeps whole rows only: the CSV file is cut back to its last whole row; the .npy file
// to its last whole record, and its header counts them, so numpy loads it.
class WriteFails : public testing::TestWithParam<std::tuple<std::string, double>> {};

TEST_P(WriteFails, MidRunOrAtTheEndIsAClearErrorAndThePartialFileKeepsWholeRows) {
  const auto& [type, t_end] = GetParam();
  const std::string file = type == "npy_sink" ? "s.npy" : "s.csv";
  TempDir dir;
  write_file(
      dir / "g.json",
      graph(
          {{"t_end", t_end}, {"dt", 1e-3}},
          {{"src", {{"type", "sine"}}},
           {"c", {{"type", "constant"}, {"params", {{"value", 2}}}}},
           {"sink", {{"type", type}, {"params", {{"path", file}, {"inputs", {"a", "b"}}}}}}},
          json::array({{{"from", "src.y"}, {"to", "sink.a"}}, {{"from", "c.y"}, {"to", "sink.b"}}}))
          .dump());
  const auto out = dir / "out";
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + out.string(),
                   "prlimit --fsize=4096 --");
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("block 'sink' (" + type + ", built-in)"));
  EXPECT_THAT(r.err, testing::HasSubstr("cannot write '" + (out / file).string() + ".partial'"));
  EXPECT_THAT(r.err, testing::HasSubstr("File too large"));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / file));
  const auto partial = out / (file + ".partial");
  ASSERT_TRUE(std::filesystem::exists(partial));
  const auto size = std::filesystem::file_size(partial);
  EXPECT_LE(size, 4096u);
  if (type == "csv_sink") {
    const std::string csv = read_file(partial);
    EXPECT_EQ(csv.rfind("t,src.y,c.y\n0E0,0E0,2E0\n", 0), 0u);
    EXPECT_GT(size, 4096u - 64) << "cut back by less than a row";
    ASSERT_EQ(csv.back(), '\n') << "ends in a whole row";
    std::istringstream rows(csv);
    for (std::string row; std::getline(rows, row);)
      EXPECT_EQ(std::count(row.begin(), row.end(), ','), 2) << row;
    return;
  }
  // 4096 bytes: the header (10 bytes, the dictionary up to the count 94, 24 for the count and
  // what follows it, '\n', padded to 192), then 162 whole rows of 24 bytes.
  EXPECT_EQ(size, 192u + 162u * 24u);
  const std::string rows_of = std::string(kPython) +
                              " -c 'import numpy, sys; print(len(numpy.load(sys.argv[1])))' '" +
                              partial.string() + "'";
  const auto loaded = run_command(rows_of);
  ASSERT_EQ(loaded.status, 0) << loaded.err;
  EXPECT_EQ(loaded.out, "162\n");
}

INSTANTIATE_TEST_SUITE_P(SinksMidRunAndAtTheEnd, WriteFails,
                         testing::Combine(testing::Values("csv_sink", "npy_sink"),
                                          testing::Values(200.0, 1.0)));

TEST(Faults, SameGraphSameSeedsGiveByteIdenticalOutputs) {
  TempDir a, b;
  const auto g = source_dir() / "graphs/paper/two_step_noise_fig7-10.json";
  ASSERT_EQ(run_cli("run " + g.string() + " --quiet --out " + a.path().string()).status, 0);
  ASSERT_EQ(run_cli("run " + g.string() + " --quiet --out " + b.path().string()).status, 0);
  const std::string csv = "two_step_noise_fig7-10.csv";
  EXPECT_EQ(read_file(a / csv), read_file(b / csv));
  EXPECT_EQ(read_file(a / "metrics.json"), read_file(b / "metrics.json"));
  EXPECT_GT(read_file(a / csv).size(), 100000u);
}

/// Peak resident set of a CLI run, KiB.
long peak_rss_kib(const std::filesystem::path& graph, const std::filesystem::path& out) {
  pid_t pid = spawn_cli({"run", graph.string(), "--quiet", "--out", out.string()});
  int status = 0;
  rusage ru{};
  EXPECT_EQ(::wait4(pid, &status, 0, &ru), pid);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  return ru.ru_maxrss;
}

TEST(Faults, MemoryStaysFlatOverTenMillionSteps) {
  TempDir dir;
  write_file(dir / "short.json", long_sine_graph(1e3, 1e-3, 100).dump());  // 1e6 steps
  write_file(dir / "long.json", long_sine_graph(1e4, 1e-3, 100).dump());   // 1e7 steps
  const long small = peak_rss_kib(dir / "short.json", dir / "o1");
  const long large = peak_rss_kib(dir / "long.json", dir / "o2");
  EXPECT_GT(std::filesystem::file_size(dir / "o2" / "s.csv"),
            9 * std::filesystem::file_size(dir / "o1" / "s.csv"));
  EXPECT_LT(large, small + 2048) << "peak RSS " << small << " KiB at 1e6 steps, " << large
                                 << " KiB at 1e7";
}

// A plugin block that throws something that is not a std::exception (`throw 42;`) from
// outputs, derivatives or update stops the run with an error naming it (exit 1), never
// std::terminate.
json non_std_throwing_graph(const std::string& type) {
  return graph(
      {{"t_end", 1}, {"dt", 0.01}},
      {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
       {"bad", {{"type", type}, {"params", {{"at", 0.5}}}}},
       {"sink", {{"type", "csv_sink"}, {"params", {{"path", "bad.csv"}}}}}},
      json::array({{{"from", "c.y"}, {"to", "bad.u"}}, {{"from", "bad.y"}, {"to", "sink.u"}}}));
}

TEST(Faults, NonStandardExceptionFromABlockIsARunErrorNamingIt) {
  const std::filesystem::path fixtures = BLOCKFLOW_FIXTURE_PLUGIN_DIR;
  Registry r;
  register_builtin_blocks(r);
  load_plugin(r, fixtures / "throws_non_std.so");
  for (const std::string type : {"int_in_outputs", "int_in_derivatives", "int_in_update"}) {
    SCOPED_TRACE(type);
    // at the major step at t = 0.5, or in a solver stage of the step from t = 0.49
    const std::string what = "block 'bad' \\(" + type +
                             ", throws_non_std\\.so\\) failed at t = 0\\.(5|49): it threw "
                             "something that is not a std::exception";
    TempDir out;
    auto d = build(non_std_throwing_graph(type), {.output_dir = out.path()}, r);
    EXPECT_THAT(run_error_of(*d), testing::MatchesRegex(what));
    EXPECT_FALSE(std::filesystem::exists(out / "bad.csv")) << "a failed run is marked partial";
    // Through the real CLI: exit 1 and that one line.
    TempDir dir;
    write_file(dir / "g.json", non_std_throwing_graph(type).dump());
    const auto cli = run_cli("run " + (dir / "g.json").string() + " --quiet --out " +
                             (dir / "out").string() + " --plugin-path " + fixtures.string());
    EXPECT_EQ(cli.status, 1) << cli.err;
    EXPECT_THAT(cli.err, testing::MatchesRegex("blockflow: " + what + "\n"));
  }
}

// The hold fixture that the tests above catch runs with: a released hold lets every run through,
// once per run, saying so each time; one never released fails the run after its timeout, naming
// the block, instead of hanging.
TEST(Faults, AHoldIsPassedOnceReleasedAndFailsTheRunWithoutARelease) {
  Registry r;
  register_builtin_blocks(r);
  load_plugin(r, Hold::plugin_dir() / "hold.so");
  const Hold hold;
  json g = graph(
      {{"t_end", 2}, {"dt", 0.01}},
      {{"src", {{"type", "sine"}}}, {"hold", hold.block(1)}, {"sink", memory_sink({"u", "y"})}},
      json::array({{{"from", "src.y"}, {"to", "hold.u"}},
                   {{"from", "src.y"}, {"to", "sink.u"}},
                   {{"from", "hold.y"}, {"to", "sink.y"}}}));
  json never = g;
  never["blocks"]["hold"]["params"]["timeout"] = 0.01;
  const auto stuck = build(never, {}, r);
  EXPECT_THAT(run_error_of(*stuck),
              testing::MatchesRegex("block 'hold' \\(hold, hold\\.so\\) failed at t = 1: held for "
                                    "0\\.01 s and no release file '.*release' appeared"));
  hold.release();
  const auto d = build(g, {}, r);
  d->run();
  d->run();
  EXPECT_EQ(read_file(hold.signal()), "holding at t = 1\nholding at t = 1\nholding at t = 1\n");
  // y = u: the signal passes unchanged.
  const Recording& rec = d->recording("sink");
  EXPECT_EQ(rec.rows(), 201u);
  EXPECT_EQ(column(rec, "hold.y"), column(rec, "src.y"));
}

}  // namespace
}  // namespace blockflow::test
