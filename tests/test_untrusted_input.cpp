// Graphs, command lines and output folders as an attacker would write them: each class of input
// below once broke a promise of the CLI (one clear line and exit 2 for bad input, exit 1 naming
// the block for a fault, nothing written outside --out, nothing lost). Real CLI runs throughout.
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

using testing::HasSubstr;
using testing::Not;

std::string quoted(const std::filesystem::path& p) {
  std::string out = "'";
  for (char c : p.string())
    out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

/// A small graph that runs: a sine recorded by a csv_sink into s.csv.
json small_graph(const std::string& sink_path = "s.csv") {
  return graph({{"t_end", 0.1}, {"dt", 0.01}},
               {{"src", {{"type", "sine"}}},
                {"sink", {{"type", "csv_sink"}, {"params", {{"path", sink_path}}}}}},
               json::array({{{"from", "src.y"}, {"to", "sink.u"}}}));
}

void expect_one_line_refusal(const CommandResult& r, const std::string& fragment) {
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, HasSubstr(fragment));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

// ---- JSON nested too deep: refused with the place it starts, never a stack overflow ------------

std::string nested(std::size_t depth, const std::string& inner = "1") {
  return std::string(depth, '[') + inner + std::string(depth, ']');
}

class DeepNesting : public testing::TestWithParam<std::size_t> {};

TEST_P(DeepNesting, AnywhereInTheGraphIsRefusedNamingWhereItStarts) {
  const std::size_t depth = GetParam();
  TempDir dir;
  const std::string deep = nested(depth);
  // In the format, a parameter, a plot's columns, t_end and a type.
  const std::vector<std::pair<std::string, std::string>> places = {
      {"/format", R"({"format": )" + deep + "}"},
      {"/blocks/src/params/amplitude",
       R"({"format": "blockflow-graph/1", "simulation": {"t_end": 1, "dt": 0.1},
           "blocks": {"src": {"type": "sine", "params": {"amplitude": )" +
           deep + "}}}}"},
      {"/plots/0/columns", R"({"plots": [{"columns": )" + deep + "}]}"},
      {"/simulation/t_end", R"({"simulation": {"t_end": )" + deep + "}}"},
      {"/blocks/a/type", R"({"blocks": {"a": {"type": )" + deep + "}}}"},
  };
  for (const auto& [pointer, text] : places) {
    write_file(dir / "g.json", text);
    const auto r = run_cli("validate " + quoted(dir / "g.json"));
    expect_one_line_refusal(r, "nested deeper than 256 arrays and objects");
    EXPECT_THAT(r.err, HasSubstr((dir / "g.json").string() + ": " + pointer)) << r.err;
  }
  // A --set value, parsed as graph files are (one argument holds at most 128 KiB).
  write_file(dir / "ok.json", small_graph().dump());
  const auto r = run_cli("validate " + quoted(dir / "ok.json") + " --set 'src.amplitude=" +
                         nested(std::min<std::size_t>(depth, 60000)) + "'");
  expect_one_line_refusal(r, "nested deeper than 256 arrays and objects");
}

INSTANTIATE_TEST_SUITE_P(Depths, DeepNesting, testing::Values(257, 100000));

TEST(DeepNesting, TheLimitItselfIsAccepted) {
  // The document is level 1, "blocks" 2, the block 3, "params" 4: a parameter's value may nest
  // 252 levels more. Those parse (the parameter is then refused for its type); 253 do not.
  TempDir dir;
  for (const std::size_t levels : {252, 253}) {
    std::string text = small_graph().dump();
    text.replace(text.find("\"type\":\"sine\""), 13,
                 "\"type\":\"sine\",\"params\":{\"amplitude\":" + nested(levels) + "}");
    write_file(dir / "g.json", text);
    const auto r = run_cli("validate " + quoted(dir / "g.json"));
    EXPECT_EQ(r.status, 2);
    EXPECT_EQ(r.err.find("nested deeper") != std::string::npos, levels == 253) << r.err;
    EXPECT_THAT(r.err, HasSubstr("amplitude"));
  }
}

// ---- A document is the whole file
// ----------------------------------------------------------------

TEST(WholeFile, BytesAfterANulAreNotIgnored) {
  TempDir dir;
  const std::string good = small_graph().dump();
  for (const std::string& tail :
       {std::string("\0", 1), std::string("\0garbage", 8), std::string("\0{\"x\": 1}", 9)}) {
    write_file(dir / "g.json", good + tail);
    const auto r = run_cli("validate " + quoted(dir / "g.json"));
    expect_one_line_refusal(r, "a NUL byte");
    EXPECT_THAT(r.err, HasSubstr("line 1, column " + std::to_string(good.size() + 1)));
  }
}

// ---- Block ids that look like others
// ---------------------------------------------------------------

class InvisibleInId : public testing::TestWithParam<std::string> {};

TEST_P(InvisibleInId, IsRefusedAndEscapedInTheError) {
  const std::string id = "a" + GetParam();
  TempDir dir;
  json g = small_graph();
  g["blocks"][id] = {{"type", "constant"}};
  write_file(dir / "g.json", g.dump());
  const auto r = run_cli("validate " + quoted(dir / "g.json"));
  expect_one_line_refusal(r, "invisible characters");
  EXPECT_THAT(r.err, Not(HasSubstr(GetParam()))) << "printed raw";
  EXPECT_THAT(r.err, HasSubstr("\\x")) << "escaped";
}

INSTANTIATE_TEST_SUITE_P(FormatAndIgnorable, InvisibleInId,
                         testing::Values("\u061c", "\u3164", "\U000E0041", "\u202e", "\u200d",
                                         "\u2066", "\ufe0f", "\u00ad", "\u180e", "\U0001D173",
                                         "\uffa0", "\u115f", "\ue000", "\ufdd0", "\U000E0001"));

TEST(PrintableLine, EscapesEveryInvisibleCodePointAndKeepsVisibleOnes) {
  EXPECT_EQ(printable_line("a\u202eb"), "a\\xE2\\x80\\xAEb");
  EXPECT_EQ(printable_line("\u061c"), "\\xD8\\x9C");
  EXPECT_EQ(printable_line("\U000E0041"), "\\xF3\\xA0\\x81\\x81");
  for (const char* visible : {"\u00e9", "\u0416", "\u4e2d", "\U0001F600", "\u0627", "\u00a9"})
    EXPECT_EQ(printable_line(visible), visible);
  for (std::uint32_t cp :
       {0x61cu, 0x3164u, 0xe0041u, 0x202eu, 0x2060u, 0xfeffu, 0xfffeu, 0x10ffffu})
    EXPECT_TRUE(is_invisible(cp)) << std::hex << cp;
  for (std::uint32_t cp : {0x41u, 0xe9u, 0x416u, 0x4e2du, 0x1f600u, 0x627u, 0xfffdu})
    EXPECT_FALSE(is_invisible(cp)) << std::hex << cp;
}

// ---- Near misses among many long names: linear, and the same answer as the full table ----------

std::size_t reference_distance(const std::string& a, const std::string& b) {
  std::vector<std::vector<std::size_t>> d(a.size() + 1, std::vector<std::size_t>(b.size() + 1));
  for (std::size_t i = 0; i <= a.size(); ++i)
    d[i][0] = i;
  for (std::size_t j = 0; j <= b.size(); ++j)
    d[0][j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i)
    for (std::size_t j = 1; j <= b.size(); ++j)
      d[i][j] = std::min(
          {d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
  return d[a.size()][b.size()];
}

TEST(ClosestMatch, AgreesWithTheFullEditDistanceTable) {
  std::mt19937 rng(7);
  auto word = [&](std::size_t n) {
    std::string s;
    for (std::size_t i = 0; i < n; ++i)
      s += static_cast<char>('a' + rng() % 3);  // few letters: many near ties
    return s;
  };
  for (int trial = 0; trial < 400; ++trial) {
    const std::string w = word(1 + rng() % 14);
    std::vector<std::string> candidates;
    for (int k = 0; k < 6; ++k)
      candidates.push_back(word(1 + rng() % 16));
    std::string expected;
    std::size_t best = std::clamp<std::size_t>(w.size() / 3, 2, 8) + 1;
    for (const auto& c : candidates)
      if (const std::size_t d = reference_distance(w, c); d < best) {
        best = d;
        expected = c;
      }
    EXPECT_EQ(closest_match(w, candidates), expected) << w;
  }
}

TEST(ClosestMatch, ThousandsOfLongIds) {
  // 5000 ids of 2000 characters: the full tables took 14 s of CPU; the band within the bound
  // gives the same answer. How long it takes is a benchmark's row (bench/bench_system.cpp,
  // load/closest_match), not a test's.
  std::vector<std::string> ids;
  for (int k = 0; k < 5000; ++k)
    ids.push_back(std::string(2000, 'b') + std::to_string(k));
  EXPECT_EQ(closest_match(std::string(2000, 'b') + "x4999", ids), std::string(2000, 'b') + "4999");
}

TEST(Dot, AChainOfManyBlocks) {
  // dot on a chain of 100 000 blocks took over 20 s (a linear type lookup per block). How its
  // time grows with the blocks is a benchmark's row (bench/bench_system.cpp, load/blockflow
  // dot); here, that the whole chain comes out.
  TempDir dir;
  const int blocks = 100000;
  json doc = {{"b0", {{"type", "sine"}}}};
  json conns = json::array();
  for (int k = 1; k < blocks; ++k) {
    doc["b" + std::to_string(k)] = {{"type", "gain"}};
    conns.push_back(
        {{"from", "b" + std::to_string(k - 1) + ".y"}, {"to", "b" + std::to_string(k) + ".u"}});
  }
  write_file(dir / "chain.json", graph({{"t_end", 1}, {"dt", 0.1}}, doc, conns).dump());
  const CommandResult r =
      run_cli("dot " + quoted(dir / "chain.json") + " --out " + quoted(dir / "out"));
  ASSERT_EQ(r.status, 0) << r.err;
  // A line for each block and each connection, three before them and one after.
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 2 * blocks - 1 + 4);
  EXPECT_THAT(r.out, HasSubstr("\nb99998->b99999  [label=\"y -> u [1]\", style=solid];\n"));
}

// ---- Usage errors are one line ------------------------------------------------------------------

TEST(Usage, ErrorsAreOneLineWithExitTwo) {
  TempDir dir;
  write_file(dir / "g.json", small_graph().dump());
  const std::string g = quoted(dir / "g.json");
  for (const std::string& args :
       {std::string("run"), std::string("run ") + g + " --no-such-flag", std::string("validate"),
        std::string("plot"), std::string("run ") + g + " --max-buffer-mb x",
        std::string("blocks --markdown --schema"), std::string("run ") + g + " " + g,
        std::string("--no-such-flag"), std::string("")}) {
    const auto r = run_cli(args);
    EXPECT_EQ(r.status, 2) << args << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << args << ": " << r.err;
    EXPECT_THAT(r.err, HasSubstr("blockflow")) << args;
  }
}

// ---- What would fail only when the run writes is refused when the graph is built
// -----------------

TEST(OutputsAtBuild, AFolderWhereAFileGoesOrAFileWhereAFolderGoes) {
  TempDir dir;
  const auto out = dir / "out";
  write_file(dir / "g.json", small_graph("sub/s.csv").dump());
  const std::string g = quoted(dir / "g.json");

  // a folder at <out>/metrics.json
  std::filesystem::create_directories(out / "metrics.json");
  for (const std::string cmd : {"validate ", "run "}) {
    const auto r = run_cli(cmd + g + " --out " + quoted(out));
    expect_one_line_refusal(r, "is a folder");
    EXPECT_THAT(r.err, HasSubstr("metrics.json"));
  }
  std::filesystem::remove_all(out);

  // the sink's path below a name that is a file
  write_file(out / "sub", "a file\n");
  for (const std::string cmd : {"validate ", "run "}) {
    const auto r = run_cli(cmd + g + " --out " + quoted(out));
    expect_one_line_refusal(r, "is a file");
    EXPECT_THAT(r.err, HasSubstr("/blocks/sink"));
  }
  EXPECT_EQ(read_file(out / "sub"), "a file\n");
  std::filesystem::remove_all(out);

  // --out that is a file
  write_file(out, "a file\n");
  for (const std::string cmd : {"validate ", "run ", "dot "}) {
    const auto r = run_cli(cmd + g + " --out " + quoted(out));
    expect_one_line_refusal(r, "is a file");
  }
  EXPECT_EQ(read_file(out), "a file\n");
}

TEST(OutputsAtBuild, APlotWithMorePanelsThanAnImageHolds) {
  // A mux of 150 signals recorded by a csv_sink: 150 signal indices, one panel each.
  TempDir dir;
  json blocks = {{"src", {{"type", "sine"}}},
                 {"mux", {{"type", "mux"}, {"params", {{"inputs", 150}}}}},
                 {"sink", {{"type", "csv_sink"}, {"params", {{"path", "s.csv"}}}}}};
  json conns = json::array({{{"from", "mux.y"}, {"to", "sink.u"}}});
  for (int k = 0; k < 150; ++k)
    conns.push_back({{"from", "src.y"}, {"to", "mux.u" + std::to_string(k)}});
  json g = graph({{"t_end", 0.1}, {"dt", 0.01}}, blocks, conns);
  g["plots"] = json::array({{{"csv", "s.csv"}, {"out", "all.png"}}});
  write_file(dir / "g.json", g.dump());
  const auto r = run_cli("validate " + quoted(dir / "g.json") + " --out " + quoted(dir / "out"));
  expect_one_line_refusal(r, "150 panels");
  EXPECT_THAT(r.err, HasSubstr("/plots/0"));
}

// ---- One run at a time in an output folder
// --------------------------------------------------------

TEST(OutputLock, ASecondRunIntoALockedFolderIsRefusedNamingTheHolder) {
  TempDir dir;
  write_file(dir / "g.json", small_graph().dump());
  const auto out = dir / "out";
  std::filesystem::create_directories(out);
  write_file(out / "s.csv.partial", "the first run's rows\n");
  // The first run: this process, holding the lock as a run does, its pid in the file.
  const int fd = ::open((out / ".blockflow.lock").c_str(), O_RDWR | O_CREAT, 0644);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);
  const std::string pid = std::to_string(::getpid()) + "\n";
  ASSERT_EQ(::write(fd, pid.data(), pid.size()), static_cast<ssize_t>(pid.size()));
  auto r = run_cli("run " + quoted(dir / "g.json") + " --out " + quoted(out));
  expect_one_line_refusal(
      r, "in use by another blockflow run (pid " + std::to_string(::getpid()) + ")");
  EXPECT_THAT(r.err, HasSubstr(out.string()));
  EXPECT_EQ(read_file(out / "s.csv.partial"), "the first run's rows\n") << "the first run's file";
  EXPECT_FALSE(std::filesystem::exists(out / "s.csv"));
  ::close(fd);  // the first run ends: the folder is free
  r = run_cli("run " + quoted(dir / "g.json") + " --out " + quoted(out));
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(std::filesystem::is_regular_file(out / "s.csv"));
}

TEST(OutputLock, TwoRealRunsIntoOneFolder) {
  // A run held at t = 1 holds the folder; a second one started meanwhile is refused, naming it,
  // and the first one's output is whole once it is released.
  TempDir dir;
  const Hold hold;
  json g = small_graph();
  g["simulation"] = {{"t_end", 2}, {"dt", 1e-3}};
  g["blocks"]["hold"] = hold.block(1);
  g["connections"].push_back({{"from", "src.y"}, {"to", "hold.u"}});
  write_file(dir / "g.json", g.dump());
  const auto out = dir / "out";
  const pid_t first = spawn_cli({"run", (dir / "g.json").string(), "--quiet", "--out", out.string(),
                                 "--plugin-path", Hold::plugin_dir().string()},
                                dir / "first.out", dir / "first.err");
  ASSERT_TRUE(hold.wait(1, first));
  const auto r = run_cli("run " + quoted(dir / "g.json") + " --out " + quoted(out) +
                         " --plugin-path " + quoted(Hold::plugin_dir()));
  expect_one_line_refusal(r, "in use by another blockflow run (pid " + std::to_string(first) + ")");
  EXPECT_TRUE(std::filesystem::exists(out / "s.csv.partial")) << "the first run's file";
  hold.release();
  EXPECT_EQ(wait_for(first), 0) << read_file(dir / "first.err");
  EXPECT_EQ(read_file(dir / "first.out") + read_file(dir / "first.err"), "");
  const std::string csv = read_file(out / "s.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 2002) << "header and every row";
  EXPECT_EQ(hold.held(), 1u) << "the second run never ran";
}

// ---- The default output folder does not leave the tree through a link
// ----------------------------

TEST(OutputFolder, ALinkAtOutGraphNameIsRefusedUnlessAllowed) {
  TempDir tree, elsewhere;
  write_file(tree / "g.json", small_graph().dump());
  std::filesystem::create_directories(tree / "out");
  std::filesystem::create_directory_symlink(elsewhere.path(), tree / "out" / "g");
  const std::string in_tree = "cd " + quoted(tree.path()) + " && ";
  auto r = run_command(in_tree + BLOCKFLOW_EXE + " run g.json");
  expect_one_line_refusal(r, "leads through a symbolic link");
  EXPECT_FALSE(std::filesystem::exists(elsewhere / "s.csv"));
  r = run_command(in_tree + BLOCKFLOW_EXE + " validate g.json");
  expect_one_line_refusal(r, "leads through a symbolic link");
  r = run_command(in_tree + BLOCKFLOW_EXE + " run g.json --allow-outside-paths --quiet");
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(elsewhere / "s.csv"));
}

// ---- A graph or study file that is not a regular file, or is too large, is refused at once -----

TEST(Documents, AFifoADeviceAndAHugeFileAreRefusedNotReadOrWaitedFor) {
  TempDir dir;
  const auto fifo = dir / "g.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  // A sparse file one byte over the limit: refused from its size, never read.
  const auto huge = dir / "huge.json";
  { std::ofstream(huge) << ' '; }
  std::filesystem::resize_file(huge, kMaxDocumentBytes + 1);
  for (const std::string command : {"validate", "run", "dot", "study"}) {
    SCOPED_TRACE(command);
    auto r = run_cli(command + " " + quoted(fifo));
    expect_one_line_refusal(r, "is not a regular file");
    r = run_cli(command + " /dev/zero");
    expect_one_line_refusal(r, "/dev/zero: is not a regular file");
    r = run_cli(command + " " + quoted(huge));
    expect_one_line_refusal(r, "larger than 64 MiB");
    r = run_cli(command + " " + quoted(dir.path()));
    expect_one_line_refusal(r, "is a directory");
  }
}

TEST(Documents, AFileAtTheLimitIsRead) {
  TempDir dir;
  std::string text = small_graph().dump();
  text.resize(static_cast<std::size_t>(kMaxDocumentBytes), ' ');  // JSON ends in spaces
  write_file(dir / "g.json", text);
  EXPECT_EQ(read_document(dir / "g.json", "graph"), text);
}

}  // namespace
}  // namespace blockflow::test
