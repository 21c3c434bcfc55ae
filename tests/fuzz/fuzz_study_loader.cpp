// libFuzzer target for the study loader: parse a study file and check it against its graph,
// building the graph once per value as load_study does (never running it). Any input must end
// in a GraphError or a loaded study; a crash, a sanitizer report, an uncaught exception of
// another type, a hang or a large allocation is a bug. The study is read as if it were
// tests/bad_studies/fuzz.json, so that "../../graphs/paper/..." names the paper's graphs.
#include <cstddef>
#include <cstdint>
#include <string>

#include "blockflow/study.hpp"
#include "fuzz_registry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    blockflow::study::parse_study(text, BLOCKFLOW_SOURCE_DIR "/tests/bad_studies/fuzz.json",
                                  blockflow::fuzz::registry());
  } catch (const blockflow::GraphError&) {
  }
  return 0;
}
