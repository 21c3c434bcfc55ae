// libFuzzer target for the graph loader: parse, then build and validate (never run). Any input
// must end in a GraphError or a built diagram; a crash, a sanitizer report, an uncaught
// exception of another type or a large allocation is a bug.
#include <cstddef>
#include <cstdint>
#include <string>

#include "blockflow/diagram.hpp"
#include "fuzz_registry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    blockflow::GraphSpec spec = blockflow::parse_graph(text, "fuzz.json");
    auto d =
        blockflow::Diagram::build(spec, blockflow::fuzz::registry(),
                                  {.output_dir = "/nonexistent", .max_buffer_bytes = 64u << 20});
  } catch (const blockflow::GraphError&) {
  }
  return 0;
}
