// The JSON Schema of graph format v1 (docs/schema/blockflow-graph-1.schema.json): generated from
// the registry by `blockflow blocks --schema`, referenced by every shipped graph, and every
// shipped graph validates against it with Debian's python3-jsonschema.
#include <algorithm>
#include <functional>
#include <string>
#include <vector>

#include "support.hpp"

namespace blockflow::test {
namespace {

const std::filesystem::path kSchema = "docs/schema/blockflow-graph-1.schema.json";

/// graphs/**/*.json and the external plugin's graph.
std::vector<std::filesystem::path> shipped_graphs() {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(source_dir() / "graphs"))
    if (e.is_regular_file() && e.path().extension() == ".json" &&
        e.path().parent_path().filename() != "studies")
      files.push_back(e.path());
  files.push_back(source_dir() / "tests/external_plugin/leaky.json");
  std::sort(files.begin(), files.end());
  return files;
}

/// Runs tests/validate_json.py SCHEMA FILES...
CommandResult validate(const std::vector<std::filesystem::path>& files) {
  TempDir tmp;
  std::string cmd = std::string(kPython) + " " +
                    (source_dir() / "tests/validate_json.py").string() + " " +
                    (source_dir() / kSchema).string();
  for (const auto& f : files)
    cmd += " '" + f.string() + "'";
  cmd += " >" + (tmp / "out").string() + " 2>" + (tmp / "err").string();
  const int raw = std::system(cmd.c_str());
  return {WIFEXITED(raw) ? WEXITSTATUS(raw) : -1, read_file(tmp / "out"), read_file(tmp / "err")};
}

bool have_jsonschema() {
  return std::system((std::string(kPython) + " -c 'import jsonschema' 2>/dev/null").c_str()) == 0;
}

TEST(Schema, CommittedFileIsTheCliOutput) {
  const auto r = run_cli("blocks --schema");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  ASSERT_TRUE(std::filesystem::exists(source_dir() / kSchema));
  EXPECT_TRUE(read_file(source_dir() / kSchema) == r.out)
      << kSchema << " is stale: regenerate it with scripts/update-docs BUILD_DIR";
}

TEST(Schema, ListsEveryBlockTypeAndItsParameters) {
  const auto r = run_cli("blocks --schema");
  ASSERT_EQ(r.status, 0) << r.err;
  const json s = json::parse(r.out);
  const json& params = s["definitions"]["params"];
  const Registry& reg = with_plugins();
  EXPECT_EQ(params.size(), reg.types().size());
  std::size_t cases = 0;
  for (const auto& [name, type] : reg.types()) {
    ASSERT_TRUE(params.contains(name)) << name;
    EXPECT_EQ(params[name]["additionalProperties"], false);
    for (const ParamSpec& p : type.params) {
      ASSERT_TRUE(params[name]["properties"].contains(p.name)) << name << "." << p.name;
      const json& prop = params[name]["properties"][p.name];
      EXPECT_EQ(prop["description"], p.type_text().empty() ? p.doc : p.doc + "; " + p.type_text());
      // The declared type and limits are the schema's, as the build checks them.
      if (p.type == ParamType::kNumber) {
        EXPECT_EQ(prop["type"], "number") << name << "." << p.name;
        if (p.limits.lo_open) {
          EXPECT_EQ(prop["exclusiveMinimum"], p.limits.lo);
        }
      }
      if (p.type == ParamType::kInteger) {
        EXPECT_EQ(prop["type"], "integer") << name << "." << p.name;
        EXPECT_EQ(prop["minimum"], p.limits.lo);
        EXPECT_EQ(prop["maximum"], p.limits.hi);
      }
      if (p.type == ParamType::kChoice) {
        EXPECT_EQ(prop["enum"], p.choices);
      }
      if (p.type == ParamType::kBoolean) {
        EXPECT_EQ(prop["type"], "boolean");
      }
      if (!p.default_value.is_null()) {
        EXPECT_EQ(params[name]["properties"][p.name]["default"], p.default_value);
      }
    }
    ++cases;
  }
  EXPECT_EQ(s["definitions"]["block"]["allOf"].size(), cases);
  EXPECT_THAT(s["definitions"]["block"]["properties"]["type"]["examples"],
              testing::Contains("two_step_differentiator"));
  EXPECT_EQ(s["properties"]["format"]["const"], kGraphFormat);
}

TEST(Schema, EveryShippedGraphReferencesIt) {
  for (const auto& f : shipped_graphs()) {
    const json doc = load_graph(f).doc;
    ASSERT_TRUE(doc.contains("$schema")) << f;
    const auto target = f.parent_path() / doc["$schema"].get<std::string>();
    EXPECT_TRUE(std::filesystem::equivalent(target, source_dir() / kSchema))
        << f << ": \"$schema\" points to " << target;
  }
}

TEST(Schema, EveryShippedGraphValidates) {
  ASSERT_TRUE(have_jsonschema())
      << "python3-jsonschema is missing: run scripts/setup-deps (Debian: python3-jsonschema)";
  const auto files = shipped_graphs();
  ASSERT_GE(files.size(), 5u);
  const auto r = validate(files);
  EXPECT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
}

TEST(Schema, CatchesWhatEditorsShouldFlag) {
  ASSERT_TRUE(have_jsonschema()) << "python3-jsonschema is missing: run scripts/setup-deps";
  TempDir dir;
  const json base = load_graph(source_dir() / "graphs/paper/two_step_fig4-6.json").doc;
  struct Case {
    std::string name, pointer, message;
    std::function<void(json&)> edit;
  };
  const std::vector<Case> cases = {
      {"unknown_param", "/blocks/delay/params", "'dleay' was unexpected",
       [](json& g) { g["blocks"]["delay"]["params"]["dleay"] = 1; }},
      {"plugin_param", "/blocks/diff/params", "'epsilon' was unexpected",
       [](json& g) { g["blocks"]["diff"]["params"]["epsilon"] = 1; }},
      {"required_param", "/blocks/c/params", "'value' is a required property",
       [](json& g) {
         g["blocks"]["c"] = {{"type", "constant"}, {"params", json::object()}};
       }},
      {"top_level_key", "/", "'plot' was unexpected", [](json& g) { g["plot"] = json::array(); }},
      {"bad_endpoint", "/connections/0/from", "does not match",
       [](json& g) { g["connections"][0]["from"] = "source"; }},
      {"bad_plot", "/plots/0/out", "does not match",
       [](json& g) { g["plots"][0]["out"] = "fig.pdf"; }},
      {"bad_solver", "/simulation/solver", "is not one of",
       [](json& g) { g["simulation"]["solver"] = "rk5"; }},
      {"bad_format", "/format", "was expected", [](json& g) { g["format"] = "blockflow-graph/2"; }},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    json g = base;
    c.edit(g);
    const auto file = dir / (c.name + ".json");
    write_file(file, g.dump(2));
    const auto r = validate({file});
    EXPECT_EQ(r.status, 1) << r.out << r.err;
    EXPECT_THAT(r.out, testing::HasSubstr(file.string() + ": " + c.pointer + ": "));
    EXPECT_THAT(r.out, testing::HasSubstr(c.message));
  }
  // a type from a plugin that is not loaded here is still a valid graph
  json g = base;
  g["blocks"]["extra"] = {{"type", "some_plugin_block"}, {"params", {{"anything", 1}}}};
  write_file(dir / "plugin.json", g.dump());
  const auto r = validate({dir / "plugin.json"});
  EXPECT_EQ(r.status, 0) << r.out << r.err;
}

}  // namespace
}  // namespace blockflow::test
