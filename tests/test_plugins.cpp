// Plugin loading: discovery, the ABI check, broken libraries, throwing blocks, and the library
// staying loaded while blocks it made exist.
#include <elf.h>
#include <link.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <cstring>

#include <unistd.h>

#include "blockflow/plugin.hpp"
#include "elf_check.hpp"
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

// The plugin that docs/writing-a-plugin.md writes, a plain Block made with make_block, gets the
// runtime's direct calls: a chain of its blocks is evaluated as batches, and computes the
// closed form. Three leaky integrators in series from a unit step, each 1/(s + a) with
// a = 1/tau: x3(t) = tau^3 (1 - e^(-t/tau) (1 + t/tau + (t/tau)^2 / 2)).
TEST(Plugins, ThePlainBlockOfTheDocsIsBatched) {
  Registry r;
  register_builtin_blocks(r);
  load_plugin(r, kFixtures / "leaky_integrator.so");
  const double tau = 0.25;
  json blocks = {{"u", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                 {"sink", {{"type", "memory_sink"}}}};
  for (const char* id : {"l1", "l2", "l3"})
    blocks[id] = {{"type", "leaky_integrator"}, {"params", {{"a", 1 / tau}}}};
  auto d = build(graph({{"t_end", 2}, {"dt", 1e-3}}, blocks,
                       json::array({{{"from", "u.y"}, {"to", "l1.u"}},
                                    {{"from", "l1.y"}, {"to", "l2.u"}},
                                    {{"from", "l2.y"}, {"to", "l3.u"}},
                                    {{"from", "l3.y"}, {"to", "sink.u"}}})),
                 {}, r);
  ASSERT_NE(d->block("l1").call_function(true, true), nullptr) << "no batch function";
  EXPECT_EQ(d->block("l1").call_function(true, true), d->block("l3").call_function(true, true));
  d->run();
  EXPECT_GE(d->num_batches(), 3u) << "the chain's derivatives in each stage program";
  const Recording& rec = d->recording("sink");
  for (std::size_t i = 0; i < rec.rows(); i += 100) {
    const double s = rec.at(i, 0) / tau;
    ASSERT_NEAR(rec.at(i, 1), tau * tau * tau * (1 - std::exp(-s) * (1 + s + s * s / 2)), 1e-12)
        << "t = " << rec.at(i, 0);
  }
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

// A plugin of this ABI version built against another nlohmann-json (or standard library, or
// with another compiler family) is refused, naming both builds, in one line.
TEST(Plugins, AnotherBuildOfTheSameAbiIsRefusedNamingBoth) {
  const auto file = (kFixtures / "forged_build.so").string();
  Registry r;
  try {
    load_plugin(r, file);
    FAIL() << "loaded a plugin built against another nlohmann-json";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()),
              file + ": built with " BLOCKFLOW_DETAIL_COMPILER ", " BLOCKFLOW_DETAIL_STDLIB
                     ", nlohmann-json 2.1.1, this runtime with " BLOCKFLOW_PLUGIN_BUILD
                     "; rebuild the plugin with the runtime's compiler, standard library and "
                     "nlohmann-json");
  }
  EXPECT_TRUE(r.types().empty());
  // The test's own build is the runtime's.
  EXPECT_THAT(
      BLOCKFLOW_PLUGIN_BUILD,
      testing::HasSubstr(", nlohmann-json " + std::to_string(NLOHMANN_JSON_VERSION_MAJOR) + "."));
  const auto cli = run_cli("blocks --plugin-path " + kFixtures.string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.out, testing::HasSubstr("not loaded: " + file +
                                          ": built with " BLOCKFLOW_DETAIL_COMPILER
                                          ", " BLOCKFLOW_DETAIL_STDLIB
                                          ", nlohmann-json 2.1.1, this runtime with"));
}

// A library of this ABI version that does not say what it was built with predates the check.
TEST(Plugins, PluginWithoutBuildInfoIsRefusedAsOlder) {
  const auto file = (kFixtures / "no_build_info.so").string();
  Registry r;
  try {
    load_plugin(r, file);
    FAIL() << "loaded a plugin without blockflow_plugin_build";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()),
              file +
                  ": built for an older plugin ABI (no blockflow_plugin_build symbol); "
                  "rebuild the plugin against this blockflow");
  }
  // The project's plugins, made with BLOCKFLOW_PLUGIN, pass.
  EXPECT_TRUE(with_plugins().failed_plugins().empty());
}

// A plugin refused for a type name that was taken: a graph naming another of its types is told
// which plugin offers it and why that one is not loaded, at the block's type; unknown types
// point at the plugin path.
TEST(Plugins, TypeOfAPluginRefusedForATakenNameSaysWhy) {
  const auto file = (kFixtures / "takes_a_builtin_name.so").string();
  Registry r;
  register_builtin_blocks(r);
  load_plugins(r, {kFixtures});
  ASSERT_EQ(r.failed_plugins().count(file), 1u);
  EXPECT_EQ(r.failed_plugins().at(file), "block type 'gain' is already provided by built-in");
  EXPECT_EQ(r.find("gain")->origin, "built-in");
  EXPECT_EQ(r.find("only_in_takes_a_builtin_name"), nullptr);
  TempDir dir;
  for (const std::string type : {"only_in_takes_a_builtin_name", "not_offered_by_anyone"}) {
    SCOPED_TRACE(type);
    write_file(dir / "g.json", graph({{"t_end", 1}, {"dt", 0.1}},
                                     {{"c", {{"type", "constant"}, {"params", {{"value", 1}}}}},
                                      {"p", {{"type", type}}}},
                                     {{{"from", "c.y"}, {"to", "p.u"}}})
                                   .dump());
    for (const char* command : {"validate", "run"}) {
      const auto cli = run_cli(std::string(command) + " " + (dir / "g.json").string() + " --out " +
                               (dir / "out").string() + " --plugin-path " + kFixtures.string());
      EXPECT_EQ(cli.status, 2) << command;
      EXPECT_EQ(std::count(cli.err.begin(), cli.err.end(), '\n'), 1) << cli.err;
      if (type == "not_offered_by_anyone") {
        EXPECT_THAT(cli.err, testing::HasSubstr("/blocks/p/type: unknown block type"));
        EXPECT_THAT(cli.err,
                    testing::HasSubstr("; if it comes from a plugin, the plugin may be missing "
                                       "from the plugin path (--plugin-path DIR; `blockflow blocks "
                                       "--plugin-path DIR` lists "
                                       "what loads)"));
      } else {
        EXPECT_THAT(cli.err, testing::HasSubstr(
                                 "/blocks/p/type: block type 'only_in_takes_a_builtin_name' is "
                                 "offered by the plugin " +
                                 file +
                                 ", which was not loaded: block type 'gain' is already provided "
                                 "by built-in"));
      }
    }
  }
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
  // The reason does not name the file: the key and `blocks`' line do.
  EXPECT_THAT(r.failed_plugins().at((dir / "garbage.so").string()),
              testing::AllOf(testing::Not(testing::HasSubstr((dir / "garbage.so").string())),
                             testing::HasSubstr("not an ELF shared object")));
  EXPECT_NE(r.find("throws_in_step"), nullptr);
}

/// One bad copy of a real plugin library: its file name, its bytes and what its reason must say.
struct Corruption {
  std::string name, bytes, reason;
};

template <typename T>
void poke(std::string& bytes, std::size_t offset, T value) {
  std::memcpy(bytes.data() + offset, &value, sizeof value);
}

/// The end of the last PT_LOAD segment's bytes in the file `elf`, a well-formed library.
std::size_t end_of_last_load_segment(const std::string& elf) {
  ElfW(Ehdr) h;
  std::memcpy(&h, elf.data(), sizeof h);
  std::size_t end = 0;
  for (std::size_t i = 0; i < h.e_phnum; ++i) {
    ElfW(Phdr) ph;
    std::memcpy(&ph, elf.data() + h.e_phoff + i * sizeof ph, sizeof ph);
    if (ph.p_type == PT_LOAD) end = std::max<std::size_t>(end, ph.p_offset + ph.p_filesz);
  }
  return end;
}

/// Truncated and altered copies of a real plugin (fixtures' throwing.so), and files that are no
/// ELF at all, each with the start of the reason it must be refused for.
std::vector<Corruption> corruptions() {
  const std::string good = read_file(kFixtures / "throwing.so");
  const std::size_t n = good.size(), page = 4096;
  EXPECT_GT(n, 2 * page) << "the fixture is too small for these cases";
  std::vector<Corruption> out;
  out.push_back({"empty.so", "", "not an ELF shared object"});
  std::mt19937 rng(12345);
  std::string random(8192, '\0');
  for (char& c : random)
    c = static_cast<char>(rng());
  out.push_back({"random.so", random, "not an ELF shared object"});
  out.push_back({"magic_only.so", good.substr(0, 4), "truncated"});
  out.push_back({"header_only.so", good.substr(0, 64), "truncated"});
  out.push_back({"half.so", good.substr(0, n / 2), "truncated"});
  out.push_back({"less_a_page.so", good.substr(0, n - page), "truncated"});
  out.push_back({"less_a_byte.so", good.substr(0, n - 1), "truncated"});
  // Just short of the last loadable segment: what dlopen maps and then dies reading (SIGBUS).
  const std::size_t load_end = end_of_last_load_segment(good);
  out.push_back({"segment_short.so", good.substr(0, load_end - 1),
                 "ends at byte " + std::to_string(load_end) + ", the file has " +
                     std::to_string(load_end - 1) + " bytes"});
  std::string machine = good;
  const std::uint16_t other = elf_runtime_machine() == EM_AARCH64 ? EM_X86_64 : EM_AARCH64;
  poke(machine, offsetof(ElfW(Ehdr), e_machine), other);
  out.push_back({"machine.so", machine,
                 std::string("built for ") + (other == EM_AARCH64 ? "AArch64" : "x86-64") +
                     ", this runtime is "});
  std::string elf_class = good;
  elf_class[EI_CLASS] = sizeof(void*) == 8 ? ELFCLASS32 : ELFCLASS64;
  out.push_back({"class.so", elf_class, sizeof(void*) == 8 ? "built as 32-bit ELF" : "64-bit"});
  std::string order = good;
  order[EI_DATA] = order[EI_DATA] == ELFDATA2LSB ? ELFDATA2MSB : ELFDATA2LSB;
  out.push_back({"byte_order.so", order, "this runtime is"});
  std::string exec = good;
  poke(exec, offsetof(ElfW(Ehdr), e_type), std::uint16_t{ET_EXEC});
  out.push_back({"executable.so", exec, "not an ELF shared object: its ELF type is an executable"});
  std::string segment = good;
  {
    ElfW(Ehdr) h;
    std::memcpy(&h, segment.data(), sizeof h);
    ElfW(Phdr) ph;
    const std::size_t at = h.e_phoff + 2 * sizeof ph;  // segment 2's offset past the end
    std::memcpy(&ph, segment.data() + at, sizeof ph);
    ph.p_offset = n;
    ph.p_filesz = 1;
    std::memcpy(segment.data() + at, &ph, sizeof ph);
  }
  out.push_back({"segment_past_end.so", segment,
                 "truncated: segment 2 ends at byte " + std::to_string(n + 1) + ", the file has " +
                     std::to_string(n) + " bytes"});
  return out;
}

TEST(ElfCheck, RealLibrariesPass) {
  for (const auto& dir : {kFixtures, default_plugin_dir()})
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
      if (entry.path().extension() == ".so") {
        EXPECT_EQ(elf_shared_object_problem(entry.path()), "") << entry.path();
      }
    }
}

TEST(ElfCheck, EveryCorruptionIsFoundWithItsReason) {
  TempDir dir;
  for (const auto& c : corruptions()) {
    SCOPED_TRACE(c.name);
    write_file(dir / c.name, c.bytes);
    const std::string why = elf_shared_object_problem(dir / c.name);
    EXPECT_THAT(why, testing::HasSubstr(c.reason));
    EXPECT_EQ(why.find('\n'), std::string::npos) << "one line";
  }
  EXPECT_EQ(elf_shared_object_problem(dir.path()), "not a regular file");
  EXPECT_THAT(elf_shared_object_problem(dir / "missing.so"), testing::HasSubstr("cannot open"));
}

// A corrupt or truncated library (dlopen of which dies of SIGBUS) is a plugin that is not loaded:
// every command still works, and `blocks` names each file with its reason.
TEST(Plugins, CorruptLibrariesAreNotLoadedAndEveryCommandStillWorks) {
  TempDir dir;
  const auto cases = corruptions();
  for (const auto& c : cases)
    write_file(dir / c.name, c.bytes);
  std::filesystem::copy_file(kFixtures / "throwing.so", dir / "throwing.so");
  const auto blocks = run_cli("blocks --plugin-path " + dir.path().string());
  ASSERT_EQ(blocks.status, 0) << blocks.err;
  EXPECT_THAT(blocks.out, testing::HasSubstr("sine  (built-in)"));
  EXPECT_THAT(blocks.out,
              testing::HasSubstr("two_step_differentiator  (two_step_differentiator.so)"));
  EXPECT_THAT(blocks.out, testing::HasSubstr("throws_in_step  (throwing.so)"));
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string file = (dir / c.name).string();
    EXPECT_THAT(blocks.out, testing::HasSubstr("not loaded: " + file + ": "));
    EXPECT_THAT(blocks.out, testing::Not(testing::HasSubstr(file + ": " + file)))
        << "the line names the file once";
    const auto line = blocks.out.find("not loaded: " + file + ": ");
    if (line != std::string::npos) {
      EXPECT_THAT(blocks.out.substr(line, blocks.out.find('\n', line) - line),
                  testing::HasSubstr(c.reason));
    }
  }
  const std::string graph = (source_dir() / "graphs/examples/delayed_sine.json").string();
  const auto validate = run_cli("validate " + graph + " --plugin-path " + dir.path().string());
  EXPECT_EQ(validate.status, 0) << validate.err;
  EXPECT_THAT(validate.out, testing::HasSubstr(": ok ("));
  const auto run = run_cli("run " + graph + " --quiet --out " + (dir / "out").string() +
                           " --plugin-path " + dir.path().string());
  EXPECT_EQ(run.status, 0) << run.err;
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
  EXPECT_TRUE(r.untrusted_plugins().empty()) << "a broken plugin is not an untrusted one";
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
  EXPECT_EQ(r.failed_plugins().at(dir.path().string()),
            "'" + dir.path().string() +
                "' is writable by others (mode 0777, no sticky bit); refusing to load code below "
                "it");
  // The CLI warns about it, naming the folder, and still runs.
  auto cli =
      run_cli("run " + (source_dir() / "graphs/examples/delayed_sine.json").string() +
              " --quiet --out " + (dir / "out").string() + " --plugin-path " + dir.path().string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.err, testing::HasSubstr("warning: plugin folder " + dir.path().string()));
}

namespace fs = std::filesystem;

/// A folder `dir`/`name` of mode `mode` holding a copy of fixtures' throwing.so.
fs::path plugin_folder(const fs::path& dir, const std::string& name, fs::perms mode) {
  const fs::path p = dir / name;
  fs::create_directories(p);
  fs::copy_file(kFixtures / "throwing.so", p / "throwing.so");
  fs::permissions(p, mode);
  return p;
}

/// The reason load_plugins records for `key` ("" and a test failure when it loaded it).
std::string refusal(const fs::path& folder, const std::string& key) {
  Registry r;
  load_plugins(r, {folder});
  EXPECT_EQ(r.find("throws_in_step"), nullptr) << "loaded code from " << folder;
  auto it = r.failed_plugins().find(key);
  if (it == r.failed_plugins().end()) {
    ADD_FAILURE() << key << " is not recorded as refused";
    return "";
  }
  EXPECT_EQ(r.untrusted_plugins().count(key), 1u) << key << " is not marked untrusted";
  return it->second;
}

bool loads(const fs::path& folder) {
  Registry r;
  load_plugins(r, {folder});
  return r.find("throws_in_step") != nullptr;
}

TEST(PluginTrust, FolderWritableByItsGroupIsRefused) {
  TempDir dir;
  const auto p = plugin_folder(dir.path(), "group", fs::perms(0775));
  EXPECT_EQ(refusal(p, p.string()), "'" + p.string() +
                                        "' is writable by its group (mode 0775, no sticky bit); "
                                        "refusing to load code below it");
}

// /tmp's sticky bit stops others from replacing what is there, not from adding a library.
TEST(PluginTrust, StickyBitDoesNotExcuseTheFolderThatHoldsTheLibraries) {
  TempDir dir;
  const auto p = plugin_folder(dir.path(), "sticky", fs::perms(01777));
  EXPECT_EQ(
      refusal(p, p.string()),
      "'" + p.string() + "' is writable by others (mode 1777); refusing to load code below it");
}

TEST(PluginTrust, FolderBelowAWritableFolderIsRefused) {
  TempDir dir;
  for (const auto& [mode, who] : {std::pair{fs::perms(0777), "others (mode 0777"},
                                  std::pair{fs::perms(0770), "its group (mode 0770"}}) {
    SCOPED_TRACE(who);
    TempDir root;
    const auto open = root / "open";
    const auto p = plugin_folder(open / "deeper", "plugins", fs::perms(0755));
    fs::permissions(open, mode);
    EXPECT_EQ(refusal(p, p.string()), "'" + open.string() + "' is writable by " + who +
                                          ", no sticky bit); refusing to load code below it");
  }
  // With the sticky bit, as /tmp has, the folder above is fine.
  TempDir root;
  const auto p = plugin_folder(root / "sticky", "plugins", fs::perms(0755));
  fs::permissions(root / "sticky", fs::perms(01777));
  EXPECT_TRUE(loads(p));
}

TEST(PluginTrust, FolderOwnedByAnotherUserIsRefused) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root to give a folder to another user";
  TempDir root;
  const auto p = plugin_folder(root / "theirs", "plugins", fs::perms(0755));
  ASSERT_EQ(::chown((root / "theirs").c_str(), 12345, 12345), 0);
  EXPECT_EQ(refusal(p, p.string()), "'" + (root / "theirs").string() +
                                        "' is owned by uid 12345, neither root nor this user "
                                        "(uid 0); refusing to load code below it");
  ASSERT_EQ(::chown((root / "theirs").c_str(), 0, 0), 0);
  EXPECT_TRUE(loads(p));
  ASSERT_EQ(::chown(p.c_str(), 12345, 12345), 0);  // the plugin folder itself
  EXPECT_THAT(refusal(p, p.string()),
              testing::HasSubstr("'" + p.string() + "' is owned by uid 12345"));
  ASSERT_EQ(::chown(p.c_str(), 0, 0), 0);
  ASSERT_EQ(::chown((p / "throwing.so").c_str(), 12345, 12345), 0);  // the library
  EXPECT_THAT(refusal(p, (p / "throwing.so").string()),
              testing::HasSubstr("the library is owned by uid 12345"));
}

TEST(PluginTrust, LibraryWritableByOthersOrItsGroupIsRefused) {
  for (const auto& [mode, who] : {std::pair{fs::perms(0666), "others (mode 0666)"},
                                  std::pair{fs::perms(0775), "its group (mode 0775)"}}) {
    SCOPED_TRACE(who);
    TempDir root;
    const auto p = plugin_folder(root.path(), "plugins", fs::perms(0755));
    const auto lib = p / "throwing.so";
    fs::permissions(lib, mode);
    EXPECT_EQ(refusal(p, lib.string()),
              "the library is writable by " + std::string(who) + "; refusing to load it");
    // load_plugin refuses it too.
    Registry r;
    EXPECT_THROW(load_plugin(r, lib), Error);
    EXPECT_TRUE(r.types().empty());
  }
}

// The CLI warns about a refused library on every command, as it does about a refused folder.
TEST(PluginTrust, CliWarnsAboutARefusedLibraryAndGoesOn) {
  TempDir root;
  const auto p = plugin_folder(root.path(), "plugins", fs::perms(0755));
  const auto lib = p / "throwing.so";
  fs::permissions(lib, fs::perms(0666));
  const std::string sine = (source_dir() / "graphs/examples/delayed_sine.json").string();
  const std::string warning = "blockflow: warning: plugin not loaded: " + lib.string() +
                              ": the library is writable by others (mode 0666); refusing to "
                              "load it\n";
  for (const auto& [args, env] : {std::pair<std::string, std::string>{
                                      "validate " + sine + " --plugin-path " + p.string(), ""},
                                  {"validate " + sine, "BLOCKFLOW_PLUGIN_PATH=" + p.string()},
                                  {"run " + sine + " --quiet --out " + (root / "out").string() +
                                       " --plugin-path " + p.string(),
                                   ""}}) {
    SCOPED_TRACE(args + " " + env);
    const auto r = run_cli(args, env);
    EXPECT_EQ(r.status, 0) << r.err;
    EXPECT_EQ(r.err, warning);
  }
  // A graph that needs a type from it is refused as bad input, pointing at the failed plugins.
  write_file(root / "g.json", graph({{"t_end", 1}, {"dt", 0.1}},
                                    {{"bad", {{"type", "throws_in_constructor"}}}}, json::array())
                                  .dump());
  const auto v = run_cli("validate " + (root / "g.json").string() + " --plugin-path " + p.string());
  EXPECT_EQ(v.status, 2);
  EXPECT_THAT(v.err, testing::HasSubstr("unknown block type 'throws_in_constructor'"));
  EXPECT_THAT(v.err, testing::HasSubstr("plugins that failed to load: 1"));
}

TEST(PluginTrust, LinkToALibraryInAnUntrustedFolderIsRefused) {
  TempDir root;
  const auto bad = plugin_folder(root.path(), "bad", fs::perms(0777));
  const auto good = root / "good";
  fs::create_directories(good);
  fs::create_symlink(bad / "throwing.so", good / "throwing.so");
  EXPECT_EQ(refusal(good, (good / "throwing.so").string()),
            "a link to '" + (bad / "throwing.so").string() + "': '" + bad.string() +
                "' is writable by others (mode 0777, no sticky bit); refusing to load it");
  // A link to a library in a folder that passes loads.
  const auto fine = plugin_folder(root.path(), "fine", fs::perms(0755));
  const auto other = root / "other";
  fs::create_directories(other);
  fs::create_symlink(fine / "throwing.so", other / "throwing.so");
  EXPECT_TRUE(loads(other));
  // A folder that is a link is judged where it leads.
  fs::create_directory_symlink(bad, root / "link_to_bad");
  EXPECT_THAT(refusal(root / "link_to_bad", (root / "link_to_bad").string()),
              testing::StartsWith("'" + bad.string() + "' is writable by others"));
  // And the CLI says so for the link it was given.
  const auto cli = run_cli("blocks --plugin-path " + good.string());
  EXPECT_EQ(cli.status, 0) << cli.err;
  EXPECT_THAT(cli.err, testing::HasSubstr("blockflow: warning: plugin not loaded: " +
                                          (good / "throwing.so").string() + ": a link to"));
  EXPECT_THAT(cli.out, testing::Not(testing::HasSubstr("throws_in_step  (throwing.so)")));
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
  EXPECT_THAT(cli.out,
              testing::HasSubstr("not loaded: " + file + ": its blockflow_plugin_abi failed"));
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
