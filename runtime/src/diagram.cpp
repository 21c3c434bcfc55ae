// The stepping loop. Per major step: outputs of every block in evaluation order, the discrete
// updates, then one solver step over the whole diagram's state vector, whose stages re-evaluate
// the outputs that the derivatives depend on at each stage time. Nothing here allocates or looks
// anything up by name.
//
// What a stage evaluates (derived once by prepare()):
//   - derivatives of every block with continuous states;
//   - outputs of the blocks those derivatives read, transitively through direct-feedthrough
//     inputs. A block whose output only feeds non-feedthrough inputs of stateless blocks (a source
//     into a delay or a sink) is not re-evaluated at stages, and neither is a block with states
//     whose outputs no derivative reads (a differentiator into a sink): nothing reads those
//     outputs before the next major step recomputes them.
//   - at the stage that repeats the major step's (t, x) (the first stage of every explicit
//     method), only those of them that have a discrete update that may change their outputs at
//     that t (Block::update_keeps_outputs), or read such a block through feedthrough inputs: the
//     others would recompute the values the major step just wrote;
//   - at a stage at the same t as the previous one (RK4's third, at the second's), only those that
//     depend on x: that have states or read such a block through feedthrough inputs.
//   - never the outputs of a block whose outputs are all states (Block::output_states): every
//     reader reads those states in place, in x_ at the major step and the first stage, in the
//     stage's own state vector at the others.
// And the major step skips the stage-evaluated outputs that do not depend on x when the last
// stage was at its t (RK4's fourth stage is at t + dt): the buffer already holds them.
// Outputs are functions of (t, x, feedthrough inputs, discrete state), and the discrete state
// changes only in update(), so the values skipped are exactly the ones already in the buffer.
// Steps run from grid point to grid point, t_k = t_start + k dt, with the step t_{k+1} - t_k, so
// a stage at "t + dt" lands exactly on t_{k+1} whenever t_{k+1} - t_k is exact (Sterbenz: t_k >=
// t_{k+1} / 2, so always for t_start >= 0). Where it is not, the times compare unequal and the
// major step evaluates everything: slower, never wrong.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "blockflow/diagram.hpp"

#include "block_arena.hpp"
#include "diagram_system.hpp"

namespace blockflow {

Diagram::~Diagram() = default;

std::size_t Diagram::index_of(const std::string& id) const {
  if (const auto it = node_index_.find(id); it != node_index_.end()) return it->second;
  std::vector<std::string> ids = schedule();
  throw Error("no block '" + id + "'" + did_you_mean(id, ids) + " (blocks: " + join(ids) + ")");
}

std::size_t Diagram::num_batches() const {
  std::size_t n = 0;
  for (const CallList* list :
       {&major_calls_, &major_rest_, &stage_program_, &first_program_, &same_t_program_})
    for (const Call& c : *list)
      n += c.run > 1;
  return n;
}

std::vector<std::string> Diagram::schedule() const {
  std::vector<std::string> ids;
  for (const auto& n : nodes_)
    ids.push_back(n.id);
  return ids;
}

Block& Diagram::block(const std::string& id) {
  return *nodes_[index_of(id)].block;
}

const Block& Diagram::block(const std::string& id) const {
  return *nodes_[index_of(id)].block;
}

const std::string& Diagram::block_type(const std::string& id) const {
  return nodes_[index_of(id)].type;
}

const Recording& Diagram::recording(const std::string& id) const {
  const Node& n = nodes_[index_of(id)];
  const Recording* r = n.block->recording();
  if (!r) throw Error("block '" + id + "' (" + n.type + ") keeps no recording in memory");
  return *r;
}

void Diagram::prepare() {
  const std::size_t n = nodes_.size();
  // Which node drives each signal element, to follow connections backwards.
  std::vector<std::size_t> owner(signals_.size());
  std::size_t n_in = 0, n_out = 0;
  for (std::size_t k = 0; k < n; ++k) {
    for (const Vec& v : nodes_[k].out)
      for (std::size_t i = 0; i < v.size(); ++i)
        owner[static_cast<std::size_t>(v.data() - signals_.data()) + i] = k;
    n_in += nodes_[k].in.size();
    n_out += nodes_[k].out.size();
  }
  auto driver = [&](const ConstVec& v) {
    return owner[static_cast<std::size_t>(v.data() - signals_.data())];
  };
  auto feedthrough = [&](std::size_t k, std::size_t p) {
    return nodes_[k].block->input_ports()[p].feedthrough;
  };
  // needed: outputs read by some derivative, directly or through feedthrough chains. A
  // derivative reads every input of its block; an output reads the block's feedthrough inputs.
  std::vector<char> needed(n, 0);
  std::vector<std::size_t> work;
  auto need = [&](const ConstVec& v) {
    const std::size_t j = driver(v);
    if (!needed[j]) {
      needed[j] = 1;
      work.push_back(j);
    }
  };
  for (std::size_t k : state_nodes_)
    for (const ConstVec& v : nodes_[k].in)
      need(v);
  while (!work.empty()) {
    const std::size_t k = work.back();
    work.pop_back();
    for (std::size_t p = 0; p < nodes_[k].in.size(); ++p)
      if (feedthrough(k, p)) need(nodes_[k].in[p]);
  }
  // changed: outputs that may differ from the major step's at the same (t, x), because the block
  // or a feedthrough ancestor updated its discrete state since (unless the block declares that
  // its update keeps its outputs at that t). Nodes are in evaluation order, in which
  // feedthrough drivers come first.
  // on_x: outputs that depend on the continuous state, directly or through feedthrough inputs.
  std::vector<char> changed(n, 0), on_x(n, 0);
  for (std::size_t k = 0; k < n; ++k) {
    changed[k] = nodes_[k].block->has_update() && !nodes_[k].block->update_keeps_outputs();
    on_x[k] = nodes_[k].nx > 0;
    for (std::size_t p = 0; p < nodes_[k].in.size(); ++p) {
      if (!feedthrough(k, p)) continue;
      const std::size_t j = driver(nodes_[k].in[p]);
      changed[k] = changed[k] || changed[j];
      on_x[k] = on_x[k] || on_x[j];
    }
  }
  // Outputs that are states (Block::output_states): their readers read the states in place, the
  // state vector of the major step (x_) or of the solver stage, which hold exactly what outputs()
  // would have written; a block with no other outputs is not called at all, and the check skips
  // the signals that only repeat states. state_of: the state each such signal element is.
  constexpr std::size_t kNone = static_cast<std::size_t>(-1);
  std::vector<std::size_t> state_of(signals_.size(), kNone);
  std::vector<char> outputs_are_states(n, 0);
  for (std::size_t k = 0; k < n; ++k) {
    const Node& node = nodes_[k];
    if (node.out.empty()) continue;
    bool all = true;
    for (std::size_t p = 0; p < node.out.size(); ++p) {
      const auto first = node.block->output_states(p);
      all = all && first.has_value();
      if (!first) continue;
      const auto at = static_cast<std::size_t>(node.out[p].data() - signals_.data());
      for (std::size_t i = 0; i < node.out[p].size(); ++i)
        state_of[at + i] = node.x_offset + *first + i;
    }
    outputs_are_states[k] = all;
  }
  // What the check reads: the states, then the runs of signals that are not copies of states, as
  // pairs of adjacent values. A run's odd one out is paired with its neighbour in the same
  // vector, which is a state copy (finite when the states are: written from them at the major
  // step, or never) or another checked value; only a vector of one value is read alone.
  check_pairs_.clear();
  check_singles_.clear();
  auto add_run = [this](const std::vector<double>& v, std::size_t i, std::size_t j) {
    for (; i + 1 < j; i += 2)
      check_pairs_.push_back(v.data() + i);
    if (i == j) return;
    if (i + 1 < v.size()) {
      check_pairs_.push_back(v.data() + i);
    } else if (i > 0) {
      check_pairs_.push_back(v.data() + i - 1);
    } else {
      check_singles_.push_back(v.data() + i);
    }
  };
  add_run(x_, 0, x_.size());
  for (std::size_t i = 0; i < signals_.size();) {
    std::size_t j = i;
    while (j < signals_.size() && state_of[j] == kNone)
      ++j;
    add_run(signals_, i, j);
    i = j + 1;
  }
  // Two sets of input views: at the major step (and the first stage, which is at x_), reads of
  // states point into x_; at the other stages into the stage's state vector, whose place is
  // known only when the solver calls (stage_base_, rebound by the system when it moves).
  in_views_.clear();
  stage_in_views_.clear();
  stage_reads_.clear();
  out_views_.clear();
  in_views_.reserve(n_in);
  stage_in_views_.reserve(n_in);
  out_views_.reserve(n_out);
  stage_base_ = x_.data();
  std::vector<Call> calls(n), stage_calls(n);
  for (std::size_t k = 0; k < n; ++k) {
    Node& node = nodes_[k];
    Call& c = calls[k];
    c.block = node.block.get();
    c.fn = c.block->call_function(false, false);
    c.in = in_views_.data() + in_views_.size();
    c.out = out_views_.data() + out_views_.size();
    c.n_in = static_cast<std::uint32_t>(node.in.size());
    c.n_out = static_cast<std::uint32_t>(node.out.size());
    c.x_offset = static_cast<std::uint32_t>(node.x_offset);
    c.nx = static_cast<std::uint32_t>(node.nx);
    c.node = static_cast<std::uint32_t>(k);
    stage_calls[k] = c;
    stage_calls[k].in = stage_in_views_.data() + stage_in_views_.size();
    for (const ConstVec& v : node.in) {
      const std::size_t s = state_of[static_cast<std::size_t>(v.data() - signals_.data())];
      if (s == kNone) {
        in_views_.push_back(v);
        stage_in_views_.push_back(v);
        continue;
      }
      stage_reads_.push_back({stage_in_views_.size(), s});
      in_views_.emplace_back(x_.data() + s, v.size());
      stage_in_views_.emplace_back(stage_base_ + s, v.size());
    }
    out_views_.insert(out_views_.end(), node.out.begin(), node.out.end());
  }
  major_calls_.clear();
  major_rest_.clear();
  stage_program_.clear();
  first_program_.clear();
  same_t_program_.clear();
  update_calls_.clear();
  for (std::size_t k : output_nodes_) {
    if (outputs_are_states[k]) continue;  // read in place everywhere
    major_calls_.push_back(calls[k]);
    if (!needed[k] || on_x[k]) major_rest_.push_back(calls[k]);
    if (needed[k]) stage_program_.push_back(stage_calls[k]);
    if (needed[k] && changed[k]) first_program_.push_back(calls[k]);
    if (needed[k] && on_x[k]) same_t_program_.push_back(stage_calls[k]);
  }
  // Every stage ends with the derivatives, which read the outputs evaluated before them.
  const std::size_t outputs_in[] = {stage_program_.size(), first_program_.size(),
                                    same_t_program_.size()};
  for (std::size_t k : state_nodes_) {
    for (auto [program, c] :
         {std::pair{&stage_program_, stage_calls[k]}, std::pair{&first_program_, calls[k]},
          std::pair{&same_t_program_, stage_calls[k]}}) {
      c.fn = c.block->call_function(true, false);
      program->push_back(c);
    }
  }
  for (std::size_t k : update_nodes_)
    update_calls_.push_back(calls[k]);
  // Runs of two or more consecutive calls of one kind to blocks of one type (make_block) are made
  // as one batch call.
  mark_batches(major_calls_, major_calls_.size());
  mark_batches(major_rest_, major_rest_.size());
  mark_batches(stage_program_, outputs_in[0]);
  mark_batches(first_program_, outputs_in[1]);
  mark_batches(same_t_program_, outputs_in[2]);
  prepared_ = true;
}

void Diagram::rebind_stage_reads(const double* x) {
  stage_base_ = x;
  for (const StageRead& r : stage_reads_)
    stage_in_views_[r.view] = ConstVec(x + r.state, stage_in_views_[r.view].size());
}

void Diagram::mark_batches(std::vector<Call>& calls, std::size_t outputs) {
  // One batch function: one block type (each has its own functions, so two plugins' classes
  // of one name never batch together), and one kind of call.
  auto batch_function = [&](std::size_t i) {
    return calls[i].block->call_function(/*derivatives=*/i >= outputs, true);
  };
  for (std::size_t i = 0; i < calls.size();) {
    std::size_t j = i + 1;
    const std::size_t kind_end = i < outputs ? outputs : calls.size();  // no batch spans both
    if (const CallFunction batch = batch_function(i)) {
      while (j < kind_end && j - i < UINT32_MAX && batch_function(j) == batch)
        ++j;
      if (j - i > 1) calls[i].fn = batch;
    }
    calls[i].run = static_cast<std::uint32_t>(j - i);
    i = j;
  }
}

namespace {

/// Whether every value that the check reads is finite. A double is NaN or infinite exactly when
/// its exponent bits are all ones; adding one to the masked exponent then carries into the sign
/// bit. Integer operations only, two values at a time in one 128-bit word (GCC's and Clang's
/// vector types), every pair folded into that word and tested once at the end. One flat list of
/// pairs (prepare()): the ranges are short (a few states, a few signals), where a loop per range
/// spends more on its set-up and remainder than on the values. In this file, so that it inlines
/// into the major step.
bool all_finite(const std::vector<const double*>& pairs,
                const std::vector<const double*>& singles) {
  using Pair = std::uint64_t __attribute__((vector_size(16)));
  constexpr std::uint64_t kExponent = 0x7ff0000000000000, kOne = 0x0010000000000000;
  constexpr Pair kExponents = {kExponent, kExponent}, kOnes = {kOne, kOne};
  Pair acc = {0, 0};
  for (const double* p : pairs) {
    Pair w;
    std::memcpy(&w, p, sizeof w);
    acc |= (w & kExponents) + kOnes;
  }
  for (const double* p : singles)
    acc |= (Pair{std::bit_cast<std::uint64_t>(*p), 0} & kExponents) + kOnes;
  return ((acc[0] | acc[1]) >> 63) == 0;
}

/// A divergence found by the diagram itself, which names the block: reported as it is.
class Divergence : public RunError {
 public:
  using RunError::RunError;
};

}  // namespace

void Diagram::major_step(double t) {
  const double* x = x_.data();
  run_calls(fresh_valid_ && t == fresh_t_ ? major_rest_ : major_calls_, t, x, nullptr);
  if (!all_finite(check_pairs_, check_singles_)) [[unlikely]]
    report_non_finite(t);
  const Call* c = update_calls_.data();
  try {
    for (const Call* const end = c + update_calls_.size(); c != end; ++c)
      c->block->update(t, ConstVec(x + c->x_offset, c->nx), Inputs(c->in, c->n_in));
  } catch (...) {
    current_ = c->node;
    throw;
  }
  major_t_ = t;
  major_fresh_ = true;
  fresh_valid_ = false;  // the updates may have changed what the outputs would be
}

void Diagram::report_non_finite(double t) const {
  for (const Node& n : nodes_) {
    for (std::size_t i = 0; i < n.nx; ++i)
      if (!std::isfinite(x_[n.x_offset + i]))
        throw Divergence("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" +
                         n.type + ") state " + std::to_string(i) + " is " +
                         Params::show(x_[n.x_offset + i]));
    for (std::size_t p = 0; p < n.out.size(); ++p)
      for (std::size_t i = 0; i < n.out[p].size(); ++i)
        if (!std::isfinite(n.out[p][i]))
          throw Divergence("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" +
                           n.type + ") output '" + n.block->output_ports()[p].name + "'[" +
                           std::to_string(i) + "] is " + Params::show(n.out[p][i]));
  }
  throw Divergence("diverged at t = " + Params::show(t));  // not reached: all_finite found one
}

RunSummary Diagram::run(const RunOptions& options) {
  RunSummary summary;
  const auto wall0 = std::chrono::steady_clock::now();
  const BuildInfo& info = info_;
  DiagramSystem system(*this);
  std::int64_t k = 0;
  auto finish_all = [&](RunStatus status) {
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      try {
        if (status == RunStatus::kCompleted) current_ = i;
        nodes_[i].block->finish(status);
      } catch (...) {
        if (status == RunStatus::kCompleted) throw;  // a failed run reports its first error
      }
    }
  };
  // The time a failure is reported at: the major step's, or the start of the step whose stages
  // failed.
  double failing_t = info.t_start;
  // The error for a failure of the block that ran last.
  auto failure = [&](const std::string& what) {
    const Node& n = nodes_[current_];
    return RunError("block '" + n.id + "' (" + n.type + ", " + n.origin +
                    ") failed at t = " + Params::show(failing_t) + ": " + what);
  };
  try {
    if (!prepared_) prepare();
    std::fill(x_.begin(), x_.end(), 0.0);
    std::fill(signals_.begin(), signals_.end(), 0.0);
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      Node& n = nodes_[i];
      current_ = i;
      n.block->initialize(info.t_start, Vec(x_.data() + n.x_offset, n.nx));
    }
    major_fresh_ = fresh_valid_ = false;
    major_step(info.t_start);
    summary.status = RunStatus::kCompleted;
    const DiagramStepFunction solver_step = diagram_step_function(*solver_, x_.size());
    const std::atomic<bool>* const stop = options.stop;
    const bool report_progress = options.progress && options.progress_every > 0;
    for (k = 0; k < info.steps; ++k) {
      const double t = info.t_start + static_cast<double>(k) * info.dt;
      const double t_next = info.t_start + static_cast<double>(k + 1) * info.dt;
      failing_t = t;  // the stages of the step from t
      if (!x_.empty()) solver_step(*solver_, system, x_, t, t_next - t);
      failing_t = t_next;
      major_step(t_next);
      if (stop && stop->load(std::memory_order_relaxed)) [[unlikely]] {
        summary.status = RunStatus::kInterrupted;
        ++k;
        break;
      }
      if (report_progress && (k + 1) % options.progress_every == 0)
        options.progress(t_next, static_cast<double>(k + 1) / static_cast<double>(info.steps));
    }
    finish_all(summary.status);
  } catch (const std::exception& e) {
    finish_all(RunStatus::kFailed);
    if (dynamic_cast<const Divergence*>(&e)) throw;
    throw failure(e.what());
  } catch (...) {  // a plugin's `throw 42;`: still the block's failure, not std::terminate
    finish_all(RunStatus::kFailed);
    throw failure("it threw something that is not a std::exception");
  }
  summary.steps = k;
  summary.t_final = info.t_start + static_cast<double>(k) * info.dt;
  summary.wall_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  for (const Node& n : nodes_) {
    for (auto& f : n.block->output_files())
      summary.output_files.push_back(f);
    if (json r = n.block->summary(); !r.is_null()) summary.reports.emplace_back(n.id, std::move(r));
  }
  return summary;
}

}  // namespace blockflow
