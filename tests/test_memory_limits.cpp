// Untrusted input within bounds: the buffer limit (BuildOptions::max_buffer_bytes,
// --max-buffer-mb) is the run's total, checked before anything is allocated, and `validate`
// neither hangs nor reads or allocates what a refused input would need. What the tests measure
// is memory and bytes read, never time.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include "support.hpp"

namespace blockflow::test {
namespace {

const json kSim = {{"t_end", 1}, {"dt", 0.001}};
/// More than `validate` reads of its own whatever the graph (its libraries' and plugins' ELF
/// headers, the graph file): some tens of KiB.
constexpr long kReadByValidate = 4 << 20;

/// A field of one of this process's /proc files ("rchar" of io, "VmHWM" of status), a number.
long proc_field(const char* file, const std::string& field) {
  std::ifstream in(std::string("/proc/self/") + file);
  for (std::string key; in >> key;) {
    if (key == field + ":") {
      long value = -1;
      in >> value;
      return value;
    }
    in.ignore(std::numeric_limits<std::streamsize>::max(), '\n');
  }
  ADD_FAILURE() << "no " << field << " in /proc/self/" << file;
  return -1;
}

/// What `blockflow validate` on `graph` with `args` did: its result, the largest resident set
/// of the children so far in KiB (each test runs in a process of its own), and the bytes that
/// it read (the kernel adds a reaped child's I/O counts to its parent's). A hang is killed after
/// 5 minutes, status 124: a safety net, not a measure.
struct Measured {
  CommandResult r;
  long max_rss_kib = 0;
  long read_bytes = 0;
};
Measured validate(const std::filesystem::path& graph, const std::string& args = "") {
  Measured m;
  const long read_before = proc_field("io", "rchar");
  m.r = run_command("timeout 300 " + std::string(BLOCKFLOW_EXE) + " validate " + graph.string() +
                    " " + args);
  m.read_bytes = proc_field("io", "rchar") - read_before;
  rusage u{};
  getrusage(RUSAGE_CHILDREN, &u);
  m.max_rss_kib = u.ru_maxrss;
  return m;
}

/// How far this process's resident set rose while `f` ran, in KiB: the kernel's high-water
/// mark, reset to the present size first (/proc/self/clear_refs), less that size.
template <class F>
long peak_rss_growth_kib(F&& f) {
  std::ofstream("/proc/self/clear_refs") << "5";
  const long before = proc_field("status", "VmRSS");
  f();
  return proc_field("status", "VmHWM") - before;
}

void write_graph(const std::filesystem::path& file, const json& doc) {
  write_file(file, doc.dump());
}

// ---- the limit is the run's total -------------------------------------------------------------

/// `n` transport delays in a chain, each with 2^17 samples (1 MiB) of history.
json chain_of_delays(int n) {
  json blocks = {{"src", {{"type", "sine"}}}}, conns = json::array();
  std::string prev = "src";
  for (int i = 1; i <= n; ++i) {
    const std::string id = "d" + std::to_string(i);
    blocks[id] = {{"type", "transport_delay"}, {"params", {{"delay", 131}}}};
    conns.push_back({{"from", prev + ".y"}, {"to", id + ".u"}});
    prev = id;
  }
  blocks["sink"] = {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}};
  conns.push_back({{"from", prev + ".y"}, {"to", "sink.u"}});
  return graph(kSim, blocks, conns);
}

TEST(BufferLimit, IsTheTotalOfAllBlocks) {
  const BuildOptions limit{.max_buffer_bytes = 3 * 1048576 + 524288};  // 3.5 MiB
  // Three fit: 3 MiB of histories, the signals and a recording of 1001 rows.
  EXPECT_NO_THROW(build(chain_of_delays(3), limit));
  // Six delays, each of them well under the limit: the fourth is the one over it.
  const GraphError e = error_of(chain_of_delays(6), builtins(), limit);
  EXPECT_EQ(e.pointer(), "/blocks/d4/params/delay") << e.what();
  EXPECT_THAT(e.message(), testing::HasSubstr("needs a history buffer of 1 MiB"));
  EXPECT_THAT(e.message(), testing::HasSubstr("the signals and the blocks before it already take "
                                              "3 MiB: 4 MiB in all, more than the 3.5 MiB limit "
                                              "(`max_buffer_bytes`)"));
  // The same through the CLI, in MiB.
  TempDir dir;
  write_graph(dir / "six.json", chain_of_delays(6));
  const Measured t = validate(dir / "six.json", "--max-buffer-mb 3.5");
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_THAT(t.r.err, testing::HasSubstr("/blocks/d4/params/delay: needs a history buffer"));
  EXPECT_THAT(t.r.err, testing::HasSubstr("more than the 3.5 MiB limit"));
}

TEST(BufferLimit, CountsEveryKindOfBlockTogether) {
  // A variable delay, a metrics block with lag buffers and a recording: each alone fits.
  const json blocks = {
      {"src", {{"type", "sine"}}},
      {"d", {{"type", "constant"}, {"params", {{"value", 0.5}}}}},
      {"vd", {{"type", "variable_delay"}, {"params", {{"max_delay", 60}}}}},  // 2^16 x 8: 0.5 MiB
      {"m", {{"type", "metrics"}, {"params", {{"max_lag", 30}}}}},  // 2 rings of 2^15: 0.56 MiB
      {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}};
  const json conns = {{{"from", "src.y"}, {"to", "vd.u"}},
                      {{"from", "d.y"}, {"to", "vd.delay"}},
                      {{"from", "vd.y"}, {"to", "m.estimate"}},
                      {{"from", "src.y"}, {"to", "m.reference"}},
                      {{"from", "vd.y"}, {"to", "rec.u"}}};
  const json doc = graph({{"t_end", 60}, {"dt", 0.001}}, blocks, conns);  // recording: 0.92 MiB
  EXPECT_NO_THROW(build(doc, {.max_buffer_bytes = 3 << 20}));
  const GraphError e = error_of(doc, builtins(), {.max_buffer_bytes = 3 << 19});
  EXPECT_THAT(e.message(), testing::HasSubstr("already take")) << e.what();
  EXPECT_THAT(e.message(), testing::HasSubstr("more than the 1.5 MiB limit")) << e.what();
}

TEST(BufferLimit, CountsTheStates) {
  // 1100 lowpasses of order 64: 70400 states, 0.537 MiB, after 0.5 MiB of history.
  json blocks = {{"src", {{"type", "sine"}}},
                 {"d", {{"type", "transport_delay"}, {"params", {{"delay", 65}}}}}};
  json conns = {{{"from", "src.y"}, {"to", "d.u"}}};
  for (int i = 0; i < 1100; ++i) {
    const std::string id = "f" + std::to_string(i);
    blocks[id] = {{"type", "lowpass"}, {"params", {{"tau", 1}, {"order", 64}}}};
    conns.push_back({{"from", "src.y"}, {"to", id + ".u"}});
  }
  const GraphError e =
      error_of(graph(kSim, blocks, conns), builtins(), {.max_buffer_bytes = 1 << 20});
  EXPECT_EQ(e.pointer(), "/blocks") << e.what();
  EXPECT_THAT(e.message(), testing::HasSubstr("the diagram's states would need 0.537 MiB, and the "
                                              "signals and the blocks already take 0.508 MiB"));
}

// ---- what grows with the input is counted before it is made -----------------------------------

/// A csv_sink of `inputs` inputs, each the same signal of width 100 x `width` (a mux of 100
/// copies of a constant).
json wide_sink(int width, int inputs) {
  json blocks = {{"c", {{"type", "constant"}, {"params", {{"value", std::vector<int>(width, 0)}}}}},
                 {"mux", {{"type", "mux"}, {"params", {{"inputs", 100}}}}}};
  json conns = json::array();
  for (int i = 0; i < 100; ++i)
    conns.push_back({{"from", "c.y"}, {"to", "mux.u" + std::to_string(i)}});
  std::vector<std::string> names;
  for (int i = 0; i < inputs; ++i) {
    names.push_back("s" + std::to_string(i));
    conns.push_back({{"from", "mux.y"}, {"to", "sink." + names.back()}});
  }
  blocks["sink"] = {{"type", "csv_sink"}, {"params", {{"path", "wide.csv"}, {"inputs", names}}}};
  return graph(kSim, blocks, conns);
}

TEST(BufferLimit, AWideCsvSinkIsRefusedBeforeItsColumnNamesAreMade) {
  // 20 million columns (20 inputs of width 1 million) from a graph of 25 kB: their names alone
  // took gigabytes before the sink was refused.
  TempDir dir;
  const json doc = wide_sink(10000, 20);
  write_graph(dir / "wide.json", doc);
  ASSERT_LT(doc.dump().size(), 30000u);
  const Measured t = validate(dir / "wide.json", "--out " + (dir / "out").string());
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_THAT(t.r.err, testing::HasSubstr("/blocks/sink/params/inputs: its 20000001 columns' "
                                          "names and buffers need"));
  EXPECT_THAT(t.r.err, testing::HasSubstr("more than the 1024 MiB limit")) << t.r.err;
  EXPECT_LT(t.max_rss_kib, 200 * 1024) << "the names were made";
  // Columns of a width-1000 signal ("mux.y[999]"): 24 bytes of text and a std::string each, and
  // 25 bytes of row buffer; a sink that fits is not refused.
  EXPECT_NO_THROW(build(wide_sink(10, 1), {.output_dir = dir / "out"}));
  const GraphError e = error_of(wide_sink(10, 1), builtins(),
                                {.output_dir = dir / "out", .max_buffer_bytes = 64 << 10});
  EXPECT_EQ(e.pointer(), "/blocks/sink/params/inputs") << e.what();
}

TEST(BufferLimit, AnNpySinkAndAMemorySinkCountTheirNamesToo) {
  for (const char* type : {"npy_sink", "memory_sink"}) {
    json doc = wide_sink(10000, 20);
    doc["blocks"]["sink"]["type"] = type;
    if (std::string(type) == "memory_sink") doc["blocks"]["sink"]["params"].erase("path");
    GraphError e("", "", "");
    const long grown =
        peak_rss_growth_kib([&] { e = error_of(doc, builtins(), {.output_dir = "/nonexistent"}); });
    EXPECT_EQ(e.pointer(), "/blocks/sink/params/inputs") << type << ": " << e.what();
    // 20 million names of about 20 characters would take well over a GiB.
    EXPECT_LT(grown, 200 * 1024) << type << ": the names were made";
  }
}

TEST(BufferLimit, APolynomialIsRefusedBeforeItsRowsArePadded) {
  // One row of 20000 coefficients among 2000 of one: 305 MiB once padded, from 48 kB of JSON.
  json rows = json::array({std::vector<int>(20000, 1)});
  for (int i = 0; i < 2000; ++i)
    rows.push_back({1});
  const json doc = graph({{"t_end", 1}, {"dt", 1}},
                         {{"p", {{"type", "polynomial"}, {"params", {{"coefficients", rows}}}}},
                          {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
                         {{{"from", "p.y"}, {"to", "sink.u"}}});
  const GraphError e = error_of(doc, builtins(), {.max_buffer_bytes = 1 << 20});
  EXPECT_EQ(e.pointer(), "/blocks/p/params/coefficients") << e.what();
  EXPECT_THAT(e.message(), testing::HasSubstr("needs a table of 305.33 MiB (2001 rows padded to "
                                              "the longest, 20000 coefficients"));
  // Rows of one length fit as before.
  EXPECT_NO_THROW(build(
      graph({{"t_end", 1}, {"dt", 1}},
            {{"p", {{"type", "polynomial"}, {"params", {{"coefficients", {{1, 2}, {3, 4}}}}}}},
             {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
            {{{"from", "p.y"}, {"to", "sink.u"}}}),
      {.max_buffer_bytes = 1 << 20}));
}

TEST(TransferFunction, AHugeOrderIsRefusedBeforeItIsRealised) {
  // Thousands of coefficients were an O(n^3) eigenvalue solve of a dense n x n matrix: minutes,
  // and for n = 5000 a matrix of 191 MiB.
  TempDir dir;
  const json doc =
      graph(kSim,
            {{"src", {{"type", "sine"}}},
             {"tf",
              {{"type", "transfer_function"},
               {"params", {{"numerator", {1}}, {"denominator", std::vector<double>(5000, 1.0)}}}}},
             {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
            {{{"from", "src.y"}, {"to", "tf.u"}}, {{"from", "tf.y"}, {"to", "sink.u"}}});
  write_graph(dir / "tf.json", doc);
  const Measured t = validate(dir / "tf.json");
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_THAT(t.r.err, testing::HasSubstr("/blocks/tf/params/denominator: has 5000 coefficients: "
                                          "the order (its length minus 1) must be in [0, 64], "
                                          "got 4999"));
  EXPECT_LT(t.max_rss_kib, 100 * 1024) << "a 5000 x 5000 matrix was made";
  // Order 64 is taken, and its realisation is counted against the limit.
  json ok = doc;
  ok["blocks"]["tf"]["params"]["denominator"] = std::vector<double>(65, 1.0);
  ok["blocks"]["tf"]["params"]["denominator"][64] = 0.5;
  try {
    build(ok);
  } catch (const GraphError& e) {  // such a denominator may well not be stable at this dt
    EXPECT_THAT(e.message(), testing::Not(testing::HasSubstr("order"))) << e.what();
  }
  const GraphError small = error_of(ok, builtins(), {.max_buffer_bytes = 64 << 10});
  EXPECT_EQ(small.pointer(), "/blocks/tf/params/denominator") << small.what();
  EXPECT_THAT(small.message(), testing::HasSubstr("its realisation (order 64) needs"));
}

// ---- csv_source: regular files only, every line bounded ---------------------------------------

json csv_graph(const std::string& path) {
  return graph(kSim,
               {{"src", {{"type", "csv_source"}, {"params", {{"path", path}}}}},
                {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
               {{{"from", "src.y"}, {"to", "sink.u"}}});
}

TEST(CsvSourceFile, AFifoIsRefusedInsteadOfWaitedFor) {
  TempDir dir;
  ASSERT_EQ(::mkfifo((dir / "data.csv").c_str(), 0600), 0);
  write_graph(dir / "g.json", csv_graph("data.csv"));
  const Measured t = validate(dir / "g.json");  // waiting would be a hang, killed: status 124
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_EQ(t.r.err, (dir / "g.json").string() + ": /blocks/src/params/path: '" +
                         (dir / "data.csv").string() +
                         "' is a FIFO, expected a regular CSV file\n");
}

TEST(CsvSourceFile, DevicesAndSocketsAreRefused) {
  TempDir dir;
  write_graph(dir / "g.json", csv_graph("/dev/zero"));
  const Measured t = validate(dir / "g.json", "--allow-outside-paths");
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_THAT(t.r.err, testing::HasSubstr("'/dev/zero' is a character device, expected a regular "
                                          "CSV file"));
  EXPECT_LT(t.read_bytes, kReadByValidate) << "read from the device";
  // A socket cannot even be opened.
  const int s = ::socket(AF_UNIX, SOCK_STREAM, 0);
  ASSERT_GE(s, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string name = (dir / "sock.csv").string();
  ASSERT_LT(name.size(), sizeof addr.sun_path);
  std::copy(name.begin(), name.end(), addr.sun_path);
  ASSERT_EQ(::bind(s, reinterpret_cast<const sockaddr*>(&addr), sizeof addr), 0);
  const GraphError e = error_of(csv_graph(name), builtins(), {.allow_outside_paths = true});
  ::close(s);
  EXPECT_EQ(e.pointer(), "/blocks/src/params/path");
  EXPECT_THAT(e.message(), testing::HasSubstr("is a socket, expected a regular CSV file"));
}

TEST(CsvSourceFile, AnEndlessLineIsRefusedWithoutBeingRead) {
  // 2 GB of a sparse file with no line break: cheap to make, and once read whole into one line.
  TempDir dir;
  {
    const int fd = ::open((dir / "data.csv").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    ASSERT_GE(fd, 0);
    ASSERT_EQ(::ftruncate(fd, off_t{2} << 30), 0);
    ::close(fd);
  }
  write_graph(dir / "g.json", csv_graph("data.csv"));
  const Measured t = validate(dir / "g.json", "--max-buffer-mb 1");
  EXPECT_EQ(t.r.status, 2) << t.r.err;
  EXPECT_THAT(t.r.err, testing::HasSubstr("/blocks/src/params/path: " +
                                          (dir / "data.csv").string() + ":1: is longer than"));
  EXPECT_THAT(t.r.err, testing::HasSubstr("of the 1 MiB limit (--max-buffer-mb)"));
  EXPECT_LT(t.read_bytes, kReadByValidate + (2 << 20)) << "read past the 1 MiB limit";
  EXPECT_LT(t.max_rss_kib, 100 * 1024);
  // After a first line that fits, a later one is held to what the data before it leave.
  std::string text = "t,y\n0,1\n1,2\n" + std::string(600000, '1') + "\n";
  write_file(dir / "long.csv", text);
  const GraphError e = error_of(csv_graph((dir / "long.csv").string()), builtins(),
                                {.max_buffer_bytes = 1 << 20, .allow_outside_paths = true});
  EXPECT_THAT(e.message(), testing::HasSubstr("long.csv:4: is longer than")) << e.what();
}

TEST(CsvSourceFile, ItsDataAreChargedToTheRunsBudget) {
  // 20000 rows (0.31 MiB of data) and a 0.5 MiB delay history: each fits in 0.75 MiB, both not.
  TempDir dir;
  std::string text;
  for (int i = 0; i < 20000; ++i)
    text += std::to_string(i) + ",1\n";
  write_file(dir / "a.csv", text);
  json doc = csv_graph("a.csv");
  doc["blocks"]["z"] = {{"type", "transport_delay"}, {"params", {{"delay", 65}}}};
  doc["connections"].push_back({{"from", "src.y"}, {"to", "z.u"}});
  doc["blocks"]["sink"]["params"]["inputs"] = {"u", "v"};
  doc["connections"].push_back({{"from", "z.y"}, {"to", "sink.v"}});
  const BuildOptions limit{.input_dir = dir.path(), .max_buffer_bytes = 3 << 18};
  const GraphError e = error_of(doc, builtins(), limit);
  EXPECT_EQ(e.pointer(), "/blocks/z/params/delay") << e.what();
  EXPECT_THAT(e.message(), testing::HasSubstr("needs a history buffer of 0.5 MiB"));
  EXPECT_THAT(e.message(), testing::HasSubstr("already take 0.328 MiB")) << e.what();
  doc["blocks"]["z"]["params"]["delay"] = 30;  // 0.25 MiB
  EXPECT_NO_THROW(build(doc, limit));
}

}  // namespace
}  // namespace blockflow::test
