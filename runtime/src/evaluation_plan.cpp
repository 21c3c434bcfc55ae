// Deriving the evaluation plan (evaluation_plan.hpp), one analysis of the wiring at a time, and
// the major step that runs it.
//
// What a stage evaluates:
//   - the derivatives of every block with continuous states;
//   - the outputs of the blocks those derivatives read, transitively through direct-feedthrough
//     inputs (needed_at_stages). A block whose output only feeds non-feedthrough inputs of
//     stateless blocks (a source into a delay or a sink) is not evaluated at stages, and neither
//     is a block with states whose outputs no derivative reads (a differentiator into a sink):
//     nothing reads those outputs before the next major step computes them again;
//   - at the stage that repeats the major step's (t, x) (the first stage of every explicit
//     method), only those of them that have a discrete update, or read such a block through
//     feedthrough inputs (changed_by_updates): the others would compute again the values that
//     the major step just wrote. A block whose input the runtime records (Block::record_input)
//     changes its discrete state too, by the sample the major step adds; but the history knows
//     whether any read since the last sample depended on how many samples there were
//     (InputHistory::take_read_newest), and only then does the first stage evaluate such blocks
//     and their feedthrough readers (first_stage_reread): a transport delay of a few dt or more
//     never reads the newest sample, and keeps the major step's outputs;
//   - at a stage at the same t as the previous one (RK4's third, at the second's), only those
//     that depend on x: that have states, or read such a block through feedthrough inputs
//     (depend_on_states);
//   - never the outputs of a block whose outputs are all states (Block::output_states): every
//     reader reads those states in place, in x at the major step and the first stage, in the
//     stage's own state vector at the others (StateOutputs).
// And the major step leaves out the stage-evaluated outputs that do not depend on x when the
// last stage was at its t (RK4's fourth stage is at t + dt): the buffer already holds them.
// Outputs are functions of (t, x, feedthrough inputs, discrete state), and the discrete state
// changes only in update(), so the values left out are exactly the ones already in the buffer.
// Steps run from grid point to grid point, t_k = t_start + k dt, with the step t_{k+1} - t_k, so
// a stage at "t + dt" lands exactly on t_{k+1} whenever t_{k+1} - t_k is exact (Sterbenz: t_k >=
// t_{k+1} / 2, so always for t_start >= 0). Where it is not, the times compare unequal and the
// major step evaluates everything: slower, never wrong.
#include "evaluation_plan.hpp"

#include <bit>
#include <cstdint>
#include <cstring>
#include <utility>

namespace blockflow {
namespace {

using Flags = std::vector<char>;  // one per node

/// Which node drives each signal element, to follow connections backwards.
class Drivers {
 public:
  Drivers(std::span<const PlanNode> nodes, std::span<const double> signals)
      : base_(signals.data()), owner_(signals.size()) {
    for (std::size_t k = 0; k < nodes.size(); ++k)
      for (const Vec& v : nodes[k].out)
        for (std::size_t i = 0; i < v.size(); ++i)
          owner_[at(v.data()) + i] = k;
  }
  std::size_t of(const ConstVec& v) const { return owner_[at(v.data())]; }
  std::size_t at(const double* p) const { return static_cast<std::size_t>(p - base_); }

 private:
  const double* base_;
  std::vector<std::size_t> owner_;
};

bool feedthrough(const PlanNode& node, std::size_t port) {
  return node.block->input_ports()[port].feedthrough;
}

/// The blocks whose outputs some input of the nodes `readers` picks reads, directly or through
/// feedthrough chains: such a reader reads every input of its block, an output its block's
/// feedthrough inputs.
template <class Reader>
Flags read_by(std::span<const PlanNode> nodes, const Drivers& drivers, Reader readers) {
  Flags needed(nodes.size(), 0);
  std::vector<std::size_t> work;
  auto need = [&](const ConstVec& v) {
    const std::size_t j = drivers.of(v);
    if (!needed[j]) {
      needed[j] = 1;
      work.push_back(j);
    }
  };
  for (std::size_t k = 0; k < nodes.size(); ++k)
    if (readers(k))
      for (const ConstVec& v : nodes[k].in)
        need(v);
  while (!work.empty()) {
    const std::size_t k = work.back();
    work.pop_back();
    for (std::size_t p = 0; p < nodes[k].in.size(); ++p)
      if (feedthrough(nodes[k], p)) need(nodes[k].in[p]);
  }
  return needed;
}

/// The blocks whose outputs some derivative reads (a derivative reads every input of its block).
Flags needed_at_stages(std::span<const PlanNode> nodes, const Drivers& drivers) {
  return read_by(nodes, drivers, [&](std::size_t k) { return nodes[k].nx > 0; });
}

/// The blocks for which `own` holds, or for a feedthrough driver. Nodes are in evaluation
/// order, in which feedthrough drivers come first.
template <class Own>
Flags through_feedthrough(std::span<const PlanNode> nodes, const Drivers& drivers, Own own) {
  Flags flags(nodes.size(), 0);
  for (std::size_t k = 0; k < nodes.size(); ++k) {
    flags[k] = own(nodes[k]);
    for (std::size_t p = 0; p < nodes[k].in.size() && !flags[k]; ++p)
      flags[k] = feedthrough(nodes[k], p) && flags[drivers.of(nodes[k].in[p])];
  }
  return flags;
}

/// The blocks whose outputs may differ from the major step's at the same (t, x): the block or a
/// feedthrough driver updated its discrete state since; with `recorded`, also by a sample of a
/// recorded input.
Flags changed_by_updates(std::span<const PlanNode> nodes, const Drivers& drivers, bool recorded) {
  return through_feedthrough(nodes, drivers, [recorded](const PlanNode& node) {
    return node.block->has_update() || (recorded && !node.block->recorded_inputs().empty());
  });
}

/// The blocks whose outputs depend on the continuous state, directly or through feedthrough.
Flags depend_on_states(std::span<const PlanNode> nodes, const Drivers& drivers) {
  return through_feedthrough(nodes, drivers, [](const PlanNode& node) { return node.nx > 0; });
}

/// Outputs that are states (Block::output_states): their readers read the states in place, the
/// state vector of the major step or of the solver stage, which hold exactly what outputs()
/// would have written; a block with no other outputs is not called at all, and the check leaves
/// out the signals that only repeat states.
struct StateOutputs {
  static constexpr std::size_t kNone = static_cast<std::size_t>(-1);
  std::vector<std::size_t> state_of;  // per signal element: the state it is, or kNone
  Flags all_states;                   // per node: has outputs, all of them states

  StateOutputs(std::span<const PlanNode> nodes, const Drivers& drivers, std::size_t n_signals)
      : state_of(n_signals, kNone), all_states(nodes.size(), 0) {
    for (std::size_t k = 0; k < nodes.size(); ++k) {
      const PlanNode& node = nodes[k];
      bool all = !node.out.empty();
      for (std::size_t p = 0; p < node.out.size(); ++p) {
        const auto first = node.block->output_states(p);
        all = all && first.has_value();
        if (!first) continue;
        const std::size_t at = drivers.at(node.out[p].data());
        for (std::size_t i = 0; i < node.out[p].size(); ++i)
          state_of[at + i] = node.x_offset + *first + i;
      }
      all_states[k] = all;
    }
  }
};

/// What the check for divergence reads: the states, then the runs of signals that are not
/// copies of states, as pairs of adjacent values; a long run (kLongCheckRun values or more: a
/// diagram of many states) as a range of pairs, which the check walks without a pointer a pair.
/// A run's odd one out is paired with its neighbour in the same vector, which is a state copy
/// (finite when the states are: written from them at the major step, or never) or another
/// checked value; only a vector of one value is read alone.
void plan_check(std::span<const double> x, std::span<const double> signals,
                const StateOutputs& states, std::vector<CheckRange>& ranges,
                std::vector<const double*>& pairs, std::vector<const double*>& singles) {
  auto add_run = [&](std::span<const double> v, std::size_t i, std::size_t j) {
    if (j - i >= kLongCheckRun) {
      const std::size_t n = (j - i) / 2;
      ranges.push_back({v.data() + i, n});
      i += 2 * n;
    }
    for (; i + 1 < j; i += 2)
      pairs.push_back(v.data() + i);
    if (i == j) return;
    if (i + 1 < v.size()) {
      pairs.push_back(v.data() + i);
    } else if (i > 0) {
      pairs.push_back(v.data() + i - 1);
    } else {
      singles.push_back(v.data() + i);
    }
  };
  add_run(x, 0, x.size());
  for (std::size_t i = 0; i < signals.size();) {
    std::size_t j = i;
    while (j < signals.size() && states.state_of[j] == StateOutputs::kNone)
      ++j;
    add_run(signals, i, j);
    i = j + 1;
  }
}

/// Sets each call's `run`, how many calls from it on are made as one batch, and a batch's
/// first call's `fn` to the batch function: runs of two or more consecutive calls of one kind
/// to blocks of one type (make_block). The first `outputs` calls are outputs() calls, the rest
/// derivatives() calls.
void mark_batches(std::span<BlockCall> calls, std::size_t outputs) {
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

/// Whether every value that the check reads is finite. A double is NaN or infinite exactly when
/// its exponent bits are all ones; adding one to the masked exponent then carries into the sign
/// bit. Integer operations only, two values at a time in one 128-bit word (GCC's and Clang's
/// vector types), every pair folded into that word and tested once at the end. Short runs (a
/// few states, a few signals) as one flat list of pairs, where a loop per run would spend more
/// on its set-up and remainder than on the values; long ones as ranges.
bool all_finite(const std::vector<CheckRange>& ranges, const std::vector<const double*>& pairs,
                const std::vector<const double*>& singles) {
  using Pair = std::uint64_t __attribute__((vector_size(16)));
  constexpr std::uint64_t kExponent = 0x7ff0000000000000, kOne = 0x0010000000000000;
  constexpr Pair kExponents = {kExponent, kExponent}, kOnes = {kOne, kOne};
  Pair acc = {0, 0};
  for (const CheckRange& r : ranges)
    for (std::size_t k = 0; k < r.pairs; ++k) {
      Pair w;
      std::memcpy(&w, r.first + 2 * k, sizeof w);
      acc |= (w & kExponents) + kOnes;
    }
  for (const double* p : pairs) {
    Pair w;
    std::memcpy(&w, p, sizeof w);
    acc |= (w & kExponents) + kOnes;
  }
  for (const double* p : singles)
    acc |= (Pair{std::bit_cast<std::uint64_t>(*p), 0} & kExponents) + kOnes;
  return ((acc[0] | acc[1]) >> 63) == 0;
}

}  // namespace

EvaluationPlan::EvaluationPlan(std::span<const PlanNode> nodes, std::span<double> signals,
                               std::span<double> x)
    : x_(x.data()), stage_base_(x.data()) {
  const std::size_t n = nodes.size();
  const Drivers drivers(nodes, signals);
  const Flags needed = needed_at_stages(nodes, drivers);
  const Flags changed = changed_by_updates(nodes, drivers, false);
  const Flags changed_or_recorded = changed_by_updates(nodes, drivers, true);
  const Flags on_x = depend_on_states(nodes, drivers);
  const StateOutputs states(nodes, drivers, signals.size());
  plan_check(x, signals, states, check_ranges_, check_pairs_, check_singles_);

  // Every node's calls, at the major step (reading states in x) and at the stages after the
  // first (reading states in the stage's vector).
  std::size_t n_in = 0, n_out = 0;
  for (const PlanNode& node : nodes) {
    n_in += node.in.size();
    n_out += node.out.size();
  }
  in_views_.reserve(n_in);  // the calls point into these: no reallocation from here on
  stage_in_views_.reserve(n_in);
  out_views_.reserve(n_out);
  std::vector<BlockCall> calls(n), stage_calls(n);
  for (std::size_t k = 0; k < n; ++k) {
    const PlanNode& node = nodes[k];
    BlockCall& c = calls[k];
    c.block = node.block;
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
      const std::size_t s = states.state_of[drivers.at(v.data())];
      if (s == StateOutputs::kNone) {
        in_views_.push_back(v);
        stage_in_views_.push_back(v);
        continue;
      }
      stage_reads_.push_back({stage_in_views_.size(), s});
      in_views_.emplace_back(x_ + s, v.size());
      stage_in_views_.emplace_back(stage_base_ + s, v.size());
    }
    out_views_.insert(out_views_.end(), node.out.begin(), node.out.end());
  }

  for (std::size_t k = 0; k < n; ++k) {
    if (nodes[k].out.empty() || states.all_states[k]) continue;  // nothing to call
    major_.push_back(calls[k]);
    if (!needed[k] || on_x[k]) major_after_stage_.push_back(calls[k]);
    if (needed[k]) stage_.push_back(stage_calls[k]);
    if (needed[k] && changed[k]) first_stage_.push_back(calls[k]);
    if (needed[k] && changed_or_recorded[k]) first_stage_reread_.push_back(calls[k]);
    if (needed[k] && on_x[k]) same_time_stage_.push_back(stage_calls[k]);
  }
  // Every stage ends with the derivatives, which read the outputs evaluated before them.
  const std::size_t outputs_in[] = {stage_.size(), first_stage_.size(), first_stage_reread_.size(),
                                    same_time_stage_.size()};
  for (std::size_t k = 0; k < n; ++k) {
    if (nodes[k].nx == 0) continue;
    for (auto [list, c] : {std::pair{&stage_, stage_calls[k]}, std::pair{&first_stage_, calls[k]},
                           std::pair{&first_stage_reread_, calls[k]},
                           std::pair{&same_time_stage_, stage_calls[k]}}) {
      c.fn = c.block->call_function(true, false);
      list->push_back(c);
    }
  }
  for (std::size_t k = 0; k < n; ++k) {
    const Block& b = *nodes[k].block;
    if (const auto& p = b.periodic_update()) {
      Periodic periodic{calls[k], *p, 0};
      if (p->before_outputs) {  // a segment of major_ starts at the block's call
        std::size_t at = 0;
        while (at < major_.size() && major_[at].node != k)
          ++at;
        if (at < major_.size()) {
          periodic.cut = major_cuts_.size();
          major_cuts_.push_back(at);
        } else {
          periodic.update.before_outputs = false;  // no outputs call: the same as after them
        }
      }
      if (p->samples_only) {
        // What a sample between steps evaluates: the outputs its inputs read, and no states
        // unless one of them depends on them (then the solver's dense output must be there).
        const Flags read = read_by(nodes, drivers, [k](std::size_t j) { return j == k; });
        for (std::size_t j = 0; j < n; ++j) {
          if (!read[j]) continue;
          periodic.sample_reads_states |= on_x[j] != 0;
          if (!nodes[j].out.empty() && !states.all_states[j])
            periodic.sample_calls.push_back(calls[j]);
        }
        mark_batches(periodic.sample_calls, periodic.sample_calls.size());
      }
      periodic_.push_back(std::move(periodic));
    } else if (b.has_update()) {
      updates_.push_back(calls[k]);
    }
    for (const Block::RecordedInput& r : b.recorded_inputs())
      recorders_.push_back({r.history, calls[k].in + r.port, k});
  }
  if (recorders_.empty()) first_stage_reread_.clear();  // never chosen
  // Batches do not span a cut: the update between two segments is made between their calls.
  std::vector<std::size_t> bounds = {0};
  bounds.insert(bounds.end(), major_cuts_.begin(), major_cuts_.end());
  bounds.push_back(major_.size());
  for (std::size_t i = 0; i + 1 < bounds.size(); ++i)
    mark_batches(std::span(major_).subspan(bounds[i], bounds[i + 1] - bounds[i]),
                 bounds[i + 1] - bounds[i]);
  major_cuts_.push_back(major_.size());
  mark_batches(major_after_stage_, major_after_stage_.size());
  mark_batches(stage_, outputs_in[0]);
  mark_batches(first_stage_, outputs_in[1]);
  mark_batches(first_stage_reread_, outputs_in[2]);
  mark_batches(same_time_stage_, outputs_in[3]);
}

std::size_t EvaluationPlan::num_batches() const {
  std::size_t n = 0;
  for (const CallList* list : {&major_, &major_after_stage_, &stage_, &first_stage_,
                               &first_stage_reread_, &same_time_stage_})
    for (const BlockCall& c : *list)
      n += c.run > 1;
  return n;
}

void EvaluationPlan::rebind_stage_reads(const double* x) {
  stage_base_ = x;
  for (const StageRead& r : stage_reads_)
    stage_in_views_[r.view] = ConstVec(x + r.state, stage_in_views_[r.view].size());
}

void EvaluationPlan::restart() {
  major_fresh_ = fresh_valid_ = reread_ = false;
  for (const Recorder& r : recorders_)
    r.history->clear();
}

void EvaluationPlan::update(const Periodic& p, double t) {
  const BlockCall& c = p.call;
  try {
    c.block->update(t, c.x(x_), c.inputs());
  } catch (...) {
    current_ = c.node;
    throw;
  }
}

bool EvaluationPlan::major_step(double t, std::span<const std::uint32_t> due) {
  bool before = false;
  for (const std::uint32_t i : due)
    before |= periodic_[i].update.before_outputs;
  if (!before) [[likely]] {
    run(fresh_valid_ && t == fresh_t_ ? major_after_stage_ : major_, t, x_, nullptr);
  } else {
    // Segment by segment, each update due before its block's outputs between two: the
    // outputs that follow see its result. The whole list: an update changes outputs that a
    // stage left in the buffer.
    const std::uint32_t* next = due.data();
    const std::uint32_t* const end = due.data() + due.size();
    std::size_t from = 0;
    for (std::size_t segment = 0; segment < major_cuts_.size(); ++segment) {
      const BlockCall* c = major_.data() + from;
      try {
        for (const BlockCall* const stop = major_.data() + major_cuts_[segment]; c != stop;
             c += c->run)
          c->fn(c, t, x_, nullptr, current_);
      } catch (...) {
        if (c->run == 1) current_ = c->node;
        throw;
      }
      from = major_cuts_[segment];
      while (next != end && !periodic_[*next].update.before_outputs)
        ++next;
      if (next != end && periodic_[*next].cut == segment) {
        update(periodic_[*next], t);
        ++next;
      }
    }
  }
  if (!all_finite(check_ranges_, check_pairs_, check_singles_)) [[unlikely]]
    return false;
  const BlockCall* c = updates_.data();
  try {
    for (const BlockCall* const end = c + updates_.size(); c != end; ++c)
      c->block->update(t, c->x(x_), c->inputs());
  } catch (...) {
    current_ = c->node;
    throw;
  }
  for (const std::uint32_t i : due)
    if (!periodic_[i].update.before_outputs) update(periodic_[i], t);
  // The new samples of the recorded inputs, after every output at t and every update.
  bool reread = false;
  const Recorder* r = recorders_.data();
  try {
    for (const Recorder* const end = r + recorders_.size(); r != end; ++r) {
      reread |= r->history->take_read_newest();
      r->history->push(*r->in);
    }
  } catch (...) {
    current_ = r->node;
    throw;
  }
  reread_ = reread;
  bool updated = !updates_.empty();
  for (const std::uint32_t i : due)
    updated |= !periodic_[i].update.samples_only;
  major_changed_ = reread || updated;
  major_t_ = t;
  major_fresh_ = true;
  fresh_valid_ = false;  // the updates may have changed what the outputs would be
  return true;
}

bool EvaluationPlan::sample_reads_states(std::span<const std::uint32_t> due) const {
  return due.size() != 1 || periodic_[due[0]].sample_reads_states;
}

void EvaluationPlan::sample(double t, std::span<const std::uint32_t> due) {
  // One block's sample evaluates what it reads; samples of several at once, everything.
  run(due.size() == 1 ? periodic_[due[0]].sample_calls : major_, t, x_, nullptr);
  for (const std::uint32_t i : due)
    update(periodic_[i], t);
  major_fresh_ = fresh_valid_ = false;
}

}  // namespace blockflow
