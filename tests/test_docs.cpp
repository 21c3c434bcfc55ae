// Docs that run: generated docs match the CLI, the plugin guide's code is the code the install
// test builds, the format reference covers every key, and every graph and study shown in the
// docs is valid.
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "blockflow/study.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

struct CodeBlock {
  std::string info;      // the fence's info string: "cpp", "json", ...
  std::string text;      // content, every line ending in '\n'
  std::string included;  // PATH of a preceding "<!-- verbatim: PATH -->" line, or ""
  std::size_t line = 0;
};

/// The fenced code blocks of a Markdown file.
std::vector<CodeBlock> code_blocks(const std::string& md) {
  std::vector<CodeBlock> blocks;
  std::istringstream in(md);
  std::string line, pending;
  std::size_t n = 0;
  const std::regex verbatim(R"(^<!-- verbatim: (\S+) -->$)");
  std::smatch m;
  while (std::getline(in, line)) {
    ++n;
    if (std::regex_match(line, m, verbatim)) {
      pending = m[1];
      continue;
    }
    if (line.rfind("```", 0) != 0) {
      if (!line.empty()) pending.clear();
      continue;
    }
    CodeBlock b{line.substr(3), "", pending, n};
    pending.clear();
    bool closed = false;
    while (std::getline(in, line)) {
      ++n;
      if (line == "```") {
        closed = true;
        break;
      }
      b.text += line + "\n";
    }
    EXPECT_TRUE(closed) << "unclosed code block at line " << b.line;
    blocks.push_back(std::move(b));
  }
  return blocks;
}

TEST(Docs, BlocksMdIsTheCliOutput) {
  const auto r = run_cli("blocks --markdown");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("## `two_step_differentiator`")) << "built with plugins";
  EXPECT_TRUE(read_file(source_dir() / "docs/blocks.md") == r.out)
      << "docs/blocks.md is stale: regenerate it with scripts/update-docs BUILD_DIR";
}

// Docs texts hold `|` (|x|) and `<...>` ("<id>"): in a table row every unescaped `|` ends a cell,
// and outside code spans a `<` starts an HTML tag, so both are escaped.
TEST(Docs, BlocksMarkdownEscapesTableCells) {
  const auto r = run_cli("blocks --markdown");
  ASSERT_EQ(r.status, 0) << r.err;
  std::istringstream in(r.out);
  std::string line;
  std::size_t rows = 0;
  while (std::getline(in, line)) {
    bool code = false;
    std::size_t pipes = 0;
    for (std::size_t i = 0; i < line.size(); ++i) {
      if (line[i] == '`') code = !code;
      if (line[i] == '|' && (i == 0 || line[i - 1] != '\\')) ++pipes;
      if (!code && line[i] == '<') ADD_FAILURE() << "a '<' outside code: " << line;
    }
    if (line.rfind("| ", 0) != 0) continue;
    ++rows;
    EXPECT_EQ(pipes, 5u) << line;
  }
  EXPECT_GT(rows, 50u);
  EXPECT_THAT(r.out, testing::HasSubstr("{\"group_delay_of\": \"&lt;id&gt;\"}"));
  EXPECT_THAT(r.out, testing::HasSubstr("error \\|F(jw)"));
}

TEST(Docs, PluginGuideShowsTheTestedPluginVerbatim) {
  const std::string md = read_file(source_dir() / "docs/writing-a-plugin.md");
  ASSERT_FALSE(md.empty());
  std::set<std::string> included;
  for (const CodeBlock& b : code_blocks(md)) {
    if (b.included.empty()) continue;
    SCOPED_TRACE(b.included + " (docs/writing-a-plugin.md line " + std::to_string(b.line) + ")");
    const auto file = source_dir() / b.included;
    ASSERT_TRUE(std::filesystem::exists(file));
    EXPECT_TRUE(read_file(file) == b.text)
        << "the code block differs from " << b.included << "; copy the file into the doc";
    included.insert(b.included);
  }
  // the files tests/install_test.sh builds and runs against the installed tree
  EXPECT_THAT(included, testing::IsSupersetOf({"tests/external_plugin/leaky_integrator.cpp",
                                               "tests/external_plugin/CMakeLists.txt",
                                               "tests/external_plugin/leaky.json"}));
}

TEST(Docs, GraphFormatNamesEveryKeyOfTheSchema) {
  const std::string md = read_file(source_dir() / "docs/graph-format.md");
  ASSERT_FALSE(md.empty());
  const json s = json::parse(read_file(source_dir() / "docs/schema/blockflow-graph-1.schema.json"));
  std::vector<std::string> keys;
  for (const auto& [k, v] : s["properties"].items())
    keys.push_back(k);
  for (const char* def : {"simulation", "connection", "plot", "block"})
    for (const auto& [k, v] : s["definitions"][def]["properties"].items())
      keys.push_back(k);
  for (const auto& k : keys)
    EXPECT_THAT(md, testing::HasSubstr("`" + k + "`")) << "docs/graph-format.md misses " << k;
  for (const char* topic : {"--set", "width", "<block id>.<port>", "plots"})
    EXPECT_THAT(md, testing::HasSubstr(topic));
}

TEST(Docs, EveryGraphShownInTheDocsIsValid) {
  std::size_t graphs = 0;
  for (const char* doc : {"README.md", "docs/graph-format.md", "docs/writing-a-plugin.md"}) {
    for (const CodeBlock& b : code_blocks(read_file(source_dir() / doc))) {
      if (b.info != "json") continue;
      json g = json::parse(b.text, nullptr, false);
      if (g.is_discarded() || !g.is_object() || !g.contains("format")) continue;
      if (!b.included.empty()) continue;  // shipped graphs run in their own tests
      SCOPED_TRACE(std::string(doc) + " line " + std::to_string(b.line));
      ++graphs;
      try {
        Diagram::build(GraphSpec{g, doc}, with_plugins(), {.output_dir = "."});
      } catch (const GraphError& e) {
        ADD_FAILURE() << e.what();
      }
    }
  }
  EXPECT_GE(graphs, 2u);
}

TEST(Docs, StudyFormatNamesEveryKeyAndItsStudiesLoadAndTheOrderExampleRuns) {
  const std::string md = read_file(source_dir() / "docs/study-format.md");
  const json schema =
      json::parse(read_file(source_dir() / "docs/schema/blockflow-study-1.schema.json"));
  for (const auto& [k, v] : schema["properties"].items())
    EXPECT_THAT(md, testing::HasSubstr("| `" + k + "` |")) << "docs/study-format.md misses " << k;
  // As if each were a file of graphs/studies/, where the shipped studies are.
  const auto at = source_dir() / "graphs/studies/docs_example.json";
  std::size_t studies = 0, ran = 0;
  for (const CodeBlock& b : code_blocks(md)) {
    if (b.info != "json" || b.text.find("blockflow-study/1") == std::string::npos) continue;
    SCOPED_TRACE("docs/study-format.md line " + std::to_string(b.line));
    ++studies;
    const study::StudySpec s = study::parse_study(b.text, at.string(), with_plugins());
    if (s.doc.contains("zip") && s.doc["zip"][0].contains("diff.order")) {
      // The example that varies the order: every run completes, each with the columns of its
      // order (an estimate of v'' only from order 3 on).
      TempDir out;
      const study::StudyResult r = study::run_study(s, with_plugins(), {.out_dir = out.path()});
      EXPECT_EQ(r.failed, 0u);
      EXPECT_EQ(r.done, s.runs());
      ASSERT_EQ(r.points.size(), 3u);
      const auto column =
          static_cast<std::size_t>(std::find(s.metric_columns.begin(), s.metric_columns.end(),
                                             "metrics.diff.stage2[2].rmse") -
                                   s.metric_columns.begin());
      ASSERT_LT(column, s.metric_columns.size());
      EXPECT_EQ(r.points[0].metrics[column].n, 0u) << "order 2 estimates v and v' only";
      EXPECT_EQ(r.points[1].metrics[column].n, 4u);
      EXPECT_EQ(r.points[2].metrics[column].n, 4u);
      ++ran;
    }
  }
  EXPECT_GE(studies, 2u);
  EXPECT_EQ(ran, 1u);
}

TEST(Docs, ReadmeFiguresExist) {
  const std::string md = read_file(source_dir() / "README.md");
  const std::regex image(R"(!\[[^\]]*\]\(([^)]+)\))");
  std::size_t n = 0;
  for (std::sregex_iterator it(md.begin(), md.end(), image), end; it != end; ++it) {
    const std::string path = (*it)[1];
    EXPECT_TRUE(std::filesystem::exists(source_dir() / path)) << path;
    ++n;
  }
  EXPECT_GE(n, 2u) << "the README shows the paper's figures and a diagram";
}

}  // namespace
}  // namespace blockflow::test
