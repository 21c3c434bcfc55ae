// The evaluation plan: which block calls the stepping loop makes at each place of a step, derived
// once from the diagram's wiring, and the one record of which outputs are still fresh.
//
// A step from t is a major step (every output at t, the check for divergence, the discrete
// updates) and a solver step, whose stages each evaluate the outputs that the derivatives read
// and then the derivatives. Most stages need fewer calls than "everything" (evaluation_plan.cpp
// says which and why), so the plan keeps one call list per place:
//
//   major             outputs at a major step: every block with outputs (not those that are all
//                     states: their readers read the states in place)
//   major_after_stage ... when the last stage was at the major step's t (RK4's fourth)
//   stage             a stage at a new time: the outputs derivatives read, then the derivatives
//   first_stage       ... at the step's own (t, x), just after the major step
//   first_stage_reread  ... when a read of a recorded input (Block::record_input) depends on
//                     the sample the major step added
//   same_time_stage   ... at the time of the stage before it
//   updates           the discrete updates of every major step, at its end
//   periodic          the blocks' periodic updates (Block::periodic_update), made at the major
//                     steps the caller says are their hits (Timetable): before the block's
//                     outputs or after every output, as each declares; a block updated before
//                     its outputs cuts `major` in segments, the update made between two
//
// Solvers see none of this: they step a StageSystem (an OdeSystem), and name the places of their
// method's stages where they know them (StageAt), which only chooses the list. A new solver is
// written against StageSystem alone.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

/// One block as the plan sees it: its ports' views into the diagram's signal buffer, and its
/// states' place in the diagram's state vector. In evaluation order.
struct PlanNode {
  Block* block = nullptr;
  std::span<const ConstVec> in;
  std::span<const Vec> out;
  std::size_t x_offset = 0, nx = 0;
};

/// Where a solver stage is. A solver that knows its method's stages names them (the stage times
/// are fixed by its tableau, and an explicit method's first stage is at the step's own t and x);
/// otherwise the plan finds out from t and x.
enum class StageAt : unsigned char {
  kUnknown,
  kStepStart,  ///< the step's own t and x, just after the major step at that t
  kNewTime,    ///< a stage state at a time no earlier stage of the step had
  kSameTime,   ///< a stage state at the time of the stage before it
};

/// A run of values that the check for divergence reads as `pairs` pairs from `first` on.
struct CheckRange {
  const double* first;
  std::size_t pairs;
};
/// The shortest run of values that the check reads as a range rather than pair by pair.
inline constexpr std::size_t kLongCheckRun = 16;

class EvaluationPlan {
 public:
  using CallList = std::vector<BlockCall>;

  /// Derives the plan for `nodes` (in evaluation order), whose output views lie in `signals` and
  /// whose states lie in `x`, the state vector that the major steps read.
  EvaluationPlan(std::span<const PlanNode> nodes, std::span<double> signals, std::span<double> x);
  EvaluationPlan(const EvaluationPlan&) = delete;
  EvaluationPlan& operator=(const EvaluationPlan&) = delete;

  /// One periodic update, in evaluation order (the index is what `due` lists name).
  struct Periodic {
    BlockCall call;
    PeriodicUpdate update;
    std::size_t cut = 0;  ///< before_outputs: the segment of `major` that the block's call starts
    /// samples_only: the outputs its inputs read, in evaluation order, and whether they depend
    /// on the states.
    CallList sample_calls;
    bool sample_reads_states = false;
  };
  const std::vector<Periodic>& periodic() const { return periodic_; }

  /// At the start of a run: nothing is fresh, the recorded inputs' histories are empty.
  void restart();
  /// The major step at t: the outputs, then, when every value that the check reads is finite,
  /// the discrete updates: every major step's, and the periodic updates of `due` (indices into
  /// periodic(), ascending), those that run before their block's outputs in place. Returns
  /// false, with no update after the outputs made, when one is not.
  bool major_step(double t, std::span<const std::uint32_t> due = {});
  /// At a time t between major steps, with x() holding the state there (the solver's dense
  /// output) when sample_reads_states(due): the outputs that the updates of `due` read (of one
  /// block; of several, every output), then those updates, which only read the diagram
  /// (PeriodicUpdate::samples_only). The next major step evaluates everything again.
  void sample(double t, std::span<const std::uint32_t> due);
  /// Whether sample(t, due) reads the states (else x() may hold any state).
  bool sample_reads_states(std::span<const std::uint32_t> due) const;
  /// Whether the last major step changed what a stage at its (t, x) computes, from the outputs
  /// of the last stage: an update ran, or a new sample of a recorded input is read. When not, a
  /// solver whose last stage was at that (t, x) may keep its derivatives (first same as last).
  bool major_changed() const { return major_changed_; }
  /// One solver stage: dx = f(x, t) of the diagram, `at` a place the caller knows or kUnknown.
  [[gnu::always_inline]] inline void stage(StageAt at, const double* x, double* dx, double t);
  /// A stage has run since the major step, the last one at `t` (a solver that names the places
  /// of its stages calls this after the last one).
  [[gnu::always_inline]] void stages_done(double t) {
    major_fresh_ = false;
    fresh_valid_ = true;
    fresh_t_ = t;
  }

  /// The node (index in evaluation order) of the call that threw last.
  std::size_t failing_node() const { return current_; }
  /// Runs of consecutive like blocks made as one call, summed over the call lists.
  std::size_t num_batches() const;

 private:
  /// Makes the calls of `list` in order; derivatives go to dx.
  [[gnu::always_inline]] inline void run(const CallList& list, double t, const double* x,
                                         double* dx);
  /// Points the stage views that read states at the stage state vector `x`.
  void rebind_stage_reads(const double* x);

  const double* x_;  // the major steps' state vector
  // The calls' port views, every node's in evaluation order. Where a view reads states (an
  // output that is states), in_views_ point into x_ (the major step, the first stage), and
  // stage_in_views_ into the stage's state vector at stage_base_ (rebound when it moves).
  std::vector<ConstVec> in_views_, stage_in_views_;
  std::vector<Vec> out_views_;
  struct StageRead {
    std::size_t view, state;  // stage_in_views_[view] starts at state `state`
  };
  std::vector<StageRead> stage_reads_;
  const double* stage_base_ = nullptr;

  /// Makes the periodic update `p` (its block's update()).
  void update(const Periodic& p, double t);

  CallList major_, major_after_stage_, stage_, first_stage_, first_stage_reread_, same_time_stage_,
      updates_;
  std::vector<Periodic> periodic_;
  std::vector<std::size_t> major_cuts_;  // where the segments of major_ start, then its size
  bool major_changed_ = true;
  struct Recorder {
    InputHistory* history;
    const ConstVec* in;  // the recorded input's view, the major step's
    std::size_t node;    // its block's
  };
  std::vector<Recorder> recorders_;  // the recorded inputs, pushed after the updates
  bool reread_ = false;  // a read of a recorded input depends on the major step's new sample
  std::vector<CheckRange> check_ranges_;      // what the check reads: long runs of pairs,
  std::vector<const double*> check_pairs_;    // ... two values at each of these
  std::vector<const double*> check_singles_;  // ... and one at each of these
  std::size_t current_ = 0;                   // the node whose call failed

  // Freshness, kept here only. major_fresh_: no stage since the major step at major_t_.
  // fresh_valid_: the stage-evaluated outputs that do not depend on x hold their values at
  // fresh_t_ (under the current discrete state).
  double major_t_ = 0, fresh_t_ = 0;
  bool major_fresh_ = false, fresh_valid_ = false;
};

inline void EvaluationPlan::run(const CallList& list, double t, const double* x, double* dx) {
  const BlockCall* c = list.data();
  const BlockCall* const end = c + list.size();
  // The failing block is named from the call that threw, so the loop stores nothing for it.
  try {
    for (; c != end; c += c->run)
      c->fn(c, t, x, dx, current_);
  } catch (...) {
    if (c->run == 1) current_ = c->node;  // a batch sets `current_` to the call that threw
    throw;
  }
}

inline void EvaluationPlan::stage(StageAt at, const double* x, double* dx, double t) {
  if (at == StageAt::kUnknown) {
    at = major_fresh_ && x == x_ && t == major_t_ ? StageAt::kStepStart
         : fresh_valid_ && t == fresh_t_          ? StageAt::kSameTime
                                                  : StageAt::kNewTime;
    stages_done(t);
  }
  // The first stage is at x_ and reads states there; the others read the stage's states.
  const CallList* list = &stage_;
  if (at == StageAt::kStepStart) {
    list = reread_ ? &first_stage_reread_ : &first_stage_;
  } else {
    if (at == StageAt::kSameTime) list = &same_time_stage_;
    if (x != stage_base_) [[unlikely]]
      rebind_stage_reads(x);
  }
  run(*list, t, x, dx);
}

/// The diagram as the solver's ODE system: each call is one stage of the plan. The class is
/// final, so the runtime's solvers, which know they step a StageSystem, call stage() directly
/// and inline it with `at` a constant: the choice of list folds away.
class StageSystem final : public OdeSystem {
 public:
  explicit StageSystem(EvaluationPlan& plan) : plan_(plan) {}
  /// One stage, for any Solver: the plan finds out where it is from t and x.
  [[gnu::always_inline]] void operator()(const State& x, State& dxdt, double t) override {
    plan_.stage(StageAt::kUnknown, x.data(), dxdt.data(), t);
  }
  [[gnu::always_inline]] void stage(StageAt at, const State& x, State& dxdt, double t) {
    plan_.stage(at, x.data(), dxdt.data(), t);
  }
  [[gnu::always_inline]] void stages_done(double t) { plan_.stages_done(t); }
  /// One stage at a state that is not a State (a library's vector): the plan finds out where.
  void stage_at(const double* x, double* dxdt, double t) {
    plan_.stage(StageAt::kUnknown, x, dxdt, t);
  }

 private:
  EvaluationPlan& plan_;
};

/// One step of `solver` over a StageSystem. For the runtime's own solvers (make_solver) the
/// stages are inlined into the stepper instead of a virtual call each, and small systems get
/// loops of their size; any other Solver is stepped through Solver::step. The function steps
/// states of `states` values only, with `solver` until the next call for it.
using StageStepFunction = void (*)(Solver& solver, StageSystem& f, State& x, double t, double dt);
StageStepFunction stage_step_function(Solver& solver, std::size_t states);

}  // namespace blockflow
