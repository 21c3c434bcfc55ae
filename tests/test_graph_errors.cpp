// Every class of graph error: each is a GraphError whose what() is one line naming the file, the
// JSON pointer and the reason.
#include <cmath>
#include <limits>
#include <regex>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

testing::AssertionResult matches(const std::string& text, const std::string& pattern) {
  if (std::regex_search(text, std::regex(pattern))) return testing::AssertionSuccess();
  return testing::AssertionFailure() << "'" << text << "' does not match /" << pattern << "/";
}

/// Checks the three parts of a GraphError and that what() is "<file>: <pointer>: <message>" on
/// one line. `message` is a regex searched in the message.
void expect_error(const GraphError& e, const std::string& file, const std::string& pointer,
                  const std::string& message) {
  EXPECT_EQ(e.file(), file);
  EXPECT_EQ(e.pointer(), pointer);
  EXPECT_TRUE(matches(e.message(), message));
  std::string prefix;
  if (!file.empty()) prefix += file + ": ";
  if (!pointer.empty()) prefix += pointer + ": ";
  EXPECT_EQ(std::string(e.what()), printable_line(prefix + e.message()));  // line breaks as \n
  EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
}

/// A valid graph: sine -> transport_delay -> memory_sink, 1 s in steps of 0.01.
json valid() {
  return graph({{"t_start", 0}, {"t_end", 1}, {"dt", 0.01}},
               {{"source", {{"type", "sine"}}},
                {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.1}}}}},
                {"rec", {{"type", "memory_sink"}, {"params", {{"inputs", {"u"}}}}}}},
               {{{"from", "source.y"}, {"to", "delay.u"}}, {{"from", "delay.y"}, {"to", "rec.u"}}});
}

// A number as Params::show prints it: "-1" or "-1.0".
const std::string kMinusOne = "-1(\\.0)?";

TEST(ErrorText, PrintableLineEscapesControlsAndBytesThatAreNotUtf8) {
  EXPECT_EQ(printable_line("plain text, 'quoted' / ~"), "plain text, 'quoted' / ~");
  EXPECT_EQ(printable_line("a\nb\rc\td"), "a\\nb\\rc\\td");
  EXPECT_EQ(printable_line("\x1b[31mred\x07\x7f"), "\\x1B[31mred\\x07\\x7F");
  EXPECT_EQ(printable_line(std::string("nul\0byte", 8)), "nul\\x00byte");
  // Well-formed UTF-8 that shows stays: 2, 3 and 4 bytes, the first and last visible ones of
  // each length (the first of 2 bytes after the C1 controls; U+FFFD before the noncharacters
  // U+FFFE and U+FFFF; U+EFFFD before the planes of private use).
  for (const char* ok : {"\xc2\xa0", "caf\xc3\xa9", "\xe2\x82\xac", "\xef\xbf\xbd",
                         "\xf0\x9f\x98\x80", "\xf3\xaf\xbf\xbd"})
    EXPECT_EQ(printable_line(ok), ok);
  // Noncharacters and private use, well-formed but showing nothing of their own.
  EXPECT_EQ(printable_line("\xef\xbf\xbf"), "\\xEF\\xBF\\xBF");
  EXPECT_EQ(printable_line("\xf4\x8f\xbf\xbf"), "\\xF4\\x8F\\xBF\\xBF");
  // Not UTF-8: a lone continuation, a lead byte cut short, overlong forms, a surrogate, above
  // U+10FFFF, bytes that never occur.
  EXPECT_EQ(printable_line("\x80"), "\\x80");
  EXPECT_EQ(printable_line("\xe2\x82"), "\\xE2\\x82");
  EXPECT_EQ(printable_line("\xc0\xaf"), "\\xC0\\xAF");
  EXPECT_EQ(printable_line("\xe0\x80\xaf"), "\\xE0\\x80\\xAF");
  EXPECT_EQ(printable_line("\xed\xa0\x80"), "\\xED\\xA0\\x80");
  EXPECT_EQ(printable_line("\xf4\x90\x80\x80"), "\\xF4\\x90\\x80\\x80");
  EXPECT_EQ(printable_line("\xff\xfe"), "\\xFF\\xFE");
  // C1 controls and the line separators, well-formed but not printable.
  EXPECT_EQ(printable_line("a\xc2\x9b"
                           "31m"),
            "a\\xC2\\x9B"
            "31m");
  EXPECT_EQ(printable_line("\xc2\x85\xc2\x80\xc2\x9f"), "\\xC2\\x85\\xC2\\x80\\xC2\\x9F");
  EXPECT_EQ(printable_line("\xe2\x80\xa8\xe2\x80\xa9\xe2\x80\xa7"),
            "\\xE2\\x80\\xA8\\xE2\\x80\\xA9\xe2\x80\xa7");
  // Every exception of the runtime carries such a line.
  EXPECT_STREQ(GraphError("g.json", "/blocks/\x1b", "bad\nvalue \xff").what(),
               "g.json: /blocks/\\x1B: bad\\nvalue \\xFF");
  EXPECT_STREQ(RunError("block 'a\x07' failed").what(), "block 'a\\x07' failed");
}

TEST(GraphErrors, ValidGraphBuilds) {
  auto d = build(valid());
  EXPECT_EQ(d->num_blocks(), 3u);
  EXPECT_EQ(d->info().steps, 100);
}

// ---- the document --------------------------------------------------------------------------

TEST(GraphErrors, MalformedJsonGivesLineAndColumn) {
  // The second comma of ",," on line 3 is the offending character.
  const std::string text = "{\n  \"format\": \"blockflow-graph/1\",\n  \"blocks\": {},,\n}\n";
  const std::size_t bad = text.find(",,") + 1;
  const std::size_t line =
      1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + bad, '\n'));
  const std::size_t column = bad - text.rfind('\n', bad);
  const GraphError e = graph_error_of([&] { parse_graph(text, "bad.json"); });
  ASSERT_EQ(line, 3u);
  expect_error(e, "bad.json", "line " + std::to_string(line) + ", column " + std::to_string(column),
               "^malformed JSON: .*unexpected ','");
}

TEST(GraphErrors, TruncatedJsonPointsAtTheEnd) {
  const std::string text = "{\n  \"format\": ";
  const GraphError e = graph_error_of([&] { parse_graph(text, "cut.json"); });
  // One past the last character of line 2.
  expect_error(e, "cut.json", "line 2, column " + std::to_string(text.size() - text.find('\n')),
               "malformed JSON: .*unexpected end of input");
}

TEST(GraphErrors, RepeatedKeysAreNamedWithTheirJsonPointer) {
  // Nested in arrays and objects, with '/' and '~' in keys escaped as in RFC 6901.
  const std::string text =
      R"({"blocks": {"a/b~c": {"params": {"k": [1, {"x": 1, "y": 2, "x": 3}]}}}})";
  expect_error(graph_error_of([&] { parse_graph(text, "dup.json"); }), "dup.json", "",
               "^the key \"x\" appears twice in /blocks/a~1b~0c/params/k/1 ");
  expect_error(graph_error_of([] { parse_graph(R"({"a": 1, "b": 2, "a": 3})", "top.json"); }),
               "top.json", "", "^the key \"a\" appears twice in / ");
  // The same key in sibling objects is not a repetition.
  EXPECT_NO_THROW(
      parse_graph(R"({"p": {"a": 1}, "q": {"a": 1}, "r": [{"a": 1}, {"a": 2}]})", "ok.json"));
}

TEST(GraphErrors, NumberOverflowGivesLineAndColumn) {
  expect_error(graph_error_of([] { parse_graph("{\n  \"x\": 1e999}", "big.json"); }), "big.json",
               "line 2, column 8", "^malformed JSON: number overflow parsing '1e999'$");
}

TEST(GraphErrors, TopLevelMustBeAnObject) {
  expect_error(graph_error_of([] { parse_graph("[1, 2]", "arr.json"); }), "arr.json", "/",
               "a graph must be a JSON object, got array");
}

TEST(GraphErrors, LoadGraphNamesTheFile) {
  TempDir dir;
  const auto bad = dir / "broken.json";
  const std::string text = "{\"format\": \"blockflow-graph/1\"; \"simulation\": {}}";
  write_file(bad, text);
  const GraphError e = graph_error_of([&] { load_graph(bad); });
  expect_error(e, bad.string(), "line 1, column " + std::to_string(text.find(';') + 1),
               "malformed JSON");
  expect_error(graph_error_of([&] { load_graph(dir / "missing.json"); }),
               (dir / "missing.json").string(), "",
               "^cannot open the graph file: No such file or directory$");
  expect_error(graph_error_of([&] { load_graph(dir.path()); }), dir.path().string(), "",
               "is a directory");
  // A good file round-trips into a buildable spec that remembers its name.
  const auto good = dir / "good.json";
  write_file(good, valid().dump(2));
  const GraphSpec spec = load_graph(good);
  EXPECT_EQ(spec.file, good.string());
  EXPECT_NO_THROW(Diagram::build(spec, builtins()));
}

TEST(GraphErrors, WrongOrMissingFormat) {
  json doc = valid();
  doc["format"] = "blockflow-graph/2";
  expect_error(error_of(doc), "test.json", "/format",
               "^must be \"blockflow-graph/1\", got \"blockflow-graph/2\"$");
  doc.erase("format");
  expect_error(error_of(doc), "test.json", "/format",
               "is required: \"format\": \"blockflow-graph/1\"");
}

TEST(GraphErrors, UnknownTopLevelKey) {
  json doc = valid();
  doc["conections"] = doc["connections"];
  expect_error(error_of(doc), "test.json", "/conections",
               "^unknown key 'conections' \\(expected: .*connections.*\\) \\(did you mean "
               "'connections'\\?\\)$");
}

TEST(GraphErrors, DescriptionMustBeAString) {
  json doc = valid();
  doc["description"] = 3;
  expect_error(error_of(doc), "test.json", "/description", "must be a string");
}

// ---- the simulation block --------------------------------------------------------------------

TEST(GraphErrors, MissingSimulation) {
  json doc = valid();
  doc.erase("simulation");
  expect_error(error_of(doc), "test.json", "/simulation", "^is required");
  doc["simulation"] = 5;
  expect_error(error_of(doc), "test.json", "/simulation", "must be an object");
}

TEST(GraphErrors, MissingSimulationKeys) {
  for (const char* key : {"t_end", "dt"}) {
    json doc = valid();
    doc["simulation"].erase(key);
    expect_error(error_of(doc), "test.json", "/simulation",
                 std::string("^\"") + key + "\" is required$");
  }
  // t_start defaults to 0.
  json doc = valid();
  doc["simulation"].erase("t_start");
  EXPECT_EQ(build(doc)->info().t_start, 0.0);
}

TEST(GraphErrors, SimulationValuesMustBeFiniteNumbers) {
  json doc = valid();
  doc["simulation"]["t_end"] = "10";
  expect_error(error_of(doc), "test.json", "/simulation/t_end", "must be a number, got \"10\"");
  doc = valid();
  doc["simulation"]["dt"] = nullptr;
  expect_error(error_of(doc), "test.json", "/simulation/dt", "^must be a number, got null$");
  doc = valid();
  doc["simulation"]["t_start"] = nullptr;  // optional, but not null
  expect_error(error_of(doc), "test.json", "/simulation/t_start",
               "must be a number, got null \\(leave it out for 0\\)");
  doc = valid();
  doc["simulation"].erase("dt");
  expect_error(error_of(doc), "test.json", "/simulation", "\"dt\" is required");
  doc = valid();
  doc["simulation"]["t_start"] = -std::numeric_limits<double>::infinity();
  expect_error(error_of(doc), "test.json", "/simulation/t_start", "^must be finite$");
}

TEST(GraphErrors, UnknownSimulationKey) {
  json doc = valid();
  doc["simulation"]["tend"] = 3;
  expect_error(error_of(doc), "test.json", "/simulation/tend",
               "unknown key 'tend' \\(expected: t_start, t_end, dt, solver, rtol, atol, "
               "max_step\\) \\(did you mean "
               "'t_end'\\?\\)");
}

TEST(GraphErrors, DtMustBePositive) {
  for (double dt : {0.0, -1.0}) {
    json doc = valid();
    doc["simulation"]["dt"] = dt;
    expect_error(error_of(doc), "test.json", "/simulation/dt",
                 "^must be > 0, got " + std::string(dt == 0 ? "-?0(\\.0)?" : kMinusOne) + "$");
  }
}

TEST(GraphErrors, DtMustNotExceedTheSpan) {
  json doc = valid();
  doc["simulation"] = {{"t_start", 1}, {"t_end", 3}, {"dt", 2.5}};
  expect_error(error_of(doc), "test.json", "/simulation/dt",
               "^must be <= t_end - t_start \\(2(\\.0)?\\), got 2\\.5$");
  // dt equal to the span is one step.
  doc["simulation"]["dt"] = 2;
  doc["blocks"]["delay"]["params"]["delay"] = 2;
  EXPECT_EQ(build(doc)->info().steps, 1);
}

TEST(GraphErrors, EndMustFollowStart) {
  for (double t_end : {1.0, 0.5}) {
    json doc = valid();
    doc["simulation"] = {{"t_start", 1}, {"t_end", t_end}, {"dt", 0.1}};
    expect_error(error_of(doc), "test.json", "/simulation/t_end",
                 "^must be > t_start \\(1(\\.0)?\\), got " +
                     std::string(t_end == 1 ? "1(\\.0)?" : "0\\.5") + "$");
  }
}

TEST(GraphErrors, DtMustDivideTheSpan) {
  json doc = valid();
  doc["simulation"] = {{"t_end", 1}, {"dt", 0.3}};
  expect_error(
      error_of(doc), "test.json", "/simulation/dt",
      "^t_end - t_start \\(1(\\.0)?\\) must be a whole number of steps of dt \\(0\\.3\\)$");
  // Decimal steps that are not exact in binary are still whole numbers of steps.
  doc["simulation"] = {{"t_start", 0.1}, {"t_end", 0.7}, {"dt", 0.1}};
  doc["blocks"]["delay"]["params"]["delay"] = 0.1;
  EXPECT_EQ(build(doc)->info().steps, 6);
}

TEST(GraphErrors, UnknownSolver) {
  json doc = valid();
  doc["simulation"]["solver"] = "rk5";
  expect_error(
      error_of(doc), "test.json", "/simulation/solver",
      "^unknown solver 'rk5' \\(known: bdf, euler, rk4, rk45\\) \\(did you mean 'rk4'\\?\\)$");
  doc["simulation"]["solver"] = 4;
  expect_error(error_of(doc), "test.json", "/simulation/solver", "must be a string");
}

// ---- blocks and parameters -------------------------------------------------------------------

TEST(GraphErrors, BlocksMustBeANonEmptyObject) {
  json doc = valid();
  doc["blocks"] = json::object();
  expect_error(error_of(doc), "test.json", "/blocks", "must be a non-empty object");
  doc.erase("blocks");
  expect_error(error_of(doc), "test.json", "/blocks", "^is required");
}

TEST(GraphErrors, BadBlockIds) {
  // Also white space and control characters beyond ASCII (U+0085, U+00A0, U+3000), a NUL, the
  // invisible U+200B, U+FEFF and soft hyphen, and bidirectional controls (U+200E, U+202E,
  // U+2066): what a reader of a CSV header would not see.
  using namespace std::string_literals;
  for (const std::string& id : {"a.b"s,
                                "a b"s,
                                "x=1"s,
                                "a,b"s,
                                "q\"x"s,
                                "a\\b"s,
                                "a`b"s,
                                "a\nb"s,
                                "a\x01"s,
                                "a\0b"s,
                                "a\x7f"s,
                                "a\xc2\x85"s,
                                "a\xc2\xa0z"s,
                                "a\xe3\x80\x80z"s,
                                "a\xe2\x80\x8bz"s,
                                "\xef\xbb\xbfz"s,
                                "a\xc2\xadz"s,
                                "a\xe2\x80\x8ez"s,
                                "a\xe2\x80\xaez"s,
                                "a\xe2\x81\xa6z"s}) {
    json doc = valid();
    doc["blocks"][id] = {{"type", "sine"}};
    expect_error(error_of(doc), "test.json", "/blocks/" + json_pointer_token(id),
                 "must be non-empty and contain no '\\.', '=', ',', '\"', '\\\\', '`', white "
                 "space, control or invisible characters");
  }
  // Letters of any script are ids.
  json letters = valid();
  letters["blocks"]["\xc3\xa9t\xc3\xa9-\xe6\xb8\xa9\xe5\xba\xa6"] = {{"type", "sine"}};
  letters["blocks"]["\xd9\x85\xd9\x87"] = {{"type", "sine"}};
  EXPECT_NO_THROW(build(letters));
  // The joiners too are invisible: "a" and "a" + U+200D would be two columns that look the same.
  json joined = valid();
  joined["blocks"]["\xd9\x85\xe2\x80\x8c\xd9\x87"] = {{"type", "sine"}};  // U+200C
  EXPECT_THROW(build(joined), GraphError);
  // A '/' in an id is escaped in the JSON pointer.
  json doc = valid();
  doc["blocks"]["a/b"] = {{"type", "sinee"}};
  expect_error(error_of(doc), "test.json", "/blocks/a~1b/type", "unknown block type");
}

TEST(GraphErrors, UnknownBlockTypeSuggestsTheClosest) {
  json doc = valid();
  doc["blocks"]["source"]["type"] = "sinee";
  const GraphError e = error_of(doc);
  expect_error(e, "test.json", "/blocks/source/type",
               "^unknown block type 'sinee' \\(did you mean 'sine'\\?\\); known: ");
  for (const auto& name : builtins().names())
    EXPECT_TRUE(contains(e.message(), name));
  // Nothing close: no suggestion.
  doc["blocks"]["source"]["type"] = "zzzzzzzz";
  EXPECT_FALSE(contains(error_of(doc).message(), "did you mean"));
  doc["blocks"]["source"].erase("type");
  expect_error(error_of(doc), "test.json", "/blocks/source/type", "^is required");
}

TEST(GraphErrors, UnknownBlockKey) {
  json doc = valid();
  doc["blocks"]["delay"]["prams"] = doc["blocks"]["delay"]["params"];
  expect_error(error_of(doc), "test.json", "/blocks/delay/prams",
               "unknown key 'prams' .*\\(did you mean 'params'\\?\\)");
}

TEST(GraphErrors, UnknownParameterSuggestsTheClosest) {
  json doc = valid();
  doc["blocks"]["delay"]["params"] = {{"dela", 0.1}};
  expect_error(error_of(doc), "test.json", "/blocks/delay/params/dela",
               "^unknown parameter 'dela' for transport_delay \\(parameters: delay, "
               "interpolation, initial\\) \\(did you mean 'delay'\\?\\)$");
}

TEST(GraphErrors, MissingRequiredParameter) {
  json doc = valid();
  doc["blocks"]["delay"].erase("params");
  expect_error(error_of(doc), "test.json", "/blocks/delay/params",
               "^parameter 'delay' of transport_delay is required");
}

TEST(GraphErrors, WrongParameterTypes) {
  struct Case {
    const char* block;
    const char* key;
    json value;
    std::string pointer, message;
  };
  const std::vector<Case> cases = {
      {"source", "amplitude", "big", "/blocks/source/params/amplitude",
       "^must be a number, got \"big\"$"},
      {"source",
       "omega",
       {1, "x"},
       "/blocks/source/params/omega/1",
       "^must be a number, got \"x\"$"},
      {"source", "phase", json::array(), "/blocks/source/params/phase",
       "must not be an empty array"},
      {"delay", "delay", true, "/blocks/delay/params/delay", "^must be a number, got true$"},
      {"delay", "delay", -1, "/blocks/delay/params/delay", "^must be > 0, got " + kMinusOne + "$"},
      {"delay", "interpolation", "cubik", "/blocks/delay/params/interpolation",
       "^must be one of cubic, linear, got 'cubik' \\(did you mean 'cubic'\\?\\)$"},
      {"delay", "interpolation", 3, "/blocks/delay/params/interpolation",
       "^must be a string, got 3$"},
      {"rec", "inputs", "u", "/blocks/rec/params/inputs", "must be an array of strings"},
      {"rec", "inputs", {"u", 2}, "/blocks/rec/params/inputs/1", "must be a string, got 2"},
      {"rec", "inputs", {"u", "u"}, "/blocks/rec/params/inputs/1", "names 'u' twice"},
      {"rec", "every", 0, "/blocks/rec/params/every", "^must be in \\[1, "},
      {"rec", "every", 1.5, "/blocks/rec/params/every", "^must be an integer, got 1\\.5$"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(std::string(c.block) + "." + c.key + " = " + c.value.dump());
    json doc = valid();
    doc["blocks"][c.block]["params"][c.key] = c.value;
    expect_error(error_of(doc), "test.json", c.pointer, c.message);
  }
}

TEST(GraphErrors, NoiseAndSumParameters) {
  json doc = graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                    {"n", {{"type", "gaussian_noise"}, {"params", {{"seed", -1}}}}},
                    {"s", {{"type", "sum"}, {"params", {{"signs", "+"}}}}}},
                   {{{"from", "c.y"}, {"to", "n.u"}}, {{"from", "n.y"}, {"to", "s.u0"}}});
  expect_error(error_of(doc), "test.json", "/blocks/n/params/seed", "^must be in \\[0, ");
  doc["blocks"]["n"]["params"] = {{"sigma", -0.5}};
  expect_error(error_of(doc), "test.json", "/blocks/n/params/sigma", "^must be >= 0, got -0\\.5$");
  doc["blocks"]["n"]["params"] = json::object();
  doc["blocks"]["s"]["params"]["signs"] = "+*";
  expect_error(error_of(doc), "test.json", "/blocks/s/params/signs",
               "must be a non-empty string of '\\+' and '-', got '\\+\\*'");
  doc["blocks"]["s"]["params"]["signs"] = "";
  expect_error(error_of(doc), "test.json", "/blocks/s/params/signs", "non-empty string");
}

TEST(GraphErrors, SineParameterLengthsMustAgree) {
  json doc = valid();
  doc["blocks"]["source"]["params"] = {{"amplitude", {1, 2, 3}}, {"omega", {1, 2}}};
  expect_error(error_of(doc), "test.json", "/blocks/source/params/omega",
               "^has 2 elements; other parameters have 3");
}

// ---- connections -----------------------------------------------------------------------------

TEST(GraphErrors, UnknownOutputPortListsPorts) {
  json doc = valid();
  doc["connections"][0]["from"] = "source.out";
  expect_error(error_of(doc), "test.json", "/connections/0/from",
               "^block 'source' \\(sine\\) has no output port 'out' \\(outputs: y[,)]");
}

TEST(GraphErrors, UnknownInputPortListsPorts) {
  json doc = valid();
  doc["connections"][0]["to"] = "delay.uu";
  expect_error(error_of(doc), "test.json", "/connections/0/to",
               "^block 'delay' \\(transport_delay\\) has no input port 'uu' \\(did you mean "
               "'u'\\?\\) \\(inputs: u\\)$");
  // A source has no inputs at all.
  doc = valid();
  doc["connections"][1]["to"] = "source.u";
  expect_error(error_of(doc), "test.json", "/connections/1/to",
               "has no input port 'u' \\(inputs: none\\)");
}

TEST(GraphErrors, UnknownBlockInAConnection) {
  json doc = valid();
  doc["connections"][0]["from"] = "sorce.y";
  expect_error(error_of(doc), "test.json", "/connections/0/from",
               "^no block 'sorce' \\(did you mean 'source'\\?\\) \\(blocks: delay, rec, "
               "source\\)$");
}

TEST(GraphErrors, MalformedEndpoints) {
  for (const json& v : {json("source"), json(".y"), json("source."), json(3)}) {
    json doc = valid();
    doc["connections"][0]["from"] = v;
    const GraphError e = error_of(doc);
    EXPECT_EQ(e.pointer(), "/connections/0/from") << v.dump();
    EXPECT_TRUE(matches(e.message(), "<block id>\\.<port>")) << v.dump();
  }
  json doc = valid();
  doc["connections"][0] = {{"from", "source.y"}, {"to", "delay.u"}, {"gain", 2}};
  expect_error(error_of(doc), "test.json", "/connections/0/gain", "unknown key 'gain'");
  doc["connections"] = json::object();
  expect_error(error_of(doc), "test.json", "/connections", "must be an array");
}

TEST(GraphErrors, InputWithoutDriver) {
  json doc = valid();
  doc["connections"].erase(0);
  expect_error(error_of(doc), "test.json", "/connections",
               "^input 'delay\\.u' has no driver; add \\{\"from\": \"<block>\\.<port>\", \"to\": "
               "\"delay\\.u\"\\}$");
}

TEST(GraphErrors, TwoDriversForOneInput) {
  json doc = valid();
  doc["blocks"]["other"] = {{"type", "constant"}, {"params", {{"value", 1}}}};
  doc["connections"].push_back({{"from", "other.y"}, {"to", "rec.u"}});
  expect_error(error_of(doc), "test.json", "/connections/2/to",
               "^input 'rec\\.u' already has a driver: 'delay\\.y' \\(/connections/1\\); an input "
               "has exactly one driver$");
}

// ---- widths ----------------------------------------------------------------------------------

json sum_of(json a, json b) {
  return graph({{"t_end", 1}, {"dt", 0.1}},
               {{"a", {{"type", "constant"}, {"params", {{"value", std::move(a)}}}}},
                {"b", {{"type", "constant"}, {"params", {{"value", std::move(b)}}}}},
                {"g", {{"type", "gain"}}},
                {"s", {{"type", "sum"}}}},
               {{{"from", "a.y"}, {"to", "g.u"}},
                {{"from", "g.y"}, {"to", "s.u0"}},
                {{"from", "b.y"}, {"to", "s.u1"}}});
}

TEST(GraphErrors, WidthMismatchIntoASum) {
  // A width-2 signal and a width-1 signal into one sum. u0's width is only known one
  // propagation round after u1's (it comes through a gain): the message still names both.
  // The error is at the connection that carries u1 (/connections/2, b.y -> s.u1).
  const GraphError e = error_of(sum_of({1, 2}, 1));
  expect_error(e, "test.json", "/connections/2",
               "^every input of a sum must have the same width: u0 has 2, u1 has 1$");
  // The other way round.
  expect_error(error_of(sum_of(1, {1, 2})), "test.json", "/connections/2",
               "^every input of a sum must have the same width: u0 has 1, u1 has 2$");
  EXPECT_NO_THROW(build(sum_of({1, 2}, {3, 4})));
}

TEST(GraphErrors, MetricsOfSignalsOfDifferentWidthsPointAtTheReference) {
  json doc =
      graph({{"t_end", 1}, {"dt", 0.1}},
            {{"a", {{"type", "constant"}, {"params", {{"value", {1, 2}}}}}},
             {"b", {{"type", "constant"}, {"params", {{"value", 1}}}}},
             {"m", {{"type", "metrics"}}}},
            {{{"from", "a.y"}, {"to", "m.estimate"}}, {{"from", "b.y"}, {"to", "m.reference"}}});
  expect_error(error_of(doc), "test.json", "/connections/1",
               "^estimate \\(a.y, width 2\\) and reference \\(b.y, width 1\\) must have equal "
               "widths$");
}

TEST(GraphErrors, WidthMismatchOfVectorParameters) {
  json doc = sum_of({1, 2, 3}, {4, 5, 6});
  doc["blocks"]["g"]["params"]["k"] = {1, 2};
  expect_error(error_of(doc), "test.json", "/blocks/g/params/k",
               "^has 2 elements but the signal has width 3 \\(give one value or 3\\)$");
  // An integrator whose x0 fixes width 3, driven by a width-2 signal.
  json integ = graph({{"t_end", 1}, {"dt", 0.1}},
                     {{"c", {{"type", "constant"}, {"params", {{"value", {1, 2}}}}}},
                      {"i", {{"type", "integrator"}, {"params", {{"x0", {0, 0, 0}}}}}}},
                     {{{"from", "c.y"}, {"to", "i.u"}}});
  expect_error(error_of(integ), "test.json", "/blocks/i/params/x0",
               "has 3 elements but input u has width 2");
  // A delay's `initial` must fit the width too.
  json delay = valid();
  delay["blocks"]["source"]["params"] = {{"amplitude", {1, 2}}};
  delay["blocks"]["delay"]["params"]["initial"] = {0, 0, 0};
  expect_error(error_of(delay), "test.json", "/blocks/delay/params/initial",
               "has 3 elements but the signal has width 2");
}

TEST(GraphErrors, WidthThatNothingFixes) {
  // integrator -> gain -> integrator: every width is inherited from the others.
  json doc = graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"i", {{"type", "integrator"}}}, {"g", {{"type", "gain"}}}},
                   {{{"from", "i.y"}, {"to", "g.u"}}, {{"from", "g.y"}, {"to", "i.u"}}});
  const GraphError e = error_of(doc);
  EXPECT_TRUE(matches(e.pointer(), "^/blocks/(g|i)$"));
  EXPECT_TRUE(matches(e.message(), "^cannot infer the width of output '(g|i)\\.y'"));
  // An array x0 fixes it: [1, 2] to width 2, and [1] to width 1 (a number does not).
  doc["blocks"]["i"]["params"]["x0"] = {1, 2};
  EXPECT_EQ(build(doc)->num_states(), 2u);
  doc["blocks"]["i"]["params"]["x0"] = json::array({1});
  EXPECT_EQ(build(doc)->num_states(), 1u);
  doc["blocks"]["i"]["params"]["x0"] = 1;
  EXPECT_TRUE(matches(error_of(doc).message(), "^cannot infer the width"));
}

// ---- loops -----------------------------------------------------------------------------------

TEST(GraphErrors, AlgebraicLoopNamesEveryBlockInIt) {
  // c -> s.u0; s -> g -> s.u1: gain and sum feed through, a loop of two; c and tail are not in it.
  json doc = graph({{"t_end", 1}, {"dt", 0.1}},
                   {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                    {"g", {{"type", "gain"}, {"params", {{"k", 0.5}}}}},
                    {"s", {{"type", "sum"}}},
                    {"tail", {{"type", "gain"}}}},
                   {{{"from", "c.y"}, {"to", "s.u0"}},
                    {{"from", "s.y"}, {"to", "g.u"}},
                    {{"from", "g.y"}, {"to", "s.u1"}},
                    {{"from", "g.y"}, {"to", "tail.u"}}});
  const GraphError e = error_of(doc);
  expect_error(e, "test.json", "/connections",
               "^algebraic loop through blocks g, s: each feeds its input straight to its output; "
               "break the loop with an integrator or a transport_delay$");
  EXPECT_FALSE(contains(e.message(), "tail"));
}

TEST(GraphErrors, SelfLoop) {
  json doc =
      graph({{"t_end", 1}, {"dt", 0.1}},
            {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}}, {"s", {{"type", "sum"}}}},
            {{{"from", "c.y"}, {"to", "s.u0"}}, {{"from", "s.y"}, {"to", "s.u1"}}});
  expect_error(error_of(doc), "test.json", "/connections", "^algebraic loop through blocks s:");
}

TEST(GraphErrors, LoopBrokenByAnIntegratorIsAccepted) {
  // x' = -x through gain -> sum -> integrator: x = x0 e^{-t}.
  json doc = graph({{"t_end", 2}, {"dt", 0.01}},
                   {{"c", {{"type", "constant"}, {"params", {{"value", 0}}}}},
                    {"s", {{"type", "sum"}, {"params", {{"signs", "+-"}}}}},
                    {"i", {{"type", "integrator"}, {"params", {{"x0", 3}}}}},
                    {"rec", {{"type", "memory_sink"}}}},
                   {{{"from", "c.y"}, {"to", "s.u0"}},
                    {{"from", "i.y"}, {"to", "s.u1"}},
                    {{"from", "s.y"}, {"to", "i.u"}},
                    {{"from", "i.y"}, {"to", "rec.u"}}});
  auto d = build(doc);
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t k = 0; k < r.rows(); ++k)
    EXPECT_NEAR(r.at(k, 1), 3 * std::exp(-r.at(k, 0)), 1e-9);
}

TEST(GraphErrors, LoopBrokenByATransportDelayIsAccepted) {
  // y = 1 + y(t - 1), y = 0 before t = 1: y(t) = floor(t) + 1 at every sample (the delay is a
  // whole number of steps, so the samples are exact).
  json doc = graph({{"t_end", 5}, {"dt", 0.25}},
                   {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                    {"s", {{"type", "sum"}}},
                    {"d", {{"type", "transport_delay"}, {"params", {{"delay", 1}}}}},
                    {"rec", {{"type", "memory_sink"}}}},
                   {{{"from", "c.y"}, {"to", "s.u0"}},
                    {{"from", "d.y"}, {"to", "s.u1"}},
                    {{"from", "s.y"}, {"to", "d.u"}},
                    {{"from", "s.y"}, {"to", "rec.u"}}});
  auto d = build(doc);
  d->run();
  const Recording& r = d->recording("rec");
  ASSERT_EQ(r.rows(), 21u);
  for (std::size_t k = 0; k < r.rows(); ++k)
    EXPECT_EQ(r.at(k, 1), std::floor(r.at(k, 0)) + 1) << "t=" << r.at(k, 0);
}

// ---- delay limits ----------------------------------------------------------------------------

TEST(GraphErrors, DelayShorterThanDtIsRefused) {
  json doc = valid();
  doc["blocks"]["delay"]["params"]["delay"] = 0.005;
  expect_error(error_of(doc), "test.json", "/blocks/delay/params/delay",
               "^must be >= dt \\(0\\.01\\), got 0\\.005: a shorter delay needs input values not "
               "yet computed$");
}

TEST(GraphErrors, DelayBufferLimit) {
  json doc = valid();
  doc["blocks"]["delay"]["params"]["delay"] = 1e6;
  const GraphError e = graph_error_of([&] {
    Diagram::build(GraphSpec{doc, "test.json"}, builtins(), {.max_buffer_bytes = 1024});
  });
  expect_error(e, "test.json", "/blocks/delay/params/delay", "needs a history buffer of .* MiB");
}

// ---- --set overrides -------------------------------------------------------------------------

GraphSpec spec_of(json doc) {
  return GraphSpec{std::move(doc), "g.json"};
}

TEST(Overrides, UnknownBlock) {
  GraphSpec spec = spec_of(valid());
  const GraphError e =
      graph_error_of([&] { apply_override(spec, "dealy.delay=0.3", &builtins()); });
  expect_error(e, "", "`set` dealy.delay=0.3",
               "^no block 'dealy' in g\\.json \\(blocks: delay, rec, source\\) \\(did you mean "
               "'delay'\\?\\)$");
}

TEST(Overrides, UnknownParameterWithTheRegistry) {
  GraphSpec spec = spec_of(valid());
  const GraphError e = graph_error_of([&] { apply_override(spec, "delay.dela=0.3", &builtins()); });
  expect_error(e, "", "`set` delay.dela=0.3",
               "^block 'delay' \\(transport_delay\\) has no parameter 'dela' \\(parameters: delay, "
               "interpolation, initial\\) \\(did you mean 'delay'\\?\\)$");
  // Without a registry the override is taken, and the build refuses it.
  apply_override(spec, "delay.dela=0.3");
  expect_error(graph_error_of([&] { Diagram::build(spec, builtins()); }), "g.json",
               "/blocks/delay/params/dela", "^unknown parameter 'dela'");
}

TEST(Overrides, SimulationKeys) {
  GraphSpec spec = spec_of(valid());
  expect_error(graph_error_of([&] { apply_override(spec, "simulation.tend=3", &builtins()); }), "",
               "`set` simulation.tend=3",
               "^no simulation key 'tend' \\(known: t_start, t_end, dt, solver, rtol, atol, "
               "max_step\\) \\(did you "
               "mean 't_end'\\?\\)$");
  apply_override(spec, "simulation.t_end=2", &builtins());
  apply_override(spec, "simulation.solver=euler", &builtins());  // a bare word is a string
  auto d = Diagram::build(spec, builtins());
  EXPECT_EQ(d->info().steps, 200);
  EXPECT_EQ(d->solver_name(), "euler");
  // An override can make the graph invalid; the build says where.
  apply_override(spec, "simulation.dt=-1", &builtins());
  expect_error(graph_error_of([&] { Diagram::build(spec, builtins()); }), "g.json",
               "/simulation/dt", "^must be > 0, got " + kMinusOne + "$");
}

TEST(Overrides, MalformedAssignments) {
  GraphSpec spec = spec_of(valid());
  for (const char* bad : {"delay.delay", "=3"})
    expect_error(graph_error_of([&] { apply_override(spec, bad, &builtins()); }), "",
                 std::string("`set` ") + bad, "^expected KEY=VALUE");
  for (const char* bad : {"delay=3", ".delay=3", "delay.=3"})
    expect_error(graph_error_of([&] { apply_override(spec, bad, &builtins()); }), "",
                 std::string("`set` ") + bad,
                 "^KEY must be <block id>\\.<param> or simulation\\.<key>");
}

TEST(Overrides, ValidOverrideChangesTheResult) {
  // rec records delay.y = sin(t - delay); --set delay.delay=0.25 moves the wave.
  GraphSpec spec = spec_of(valid());
  apply_override(spec, "delay.delay=0.25", &builtins());
  apply_override(spec, "source.amplitude=[2]", &builtins());
  EXPECT_EQ(spec.doc["blocks"]["delay"]["params"]["delay"], 0.25);
  auto d = Diagram::build(spec, builtins());
  d->run();
  const Recording& r = d->recording("rec");
  for (std::size_t k = 0; k < r.rows(); ++k) {
    const double t = r.at(k, 0);
    const double expected = t < 0.25 - 1e-9 ? 0.0 : 2 * std::sin(t - 0.25);
    EXPECT_NEAR(r.at(k, 1), expected, 1e-8) << "t=" << t;
  }
  // A value that breaks a block's own check is caught by the build at the parameter.
  apply_override(spec, "delay.interpolation=quadratic", &builtins());
  expect_error(graph_error_of([&] { Diagram::build(spec, builtins()); }), "g.json",
               "/blocks/delay/params/interpolation", "must be one of cubic, linear");
}

}  // namespace
}  // namespace blockflow::test
