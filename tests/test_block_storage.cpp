// Where blocks live: a diagram places its blocks one after another in its own storage (so the
// stepping loop walks them like an array); blocks made outside a build come from the heap; both
// are deleted through the same BlockPtr, and over-aligned block types keep their alignment.
#include <cstdint>

#include "support.hpp"

namespace blockflow::test {
namespace {

class Aligned : public Block {
 public:
  explicit Aligned(const Params&) {}
  alignas(64) double lane[8] = {};

 protected:
  void do_outputs(double, ConstVec, Inputs, Outputs y) override { y[0][0] = lane[0]; }
};

const Registry& storage_registry() {
  static const Registry r =
      builtins_and({.name = "aligned",
                    .doc = "a block with a 64-byte aligned member",
                    .outputs = {{"y", "1", ""}},
                    .factory = [](const Params& p) { return make_block<Aligned>(p); }});
  return r;
}

std::uintptr_t address(const Block& b) {
  return reinterpret_cast<std::uintptr_t>(&b);
}

TEST(BlockStorage, ADiagramsBlocksSitOneAfterAnother) {
  json blocks = {{"src", {{"type", "sine"}}}, {"zsink", {{"type", "memory_sink"}}}};
  json conns = json::array();
  std::string prev = "src.y";
  for (int i = 0; i < 100; ++i) {
    const std::string id = "g" + std::to_string(100 + i);  // ids sort in chain order
    blocks[id] = {{"type", "gain"}, {"params", {{"k", 2}}}};
    conns.push_back({{"from", prev}, {"to", id + ".u"}});
    prev = id + ".y";
  }
  conns.push_back({{"from", prev}, {"to", "zsink.u"}});
  auto d = build(graph({{"t_end", 0.01}, {"dt", 0.001}}, blocks, conns), {}, storage_registry());
  // Built in the order of the ids: each gain right after the previous one (the storage comes in
  // 64 KiB chunks, so at most one jump).
  int jumps = 0;
  for (int i = 1; i < 100; ++i) {
    const auto a = address(d->block("g" + std::to_string(99 + i)));
    const auto b = address(d->block("g" + std::to_string(100 + i)));
    if (!(b > a && b - a < 1024)) ++jumps;
  }
  if (kBlocksInArena) {
    EXPECT_LE(jumps, 1);
  }
  d->run();  // and they run
  const Recording& r = d->recording("zsink");
  EXPECT_DOUBLE_EQ(r.at(r.rows() - 1, 1), std::sin(0.01) * std::pow(2.0, 100));
}

TEST(BlockStorage, OverAlignedBlocksKeepTheirAlignment) {
  auto d = build(graph({{"t_end", 0.01}, {"dt", 0.001}},
                       {{"a", {{"type", "aligned"}}},
                        {"b", {{"type", "aligned"}}},
                        {"sink", {{"type", "memory_sink"}, {"params", {{"inputs", {"u", "v"}}}}}}},
                       json::array({{{"from", "a.y"}, {"to", "sink.u"}},
                                    {{"from", "b.y"}, {"to", "sink.v"}}})),
                 {}, storage_registry());
  for (const char* id : {"a", "b"})
    EXPECT_EQ(address(d->block(id)) % 64, 0u) << id;
  d->run();
}

TEST(BlockStorage, BlocksMadeOutsideABuildAreDeletedTheSameWay) {
  const Registry& reg = storage_registry();
  std::vector<BlockPtr> made;
  for (const char* type : {"aligned", "constant", "gain", "aligned"}) {
    BlockPtr b = reg.find(type)->make(
        Params(json::object({{"value", 1.0}, {"k", 1.0}}), "", "/blocks/x/params"));
    ASSERT_TRUE(b);
    if (std::string(type) == "aligned") {
      EXPECT_EQ(address(*b) % 64, 0u);
    }
    made.push_back(std::move(b));
  }
  made.clear();  // sanitizer builds check these deletes
}

}  // namespace
}  // namespace blockflow::test
