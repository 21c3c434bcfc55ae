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
      set_output_width("y", static_cast<int>(w));
    if (const auto w = p.integer("set_second", -2, 8); w != -1)
      set_output_width(p.string("second_name"), static_cast<int>(w));
    if (p.boolean("feedthrough_off")) set_feedthrough("b", false);
    if (p.boolean("declare_own_input")) declare_input("mine");
  }
};

BlockType configurable(std::string first_width) {
  return {
      .name = "configurable",
      .doc = "test block",
      .params = {{"set_width", -1, "set_output_width(\"y\", this) unless -1"},
                 {"set_second", -1, "set_output_width(second_name, this) unless -1"},
                 {"second_name", "z", "the port that set_second sets"},
                 {"n", 3, "a width for the rule \"n\"", false, ParamType::kInteger, closed(0, 8)},
                 {"list", json::array({1, 2}), "a width for the rule \"len(list)\""},
                 {"feedthrough_off", false, "set_feedthrough(\"b\", false)"},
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
  // A type with variable inputs cannot set one of its declaration's.
  EXPECT_THAT(error_of(variable, {{"feedthrough_off", true}}),
              testing::HasSubstr("sets input 'b', but its inputs come from parameter "
                                 "'declare_own_input'"));
}

TEST(BlockPorts, APortSetByANameNotDeclaredIsRefused) {
  EXPECT_THAT(error_of(configurable("1"), {{"set_second", 2}, {"second_name", "w"}}),
              testing::HasSubstr("block type 'configurable' (built-in) sets output 'w', which it "
                                 "does not declare (outputs: y, z)"));
}

TEST(BlockPorts, ARuleNamingAnIntegerParameterOrALengthIsAppliedByTheRuntime) {
  EXPECT_EQ(make(configurable("n"))->output_ports()[0].width, 3);
  EXPECT_EQ(make(configurable("n"), {{"n", 7}})->output_ports()[0].width, 7);
  EXPECT_EQ(make(configurable("len(list)"))->output_ports()[0].width, 2);
  EXPECT_EQ(make(configurable("len(list)"), {{"list", 5}})->output_ports()[0].width, 1);
  // A count of 0 is no width (0 would read as "inherited"): the rule stays the block's.
  EXPECT_THAT(error_of(configurable("n"), {{"n", 0}}),
              testing::HasSubstr("a rule for the block to apply"));
  // A parameter of another type is no width: the rule stays the block's.
  EXPECT_THAT(error_of(configurable("second_name"), {}),
              testing::HasSubstr("a rule for the block to apply"));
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
    record_input("u", history_);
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

/// A type with one parameter of each kind, to see what the declarations check.
BlockType typed() {
  return {.name = "typed",
          .doc = "test block",
          .params = {param::number("tau", 1.0, "s", kPositive),
                     param::numbers("k", 1.0, "gains", kNonNegative),
                     param::integer("order", 2, "stages", 1, 8),
                     param::choice("mode", "a", "mode", {"a", "b"}),
                     param::boolean("on", true, "switch"),
                     param::strings("names", json::array({"u"}), "names"),
                     param::number("limit", param::kOptional, "largest |y|", closed(0, 1))},
          .inputs = {},
          .outputs = {},
          .factory = [](const Params&) { return make_block<Block>(); }};
}

std::string param_error(json params) {
  try {
    make(typed(), std::move(params));
  } catch (const GraphError& e) {
    return e.pointer() + ": " + e.message();
  }
  return "no error";
}

TEST(ParamDeclarations, AreCheckedBeforeTheBlockIsMade) {
  EXPECT_EQ(param_error(json::object()), "no error");
  EXPECT_EQ(param_error({{"tau", -1}}), "/blocks/b/params/tau: must be > 0, got -1");
  EXPECT_EQ(param_error({{"tau", "x"}}), "/blocks/b/params/tau: must be a number, got \"x\"");
  EXPECT_EQ(param_error({{"k", {1, -2}}}), "/blocks/b/params/k/1: must be >= 0, got -2");
  EXPECT_EQ(param_error({{"k", -2}}), "/blocks/b/params/k: must be >= 0, got -2");
  EXPECT_EQ(param_error({{"order", 9}}), "/blocks/b/params/order: must be in [1, 8], got 9");
  EXPECT_EQ(param_error({{"order", 1.5}}), "/blocks/b/params/order: must be an integer, got 1.5");
  EXPECT_THAT(param_error({{"mode", "c"}}),
              testing::StartsWith("/blocks/b/params/mode: must be one of a, b, got 'c'"));
  EXPECT_EQ(param_error({{"on", 1}}), "/blocks/b/params/on: must be true or false, got 1");
  EXPECT_EQ(param_error({{"names", {"u", 2}}}),
            "/blocks/b/params/names/1: must be a string, got 2");
  EXPECT_EQ(param_error({{"limit", 2}}), "/blocks/b/params/limit: must be in [0, 1], got 2");
  EXPECT_EQ(param_error({{"limit", 0.5}}), "no error");
}

TEST(ParamDeclarations, SayTheirTypeAndLimits) {
  std::vector<std::string> texts;
  for (const ParamSpec& p : typed().params)
    texts.push_back(p.type_text());
  EXPECT_THAT(texts, testing::ElementsAre("number > 0", "number or array of numbers, each >= 0",
                                          "integer in [1, 8]", "'a' or 'b'", "true or false",
                                          "array of strings", "number in [0, 1]"));
  EXPECT_TRUE(typed().params.back().optional);
  EXPECT_EQ((Limits{.hi = 1, .hi_open = true}).text(), "< 1");
  EXPECT_EQ((Limits{.lo = 0, .hi = 1, .lo_open = true}).text(), "in (0, 1]");
}

TEST(ParamDeclarations, EveryShippedParameterIsTypedOrItsBlockChecksItsShape) {
  // The parameters that take more than one shape (a number or an object, a number or a string)
  // are checked by their blocks; every other parameter of every shipped type declares its type.
  const std::set<std::string> shaped = {"polynomial.coefficients",
                                        "product.inputs",
                                        "select.indices",
                                        "high_gain_differentiator.R",
                                        "two_step_differentiator.R",
                                        "two_step_differentiator.delta_g",
                                        "taylor_shift.delta"};
  std::set<std::string> untyped;
  for (const auto& [name, type] : with_plugins().types())
    for (const ParamSpec& p : type.params)
      if (p.type == ParamType::kAny) untyped.insert(name + "." + p.name);
  EXPECT_EQ(untyped, shaped);
}

TEST(BlockCapabilities, AreInterfacesOfTheirOwnFoundInBuiltinsAndPlugins) {
  // A built-in filter, a plugin's differentiator and reporter, a sink and a block with none.
  auto d = build(graph({{"t_end", 0.01}, {"dt", 0.01}},
                       {{"src", {{"type", "sine"}}},
                        {"f", {{"type", "lowpass"}, {"params", {{"tau", 0.1}}}}},
                        {"g", {{"type", "gain"}}},
                        {"diff",
                         {{"type", "two_step_differentiator"},
                          {"params", {{"delta", 0.1}, {"delta_g", {{"group_delay_of", "f"}}}}}}},
                        {"sink", {{"type", "memory_sink"}}}},
                       {{{"from", "src.y"}, {"to", "diff.u"}},
                        {{"from", "diff.stage2"}, {"to", "g.u"}},
                        {{"from", "g.y"}, {"to", "f.u"}},
                        {{"from", "f.y"}, {"to", "sink.u"}}}),
                 {}, with_plugins());
  EXPECT_NE(capability<LinearFilter>(d->block("f")), nullptr);
  EXPECT_NE(capability<KnownModes>(d->block("f")), nullptr);
  EXPECT_EQ(capability<Sink>(d->block("f")), nullptr);
  EXPECT_NE(capability<KnownModes>(d->block("diff")), nullptr);
  EXPECT_NE(capability<Reporter>(d->block("diff")), nullptr);
  EXPECT_EQ(capability<LinearFilter>(d->block("diff")), nullptr);
  EXPECT_NE(capability<Sink>(d->block("sink")), nullptr);
  for (const char* none : {"g", "src"}) {
    EXPECT_EQ(capability<Sink>(d->block(none)), nullptr) << none;
    EXPECT_EQ(capability<Reporter>(d->block(none)), nullptr) << none;
    EXPECT_EQ(capability<LinearFilter>(d->block(none)), nullptr) << none;
    EXPECT_TRUE(eigenvalues_of(d->block(none)).empty()) << none;
  }
  // The plugin read the built-in filter's group delay through its capability: 1 tau.
  EXPECT_DOUBLE_EQ(report_of(d->block("diff"))["delta_g"].get<double>(), 0.1);
  EXPECT_EQ(recorded_columns_of(d->block("sink")).front(), "t");
}

}  // namespace
}  // namespace blockflow::test
