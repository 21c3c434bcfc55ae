// csv_source against a known signal written to a temporary CSV (linear and cubic interpolation,
// non-uniform time stamps) and its error cases.
#include <algorithm>
#include <cmath>

#include "support.hpp"

namespace blockflow::test {
namespace {

const json kSim = {{"t_start", 0}, {"t_end", 2}, {"dt", 0.01}};

/// Runs one source "src" with `params`, recording y (and dy when present).
std::unique_ptr<Diagram> run_source(const std::string& type, json params, bool with_dy,
                                    json sim = kSim) {
  json blocks = {{"src", {{"type", type}, {"params", std::move(params)}}}};
  std::vector<std::pair<std::string, std::string>> probes = {{"y", "src.y"}};
  if (with_dy) probes.push_back({"dy", "src.dy"});
  // The CSV files of these tests live in temporary folders, outside any graph's folder.
  return run_probe(std::move(sim), std::move(blocks), json::array(), probes, builtins(),
                   {.allow_outside_paths = true});
}

const BuildOptions kOutside{.allow_outside_paths = true};

json one(const std::string& type, json params) {
  return graph(kSim, {{"src", {{"type", type}, {"params", std::move(params)}}}}, json::array());
}

/// Writes t, sin(t), t^2 at non-uniform times (steps alternating 0.05 and 0.1) to a CSV.
std::filesystem::path write_signal(const TempDir& dir) {
  std::ostringstream s;
  s << "# a recorded signal\ntime,sin,square\n";
  double t = 0;
  for (int i = 0; t <= 2.3; ++i) {
    s.precision(17);
    s << t << ", " << std::sin(t) << "," << t * t << "\n";
    t += i % 2 ? 0.1 : 0.05;
  }
  const auto p = dir / "signal.csv";
  write_file(p, s.str());
  return p;
}

json csv_params(const std::filesystem::path& p, const std::string& interp) {
  return {{"path", p.string()}, {"interpolation", interp}};
}

TEST(CsvSource, LinearInterpolationReproducesTheSignal) {
  TempDir dir;
  const auto path = write_signal(dir);
  auto d = run_source("csv_source", csv_params(path, "linear"), false);
  const Recording& r = d->recording("sink");
  ASSERT_EQ(r.columns.size(), 3u);
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    // Linear interpolation error <= h^2/8 max|f''| with h <= 0.1: 1.25e-3 for both columns.
    EXPECT_NEAR(r.at(row, 1), std::sin(t), 1.3e-3) << t;
    EXPECT_NEAR(r.at(row, 2), t * t, 2.6e-3) << t;
  }
}

TEST(CsvSource, CubicSplineIsMuchCloserThanLinear) {
  TempDir dir;
  const auto path = write_signal(dir);
  auto d = run_source("csv_source", csv_params(path, "cubic"), false);
  const Recording& r = d->recording("sink");
  double worst = 0;
  for (std::size_t row = 0; row < r.rows(); ++row) {
    const double t = r.at(row, 0);
    // Exact at the knots; between them a natural spline of sin is within ~h^4 inside and
    // limited near the ends by the natural end condition (sin'' = 0 at t = 0, not at 2.3).
    if (t > 0.3 && t < 2.0) worst = std::max(worst, std::abs(r.at(row, 1) - std::sin(t)));
  }
  EXPECT_LT(worst, 2e-5);
  // At a knot the value is the sample.
  EXPECT_NEAR(r.at(5, 1), std::sin(0.05), 1e-12);  // t = 0.05 is the second knot
}

TEST(CsvSource, HoldsOrZeroesOutsideTheData) {
  TempDir dir;
  write_file(dir / "s.csv", "1,10\n2,20\n");
  json p = csv_params(dir / "s.csv", "linear");
  auto d = run_source("csv_source", p, false, {{"t_start", 0}, {"t_end", 3}, {"dt", 0.5}});
  const Recording& r = d->recording("sink");
  const std::vector<double> hold = {10, 10, 10, 15, 20, 20, 20};
  for (std::size_t i = 0; i < r.rows(); ++i)
    EXPECT_DOUBLE_EQ(r.at(i, 1), hold[i]);
  p["outside"] = "zero";
  d = run_source("csv_source", p, false, {{"t_start", 0}, {"t_end", 3}, {"dt", 0.5}});
  const std::vector<double> zero = {0, 0, 10, 15, 20, 0, 0};
  for (std::size_t i = 0; i < d->recording("sink").rows(); ++i)
    EXPECT_DOUBLE_EQ(d->recording("sink").at(i, 1), zero[i]);
}

TEST(CsvSource, RelativePathIsTakenFromTheGraphFolder) {
  TempDir dir;
  write_file(dir / "data" / "s.csv", "t,a,b\n0,1,2\n1,3,4\n");
  write_file(dir / "g.json",
             graph(kSim, {{"src", {{"type", "csv_source"}, {"params", {{"path", "data/s.csv"}}}}}},
                   json::array())
                 .dump());
  auto d = Diagram::build(load_graph(dir / "g.json"), builtins());
  EXPECT_EQ(d->block("src").output_ports()[0].width, 2);
}

std::string csv_error(const std::string& text, const std::string& interp = "linear") {
  TempDir dir;
  write_file(dir / "bad.csv", text);
  GraphError e =
      error_of(one("csv_source", csv_params(dir / "bad.csv", interp)), builtins(), kOutside);
  EXPECT_EQ(e.pointer(), "/blocks/src/params/path");
  // Name the file without the temp folder.
  std::string m = e.message();
  const std::string prefix = (dir / "bad.csv").string();
  EXPECT_EQ(m.rfind(prefix, 0), 0u) << m;
  return m.substr(std::min(m.size(), prefix.size()));
}

TEST(CsvSource, DataErrorsNameFileAndLine) {
  EXPECT_EQ(
      csv_error("t,v\n0,1\n2,2\n1,3\n"),
      ":4: time 1 is not after the previous time 2 (line 3): time stamps must increase strictly");
  EXPECT_EQ(
      csv_error("0,1\n0,2\n", "cubic"),
      ":2: time 0 is not after the previous time 0 (line 1): time stamps must increase strictly");
  EXPECT_EQ(csv_error("t,v\n0,1\n1,nan\n"), ":3: column 2: non-finite value 'nan'");
  EXPECT_EQ(csv_error("0,1\ninf,2\n"), ":2: column 1: non-finite value 'inf'");
  EXPECT_EQ(csv_error("0,1\n1,x\n"), ":2: column 2: 'x' is not a number");
  EXPECT_EQ(csv_error("0,1\n1,+-2\n"), ":2: column 2: '+-2' is not a number");  // one sign
  EXPECT_EQ(csv_error("0,1\n1,\x7f" + std::string(50, 'y') + "\n"),
            ":2: column 2: '\\x7f" + std::string(39, 'y') + "...' is not a number");
  EXPECT_EQ(csv_error("0,1\n1,2,3\n"), ":2: has 3 columns, expected 2 (time and 1 values)");
  EXPECT_EQ(csv_error("0,1\n"), ": needs at least 2 data rows, got 1");
  EXPECT_EQ(csv_error("t\n0\n1\n"),
            ": needs a time column and at least one value column, got 1 column");
  EXPECT_EQ(csv_error("# nothing\n"), ": has no data rows");
  // A header that names more or fewer columns than the rows have.
  EXPECT_EQ(csv_error("t,v,w\n0,1\n1,2\n"), ":2: has 2 columns, the header (line 1) 3");
  EXPECT_EQ(csv_error("# c\nt,v\n\n0,1,5\n1,2,6\n"), ":4: has 3 columns, the header (line 2) 2");
}

// A UTF-8 byte-order mark (spreadsheets write one) is not part of the first field: a file that
// starts with one reads as the same file without, with its header or without one.
TEST(CsvSource, AByteOrderMarkIsNotPartOfTheFirstLine) {
  TempDir dir;
  const std::string bom = "\xEF\xBB\xBF";
  for (const std::string header : {"", "t,v\n", "# c\nt,v\n"}) {
    SCOPED_TRACE(header);
    write_file(dir / "s.csv", bom + header + "0,0\n1,10\n2,20\n");
    auto d = run_source("csv_source", csv_params(dir / "s.csv", "linear"), false,
                        {{"t_start", 0}, {"t_end", 2}, {"dt", 0.5}});
    const Recording& r = d->recording("sink");
    ASSERT_EQ(r.rows(), 5u);
    for (std::size_t i = 0; i < r.rows(); ++i)
      EXPECT_DOUBLE_EQ(r.at(i, 1), 5.0 * static_cast<double>(i)) << i;  // the ramp from 0
  }
  // elsewhere those bytes are text, and not a number
  EXPECT_EQ(csv_error("0,1\n" + bom + "1,2\n"), ":2: column 1: '\\xef\\xbb\\xbf1' is not a number");
}

TEST(CsvSource, PathsOutsideTheGraphFolderAreRefused) {
  expect_error(error_of(one("csv_source", {{"path", "/etc/passwd"}})), "/blocks/src/params/path",
               "must be relative to the graph's folder");
  expect_error(error_of(one("csv_source", {{"path", "../x.csv"}})), "/blocks/src/params/path",
               "must stay inside the graph's folder");
}

TEST(CsvSource, ParameterErrors) {
  expect_error(error_of(one("csv_source", {{"path", "/nonexistent/x.csv"}}), builtins(), kOutside),
               "/blocks/src/params/path", "cannot open '/nonexistent/x.csv'");
  expect_error(error_of(one("csv_source", {{"path", ""}}), builtins(), kOutside),
               "/blocks/src/params/path", "must not be empty");
  TempDir dir;
  std::filesystem::create_directories(dir / "data");
  expect_error(
      error_of(one("csv_source", {{"path", (dir / "data").string()}}), builtins(), kOutside),
      "/blocks/src/params/path", "'" + (dir / "data").string() + "' is a folder, expected a file");
  write_file(dir / "s.csv", "0,1\n1,2\n");
  expect_error(
      error_of(one("csv_source", {{"path", (dir / "s.csv").string()}, {"interpolation", "spline"}}),
               builtins(), kOutside),
      "/blocks/src/params/interpolation", "must be one of");
  expect_error(error_of(one("csv_source", {{"path", (dir / "s.csv").string()}, {"outside", "x"}}),
                        builtins(), kOutside),
               "/blocks/src/params/outside", "must be one of");
  std::string big;
  for (int i = 0; i < 200; ++i)
    big += std::to_string(i) + ",1\n";
  write_file(dir / "big.csv", big);
  GraphError e = error_of(one("csv_source", {{"path", (dir / "big.csv").string()}}), builtins(),
                          {.max_buffer_bytes = 1024, .allow_outside_paths = true});
  // Refused as the data fill the limit: at a row, or at the line they leave no room for.
  expect_error(e, "/blocks/src/params/path", "after the data before it (");
}

}  // namespace
}  // namespace blockflow::test
