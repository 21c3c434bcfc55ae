// Plugin loading: discovery, the ABI check, broken libraries, throwing blocks, and the library
// staying loaded while blocks it made exist.
#include <cstdlib>

#include "blockflow/plugin.hpp"
#include "support.hpp"

namespace blockflow::test {
namespace {

const std::filesystem::path kFixtures = BLOCKFLOW_FIXTURE_PLUGIN_DIR;

TEST(Plugins, ProjectPluginsAreFoundWithoutConfiguration) {
  const Registry& r = with_plugins();
  ASSERT_NE(r.find("high_gain_differentiator"), nullptr);
  ASSERT_NE(r.find("two_step_differentiator"), nullptr);
  EXPECT_EQ(r.find("high_gain_differentiator")->origin, "high_gain_differentiator.so");
  EXPECT_EQ(r.find("two_step_differentiator")->origin, "two_step_differentiator.so");
  EXPECT_EQ(r.find("sine")->origin, "built-in");
  EXPECT_TRUE(r.failed_plugins().empty());
}

TEST(Plugins, WrongAbiIsRefusedNamingFileAndBothVersions) {
  Registry r;
  try {
    load_plugin(r, kFixtures / "wrong_abi.so");
    FAIL() << "loaded a plugin of another ABI";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), testing::HasSubstr("wrong_abi.so"));
    EXPECT_THAT(e.what(), testing::HasSubstr("ABI version 999"));
    EXPECT_THAT(e.what(), testing::HasSubstr("this runtime has version " +
                                             std::to_string(kPluginAbiVersion)));
  }
  EXPECT_TRUE(r.types().empty());
}

TEST(Plugins, LibraryWithoutSymbolsIsNotAPlugin) {
  Registry r;
  EXPECT_THROW(
      {
        try {
          load_plugin(r, kFixtures / "no_symbols.so");
        } catch (const Error& e) {
          EXPECT_THAT(e.what(), testing::HasSubstr("not a blockflow plugin"));
          throw;
        }
      },
      Error);
}

TEST(Plugins, FileThatIsNotALibraryDoesNotCrashTheLoader) {
  TempDir dir;
  write_file(dir / "garbage.so", "this is not an ELF file\n");
  std::filesystem::copy_file(kFixtures / "throwing.so", dir / "throwing.so");
  std::filesystem::permissions(dir.path(), std::filesystem::perms::owner_all);
  Registry r;
  load_plugins(r, {dir.path()});
  // The bad file is recorded with a reason; the good one next to it still loads.
  ASSERT_EQ(r.failed_plugins().count((dir / "garbage.so").string()), 1u);
  // with the dynamic loader's own reason
  EXPECT_THAT(r.failed_plugins().at((dir / "garbage.so").string()),
              testing::AllOf(testing::HasSubstr("cannot load " + (dir / "garbage.so").string()),
                             testing::AnyOf(testing::HasSubstr("file too short"),
                                            testing::HasSubstr("invalid ELF header"))));
  EXPECT_NE(r.find("throws_in_step"), nullptr);
}

// A registration that throws anything is a plugin that failed to load, not an abort.
TEST(Plugins, RegistrationThrowingANonStandardExceptionIsRecorded) {
  Registry r;
  load_plugins(r, {kFixtures});
  const auto file = (kFixtures / "register_throws.so").string();
  ASSERT_EQ(r.failed_plugins().count(file), 1u);
  EXPECT_THAT(r.failed_plugins().at(file),
              testing::HasSubstr("registration failed: it threw something that is not a "
                                 "std::exception"));
  const auto cli = run_cli("blocks --plugin-path " + kFixtures.string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.out, testing::HasSubstr("not loaded: " + file));
}

// A --plugin-path that is not a folder is a typo: exit 2, one line.
TEST(Plugins, PluginPathThatIsNoFolderIsRefused) {
  TempDir dir;
  write_file(dir / "file.so", "");
  for (const auto& [path, why] : {std::pair{(dir / "nope").string(), "no such folder"},
                                  std::pair{(dir / "file.so").string(), "not a folder"}}) {
    const auto r = run_cli("blocks --plugin-path " + path);
    EXPECT_EQ(r.status, 2);
    EXPECT_EQ(r.err, "blockflow: --plugin-path " + path + ": " + why + "\n");
  }
}

// BLOCKFLOW_PLUGIN_PATH is a search path, whose folders may be missing: a warning each, and the
// command goes on.
TEST(Plugins, APluginPathFolderThatIsMissingIsAWarning) {
  TempDir dir;
  const auto r = run_cli("blocks", "BLOCKFLOW_PLUGIN_PATH=" + (dir / "nope").string() + ":");
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err, "blockflow: warning: BLOCKFLOW_PLUGIN_PATH names " + (dir / "nope").string() +
                       ": no such folder\n");
  EXPECT_THAT(r.out, testing::HasSubstr("two_step_differentiator"))
      << "the installed plugins still load";
}

TEST(Plugins, BadPluginsInAFolderAreRecordedAndLoadingGoesOn) {
  Registry r;
  register_builtin_blocks(r);
  load_plugins(r, {kFixtures});
  EXPECT_EQ(r.failed_plugins().count((kFixtures / "wrong_abi.so").string()), 1u);
  EXPECT_EQ(r.failed_plugins().count((kFixtures / "no_symbols.so").string()), 1u);
  EXPECT_NE(r.find("throws_in_constructor"), nullptr);
  EXPECT_NE(r.find("two_step_differentiator"), nullptr);  // the default folder still searched
}

TEST(Plugins, WorldWritableFolderIsRefused) {
  TempDir dir;
  std::filesystem::copy_file(kFixtures / "throwing.so", dir / "throwing.so");
  std::filesystem::permissions(dir.path(), std::filesystem::perms::all);
  Registry r;
  load_plugins(r, {dir.path()});
  EXPECT_EQ(r.find("throws_in_step"), nullptr);
  ASSERT_EQ(r.failed_plugins().count(dir.path().string()), 1u);
  EXPECT_THAT(r.failed_plugins().at(dir.path().string()), testing::HasSubstr("world-writable"));
  // The CLI warns about it, naming the folder, and still runs.
  auto cli =
      run_cli("run " + (source_dir() / "graphs/examples/delayed_sine.json").string() +
              " --quiet --out " + (dir / "out").string() + " --plugin-path " + dir.path().string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.err, testing::HasSubstr("warning: plugin folder " + dir.path().string()));
}

TEST(Plugins, SearchPathOrderIsCommandLineThenEnvironmentThenDefault) {
  ::setenv("BLOCKFLOW_PLUGIN_PATH", "/env/a::/env/b", 1);
  auto dirs = plugin_search_path({"/cli/x"});
  ::unsetenv("BLOCKFLOW_PLUGIN_PATH");
  ASSERT_EQ(dirs.size(), 4u);
  EXPECT_EQ(dirs[0], "/cli/x");
  EXPECT_EQ(dirs[1], "/env/a");
  EXPECT_EQ(dirs[2], "/env/b");
  EXPECT_EQ(dirs[3], default_plugin_dir());
  EXPECT_TRUE(std::filesystem::exists(dirs[3] / "two_step_differentiator.so"));
}

json throwing_graph(const std::string& type) {
  return graph({{"t_end", 2}, {"dt", 0.01}},
               {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                {"bad", {{"type", type}}},
                {"sink", {{"type", "memory_sink"}}}},
               json::array({{{"from", "bad.y"}, {"to", "sink.u"}}}));
}

Registry throwing_registry() {
  Registry r;
  register_builtin_blocks(r);
  load_plugin(r, kFixtures / "throwing.so");
  return r;
}

TEST(Plugins, ThrowInConstructorNamesBlockAndPlugin) {
  Registry r = throwing_registry();
  try {
    build(throwing_graph("throws_in_constructor"), {}, r);
    FAIL();
  } catch (const GraphError& e) {
    EXPECT_EQ(e.pointer(), "/blocks/bad");
    EXPECT_THAT(e.what(), testing::HasSubstr("throwing.so"));
    EXPECT_THAT(e.what(), testing::HasSubstr("deliberate failure in the constructor"));
  }
}

TEST(Plugins, ThrowWhileSteppingIsARunErrorNamingBlockPluginAndTime) {
  Registry r = throwing_registry();
  json g = throwing_graph("throws_in_step");
  g["connections"].push_back({{"from", "c.y"}, {"to", "bad.u"}});
  auto d = build(g, {}, r);
  const std::string error = run_error_of(*d);
  EXPECT_THAT(error, testing::HasSubstr("block 'bad'"));
  EXPECT_THAT(error, testing::HasSubstr("throwing.so"));
  EXPECT_THAT(error, testing::HasSubstr("deliberate failure in derivatives"));
  EXPECT_THAT(error, testing::ContainsRegex("t = 0\\.99|t = 1[^0-9]"));
}

// Something that is not a std::exception, from a plugin's ABI function, is a plugin that failed
// to load, not std::terminate.
TEST(Plugins, AbiFunctionThrowingANonStandardExceptionIsRecorded) {
  const auto file = (kFixtures / "abi_throws.so").string();
  Registry r;
  try {
    load_plugin(r, file);
    FAIL() << "loaded it";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), file +
                                         ": its blockflow_plugin_abi failed: it threw something "
                                         "that is not a std::exception");
  }
  const auto cli = run_cli("blocks --plugin-path " + kFixtures.string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.out, testing::HasSubstr("not loaded: " + file + ": " + file +
                                          ": its blockflow_plugin_abi failed"));
  EXPECT_THAT(cli.out, testing::HasSubstr("int_in_update  (throws_non_std.so)"));
}

// A factory or configure() that throws something that is not a std::exception is bad input
// (exit 2) naming the block and the plugin.
TEST(Plugins, NonStandardExceptionAtBuildNamesBlockAndPlugin) {
  Registry r;
  register_builtin_blocks(r);
  load_plugin(r, kFixtures / "throws_non_std.so");
  for (const auto& [type, what] :
       {std::pair{"int_in_constructor",
                  "block type 'int_in_constructor' (throws_non_std.so) failed to construct: it "
                  "threw something that is not a std::exception"},
        std::pair{"int_in_configure",
                  "block 'bad' (int_in_configure, throws_non_std.so) cannot be configured: it "
                  "threw something that is not a std::exception"}}) {
    SCOPED_TRACE(type);
    try {
      build(throwing_graph(type), {}, r);
      FAIL() << "built it";
    } catch (const GraphError& e) {
      EXPECT_EQ(e.pointer(), "/blocks/bad");
      EXPECT_THAT(e.what(), testing::HasSubstr(what));
    }
    TempDir dir;
    write_file(dir / "g.json", throwing_graph(type).dump());
    for (const std::string command : {"validate", "run"}) {
      const auto cli = run_cli(command + " " + (dir / "g.json").string() + " --out " +
                               (dir / "out").string() + " --plugin-path " + kFixtures.string());
      EXPECT_EQ(cli.status, 2) << command << ": " << cli.err;
      EXPECT_THAT(cli.err, testing::HasSubstr(what)) << command;
    }
  }
}

TEST(Plugins, LibraryStaysLoadedWhileItsBlocksLive) {
  std::unique_ptr<Diagram> d;
  {
    Registry r;
    register_builtin_blocks(r);
    load_plugins(r);
    d = build(graph({{"t_end", 1}, {"dt", 0.01}},
                    {{"src", {{"type", "sine"}}},
                     {"diff", {{"type", "high_gain_differentiator"}, {"params", {{"R", 10}}}}},
                     {"sink", {{"type", "memory_sink"}}}},
                    json::array({{{"from", "src.y"}, {"to", "diff.u"}},
                                 {{"from", "diff.x"}, {"to", "sink.u"}}})),
              {}, r);
  }          // the registry, and its references to the libraries, are gone
  d->run();  // runs plugin code
  EXPECT_EQ(d->recording("sink").rows(), 101u);
  d.reset();  // destroys plugin blocks, then unloads
}

TEST(Plugins, BlocksCommandMarksPluginOrigin) {
  auto r = run_cli("blocks");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("two_step_differentiator  (two_step_differentiator.so)"));
  EXPECT_THAT(r.out, testing::HasSubstr("sine  (built-in)"));
}

TEST(Plugins, PluginPathOptionAddsAFolder) {
  auto r = run_cli("blocks --plugin-path " + kFixtures.string());
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, testing::HasSubstr("throws_in_step  (throwing.so)"));
  EXPECT_THAT(r.out, testing::HasSubstr("not loaded: " + (kFixtures / "wrong_abi.so").string()));
  auto env = run_cli("blocks", "BLOCKFLOW_PLUGIN_PATH=" + kFixtures.string());
  EXPECT_THAT(env.out, testing::HasSubstr("throws_in_step  (throwing.so)"));
}

}  // namespace
}  // namespace blockflow::test
