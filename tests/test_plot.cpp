// Figures: `blockflow plot`, the graphs' "plots" and scripts/paper-figures. The images are
// checked for what a reader needs: the file exists, is a PNG (signature and IHDR size) or an SVG
// (root element), of a sensible size.
#include <algorithm>
#include <cctype>
#include <cstdint>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

struct Png {
  bool valid = false;
  std::uint32_t width = 0, height = 0;
};

Png read_png(const std::filesystem::path& p) {
  const std::string b = read_file(p);
  Png png;
  static const std::string signature("\x89PNG\r\n\x1a\n", 8);
  if (b.size() < 33 || b.compare(0, 8, signature) != 0 || b.compare(12, 4, "IHDR") != 0) return png;
  auto be32 = [&](std::size_t at) {
    return static_cast<std::uint32_t>(static_cast<unsigned char>(b[at])) << 24 |
           static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 1])) << 16 |
           static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 2])) << 8 |
           static_cast<std::uint32_t>(static_cast<unsigned char>(b[at + 3]));
  };
  png.valid = true;
  png.width = be32(16);
  png.height = be32(20);
  return png;
}

void expect_png(const std::filesystem::path& p, std::uint32_t min_height = 300) {
  ASSERT_TRUE(std::filesystem::exists(p)) << p;
  const Png png = read_png(p);
  ASSERT_TRUE(png.valid) << p << " is not a PNG";
  EXPECT_GE(png.width, 600u) << p;
  EXPECT_LE(png.width, 4000u) << p;
  EXPECT_GE(png.height, min_height) << p;
  EXPECT_LE(png.height, 4000u) << p;
  EXPECT_GT(std::filesystem::file_size(p), 5000u) << p << ": too small to hold a plot";
}

void expect_svg(const std::filesystem::path& p) {
  ASSERT_TRUE(std::filesystem::exists(p)) << p;
  const std::string s = read_file(p);
  auto root = s.find("<svg");
  ASSERT_NE(root, std::string::npos) << p << " has no <svg> root element";
  // Only a prologue, comments or a doctype may come before the root element.
  const std::string before = s.substr(0, root);
  EXPECT_EQ(before.find("<svg"), std::string::npos);
  EXPECT_NE(s.find("xmlns=\"http://www.w3.org/2000/svg\""), std::string::npos);
  EXPECT_NE(s.find("width=\"900\""), std::string::npos);
  EXPECT_NE(s.find("</svg>"), std::string::npos);
  EXPECT_NE(s.find("<path"), std::string::npos) << p << " draws nothing";
}

/// A CSV like csv_sink writes: t, a width-1 signal and two width-3 signals.
std::filesystem::path write_run_csv(const TempDir& dir) {
  std::string text = "t,src.y,truth.y[0],truth.y[1],truth.y[2],diff.x[0],diff.x[1],diff.x[2]\n";
  for (int k = 0; k <= 200; ++k) {
    const double t = 0.05 * k;
    char row[256];
    std::snprintf(row, sizeof row, "%g,%g,%g,%g,%g,%g,%g,%g\n", t, std::sin(t - 0.5), std::sin(t),
                  std::cos(t), -std::sin(t), std::sin(t) * 0.98, std::cos(t) * 0.97,
                  -std::sin(t) * 0.9);
    text += row;
  }
  write_file(dir / "run.csv", text);
  return dir / "run.csv";
}

TEST(PlotCommand, DrawsOnePanelPerIndexAsPng) {
  TempDir dir;
  const auto csv = write_run_csv(dir);
  const auto r = run_cli("plot " + csv.string() + " --out " + (dir / "fig.png").string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.out, "wrote " + (dir / "fig.png").string() + "\n");
  expect_png(dir / "fig.png");
  // three panels (indices 0, 1, 2; src.y joins panel 0): taller than one panel
  EXPECT_GE(read_png(dir / "fig.png").height, 700u);
  EXPECT_FALSE(std::filesystem::exists(dir / "fig.png.partial"));
}

TEST(PlotCommand, DrawsSvgAndSelectsColumnsOrGroups) {
  TempDir dir;
  const auto csv = write_run_csv(dir);
  auto r = run_cli("plot " + csv.string() + " --out " + (dir / "fig.svg").string() +
                   " --columns 'truth.y[1],diff.x[1]' --title 'first derivative'");
  ASSERT_EQ(r.status, 0) << r.err;
  expect_svg(dir / "fig.svg");
  const std::string svg = read_file(dir / "fig.svg");
  EXPECT_NE(svg.find("first derivative"), std::string::npos);
  EXPECT_NE(svg.find("diff.x[1]"), std::string::npos) << "legend from the column names";
  EXPECT_EQ(svg.find("diff.x[0]"), std::string::npos) << "only the chosen columns";
  EXPECT_NE(svg.find("t [s]"), std::string::npos) << "time axis label";

  r = run_cli("plot " + csv.string() + " --out " + (dir / "group.png").string() +
              " --columns diff.x --columns src.y");
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(dir / "group.png", 700);
}

TEST(PlotCommand, BackquotesInTitlesAndColumnNamesAreTextNotCommands) {
  // gnuplot runs `...` even inside a quoted string; a graph's plot title or a block id must
  // never run a command.
  TempDir dir;
  const auto marker = dir / "ran";
  const std::string command = "`touch " + marker.string() + "`";
  write_file(dir / "run.csv", "t,a" + command + ".y\n0,1\n1,2\n2,3\n");
  const auto r = run_cli("plot " + (dir / "run.csv").string() + " --out " +
                         (dir / "fig.svg").string() + " --title 'x" + command + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_FALSE(std::filesystem::exists(marker)) << "a backquoted command ran";
  const std::string svg = read_file(dir / "fig.svg");
  EXPECT_NE(svg.find("x`touch"), std::string::npos) << "the title is drawn as written";
  EXPECT_NE(svg.find("a`touch"), std::string::npos) << "the legend too";
}

TEST(PlotCommand, DefaultsToThePngBesideTheCsv) {
  TempDir dir;
  const auto csv = write_run_csv(dir);
  const auto r = run_cli("plot " + csv.string());
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(dir / "run.png");
}

TEST(PlotCommand, RefusesUnknownColumnsAndBadFiles) {
  TempDir dir;
  const auto csv = write_run_csv(dir);
  auto r =
      run_cli("plot " + csv.string() + " --out " + (dir / "f.png").string() + " --columns diff.z");
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("no column 'diff.z'"));
  EXPECT_THAT(r.err, testing::HasSubstr("diff.x[0]"));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "f.png"));

  r = run_cli("plot " + (dir / "missing.csv").string() + " --out " + (dir / "f.png").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("cannot read"));

  r = run_cli("plot " + csv.string() + " --out " + (dir / "f.pdf").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr(".png or .svg"));

  // A folder that does not exist: the reason, on one printable line.
  r = run_cli("plot " + csv.string() + " --out " + (dir / "no/such/f.png").string());
  EXPECT_EQ(r.status, 1);
  EXPECT_THAT(r.err, testing::HasSubstr("cannot create '" + (dir / "no/such/f.png").string() +
                                        ".partial': No such file or directory"));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_TRUE(std::all_of(r.err.begin(), r.err.end() - 1, [](char c) {
    return std::isprint(static_cast<unsigned char>(c));
  })) << r.err;

  write_file(dir / "empty.csv", "t,a\n");
  r = run_cli("plot " + (dir / "empty.csv").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, testing::HasSubstr("fewer than two rows"));
}

TEST(PlotCommand, RefusesACsvWhoseCellsAreNotAllNumbersOrWhoseRowsAreShort) {
  // gnuplot would draw through such a file and say nothing; the plot names the line and the
  // column. Comment lines, blank lines and CRLF line ends are read as csv_source reads them.
  TempDir dir;
  const std::pair<std::string, std::string> bad[] = {
      {"t,a\n0,1\n1,abc\n", "line 3, column 'a': expected a finite number, got 'abc'"},
      {"t,a\n0,1\n# note\n\n1,\n", "line 5, column 'a': expected a finite number, got ''"},
      {"t,a\r\n0,1\r\nnan,2\r\n", "line 3, column 't': expected a finite number, got 'nan'"},
      {"t,a\n0,1\n1,inf\n", "line 3, column 'a': expected a finite number, got 'inf'"},
      {"t,a,b\n0,1,2\n1,2\n", "line 3 has 2 columns, the header 3"},
      {"t,a\n0,1,2\n1,2\n", "line 2 has 3 columns, the header 2"},
      {"t,a\n0,1\n1,+-1\n", "line 3, column 'a': expected a finite number, got '+-1'"},
      {"t,a\n0,1\n1,\x01" + std::string(60, 'x') + "\n",
       "got '\\x01" + std::string(39, 'x') + "...'"},
      {"# only a comment\n\n", "has no header line"}};
  for (const auto& [text, message] : bad) {
    SCOPED_TRACE(text);
    write_file(dir / "h.csv", text);
    const auto r = run_cli("plot " + (dir / "h.csv").string());
    EXPECT_EQ(r.status, 2);
    EXPECT_THAT(r.err, testing::HasSubstr(message));
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "h.png"));
  }
  // The same forms that are fine: comments (before the header too), blank lines, spaces, '+',
  // CRLF.
  write_file(dir / "h.csv", "# made by hand\r\nt,a\r\n# t in s\r\n0, +1\r\n\r\n 1 ,2e-3\r\n");
  const auto r = run_cli("plot " + (dir / "h.csv").string());
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(dir / "h.png");
}

json plotted_graph(json plots) {
  json g = graph({{"t_end", 2}, {"dt", 0.01}},
                 {{"src", {{"type", "sine"}, {"params", {{"derivatives", 2}}}}},
                  {"sink",
                   {{"type", "csv_sink"},
                    {"params", {{"path", "sig.csv"}, {"inputs", json::array({"y", "dy"})}}}}}},
                 json::array({{{"from", "src.y"}, {"to", "sink.y"}},
                              {{"from", "src.dy"}, {"to", "sink.dy"}}}));
  g["plots"] = std::move(plots);
  return g;
}

TEST(GraphPlots, AreDrawnAfterTheRun) {
  TempDir dir;
  write_file(dir / "g.json", plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "all.png"}},
                                                        {{"csv", "sig.csv"},
                                                         {"out", "figs/dy.svg"},
                                                         {"columns", json::array({"src.dy"})},
                                                         {"title", "derivatives"}}}))
                                 .dump());
  const auto out = dir / "out";
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + out.string());
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(out / "all.png");
  expect_svg(out / "figs/dy.svg");
  EXPECT_THAT(r.out, testing::HasSubstr("wrote " + (out / "all.png").string()));
  EXPECT_THAT(r.out, testing::HasSubstr("wrote " + (out / "figs/dy.svg").string()));

  // --no-plots runs without them; --json lists them
  TempDir dir2;
  r = run_cli("run " + (dir / "g.json").string() + " --no-plots --out " + dir2.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir2 / "all.png"));
  r = run_cli("run " + (dir / "g.json").string() + " --json --out " + dir2.path().string());
  ASSERT_EQ(r.status, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["plots"],
            json::array({(dir2 / "all.png").string(), (dir2 / "figs/dy.svg").string()}));
}

// The sink's columns are known once the graph is built: a plot of one it does not record is
// refused before the run (by validate too), not after the run has been paid for.
TEST(GraphPlots, AColumnThatIsNotInTheCsvNamesThePlotEntryBeforeTheRun) {
  TempDir dir;
  write_file(dir / "g.json",
             plotted_graph(json::array({{{"csv", "sig.csv"},
                                         {"out", "a.png"},
                                         {"columns", json::array({"src.y", "src.ddy"})}}}))
                 .dump());
  for (const std::string cmd : {"run", "validate"}) {
    const auto r =
        run_cli(cmd + " " + (dir / "g.json").string() + " --out " + (dir / "out").string());
    EXPECT_EQ(r.status, 2) << cmd;
    EXPECT_THAT(r.err, testing::HasSubstr((dir / "g.json").string() +
                                          ": /plots/0/columns/1: no column 'src.ddy'"))
        << cmd;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "out/sig.csv")) << "refused before the run";
  EXPECT_FALSE(std::filesystem::exists(dir / "out/sig.csv.partial"));
}

// A plot of a file that no sink writes is refused before the run, by validate too: found after
// the run it would cost the run, and a file of that name from an earlier run would be drawn.
TEST(GraphPlots, ACsvNoSinkWritesIsRefusedBeforeTheRun) {
  TempDir dir;
  write_file(dir / "g.json", plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "a.png"}},
                                                        {{"csv", "sigs.csv"}, {"out", "b.png"}}}))
                                 .dump());
  write_file(dir / "out/sigs.csv", "t,src.y\n0,1\n");  // an earlier run's, not this graph's
  for (const std::string cmd : {"run", "validate"}) {
    const auto r =
        run_cli(cmd + " " + (dir / "g.json").string() + " --out " + (dir / "out").string());
    EXPECT_EQ(r.status, 2) << cmd;
    EXPECT_EQ(r.err, (dir / "g.json").string() +
                         ": /plots/1/csv: 'sigs.csv' is not a file that a sink of this graph "
                         "writes (sinks write: sig.csv) (did you mean 'sig.csv'?)\n")
        << cmd;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "out/sig.csv")) << "refused before the run";
  EXPECT_FALSE(std::filesystem::exists(dir / "out/b.png"));
}

// A plot draws CSV: a sink whose file is another format (Sink::file_format) is refused before
// the run, whatever the file is named.
TEST(GraphPlots, AFileThatIsNotCsvIsRefusedBeforeTheRun) {
  TempDir dir;
  json g = plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "a.png"}}}));
  g["blocks"]["sink"]["type"] = "npy_sink";
  write_file(dir / "g.json", g.dump());
  const auto r =
      run_cli("validate " + (dir / "g.json").string() + " --out " + (dir / "out").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(r.err, (dir / "g.json").string() +
                       ": /plots/0/csv: 'sig.csv' is written by block 'sink', which does not "
                       "write CSV: a plot draws a CSV file\n");
}

// Column names with commas and quotes are CSV fields in the sink's header, and read back whole.
TEST(Plot, ReadsQuotedColumnNames) {
  TempDir dir;
  write_file(dir / "q.csv", "t,\"a,b\",\"say \"\"hi\"\"\"\n0,1,2\n1,2,3\n");
  const auto r = run_cli("plot " + (dir / "q.csv").string() + " --out " + (dir / "q.png").string() +
                         " --columns a,b");
  EXPECT_NE(r.err.find("no column 'a'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("(columns: a,b, say \"hi\")"), std::string::npos) << r.err;
}

TEST(GraphPlots, MissingGnuplotStopsBeforeRunning) {
  TempDir dir;
  write_file(dir / "g.json",
             plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "a.png"}}})).dump());
  auto r = run_cli("run " + (dir / "g.json").string() + " --out " + (dir / "out").string(),
                   "BLOCKFLOW_GNUPLOT=/nonexistent/gnuplot");
  EXPECT_EQ(r.status, 1);
  EXPECT_THAT(r.err, testing::HasSubstr("the graph declares 1 plots, but "
                                        "BLOCKFLOW_GNUPLOT='/nonexistent/gnuplot' is not an "
                                        "executable file"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/sig.csv"));
  // no gnuplot on PATH
  r = run_cli("run " + (dir / "g.json").string() + " --out " + (dir / "out").string(),
              "PATH=" + dir.path().string() + " BLOCKFLOW_GNUPLOT=");
  EXPECT_EQ(r.status, 1);
  EXPECT_THAT(r.err,
              testing::HasSubstr("the graph declares 1 plots, but gnuplot is not installed"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/sig.csv"));
  r = run_cli("run " + (dir / "g.json").string() + " --no-plots --out " + (dir / "out").string(),
              "BLOCKFLOW_GNUPLOT=/nonexistent/gnuplot");
  EXPECT_EQ(r.status, 0) << r.err;
}

struct BadPlot {
  json plots;
  std::string pointer, message;
};

TEST(GraphPlots, ShapeIsCheckedByTheBuilder) {
  const std::vector<BadPlot> cases = {
      {json::object(), "/plots", "must be an array"},
      {json::array({1}), "/plots/0", "must be an object"},
      {json::array({{{"out", "a.png"}}}), "/plots/0", "\"csv\" is required"},
      {json::array({{{"csv", "sig.csv"}}}), "/plots/0", "\"out\" is required"},
      {json::array({{{"csv", "sig.csv"}, {"out", "a.pdf"}}}), "/plots/0/out", ".png or .svg"},
      {json::array({{{"csv", ""}, {"out", "a.png"}}}), "/plots/0/csv", "non-empty file name"},
      {json::array({{{"csv", "sig.csv"}, {"out", "/tmp/a.png"}}}), "/plots/0/out",
       "relative to the output folder"},
      {json::array({{{"csv", "../sig.csv"}, {"out", "a.png"}}}), "/plots/0/csv",
       "stay inside the output folder"},
      {json::array({{{"csv", "sig.csv"}, {"out", "a.png"}, {"colums", json::array({"y"})}}}),
       "/plots/0/colums", "did you mean 'columns'?"},
      {json::array({{{"csv", "sig.csv"}, {"out", "a.png"}, {"columns", json::array()}}}),
       "/plots/0/columns", "non-empty array"},
      {json::array({{{"csv", "sig.csv"}, {"out", "a.png"}, {"columns", json::array({3})}}}),
       "/plots/0/columns/0", "must be a column name"},
      {json::array({{{"csv", "sig.csv"}, {"out", "a.png"}, {"title", 3}}}), "/plots/0/title",
       "must be a string"},
      {json::array(
           {{{"csv", "sig.csv"}, {"out", "a.png"}}, {{"csv", "sig.csv"}, {"out", "a.png"}}}),
       "/plots/1/out", "also written by /plots/0"},
  };
  for (const BadPlot& c : cases) {
    SCOPED_TRACE(c.plots.dump());
    try {
      build(plotted_graph(c.plots));
      ADD_FAILURE() << "accepted";
    } catch (const GraphError& e) {
      EXPECT_EQ(e.file(), "test.json");
      EXPECT_EQ(e.pointer(), c.pointer);
      EXPECT_THAT(e.message(), testing::HasSubstr(c.message));
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
    }
  }
  // and the CLI's validate reports them as one line with file and pointer
  TempDir dir;
  write_file(dir / "g.json",
             plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "a.gif"}}})).dump());
  const auto r = run_cli("validate " + (dir / "g.json").string());
  EXPECT_EQ(r.status, 2);
  EXPECT_EQ(r.err,
            (dir / "g.json").string() + ": /plots/0/out: must end in .png or .svg, got 'a.gif'\n");
}

TEST(GraphPlots, AreKeptOnTheDiagram) {
  auto d = build(plotted_graph(json::array({{{"csv", "sig.csv"},
                                             {"out", "a.png"},
                                             {"columns", json::array({"src.y"})},
                                             {"title", "T"}}})));
  ASSERT_EQ(d->plots().size(), 1u);
  EXPECT_EQ(d->plots()[0].csv, "sig.csv");
  EXPECT_EQ(d->plots()[0].out, "a.png");
  EXPECT_EQ(d->plots()[0].columns, std::vector<std::string>{"src.y"});
  EXPECT_EQ(d->plots()[0].title, "T");
  EXPECT_EQ(d->plots()[0].pointer, "/plots/0");
}

// A link left at a figure's .partial (symbolic or hard), or a hard link at the figure itself, is
// replaced, never written through: it could point at any file outside the output folder. (A
// symbolic link at the figure's name that leads outside is refused before the run, as for a
// sink's file: GraphPlots.ASymbolicLinkAtTheFigureLeadingOutsideIsRefused.)
class LinkAtTheFigure : public testing::TestWithParam<std::tuple<bool, std::string>> {};

/// Runs a graph that draws out/fig.png, with a link (hard or symbolic) at out/`name` to
/// precious.txt beside the graph, a file outside the output folder.
CommandResult run_with_a_link(const TempDir& dir, bool hard, const std::string& name) {
  write_file(dir / "g.json",
             plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "fig.png"}}})).dump());
  write_file(dir / "precious.txt", "keep me\n");
  const auto out = dir / "out";
  std::filesystem::create_directories(out);
  if (hard)
    std::filesystem::create_hard_link(dir / "precious.txt", out / name);
  else
    std::filesystem::create_symlink(dir / "precious.txt", out / name);
  return run_cli("run " + (dir / "g.json").string() + " --out " + out.string());
}

TEST_P(LinkAtTheFigure, IsReplacedNotFollowed) {
  const auto& [hard, name] = GetParam();
  TempDir dir;
  const auto out = dir / "out";
  const auto r = run_with_a_link(dir, hard, name);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(read_file(dir / "precious.txt"), "keep me\n");
  EXPECT_FALSE(std::filesystem::is_symlink(out / "fig.png"));
  expect_png(out / "fig.png");
  EXPECT_FALSE(std::filesystem::exists(out / "fig.png.partial"));
}

INSTANTIATE_TEST_SUITE_P(SymbolicOrHard, LinkAtTheFigure,
                         testing::Values(std::tuple{false, "fig.png.partial"},
                                         std::tuple{true, "fig.png.partial"},
                                         std::tuple{true, "fig.png"}));

TEST(GraphPlots, ASymbolicLinkAtTheFigureLeadingOutsideIsRefused) {
  TempDir dir;
  const auto r = run_with_a_link(dir, /*hard=*/false, "fig.png");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_THAT(r.err, testing::HasSubstr("/plots/0/out"));
  EXPECT_THAT(r.err, testing::HasSubstr("symbolic link"));
  EXPECT_EQ(read_file(dir / "precious.txt"), "keep me\n");
}

// gnuplot reads a file name beginning with '<' as a command to run and '|' as a pipe, "-" and
// "+" as its special files: every name reaches it as the file it names.
class FileNamesGnuplotWouldRun : public testing::TestWithParam<std::string> {};

TEST_P(FileNamesGnuplotWouldRun, AreReadAndWrittenAsFiles) {
  TempDir dir;
  const std::string name = GetParam();
  const auto marker = dir / "ran";
  write_file(dir / "data.csv", read_file(write_run_csv(dir)));
  // The CSV given to `blockflow plot`, and the figure, under such a name, run from their folder.
  std::filesystem::copy_file(dir / "data.csv", dir / name);
  const std::string in_dir = "cd '" + dir.path().string() + "' && ";
  auto r = run_command(in_dir + BLOCKFLOW_EXE + " plot --out='" + name + ".png' -- '" + name + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(dir / (name + ".png"));
  EXPECT_FALSE(std::filesystem::exists(marker)) << "a command in the file name ran";
  // A graph's plots under an output folder of such a name (in a folder of its own).
  write_file(dir / "run" / "g.json",
             plotted_graph(json::array({{{"csv", "sig.csv"}, {"out", "fig.png"}}})).dump());
  r = run_command("cd '" + (dir / "run").string() + "' && " + BLOCKFLOW_EXE +
                  " run g.json --out='" + name + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  expect_png(dir / "run" / name / "fig.png");
  EXPECT_FALSE(std::filesystem::exists(marker)) << "a command in the folder's name ran";
}

INSTANTIATE_TEST_SUITE_P(ShellAndSpecialFiles, FileNamesGnuplotWouldRun,
                         testing::Values("<touch ran;cat data.csv", "|touch ran", "-", "+",
                                         "<data.csv"));

TEST(PaperFigures, ScriptRegeneratesFigures1To10) {
  TempDir dir;
  const std::string cmd = "BLOCKFLOW=" + std::string(BLOCKFLOW_EXE) + " " +
                          (source_dir() / "scripts/paper-figures").string() + " " +
                          (dir / "figs").string() + " >" + (dir / "log").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_file(dir / "log");
  const std::vector<std::string> figures = {
      "fig01_high_gain_x1.png",      "fig02_high_gain_x2.png",     "fig03_high_gain_x3.png",
      "fig04_two_step_v.png",        "fig05_two_step_dv.png",      "fig06_two_step_ddv.png",
      "fig07_noisy_input.png",       "fig08_noisy_two_step_v.png", "fig09_noisy_two_step_dv.png",
      "fig10_noisy_two_step_ddv.png"};
  for (const auto& f : figures)
    expect_png(dir / "figs" / f);
  std::size_t pngs = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "figs"))
    pngs += e.path().extension() == ".png";
  EXPECT_EQ(pngs, figures.size());
  EXPECT_TRUE(std::filesystem::exists(dir / "figs/two_step_fig4-6/two_step_fig4-6.csv"));
}

}  // namespace
}  // namespace blockflow::test
