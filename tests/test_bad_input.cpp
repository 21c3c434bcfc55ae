// The bad-input catalogues (tests/bad_graphs/, tests/bad_studies/): every graph and study there
// must be refused by the real CLI with exit status 2 and one line naming the file and containing
// the expected fragment; a study before any run.
#include <fstream>

#include "support.hpp"

namespace blockflow::test {
namespace {

struct BadCase {
  std::string name;
  std::filesystem::path graph;
  std::string fragment, args;
};

std::vector<BadCase> catalogue(const char* folder = "tests/bad_graphs") {
  std::vector<BadCase> cases;
  for (const auto& e : std::filesystem::directory_iterator(source_dir() / folder)) {
    if (e.path().extension() != ".json") continue;
    BadCase c{e.path().stem().string(), e.path(), "", ""};
    std::ifstream in(std::filesystem::path(e.path()).replace_extension(".expect"));
    std::getline(in, c.fragment);
    std::getline(in, c.args);
    cases.push_back(c);
  }
  std::sort(cases.begin(), cases.end(), [](auto& a, auto& b) { return a.name < b.name; });
  return cases;
}

class BadInput : public testing::TestWithParam<BadCase> {};

TEST_P(BadInput, IsRefusedWithOneClearLine) {
  const BadCase& c = GetParam();
  ASSERT_FALSE(c.fragment.empty()) << c.name << ".expect is missing or empty";
  // A hang is killed after 5 minutes (status 124): a safety net, not a measure.
  auto r = run_cli("validate " + c.graph.string() + " " + c.args, "timeout 300");
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find(c.fragment), std::string::npos)
      << "expected \"" << c.fragment << "\" in: " << r.err;
  if (c.args.empty()) {
    EXPECT_EQ(r.err.rfind(c.graph.string() + ": ", 0), 0u) << r.err;
  }
  EXPECT_TRUE(r.out.empty()) << r.out;
}

INSTANTIATE_TEST_SUITE_P(Catalogue, BadInput, testing::ValuesIn(catalogue()),
                         [](const auto& info) { return info.param.name; });

class BadStudy : public testing::TestWithParam<BadCase> {};

TEST_P(BadStudy, IsRefusedWithOneClearLineBeforeAnyRun) {
  const BadCase& c = GetParam();
  ASSERT_FALSE(c.fragment.empty()) << c.name << ".expect is missing or empty";
  TempDir out;
  const auto r = run_cli("study " + c.graph.string() + " --out " + (out / "o").string());
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find(c.fragment), std::string::npos)
      << "expected \"" << c.fragment << "\" in: " << r.err;
  EXPECT_EQ(r.err.rfind(c.graph.string() + ": ", 0), 0u) << r.err;
  EXPECT_FALSE(std::filesystem::exists(out / "o")) << "nothing is written for a refused study";
}

INSTANTIATE_TEST_SUITE_P(Catalogue, BadStudy, testing::ValuesIn(catalogue("tests/bad_studies")),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace blockflow::test
