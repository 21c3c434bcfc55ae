// memory_sink's time column; csv_sink and npy_sink against memory_sink, bit for bit, and the
// files they leave while a run goes and after it stops.
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

TEST(Recording, TimeColumnIsTheMajorStepGrid) {
  // t_start = 1, 40 steps of 0.25, every 4th step: rows at 1, 2, ..., 11.
  auto d = build(graph(
      {{"t_start", 1.0}, {"t_end", 11.0}, {"dt", 0.25}},
      {{"c", {{"type", "constant"}, {"params", {{"value", 7}}}}}, {"rec", memory_sink({"u"}, 4)}},
      {{{"from", "c.y"}, {"to", "rec.u"}}}));
  EXPECT_EQ(d->info().steps, 40);
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.columns, (std::vector<std::string>{"t", "c.y"}));
  ASSERT_EQ(r.rows(), 40u / 4u + 1u);
  for (std::size_t i = 0; i < r.rows(); ++i) {
    EXPECT_DOUBLE_EQ(r.at(i, 0), 1.0 + static_cast<double>(i));
    EXPECT_EQ(r.at(i, 1), 7.0);
  }
}

TEST(CsvSink, AnEarlierRunsFileIsGoneWhileTheNextRunGoes) {
  // While a run goes only its .partial file is there: the earlier run's complete-looking file
  // goes when the run starts, and the new one takes its name when the run completes.
  TempDir dir;
  auto d = sine_into_csv(dir);
  write_file(dir / "p.csv", "t,s.y\n0,42\n");  // an earlier run's
  int seen = 0;
  RunOptions watching;
  watching.progress_every = 50;
  watching.progress = [&](double, double) {
    ++seen;
    EXPECT_FALSE(std::filesystem::exists(dir / "p.csv"));
    EXPECT_TRUE(std::filesystem::exists(dir / "p.csv.partial"));
  };
  ASSERT_EQ(d->run(watching).status, RunStatus::kCompleted);
  EXPECT_EQ(seen, 2);
  EXPECT_FALSE(std::filesystem::exists(dir / "p.csv.partial"));
  const std::vector<double> v = csv_numbers(read_file(dir / "p.csv"));
  ASSERT_EQ(v.size(), 2u * 101);
  EXPECT_EQ(v[1], 0.0);  // the new run's first row, not the earlier 42
  EXPECT_DOUBLE_EQ(v[2 * 100 + 1], std::sin(1.0));
}

/// w sines -> gaussian_noise -> memory_sink "mem" and `file_sink` (block "file", writing into
/// `dir`), `steps` steps of 1 ms.
std::unique_ptr<Diagram> noise_into(const TempDir& dir, int w, int steps, json file_sink) {
  std::vector<double> phase;
  for (int i = 0; i < w; ++i)
    phase.push_back(0.1 * i);
  return build(graph(sim(steps * 1e-3, 1e-3),
                     {{"s", {{"type", "sine"}, {"params", {{"phase", phase}}}}},
                      {"n", {{"type", "gaussian_noise"}, {"params", {{"seed", 5}}}}},
                      {"mem", memory_sink({"u"})},
                      {"file", std::move(file_sink)}},
                     {{{"from", "s.y"}, {"to", "n.u"}},
                      {{"from", "n.y"}, {"to", "mem.u"}},
                      {{"from", "n.y"}, {"to", "file.u"}}}),
               {.output_dir = dir.path()});
}

class CsvMatchesMemory : public testing::TestWithParam<std::pair<int, int>> {};

TEST_P(CsvMatchesMemory, BitForBitOverManyBufferFlushes) {
  // csv_sink formats rows into a text buffer that goes to the file when the next row might not
  // fit; every row must reach the file in order, round-trip exactly, over many flushes, over rows
  // wider than the buffer's default size, and again on a second run of the same diagram.
  const auto [w, steps] = GetParam();
  TempDir dir;
  auto d = noise_into(dir, w, steps, {{"type", "csv_sink"}, {"params", {{"path", "c.csv"}}}});
  for (int run = 0; run < 2; ++run) {
    std::filesystem::remove(dir / "c.csv");
    ASSERT_EQ(d->run().status, RunStatus::kCompleted);
    const Recording& r = d->recording("mem");
    ASSERT_EQ(r.rows(), static_cast<std::size_t>(steps + 1));
    const std::string text = read_file(dir / "c.csv");
    EXPECT_EQ(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')), r.rows() + 1);
    EXPECT_EQ(csv_numbers(text), r.data) << "run " << run;
  }
}

TEST(InMemory, EverySinkKeepsItsRowsAndNoFileIsWritten) {
  // A diagram built in_memory (the Python module's runs without a folder): csv_sink and npy_sink
  // keep what memory_sink keeps, and write nothing, on every run of the diagram.
  for (const char* type : {"csv_sink", "npy_sink"}) {
    TempDir dir;
    const std::string path = std::string("f.") + (type[0] == 'c' ? "csv" : "npy");
    const auto sink = json{{"type", type}, {"params", {{"path", path}}}};
    std::vector<double> phase = {0.0, 0.3};
    auto d = build(graph(sim(0.5, 1e-3),
                         {{"s", {{"type", "sine"}, {"params", {{"phase", phase}}}}},
                          {"n", {{"type", "gaussian_noise"}, {"params", {{"seed", 5}}}}},
                          {"mem", memory_sink({"u"})},
                          {"file", sink}},
                         {{{"from", "s.y"}, {"to", "n.u"}},
                          {{"from", "n.y"}, {"to", "mem.u"}},
                          {{"from", "n.y"}, {"to", "file.u"}}}),
                   {.output_dir = dir.path(), .in_memory = true});
    for (int run = 0; run < 2; ++run) {
      const RunSummary s = d->run();
      ASSERT_EQ(s.status, RunStatus::kCompleted);
      const Recording& mem = d->recording("mem");
      const Recording& file = d->recording("file");
      ASSERT_EQ(file.rows(), 501u) << type;
      EXPECT_EQ(file.columns, mem.columns);
      EXPECT_EQ(file.data, mem.data);
      EXPECT_TRUE(s.output_files.empty());
      EXPECT_TRUE(std::filesystem::is_empty(dir.path())) << type;
    }
  }
  // Built to write files, a file sink keeps no recording.
  TempDir dir;
  auto d = noise_into(dir, 1, 10, {{"type", "csv_sink"}, {"params", {{"path", "c.csv"}}}});
  EXPECT_THROW(d->recording("file"), Error);
}

TEST(CsvSink, WritesTheDoublesOfEveryMagnitudeSoThatTheyReadBackBitForBit) {
  // The extremes of the format: both zeros, the smallest subnormal, the largest subnormal, the
  // smallest normal, the longest text (24 characters), the largest double, and numbers around 1.
  const std::vector<double> values = {0.0,
                                      -0.0,
                                      5e-324,
                                      2.225073858507201e-308,
                                      -2.2250738585072014e-308,
                                      1.7976931348623157e308,
                                      -1.7976931348623157e308,
                                      0.1,
                                      1.0 / 3.0,
                                      -123456.789,
                                      1e21,
                                      1e-7,
                                      20.0};
  TempDir dir;
  auto d = build(graph(sim(0.01, 0.01),
                       {{"c", {{"type", "constant"}, {"params", {{"value", values}}}}},
                        {"csv", {{"type", "csv_sink"}, {"params", {{"path", "c.csv"}}}}}},
                       {{{"from", "c.y"}, {"to", "csv.u"}}}),
                 {.output_dir = dir.path()});
  ASSERT_EQ(d->run().status, RunStatus::kCompleted);
  const std::vector<double> read = csv_numbers(read_file(dir / "c.csv"));
  ASSERT_EQ(read.size(), 2 * (values.size() + 1));  // two rows: t = 0 and t = 0.01
  for (std::size_t row = 0; row < 2; ++row)
    for (std::size_t i = 0; i < values.size(); ++i)
      EXPECT_EQ(std::bit_cast<std::uint64_t>(read[row * (values.size() + 1) + 1 + i]),
                std::bit_cast<std::uint64_t>(values[i]))
          << "row " << row << ": " << values[i];
}

TEST(CsvSink, WritesRowsOfTheLongestNumbersAndAHeaderLongerThanItsBuffer) {
  // 3000 columns of the longest text a double takes (24 characters) fill a row exactly as far as
  // the sink reserves for one; 3000 names of 60 characters make a header of about 190 KB, three
  // times the sink's 64 KiB of text. Both must reach the file whole (and, under
  // AddressSanitizer, without writing past the buffer).
  const std::string id(56, 'c');
  const double longest = -2.2250738585072014e-308;
  TempDir dir;
  auto d = build(
      graph(sim(0.01, 0.01),
            {{id,
              {{"type", "constant"}, {"params", {{"value", std::vector<double>(3000, longest)}}}}},
             {"csv", {{"type", "csv_sink"}, {"params", {{"path", "c.csv"}}}}}},
            {{{"from", id + ".y"}, {"to", "csv.u"}}}),
      {.output_dir = dir.path()});
  ASSERT_EQ(d->run().status, RunStatus::kCompleted);
  const std::string text = read_file(dir / "c.csv");
  std::string header = "t";
  for (int i = 0; i < 3000; ++i)
    header += "," + id + ".y[" + std::to_string(i) + "]";
  EXPECT_EQ(text.substr(0, text.find('\n')), header);
  const std::vector<double> read = csv_numbers(text);
  ASSERT_EQ(read.size(), 2u * 3001u);
  for (std::size_t i = 0; i < read.size(); ++i) {
    if (i % 3001 == 0) continue;  // t
    ASSERT_EQ(std::bit_cast<std::uint64_t>(read[i]), std::bit_cast<std::uint64_t>(longest)) << i;
  }
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 3);
}

// (width, steps): 40 001 rows of 2 numbers and 5 001 rows of 21 are many 64 KiB buffers of text
// and end in a partly filled one; a row of 40 001 numbers needs a larger buffer, one row a flush.
INSTANTIATE_TEST_SUITE_P(Shapes, CsvMatchesMemory,
                         testing::Values(std::pair{1, 40000}, std::pair{20, 5000},
                                         std::pair{40000, 3}));

// ---- npy_sink: NumPy's .npy format -----------------------------------------------------------

/// A .npy file taken apart by the format's definition (numpy/lib/format.py): the magic string
/// "\x93NUMPY", a major and a minor version byte, the header's length (2 bytes little-endian in
/// version 1, 4 in version 2), the header, then the data.
struct NpyFile {
  int major = 0, minor = 0;
  std::size_t data_offset = 0;  // where the data starts: preamble and header
  std::string dict;             // the header without its padding and final '\n'
  std::vector<double> data;
};

NpyFile parse_npy(const std::string& bytes) {
  NpyFile f;
  if (bytes.size() < 12 || bytes.compare(0, 6, "\x93NUMPY") != 0) {
    ADD_FAILURE() << "not a .npy file (" << bytes.size() << " bytes)";
    return f;
  }
  const auto byte = [&](std::size_t i) {
    return std::size_t{static_cast<unsigned char>(bytes[i])};
  };
  f.major = static_cast<int>(byte(6));
  f.minor = static_cast<int>(byte(7));
  const std::size_t preamble = f.major == 1 ? 10 : 12;
  std::size_t length = byte(8) | byte(9) << 8;
  if (f.major != 1) length |= byte(10) << 16 | byte(11) << 24;
  f.data_offset = preamble + length;
  if (f.data_offset > bytes.size()) {
    ADD_FAILURE() << "header runs past the file";
    return f;
  }
  std::string header = bytes.substr(preamble, length);
  EXPECT_EQ(header.back(), '\n') << "the header ends in a newline";
  header.pop_back();
  f.dict = header.substr(0, header.find_last_not_of(' ') + 1);
  const std::size_t n = bytes.size() - f.data_offset;
  EXPECT_EQ(n % sizeof(double), 0u) << "whole doubles";
  f.data.resize(n / sizeof(double));
  if (!f.data.empty())  // (memcpy takes no null pointer, even for no bytes)
    std::memcpy(f.data.data(), bytes.data() + f.data_offset, f.data.size() * sizeof(double));
  return f;
}

/// The header's dictionary for records of float64 fields of these names (each already a Python
/// string literal) and `rows` records.
std::string dict_for(const std::vector<std::string>& literals, std::size_t rows) {
  const char* f8 = std::endian::native == std::endian::little ? "'<f8'" : "'>f8'";
  std::string d = "{'descr': [";
  for (std::size_t i = 0; i < literals.size(); ++i)
    d += (i ? ", (" : "(") + literals[i] + ", " + f8 + ")";
  return d + "], 'fortran_order': False, 'shape': (" + std::to_string(rows) + ",), }";
}

/// Python literals of CSV-style column names: "t", then `source` or `source[i]`.
std::vector<std::string> literals_of(const std::string& source, int w) {
  std::vector<std::string> v = {"'t'"};
  for (int i = 0; i < w; ++i)
    v.push_back("'" + source + (w == 1 ? "" : "[" + std::to_string(i) + "]") + "'");
  return v;
}

/// Bit for bit, so that -0 and NaN count.
bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
}

json npy_sink(const std::string& path) {
  return {{"type", "npy_sink"}, {"params", {{"path", path}}}};
}

bool have_numpy() {
  return run_command(std::string(kPython) + " -c 'import numpy'").status == 0;
}

/// What numpy.load makes of `file`: its field names, shape and the 64-bit patterns of its
/// numbers, as JSON (null and a test failure when it cannot load the file).
json numpy_load(const std::filesystem::path& file) {
  TempDir tmp;
  write_file(tmp / "read.py",
             "import json, sys, numpy\n"
             "a = numpy.load(sys.argv[1], max_header_size=1 << 24)\n"
             "bits = a.view(numpy.uint64).reshape(len(a), -1)\n"
             "print(json.dumps({'names': list(a.dtype.names), 'shape': list(a.shape),\n"
             "                  'bits': [[int(x) for x in row] for row in bits]}))\n");
  const auto r = run_command(std::string(kPython) + " '" + (tmp / "read.py").string() + "' '" +
                             file.string() + "'");
  if (r.status != 0) {
    ADD_FAILURE() << "numpy.load(" << file << "): " << r.err;
    return nullptr;
  }
  return json::parse(r.out);
}

/// The doubles of numpy_load()'s patterns, row after row.
std::vector<double> numpy_values(const json& loaded) {
  std::vector<double> v;
  if (loaded.is_null()) return v;
  for (const auto& row : loaded["bits"])
    for (const auto& b : row)
      v.push_back(std::bit_cast<double>(b.get<std::uint64_t>()));
  return v;
}

class NpyMatchesMemory : public testing::TestWithParam<std::pair<int, int>> {};

TEST_P(NpyMatchesMemory, BitForBitOverManyFlushesWithTheHeaderTheFormatDefines) {
  // The rows go through a 64 KiB buffer: many flushes for 40 001 rows of 2 doubles and 5 001
  // of 21; a row of 40 001 doubles is larger than the buffer, and its names make a header
  // longer than version 1.0 can count (65 535 bytes), so the file is version 2.0.
  const auto [w, steps] = GetParam();
  TempDir dir;
  auto d = noise_into(dir, w, steps, npy_sink("r.npy"));
  for (int run = 0; run < 2; ++run) {
    ASSERT_EQ(d->run().status, RunStatus::kCompleted);
    const Recording& r = d->recording("mem");
    ASSERT_EQ(r.rows(), static_cast<std::size_t>(steps + 1));
    EXPECT_FALSE(std::filesystem::exists(dir / "r.npy.partial"));
    const NpyFile f = parse_npy(read_file(dir / "r.npy"));
    const std::string dict = dict_for(literals_of("n.y", w), r.rows());
    // Version 1.0 counts the header's bytes in 16 bits.
    EXPECT_EQ(f.major, dict.size() < 65000 ? 1 : 2) << "run " << run;
    EXPECT_EQ(f.minor, 0);
    EXPECT_EQ(f.data_offset % 64, 0u) << "the data starts 64-byte aligned, as numpy writes it";
    EXPECT_EQ(f.dict, dict) << "run " << run;
    EXPECT_TRUE(same_bits(f.data, r.data)) << "run " << run;
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, NpyMatchesMemory,
                         testing::Values(std::pair{1, 40000}, std::pair{20, 5000},
                                         std::pair{40000, 3}));

TEST(NpySink, TheFileSaysHowManyRowsItHoldsAfterEveryFlushAndAfterAStop) {
  // While the run goes, the .partial file holds whole rows and a header that counts them, so a
  // run that is killed leaves a file numpy reads; a run that stops ends its file the same way.
  TempDir dir;
  auto d = build(
      graph(sim(20, 1e-3),
            {{"s", {{"type", "sine"}}}, {"mem", memory_sink({"u"})}, {"npy", npy_sink("r.npy")}},
            {{{"from", "s.y"}, {"to", "mem.u"}}, {{"from", "s.y"}, {"to", "npy.u"}}}),
      {.output_dir = dir.path()});
  const std::string final_bytes = [&] {
    d->run();
    return read_file(dir / "r.npy");
  }();
  const NpyFile complete = parse_npy(final_bytes);
  ASSERT_EQ(complete.data.size(), 2u * 20001);
  std::size_t grew = 0, last_rows = 0;
  RunOptions watching;
  watching.progress_every = 500;
  watching.progress = [&](double, double) {
    const NpyFile f = parse_npy(read_file(dir / "r.npy.partial"));
    const std::size_t rows = f.data.size() / 2;
    if (rows == 8192)  // after the second flush: a file as a killed run would leave it, for numpy
      std::filesystem::copy_file(dir / "r.npy.partial", dir / "mid-run.npy",
                                 std::filesystem::copy_options::overwrite_existing);
    EXPECT_EQ(f.dict, dict_for({"'t'", "'s.y'"}, rows));
    EXPECT_EQ(f.data_offset, complete.data_offset);
    // The rows so far are the complete run's first rows.
    EXPECT_TRUE(std::equal(f.data.begin(), f.data.end(), complete.data.begin()));
    grew += rows > last_rows;
    last_rows = rows;
  };
  ASSERT_EQ(d->run(watching).status, RunStatus::kCompleted);
  EXPECT_EQ(grew, 4u) << "20 001 rows, 4096 of 16 bytes to the 64 KiB buffer: 4 flushes in the run";
  EXPECT_EQ(read_file(dir / "r.npy"), final_bytes);
  ASSERT_TRUE(have_numpy()) << "python3-numpy is missing: run scripts/setup-deps";
  const json mid = numpy_load(dir / "mid-run.npy");
  ASSERT_FALSE(mid.is_null());
  EXPECT_EQ(mid["shape"], json::array({8192}));
  EXPECT_TRUE(same_bits(numpy_values(mid), std::vector<double>(complete.data.begin(),
                                                               complete.data.begin() + 2 * 8192)));

  const std::atomic<bool> stop{true};
  RunOptions stopping;
  stopping.stop = &stop;
  ASSERT_EQ(d->run(stopping).status, RunStatus::kInterrupted);
  EXPECT_FALSE(std::filesystem::exists(dir / "r.npy"));
  const NpyFile stopped = parse_npy(read_file(dir / "r.npy.partial"));
  EXPECT_EQ(stopped.dict, dict_for({"'t'", "'s.y'"}, 2));  // t = 0 and t = 0.001
  EXPECT_TRUE(same_bits(stopped.data,
                        std::vector<double>(complete.data.begin(), complete.data.begin() + 4)));
}

TEST(NpySink, NumpyLoadsTheNamesAndTheNumbers) {
  // Block ids may hold quotes and non-ASCII letters (not control characters); the header is
  // ASCII, so they travel as Python escapes. numpy must give back the names csv_sink writes and
  // every double bit for bit (the script prints them as their 64-bit patterns).
  ASSERT_TRUE(have_numpy()) << "python3-numpy is missing: run scripts/setup-deps";
  const std::string odd = "it's-\xc3\xa9-\xe6\xb8\xa9\xe5\xba\xa6-\xf0\x9f\x8c\xa1-\xc3\xbf";
  TempDir dir;
  auto d = build(graph(sim(1, 0.01),
                       {{odd, {{"type", "constant"}, {"params", {{"value", {-0.0, 1e-300, 3}}}}}},
                        {"s", {{"type", "sine"}}},
                        {"mem", memory_sink({"a", "b"})},
                        {"npy", {{"type", "npy_sink"}, {"params", {{"inputs", {"a", "b"}}}}}},
                        {"csv", {{"type", "csv_sink"}, {"params", {{"inputs", {"a", "b"}}}}}}},
                       {{{"from", odd + ".y"}, {"to", "mem.a"}},
                        {{"from", "s.y"}, {"to", "mem.b"}},
                        {{"from", odd + ".y"}, {"to", "npy.a"}},
                        {{"from", "s.y"}, {"to", "npy.b"}},
                        {{"from", odd + ".y"}, {"to", "csv.a"}},
                        {{"from", "s.y"}, {"to", "csv.b"}}}),
                 {.output_dir = dir.path()});
  ASSERT_EQ(d->run().status, RunStatus::kCompleted);
  const json got = numpy_load(dir / "out.npy");
  ASSERT_FALSE(got.is_null());
  const std::string csv = read_file(dir / "out.csv");
  std::vector<std::string> names;
  for (std::size_t p = 0, q; p <= csv.find('\n'); p = q + 1) {
    q = csv.find_first_of(",\n", p);
    names.push_back(csv.substr(p, q - p));
  }
  EXPECT_EQ(got["names"].get<std::vector<std::string>>(), names);
  EXPECT_EQ(names.at(1), odd + ".y[0]");
  const Recording& m = d->recording("mem");
  ASSERT_EQ(got["shape"], json::array({m.rows()}));
  EXPECT_TRUE(same_bits(numpy_values(got), m.data));
}

TEST(NpySink, NumpyLoadsHeadersOnBothSidesOfVersion1sLimit) {
  // Version 1.0 counts the header's bytes in 16 bits: the largest header it can hold, padded
  // to 64 bytes, is 65 536 bytes with the preamble. The sink reserves 19 digits for the row
  // count, so a name one byte longer than the one that fills that exactly needs version 2.0.
  // numpy loads both, and the data starts where the header says.
  ASSERT_TRUE(have_numpy()) << "python3-numpy is missing: run scripts/setup-deps";
  // The header with a 19-digit count: 10 bytes of preamble, the dictionary, '\n'; with a block
  // id of n characters the dictionary is fixed + n bytes long.
  const std::size_t fixed = dict_for({"'t'", "'.y'"}, 1000000000000000000).size();
  const std::size_t fits = 65536 - 10 - 1 - fixed;  // the longest id version 1.0 takes
  for (const std::size_t n : {fits - 1, fits, fits + 1, fits + 64}) {
    const std::string id(n, 'b');
    TempDir dir;
    auto d = build(
        graph(sim(0.02, 0.01),
              {{id, {{"type", "constant"}, {"params", {{"value", 0.5}}}}},
               {"mem", memory_sink({"u"})},
               {"npy", npy_sink("r.npy")}},
              {{{"from", id + ".y"}, {"to", "mem.u"}}, {{"from", id + ".y"}, {"to", "npy.u"}}}),
        {.output_dir = dir.path()});
    ASSERT_EQ(d->run().status, RunStatus::kCompleted);
    const NpyFile f = parse_npy(read_file(dir / "r.npy"));
    EXPECT_EQ(f.major, n <= fits ? 1 : 2) << n;
    EXPECT_EQ(f.data_offset, n <= fits ? 65536u : (12 + fixed + n + 1 + 63) / 64 * 64) << n;
    const json got = numpy_load(dir / "r.npy");
    ASSERT_FALSE(got.is_null()) << n;
    EXPECT_EQ(got["names"], json::array({"t", id + ".y"}));
    EXPECT_TRUE(same_bits(numpy_values(got), d->recording("mem").data)) << n;
  }
}

TEST(NpySink, RefusesToRecordOneSignalTwice) {
  // A record's fields need distinct names; csv_sink takes the same signal twice, npy_sink says
  // why it cannot, at build time.
  const std::string e = what_of([] {
    build(graph(sim(1, 0.1),
                {{"s", {{"type", "sine"}}},
                 {"npy", {{"type", "npy_sink"}, {"params", {{"inputs", {"a", "b"}}}}}}},
                {{{"from", "s.y"}, {"to", "npy.a"}}, {{"from", "s.y"}, {"to", "npy.b"}}}));
  });
  EXPECT_THAT(e, testing::HasSubstr("/blocks/npy/params/inputs"));
  EXPECT_THAT(e, testing::HasSubstr("records 's.y' twice"));
  // Names that are not UTF-8 (possible through the C++ API only: graph files are UTF-8) cannot
  // be a header's text; the builder refuses such a block id before the sink sees it.
  const std::string bad = "\xff";
  const std::string e2 = what_of([&] {
    build(graph(sim(1, 0.1), {{bad, {{"type", "sine"}}}, {"npy", npy_sink("r.npy")}},
                {{{"from", bad + ".y"}, {"to", "npy.u"}}}));
  });
  EXPECT_THAT(e2, testing::HasSubstr("/blocks/\\xFF: block id '\\xFF' must be"));
}

}  // namespace
}  // namespace blockflow::test
