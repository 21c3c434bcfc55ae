#include "support.hpp"

namespace blockflow::test {
namespace {

TEST(Smoke, ExampleGraphRuns) {
  TempDir dir;
  auto r = run_cli("run " + (source_dir() / "graphs/examples/delayed_sine.json").string() +
                   " --out " + dir.path().string());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "out.csv"));
}

}  // namespace
}  // namespace blockflow::test
