// End-to-end runs of the blockflow executable: exit status, messages and the files it writes.
#include <charconv>
#include <cmath>
#include <string>
#include <system_error>
#include <vector>

#include "blockflow/text.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

std::string example() {
  return (source_dir() / "graphs/examples/delayed_sine.json").string();
}

/// A CSV file written by csv_sink: its header and its rows, every field parsed in full.
struct Csv {
  std::string header;
  std::vector<std::vector<double>> rows;
};

Csv read_csv(const std::filesystem::path& p) {
  const std::string text = read_file(p);
  Csv csv;
  EXPECT_FALSE(text.empty()) << p;
  if (text.empty()) return csv;
  EXPECT_EQ(text.back(), '\n');
  auto lines = split(text.substr(0, text.size() - 1), '\n');
  csv.header = lines[0];
  const std::size_t ncol = split(csv.header, ',').size();
  for (std::size_t i = 1; i < lines.size(); ++i) {
    std::vector<double> row;
    for (const std::string& field : split(lines[i], ',')) {
      double v = 0;
      const auto [ptr, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
      EXPECT_EQ(ec, std::errc()) << "line " << i + 1 << ": '" << field << "'";
      EXPECT_EQ(ptr, field.data() + field.size()) << "line " << i + 1 << ": '" << field << "'";
      row.push_back(v);
    }
    EXPECT_EQ(row.size(), ncol) << "line " << i + 1;
    csv.rows.push_back(std::move(row));
  }
  return csv;
}

/// stderr is exactly one line.
testing::AssertionResult one_line(const std::string& text) {
  if (!text.empty() && text.back() == '\n' && text.find('\n') == text.size() - 1)
    return testing::AssertionSuccess();
  return testing::AssertionFailure() << "not one line: '" << text << "'";
}

/// Checks a delayed_sine CSV: rows every 10 steps of 0.001 up to t_end; source.y = sin(t)
/// exactly (shortest round-trip numbers), delay.y = sin(t - delay) after the delay, 0 before.
void expect_delayed_sine(const Csv& csv, double delay, double t_end) {
  EXPECT_EQ(csv.header, "t,delay.y,source.y");
  ASSERT_EQ(csv.rows.size(), static_cast<std::size_t>(std::lround(t_end / 0.01)) + 1);
  for (std::size_t k = 0; k < csv.rows.size(); ++k) {
    const auto& row = csv.rows[k];
    ASSERT_EQ(row.size(), 3u);
    const double t = row[0];
    EXPECT_NEAR(t, 0.01 * static_cast<double>(k), 1e-12);
    EXPECT_EQ(row[2], std::sin(t)) << "t=" << t;
    if (t < delay - 1e-9)
      EXPECT_EQ(row[1], 0.0) << "t=" << t;
    else
      EXPECT_NEAR(row[1], std::sin(t - delay), 1e-9) << "t=" << t;
  }
  EXPECT_NEAR(csv.rows.back()[0], t_end, 1e-12);
}

// ---- run -------------------------------------------------------------------------------------

TEST(Cli, RunWritesTheCsv) {
  TempDir dir;
  const auto r = run_cli("run " + example() + " --out " + dir.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err, "");
  // 20 s in steps of 0.001.
  EXPECT_TRUE(contains(r.out, example() + ": 20000 steps of rk4 to t = 20 in "));
  EXPECT_TRUE(contains(r.out, "wrote " + (dir / "out.csv").string() + "\n"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out.csv.partial"));
  expect_delayed_sine(read_csv(dir / "out.csv"), 0.5, 20);
}

TEST(Cli, QuietPrintsNothing) {
  TempDir dir;
  const auto r = run_cli("run -q " + example() + " --out " + dir.path().string());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.out, "");
  EXPECT_EQ(r.err, "");
  EXPECT_TRUE(std::filesystem::exists(dir / "out.csv"));
}

TEST(Cli, SetOverridesTakeEffect) {
  TempDir dir;
  const auto r = run_cli("run " + example() + " --out " + dir.path().string() +
                         " --set delay.delay=0.3 --set simulation.t_end=5");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(contains(r.out, ": 5000 steps of rk4 to t = 5 in "));
  expect_delayed_sine(read_csv(dir / "out.csv"), 0.3, 5);
}

TEST(Cli, SetSolverAndSinkPath) {
  TempDir dir;
  const auto r = run_cli("run " + example() + " --out " + dir.path().string() +
                         " --set simulation.solver=euler --set sink.path=sub/run.csv" +
                         " --set simulation.t_end=1");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "1000 steps of euler"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out.csv"));
  expect_delayed_sine(read_csv(dir / "sub" / "run.csv"), 0.5, 1);
}

TEST(Cli, DivergenceExitsOneAndLeavesOnlyAPartialFile) {
  // x' = 1000 x from x0 = 1 overflows a double near t = 0.71.
  TempDir dir;
  const auto g = dir / "blowup.json";
  write_file(g, graph({{"t_end", 2}, {"dt", 0.001}},
                      {{"i", {{"type", "integrator"}, {"params", {{"x0", {1}}}}}},
                       {"g", {{"type", "gain"}, {"params", {{"k", 1000}}}}},
                       {"sink", {{"type", "csv_sink"}, {"params", {{"path", "x.csv"}}}}}},
                      {{{"from", "i.y"}, {"to", "g.u"}},
                       {{"from", "g.y"}, {"to", "i.u"}},
                       {{"from", "i.y"}, {"to", "sink.u"}}})
                    .dump());
  const auto r = run_cli("run " + g.string() + " --out " + (dir / "out").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_TRUE(one_line(r.err));
  EXPECT_TRUE(contains(r.err, "blockflow: diverged at t = "));
  EXPECT_FALSE(std::filesystem::exists(dir / "out" / "x.csv"));
  EXPECT_TRUE(std::filesystem::exists(dir / "out" / "x.csv.partial"));
}

// ---- bad input: exit 2, one line ---------------------------------------------------------------

TEST(Cli, MalformedGraphFile) {
  TempDir dir;
  const auto g = dir / "bad.json";
  write_file(g, "{\n  \"format\": \"blockflow-graph/1\",\n  ]\n}\n");
  for (const char* cmd : {"run", "validate"}) {
    const std::string out = std::string(cmd) == "run" ? " --out " + dir.path().string() : "";
    const auto r = run_cli(std::string(cmd) + " " + g.string() + out);
    EXPECT_EQ(r.status, 2) << cmd;
    EXPECT_TRUE(one_line(r.err)) << cmd;
    EXPECT_EQ(r.err.rfind(g.string() + ": line 3, column 3: malformed JSON: ", 0), 0u) << r.err;
    EXPECT_EQ(r.out, "");
  }
}

TEST(Cli, BytesFromTheInputAreShownEscapedAndJsonOutputStaysValid) {
  // A malformed file's bytes quoted in the message (a byte that is not UTF-8), and a key that
  // holds terminal escapes: the error line shows them as \xHH, and --json prints a document
  // (nlohmann refuses to dump bytes that are not UTF-8: this used to abort).
  TempDir dir;
  const auto bad = dir / "bytes.json";
  write_file(bad, "{\"blocks\": \"\xff\xfe\" }");
  const auto keys = dir / "keys.json";
  write_file(keys,
             "{\"format\": \"blockflow-graph/1\", \"blocks\": {\"\\u001b[31mx\": {}, "
             "\"\\u001b[31mx\": {}}}");
  for (const auto& [g, shown] :
       {std::pair{bad, std::string("\\xFF")}, std::pair{keys, std::string("\\x1B[31mx")}}) {
    SCOPED_TRACE(g.filename().string());
    const auto r = run_cli("run " + g.string() + " --out " + dir.path().string());
    EXPECT_EQ(r.status, 2);
    EXPECT_TRUE(one_line(r.err)) << r.err;
    EXPECT_NE(r.err.find(shown), std::string::npos) << r.err;
    for (char c : r.err.substr(0, r.err.size() - 1))
      ASSERT_TRUE(static_cast<unsigned char>(c) >= 0x20 && c != 0x7f) << r.err;
    const auto j = run_cli("run --json " + g.string() + " --out " + dir.path().string());
    EXPECT_EQ(j.status, 2);
    const json doc = json::parse(j.out);
    EXPECT_EQ(doc["status"], "invalid");
    EXPECT_NE(doc["error"].get<std::string>().find(shown), std::string::npos) << j.out;
  }
  // A graph path that is not UTF-8 (Linux paths are bytes): the document still prints.
  const auto odd = dir / "odd\xff.json";
  write_file(odd, "{");
  const auto j = run_cli("run --json " + odd.string() + " --out " + dir.path().string());
  EXPECT_EQ(j.status, 2);
  EXPECT_EQ(json::parse(j.out)["status"], "invalid") << j.out;
}

TEST(Cli, InvalidGraphFile) {
  TempDir dir;
  const auto g = dir / "typo.json";
  json doc = json::parse(read_file(example()));
  doc["blocks"]["source"]["type"] = "sinee";
  write_file(g, doc.dump(2));
  const auto r = run_cli("run " + g.string() + " --out " + dir.path().string());
  EXPECT_EQ(r.status, 2);
  EXPECT_TRUE(one_line(r.err));
  EXPECT_EQ(
      r.err.rfind(g.string() + ": /blocks/source/type: unknown block type 'sinee' (did you mean "
                               "'sine'?); known: ",
                  0),
      0u)
      << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.csv"));
}

TEST(Cli, MissingGraphFile) {
  TempDir dir;
  const auto r = run_cli("validate " + (dir / "nope.json").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(r.err, (dir / "nope.json").string() +
                       ": cannot open the graph file: No such file or directory\n");
}

TEST(Cli, UnknownSetKeys) {
  TempDir dir;
  const std::string base = "run " + example() + " --out " + dir.path().string() + " --set ";
  struct Case {
    std::string set, message;
  };
  for (const Case& c : std::vector<Case>{
           {"nope.k=1", "--set nope.k=1: no block 'nope' in " + example() + " (blocks: "},
           {"delay.dela=1",
            "--set delay.dela=1: block 'delay' (transport_delay) has no parameter 'dela'"},
           {"simulation.tend=1",
            "--set simulation.tend=1: no simulation key 'tend' (known: t_start, t_end, dt, "
            "solver, rtol, atol, max_step) (did you mean 't_end'?)"},
           {"delay.delay", "--set delay.delay: expected KEY=VALUE"},
           {"delay.delay=-1", example() + ": /blocks/delay/params/delay: must be > 0, got -1"},
           // parsed as a graph file is: no number beyond a double, no repeated key
           {"simulation.t_end=1e400", "--set simulation.t_end=1e400: a number is out of range"},
           {"delay.initial=[1,1e999]", "--set delay.initial=[1,1e999]: a number is out of range"},
           {"delay.initial={\"a\":1,\"a\":2}",
            "--set delay.initial={\"a\":1,\"a\":2}: the key \"a\" appears twice in /"},
           // an array or object cut short is not taken as a string
           {"delay.initial=[1,2", "--set delay.initial=[1,2: the value is not valid JSON: "},
           {"source.amplitude={", "--set source.amplitude={: the value is not valid JSON: "},
       }) {
    const auto r = run_cli(base + "'" + c.set + "'");  // the shell keeps the JSON quotes
    EXPECT_EQ(r.status, 2) << c.set;
    EXPECT_TRUE(one_line(r.err)) << c.set;
    EXPECT_EQ(r.err.rfind(c.message, 0), 0u) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "out.csv")) << c.set;
  }
}

TEST(Cli, UsageErrors) {
  for (const char* args : {"", "run", "frobnicate", "run x.json --bogus", "validate a.json b.json",
                           "run x.json --max-buffer-mb -1"}) {
    const auto r = run_cli(args);
    EXPECT_EQ(r.status, 2) << "'" << args << "'";
    EXPECT_FALSE(r.err.empty()) << "'" << args << "'";
  }
  // Each says what is wrong with which argument.
  for (const auto& [args, message] :
       {std::pair{"frobnicate",
                  "blockflow: unknown command 'frobnicate' (commands: run, "
                  "validate, blocks, dot, plot, study, serve)\n"},
        std::pair{"valdate x.json",
                  "blockflow: unknown command 'valdate' (commands: run, "
                  "validate, blocks, dot, plot, study, serve) (did you mean 'validate'?)\n"},
        std::pair{"run ''", "graph: must not be empty"},
        std::pair{"run x.json --out ''", "--out: must not be empty"},
        std::pair{"run x.json --max-buffer-mb 0", "--max-buffer-mb: must be > 0 MiB, got 0"},
        std::pair{"run x.json --max-buffer-mb nan", "--max-buffer-mb: must be > 0 MiB, got nan"},
        std::pair{"run x.json --max-buffer-mb abc",
                  "--max-buffer-mb: must be a number of MiB, got 'abc'"}}) {
    const auto r = run_cli(args);
    EXPECT_EQ(r.status, 2) << args;
    EXPECT_TRUE(contains(r.err, message)) << args << ": " << r.err;
  }
  // A string parameter takes text that only looks like JSON; huge limits are no limit.
  for (const std::string& args : {"validate " + example() + " --set 'sink.path=[run1].csv'",
                                  "validate " + example() + " --max-buffer-mb 1e999",
                                  "validate " + example() + " --max-buffer-mb +5"}) {
    const auto r = run_cli(args);
    EXPECT_EQ(r.status, 0) << args << ": " << r.err;
  }
  const auto version = run_cli("--version");
  EXPECT_EQ(version.status, 0);
  EXPECT_THAT(version.out, testing::MatchesRegex("blockflow [0-9]+\\.[0-9]+\\.[0-9]+\n"));
}

// The default output folder is out/<the graph's name without .json>, below out/ whatever the name
// ("..." would make it out/..), and the summary's time has every digit it needs.
TEST(Cli, DefaultOutputFolderAndTheSummarysTime) {
  TempDir dir;
  const std::string graph = (dir / "...").string();
  write_file(graph, read_file(example()));
  const auto r = run_command("cd " + dir.path().string() + " && " + BLOCKFLOW_EXE +
                             " run ... --set simulation.t_start=1000000000 --set "
                             "simulation.t_end=1000000001");
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "out/.../out.csv"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/out.csv"));
  EXPECT_TRUE(contains(r.out, "1000 steps of rk4 to t = 1000000001 in ")) << r.out;
}

// ---- information ---------------------------------------------------------------------------

TEST(Cli, BlocksListsEveryType) {
  const auto r = run_cli("blocks");
  EXPECT_EQ(r.status, 0) << r.err;
  for (const auto& [name, type] : builtins().types()) {
    EXPECT_TRUE(contains(r.out, "\n" + name + "  (built-in)\n    " + type.doc + "\n") ||
                r.out.rfind(name + "  (built-in)\n", 0) == 0)
        << name;
    for (const auto& p : type.params)
      EXPECT_TRUE(contains(r.out, "param " + p.name + " = ")) << name;
  }
  const auto md = run_cli("blocks --markdown");
  EXPECT_EQ(md.status, 0) << md.err;
  for (const auto& name : builtins().names())
    EXPECT_TRUE(contains(md.out, "## `" + name + "`\n"));
}

TEST(Cli, Help) {
  const auto r = run_cli("--help");
  EXPECT_EQ(r.status, 0) << r.err;
  for (const char* word : {"run", "validate", "blocks"})
    EXPECT_TRUE(contains(r.out, word));
  const auto run = run_cli("run --help");
  EXPECT_EQ(run.status, 0) << run.err;
  for (const char* word : {"--set", "--out", "--allow-outside-paths"})
    EXPECT_TRUE(contains(run.out, word));
}

// Every command that loads plugins says so in its help; plot draws a CSV and loads none.
TEST(Cli, HelpListsPluginPathForEveryCommandThatLoadsPlugins) {
  for (const char* command : {"run", "validate", "blocks", "dot"}) {
    const auto r = run_cli(std::string(command) + " --help");
    EXPECT_EQ(r.status, 0) << r.err;
    EXPECT_TRUE(contains(r.out, "--plugin-path")) << command;
  }
}

/// The column each whitespace-separated word of `line` starts at.
std::vector<std::size_t> word_starts(const std::string& line) {
  std::vector<std::size_t> starts;
  for (std::size_t i = 0; i < line.size(); ++i)
    if (line[i] != ' ' && (i == 0 || line[i - 1] == ' ')) starts.push_back(i);
  return starts;
}

// The metrics table keeps its columns under their headers for ids of one character, whose
// names are narrower than the headers, and for long ones.
TEST(Cli, MetricsTableColumnsAlign) {
  TempDir dir;
  for (const std::string id : {"a", "a_block_id_much_wider_than_the_header"}) {
    SCOPED_TRACE(id);
    const auto file = dir / (id + ".json");
    write_file(file, graph({{"t_end", 1}, {"dt", 0.1}},
                           {{id, {{"type", "sine"}}},
                            {"b", {{"type", "constant"}, {"params", {{"value", 0.5}}}}},
                            {"m", {{"type", "metrics"}, {"params", {{"max_lag", 0.2}}}}}},
                           {{{"from", id + ".y"}, {"to", "m.estimate"}},
                            {{"from", "b.y"}, {"to", "m.reference"}}})
                         .dump());
    const auto r = run_cli("run " + file.string() + " --out " + (dir / "out").string());
    ASSERT_EQ(r.status, 0) << r.err;
    std::istringstream in(r.out);
    std::string line;
    while (std::getline(in, line) && line.rfind("metrics 'm'", 0) != 0) {
    }
    std::string header, row;
    ASSERT_TRUE(std::getline(in, header) && std::getline(in, row)) << r.out;
    EXPECT_EQ(word_starts(header).size(), 6u) << header;
    EXPECT_EQ(word_starts(header), word_starts(row)) << header << "\n" << row;
  }
}

TEST(Cli, ValidatePrintsOk) {
  // 3 blocks, no continuous state, 20 s / 0.001 s steps.
  const auto r = run_cli("validate " + example());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.out, example() + ": ok (3 blocks, 0 states, 20000 steps of rk4)\n");
  EXPECT_EQ(r.err, "");
  const auto e = run_cli("validate " + example() + " --set simulation.solver=euler");
  EXPECT_EQ(e.status, 0) << e.err;
  EXPECT_TRUE(contains(e.out, "steps of euler)"));
}

TEST(Cli, ValidateAcceptsWhatRunWithTheSameOptionsAccepts) {
  // validate builds as run does: the same output folder, paths and buffer limit, so it refuses
  // with run's words what run would refuse, and takes the options that permit it.
  TempDir dir;
  const std::string out = " --out " + (dir / "out").string();
  const std::string outside = " --set sink.path=" + (dir / "abs.csv").string();
  for (const std::string& args :
       {outside, std::string(" --max-buffer-mb 0.001"), std::string(" --set sink.path=../x.csv")}) {
    const auto v = run_cli("validate " + example() + out + args);
    const auto r = run_cli("run " + example() + out + args);
    EXPECT_EQ(v.status, 2) << args;
    EXPECT_TRUE(one_line(v.err)) << v.err;
    EXPECT_EQ(v.err, r.err) << args;
  }
  const auto v = run_cli("validate " + example() + out + outside + " --allow-outside-paths");
  EXPECT_EQ(v.status, 0) << v.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "abs.csv"));  // validate writes nothing
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));
  for (const char* mb : {"1", "1e30"}) {
    const auto big = run_cli("validate " + example() + out + " --max-buffer-mb " + mb);
    EXPECT_EQ(big.status, 0) << mb << ": " << big.err;
  }
}

// ---- where sinks may write ---------------------------------------------------------------------

TEST(Cli, SinkPathOutsideTheOutputFolderIsRefused) {
  TempDir dir;
  const auto out = dir / "out";
  const std::string base = "run " + example() + " --out " + out.string() + " --set sink.path=";
  for (const std::string& path : {std::string("../escape.csv"), std::string("a/../../escape.csv"),
                                  (dir / "abs.csv").string()}) {
    const auto r = run_cli(base + path);
    EXPECT_EQ(r.status, 2) << path;
    EXPECT_TRUE(one_line(r.err)) << path;
    const bool absolute = path[0] == '/';
    EXPECT_TRUE(contains(r.err, example() + ": /blocks/sink/params/path: " +
                                    (absolute ? "must be relative to the output folder, got '"
                                              : "must stay inside the output folder, got '") +
                                    path + "' (--allow-outside-paths permits it)"))
        << path;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "escape.csv"));
  EXPECT_FALSE(std::filesystem::exists(dir / "abs.csv"));
  // The flag permits an absolute path.
  const auto r = run_cli(base + (dir / "abs.csv").string() + " --allow-outside-paths" +
                         " --set simulation.t_end=1");
  EXPECT_EQ(r.status, 0) << r.err;
  expect_delayed_sine(read_csv(dir / "abs.csv"), 0.5, 1);
}

// A path spelled inside the output folder may still lead out of it, or onto what the run must
// keep; each is refused before the run (exit 2), and nothing is written.
TEST(Cli, SinkPathsThatLeadOutOfTheFolderOrOntoTheGraphAreRefused) {
  TempDir dir;
  const auto out = dir / "out";
  std::filesystem::create_directories(out / "sub");
  std::filesystem::create_directories(dir / "elsewhere");
  std::filesystem::create_symlink(dir / "elsewhere", out / "link");
  const std::string graph = (dir / "g.json").string();
  write_file(graph, read_file(example()));
  const auto refused = [&](const std::string& args, const std::string& message) {
    const auto v = run_cli("validate " + graph + " --out " + out.string() + " " + args);
    EXPECT_EQ(v.status, 2) << args << ": " << v.err;
    EXPECT_TRUE(one_line(v.err)) << v.err;
    EXPECT_TRUE(contains(v.err, graph + ": " + message)) << v.err;
    const auto r = run_cli("run " + graph + " --out " + out.string() + " " + args);
    EXPECT_EQ(r.status, 2) << args << ": " << r.err;
  };
  // Through a symbolic link among its folders.
  refused("--set sink.path=link/x.csv",
          "/blocks/sink/params/path: must stay inside the output folder, but 'link/x.csv' leads "
          "through a symbolic link to '" +
              (dir / "elsewhere/x.csv").string() + "' (--allow-outside-paths permits it)");
  EXPECT_FALSE(std::filesystem::exists(dir / "elsewhere/x.csv"));
  // An existing folder: found by validate, not when the run starts.
  refused("--set sink.path=sub", "/blocks/sink/params/path: '" + (out / "sub").string() +
                                     "' is a folder, expected a file");
  // A NUL, which would cut "x.csv\0a" and "x.csv\0b" to one file that two sinks write.
  refused("--set 'sink.path=\"x.csv\\u0000a\"'",
          "/blocks/sink/params/path: must not contain a NUL character");
  // A name that its .partial makes too long.
  refused("--set sink.path=" + std::string(250, 'a') + ".csv",
          "/blocks/sink/params/path: names a file too long for its .partial");
  // The graph's own file, written over by its sink when the output folder is the graph's.
  const auto r =
      run_cli("run " + graph + " --out " + dir.path().string() + " --set sink.path=g.json");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_TRUE(contains(r.err, graph + ": /blocks/sink: '" + graph +
                                  "' is the graph's own file, and block 'sink' would replace it"))
      << r.err;
  EXPECT_EQ(read_file(graph), read_file(example()));
  // With the flag, the link may be followed.
  const auto allowed = run_cli("run " + graph + " --out " + out.string() +
                               " --set sink.path=link/x.csv --allow-outside-paths");
  EXPECT_EQ(allowed.status, 0) << allowed.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "elsewhere/x.csv"));
}

// One writer per file, however its path is spelled: a sink given the metrics report's file by an
// absolute path, through "." and "..", or two sinks on one file, relative and absolute.
TEST(Cli, OneWriterPerFileWhateverTheSpelling) {
  TempDir dir;
  const auto out = dir / "out";
  // The output folder relative to the working folder, the sinks' paths absolute.
  const auto out_relative = std::filesystem::relative(out.parent_path()) / "out";
  std::filesystem::create_directories(out / "sub");
  const std::string base = "run " + example() + " --out " + out_relative.string() +
                           " --allow-outside-paths --set sink.path=";
  for (const std::string& path : {(out / "metrics.json").string(),
                                  (dir / "." / "out" / "sub" / ".." / "metrics.json").string()}) {
    const auto r = run_cli(base + path);
    EXPECT_EQ(r.status, 2) << path;
    EXPECT_TRUE(one_line(r.err)) << r.err;
    EXPECT_TRUE(contains(r.err, example() + ": /blocks/sink/params/path: '" + path +
                                    "' is also written by the run's metrics report"))
        << r.err;
  }
  TempDir g;
  write_file(
      g / "g.json",
      graph({{"t_end", 1}, {"dt", 0.1}},
            {{"src", {{"type", "sine"}}},
             {"a", {{"type", "csv_sink"}, {"params", {{"path", "a.csv"}}}}},
             {"b", {{"type", "csv_sink"}, {"params", {{"path", (out / "a.csv").string()}}}}}},
            {{{"from", "src.y"}, {"to", "a.u"}}, {{"from", "src.y"}, {"to", "b.u"}}})
          .dump());
  const auto r = run_cli("validate " + (g / "g.json").string() + " --out " + out_relative.string() +
                         " --allow-outside-paths");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_TRUE(contains(r.err, "/blocks/b/params/path: '" + (out / "a.csv").string() +
                                  "' is also written by block 'a'"))
      << r.err;
}

// A sink on the file a csv_source reads would replace the data with the run's output: refused,
// whichever of the two blocks is configured first (in the order of their ids), and the data
// stay as they were.
TEST(Cli, ASinkOnTheFileASourceReadsIsRefused) {
  for (const auto& [source, sink] : {std::pair{"a_src", "z_sink"}, std::pair{"z_src", "a_sink"}}) {
    TempDir dir;
    const std::string data = "t,v\n0,1\n1,2\n";
    write_file(dir / "rec.csv", data);
    write_file(dir / "g.json",
               graph({{"t_end", 1}, {"dt", 0.1}},
                     {{source, {{"type", "csv_source"}, {"params", {{"path", "rec.csv"}}}}},
                      {sink, {{"type", "csv_sink"}, {"params", {{"path", "rec.csv"}}}}}},
                     {{{"from", std::string(source) + ".y"}, {"to", std::string(sink) + ".u"}}})
                   .dump());
    const auto r = run_cli("run " + (dir / "g.json").string() + " --out " + dir.path().string());
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_TRUE(one_line(r.err)) << r.err;
    EXPECT_TRUE(contains(r.err, (dir / "g.json").string() + ": /blocks/" + source +
                                    "/params/path: '" + (dir / "rec.csv").string() +
                                    "' is written by block '" + sink + "' in this run"))
        << r.err;
    EXPECT_EQ(read_file(dir / "rec.csv"), data);
  }
  // nor what the run writes besides its sinks: the metrics report
  TempDir dir;
  write_file(dir / "metrics.json", "t,v\n0,1\n1,2\n");
  write_file(dir / "g.json",
             graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"src", {{"type", "csv_source"}, {"params", {{"path", "metrics.json"}}}}},
                    {"sink", {{"type", "memory_sink"}}}},
                   {{{"from", "src.y"}, {"to", "sink.u"}}})
                 .dump());
  const auto r = run_cli("run " + (dir / "g.json").string() + " --out " + dir.path().string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_TRUE(contains(r.err, "/blocks/src/params/path: '" + (dir / "metrics.json").string() +
                                  "' is written by the run's metrics report in this run"))
      << r.err;
}

// --set on a graph whose block, params or simulation is not an object: the builder's message
// for that place (exit 2, one line), not a failure inside the JSON library.
TEST(Cli, SetOnAGraphOfTheWrongShape) {
  TempDir dir;
  struct Case {
    json doc;
    std::string set, message;
  };
  const json sine = {{"type", "sine"}};
  const std::vector<Case> cases = {
      {graph({{"t_end", 1}, {"dt", 0.1}}, {{"src", 5}}, json::array()), "src.amplitude=2",
       "/blocks/src: must be an object"},
      {graph({{"t_end", 1}, {"dt", 0.1}}, {{"src", {{"type", "sine"}, {"params", {1}}}}},
             json::array()),
       "src.amplitude=2", "/blocks/src/params: must be an object"},
      {graph(json("fast"), {{"src", sine}}, json::array()), "simulation.dt=0.1",
       "/simulation: must be an object"},
  };
  for (const Case& c : cases) {
    write_file(dir / "g.json", c.doc.dump());
    for (const char* cmd : {"run", "validate", "dot"}) {
      const auto r = run_cli(std::string(cmd) + " " + (dir / "g.json").string() + " --out " +
                             (dir / "out").string() + " --set " + c.set);
      EXPECT_EQ(r.status, 2) << cmd << " " << c.set << ": " << r.err;
      EXPECT_TRUE(one_line(r.err)) << r.err;
      EXPECT_EQ(r.err.rfind((dir / "g.json").string() + ": " + c.message, 0), 0u) << r.err;
    }
  }
}

// Options may come before the graph: each --set and --plugin-path takes one value.
TEST(Cli, OptionsBeforeTheGraph) {
  TempDir dir;
  // An option that takes a list of values would take the graph as one more.
  const auto r = run_cli("run --set delay.delay=0.3 --set simulation.t_end=5 " + example() +
                         " --out " + dir.path().string() + " --plugin-path " + dir.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  expect_delayed_sine(read_csv(dir / "out.csv"), 0.3, 5);
  const auto p = run_cli("validate --plugin-path " + dir.path().string() + " " + example() +
                         " --set delay.delay=0.3");
  EXPECT_EQ(p.status, 0) << p.err;
}

// An earlier run's metrics report, whole or partial, never stays beside a new run's data: a
// failed run and a run with no metrics block remove both files.
TEST(Cli, NoEarlierMetricsStayBesideANewRun) {
  TempDir dir;
  const auto out = dir / "out";
  // x' = 1000 x from x0 = 1 overflows a double near t = 0.71.
  const auto blowup = dir / "blowup.json";
  write_file(blowup, graph({{"t_end", 2}, {"dt", 0.001}},
                           {{"i", {{"type", "integrator"}, {"params", {{"x0", {1}}}}}},
                            {"g", {{"type", "gain"}, {"params", {{"k", 1000}}}}},
                            {"m", {{"type", "metrics"}}}},
                           {{{"from", "i.y"}, {"to", "g.u"}},
                            {{"from", "g.y"}, {"to", "i.u"}},
                            {{"from", "i.y"}, {"to", "m.estimate"}},
                            {{"from", "g.y"}, {"to", "m.reference"}}})
                         .dump());
  for (const auto& [graph_file, status] :
       {std::pair{example(), 0}, std::pair{blowup.string(), 1}}) {
    write_file(out / "metrics.json", "{\"from\": \"an earlier run\"}\n");
    write_file(out / "metrics.json.partial", "{\"from\": \"an earlier run\"}\n");
    const auto r = run_cli("run " + graph_file + " --out " + out.string());
    EXPECT_EQ(r.status, status) << r.err;
    EXPECT_FALSE(std::filesystem::exists(out / "metrics.json")) << graph_file;
    EXPECT_FALSE(std::filesystem::exists(out / "metrics.json.partial")) << graph_file;
  }
}

TEST(StudyCommand, JobsOutsideOneTo65536AreRefusedNotWrapped) {
  // A count beyond size_t once wrapped to a small one and ran, exit 0.
  const std::string study = (source_dir() / "graphs/studies/noise_vs_gain.json").string();
  TempDir out;
  for (const std::string jobs : {"1000000000000000000000000000000", "18446744073709551617", "0",
                                 "-1", "65537", "2.5", "many"}) {
    SCOPED_TRACE(jobs);
    const auto r =
        run_cli("study " + study + " --quiet --out " + (out / "s").string() + " --jobs " + jobs);
    EXPECT_EQ(r.status, 2) << r.err;
    EXPECT_THAT(r.err, testing::HasSubstr("--jobs"));
    EXPECT_FALSE(std::filesystem::exists(out / "s" / "runs.csv"));
  }
}

}  // namespace
}  // namespace blockflow::test
