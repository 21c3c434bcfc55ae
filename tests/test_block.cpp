// A block type's ports are declared once, in its registration (PortDecl): BlockType::make gives
// every block of the type those ports, with the widths and feedthrough its constructor set from
// its parameters, and refuses a block that does not agree with its declaration.
#include "support.hpp"

namespace blockflow::test {
namespace {

/// Sets what its parameters ask for: set_output_width / set_feedthrough / declare_input.
class Configurable : public Block {
 public:
  explicit Configurable(const Params& p) {
    if (const auto w = p.integer("set_width", -2, 8); w != -1)
      set_output_width(0, static_cast<int>(w));
    if (const auto w = p.integer("set_second", -2, 8); w != -1)
      set_output_width(1, static_cast<int>(w));
    if (p.boolean("feedthrough_off")) set_feedthrough(1, false);
    if (p.boolean("declare_own_input")) declare_input("mine");
  }
};

BlockType configurable(std::string first_width) {
  return {.name = "configurable",
          .doc = "test block",
          .params = {{"set_width", -1, "set_output_width(0, this) unless -1"},
                     {"set_second", -1, "set_output_width(1, this) unless -1"},
                     {"feedthrough_off", false, "set_feedthrough(1, false)"},
                     {"declare_own_input", false, "declare_input(\"mine\")"}},
          .inputs = {{"a", "2", "fixed width"},
                     {.name = "b", .width = "inherited", .doc = "", .feedthrough = true},
                     {.name = "c", .width = "as b", .doc = "", .feedthrough = false}},
          .outputs = {{"y", std::move(first_width), ""}, {"z", "1", ""}},
          .factory = [](const Params& p) { return make_block<Configurable>(p); }};
}

BlockPtr make(const BlockType& type, json params = json::object()) {
  for (const ParamSpec& s : type.params)
    if (!params.contains(s.name)) params[s.name] = s.default_value;
  return type.make(Params(params, "test.json", "/blocks/b/params"));
}

std::string error_of(const BlockType& type, json params) {
  try {
    make(type, std::move(params));
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected an Error";
  return "";
}

TEST(BlockPorts, AreTheDeclarationsWidthsAndFeedthrough) {
  const BlockPtr b = make(configurable("as a"));
  ASSERT_EQ(b->input_ports().size(), 3u);
  EXPECT_EQ(b->input_ports()[0].name, "a");
  EXPECT_EQ(b->input_ports()[0].width, 2);
  EXPECT_TRUE(b->input_ports()[0].feedthrough);
  EXPECT_EQ(b->input_ports()[1].width, kInherit);
  EXPECT_EQ(b->input_ports()[2].width, kInherit);
  EXPECT_FALSE(b->input_ports()[2].feedthrough);
  ASSERT_EQ(b->output_ports().size(), 2u);
  EXPECT_EQ(b->output_ports()[0].width, kInherit);
  EXPECT_EQ(b->output_ports()[1].name, "z");
  EXPECT_EQ(b->output_ports()[1].width, 1);
}

TEST(BlockPorts, TheConstructorSetsWhatDependsOnTheParameters) {
  const BlockPtr b = make(configurable("order"), {{"set_width", 5}, {"feedthrough_off", true}});
  EXPECT_EQ(b->output_ports()[0].width, 5);
  EXPECT_FALSE(b->input_ports()[1].feedthrough);
  // A constructor may also replace a rule the runtime knows (a fixed or an inherited width).
  EXPECT_EQ(make(configurable("3"), {{"set_width", 4}})->output_ports()[0].width, 4);
  // The last outputs may be left out.
  EXPECT_EQ(make(configurable("1"), {{"set_second", kNoPort}})->output_ports().size(), 1u);
}

TEST(BlockPorts, ARuleForTheBlockThatItDoesNotApplyIsRefused) {
  EXPECT_THAT(error_of(configurable("order"), {}),
              testing::HasSubstr("block type 'configurable' (built-in): the width of output 'y' "
                                 "is \"order\", a rule for the block to apply "
                                 "(set_output_width in its constructor), and it did not"));
}

TEST(BlockPorts, OnlyTheLastOutputsMayBeLeftOut) {
  EXPECT_THAT(error_of(configurable("1"), {{"set_width", kNoPort}}),
              testing::HasSubstr("leaves out output 'y' but not the later 'z'"));
}

TEST(BlockPorts, AnInputTheBlockDeclaresItselfNeedsVariablePorts) {
  EXPECT_THAT(error_of(configurable("1"), {{"declare_own_input", true}}),
              testing::HasSubstr("declares input 'mine' itself"));
  BlockType variable = configurable("1");
  variable.variable_ports = "declare_own_input";
  const BlockPtr b = make(variable, {{"declare_own_input", true}});
  ASSERT_EQ(b->input_ports().size(), 1u);
  EXPECT_EQ(b->input_ports()[0].name, "mine");
  // A type with variable inputs cannot set one by its place in the declaration.
  EXPECT_THAT(error_of(variable, {{"feedthrough_off", true}}),
              testing::HasSubstr("sets an input by its place, but its inputs come from parameter "
                                 "'declare_own_input'"));
}

TEST(BlockPorts, AWidthSetBeyondTheDeclarationIsRefused) {
  BlockType one_output = configurable("1");
  one_output.outputs.pop_back();
  EXPECT_THAT(error_of(one_output, {{"set_second", 2}}),
              testing::HasSubstr("sets the width of output 1, but declares 1 outputs"));
}

TEST(BlockPorts, ADisagreementIsAGraphErrorAtTheBlock) {
  const Registry reg = builtins_and(configurable("order"));
  try {
    build(
        graph({{"t_end", 0.01}, {"dt", 0.01}}, {{"b", {{"type", "configurable"}}}}, json::array()),
        {}, reg);
    ADD_FAILURE() << "expected a GraphError";
  } catch (const GraphError& e) {
    EXPECT_EQ(e.pointer(), "/blocks/b");
    EXPECT_THAT(e.what(), testing::HasSubstr("failed to construct: block type 'configurable'"));
  }
}

/// Records input u in a history of the width its parameter says (0: one never assigned).
class Recorder : public Block {
 public:
  explicit Recorder(const Params& p) : width_(p.integer("history_width", 0, 8)) {}

 protected:
  void do_configure(const Configuration&) override {
    if (width_ > 0) history_.assign(8, static_cast<std::size_t>(width_));
    record_input(0, history_);
  }

 private:
  std::int64_t width_;
  InputHistory history_;
};

TEST(BlockRecordedInputs, AHistoryThatDoesNotFitTheInputIsRefused) {
  const Registry reg =
      builtins_and({.name = "recorder",
                    .doc = "test block",
                    .params = {{"history_width", 0, "the history's width (0: not assigned)"}},
                    .inputs = {{"u", "inherited", ""}},
                    .outputs = {},
                    .factory = [](const Params& p) { return make_block<Recorder>(p); }});
  for (const int width : {0, 3}) {
    SCOPED_TRACE(width);
    try {
      build(graph({{"t_end", 0.01}, {"dt", 0.01}},
                  {{"src", {{"type", "sine"}}},
                   {"r", {{"type", "recorder"}, {"params", {{"history_width", width}}}}}},
                  {{{"from", "src.y"}, {"to", "r.u"}}}),
            {}, reg);
      ADD_FAILURE() << "expected an Error";
    } catch (const Error& e) {
      EXPECT_THAT(e.what(), testing::HasSubstr("(block 'r') records input 0 (width 1) in a "
                                               "history of width " +
                                               std::to_string(width)));
    }
  }
}

}  // namespace
}  // namespace blockflow::test
