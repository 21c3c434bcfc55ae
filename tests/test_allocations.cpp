// The stepping loop allocates nothing: a run of twice the steps makes exactly as many heap
// allocations as the shorter one, for the estimators (their discrete updates and predictions
// included) and the paper's diagram. The count is of this test binary's operator new.
#include <atomic>
#include <cstdlib>
#include <new>

#include "support.hpp"

namespace {
std::atomic<std::size_t> g_allocations{0};
}  // namespace

// The replacements pair malloc with free; GCC cannot see that they are the pair.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

void* operator new(std::size_t size) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}

namespace blockflow::test {
namespace {

/// Heap allocations of one run of `blocks` wired by `connections` over t_end.
std::size_t allocations_of_run(const json& blocks, const json& connections, double t_end) {
  auto d = build(graph({{"t_end", t_end}, {"dt", 0.01}}, blocks, connections), {}, with_plugins());
  d->run();  // a first run: whatever a run sets up once is in place
  const std::size_t before = g_allocations.load();
  d->run();
  return g_allocations.load() - before;
}

TEST(Allocations, TheCountSeesTheLibrariesAllocations) {
  // A run's summary with a report (the steady Kalman filter's gain) is made in the runtime's
  // library: the count of this binary's operator new includes it.
  const json blocks = {{"src", {{"type", "sine"}}},
                       {"kf", {{"type", "kalman_differentiator"}, {"params", {{"order", 2}}}}}};
  EXPECT_GT(allocations_of_run(blocks, json::array({{{"from", "src.y"}, {"to", "kf.u"}}}), 1), 0u);
}

TEST(Allocations, TheEstimatorsAllocateNothingPerStep) {
  const json src = {{"type", "sine"}, {"params", {{"derivatives", 2}}}};
  struct Case {
    const char* name;
    json block;
  };
  for (const Case& c : std::vector<Case>{
           {"savitzky_golay",
            {{"type", "savitzky_golay_differentiator"},
             {"params", {{"order", 3}, {"window", 15}, {"period", 0.02}}}}},
           {"kalman steady", {{"type", "kalman_differentiator"}, {"params", {{"order", 3}}}}},
           {"kalman varying",
            {{"type", "kalman_differentiator"},
             {"params", {{"order", 3}, {"steady_state", false}, {"period", 0.03}}}}},
           {"levant discrete",
            {{"type", "levant_differentiator"}, {"params", {{"order", 4}, {"period", 0.02}}}}},
           {"levant continuous",
            {{"type", "levant_differentiator"}, {"params", {{"method", "continuous"}}}}},
           {"two_step", {{"type", "two_step_differentiator"}, {"params", {{"delta", 0.1}}}}}}) {
    SCOPED_TRACE(c.name);
    const json blocks = {{"src", src},
                         {"delay", {{"type", "transport_delay"}, {"params", {{"delay", 0.1}}}}},
                         {"est", c.block},
                         {"shift", {{"type", "taylor_shift"}, {"params", {{"delta", 0.1}}}}},
                         {"int", {{"type", "integrator"}}}};
    const std::string out = c.block["type"] == "two_step_differentiator" ? "est.stage1" : "est.x";
    const json conns = json::array({{{"from", "src.y"}, {"to", "delay.u"}},
                                    {{"from", "delay.y"}, {"to", "est.u"}},
                                    {{"from", out}, {"to", "shift.u"}},
                                    {{"from", "shift.y"}, {"to", "int.u"}}});
    EXPECT_EQ(allocations_of_run(blocks, conns, 4), allocations_of_run(blocks, conns, 2));
  }
}

}  // namespace
}  // namespace blockflow::test
