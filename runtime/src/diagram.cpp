// The stepping loop. Per major step: outputs of every block in evaluation order, the discrete
// updates, then one solver step over the whole diagram's state vector, whose stages evaluate
// again the outputs that the derivatives depend on at each stage time. Which calls each place
// makes is the evaluation plan's (evaluation_plan.hpp); the loop here runs it. Nothing here
// allocates or looks anything up by name.
#include <cmath>
#include <cstdio>

#include "blockflow/capabilities.hpp"
#include "blockflow/diagram.hpp"

#include "block_arena.hpp"
#include "evaluation_plan.hpp"
#include "timetable.hpp"
#include "variable_step.hpp"

namespace blockflow {

Diagram::Diagram() = default;
Diagram::~Diagram() = default;

std::size_t Diagram::index_of(const std::string& id) const {
  if (const auto it = node_index_.find(id); it != node_index_.end()) return it->second;
  std::vector<std::string> ids = schedule();
  throw Error("no block '" + id + "'" + did_you_mean(id, ids) + " (blocks: " + join(ids) + ")");
}

std::size_t Diagram::num_batches() const {
  return plan_->num_batches();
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
  const Recording* r = recording_of(*n.block);
  if (!r) throw Error("block '" + id + "' (" + n.type + ") keeps no recording in memory");
  return *r;
}

void Diagram::plan(const std::string& file) {
  std::vector<PlanNode> nodes;
  nodes.reserve(nodes_.size());
  for (const Node& n : nodes_)
    nodes.push_back({n.block.get(), n.in, n.out, n.x_offset, n.nx});
  // An update before the outputs reads the inputs at its time: only a direct-feedthrough input
  // is sure to be computed by then (the schedule orders by those alone).
  for (const Node& n : nodes_)
    if (const auto& p = n.block->periodic_update(); p && p->before_outputs)
      for (const PortSpec& port : n.block->input_ports())
        if (!port.feedthrough)
          throw Error("block type '" + n.type + "' (" + n.origin +
                      ") updates before its outputs, which reads its inputs at the sample, but "
                      "input '" +
                      port.name + "' is not direct feedthrough");
  plan_ = std::make_unique<EvaluationPlan>(nodes, signals_, x_);
  timetable_ = std::make_unique<Timetable>(*plan_, info_.t_start, info_.t_end);
  if (solver_) {  // fixed step: every hit a step of the grid
    std::string why;
    const std::size_t bad = timetable_->on_grid(info_.dt, why);
    if (bad < timetable_->size()) {
      const auto& p = plan_->periodic()[bad];
      const Node& n = nodes_[p.call.node];
      const double value = why == "period" ? p.update.period : p.update.offset;
      throw GraphError(
          file,
          "/blocks/" + json_pointer_token(n.id) +
              (p.update.param.empty() ? "" : "/params/" + json_pointer_token(p.update.param)),
          "samples with " + why + " " + Params::show(value) + " s, which is not a whole number " +
              "of steps of dt (" + Params::show(info_.dt) + "): a fixed-step run cannot hit its " +
              "samples. Take a multiple of dt, or a variable-step solver (rk45, bdf)");
    }
  }
  // The variable-step solver's step limit, and every state's rounding floor and memory (the time
  // over which its errors are forgotten: the slowest decay of its block's modes, else the run).
  max_step_ = settings_.max_step;
  check_.floor.assign(x_.size(), 0.0);
  check_.memory.assign(x_.size(), HUGE_VAL);
  std::vector<double> weights(x_.size(), 1.0);  // the variable-step solvers' (StateScale)
  for (const Node& n : nodes_) {
    max_step_ = std::min(max_step_, n.block->max_step());
    double slowest = 0;
    for (const auto lambda : eigenvalues_of(*n.block))
      if (lambda.real() < 0 && (slowest == 0 || -lambda.real() < slowest)) slowest = -lambda.real();
    for (std::size_t i = 0; i < n.nx; ++i) {
      const StateScale scale = n.block->state_scale(i);
      check_.floor[n.x_offset + i] = kRoundingFloor * scale.rounding;
      weights[n.x_offset + i] = scale.weight;
      if (slowest > 0) check_.memory[n.x_offset + i] = 1 / slowest;
    }
  }
  if (!solver_ && !x_.empty()) {
    VariableStepSolver::Options o;
    o.rtol = settings_.rtol;
    o.atol = settings_.atol;
    o.max_step = max_step_;
    o.first_step = std::min(info_.dt, max_step_);
    o.floors = check_.floor;
    o.weights = std::move(weights);
    variable_ = make_variable_step_solver(settings_.name, x_.size(), o);
  }
  // Fixed step: about 200 checks of the local error a run, spread evenly, and no more than one
  // in 64 steps (a check costs two steps).
  if (solver_) {
    check_.every = std::max<std::int64_t>(64, info_.steps / 200);
    check_.before.assign(x_.size(), 0.0);
    check_.half.assign(x_.size(), 0.0);
    check_.local.assign(x_.size(), 0.0);
  }
}

std::pair<const Diagram::Node*, std::size_t> Diagram::state_owner(std::size_t i) const {
  for (const Node& n : nodes_)
    if (i >= n.x_offset && i < n.x_offset + n.nx) return {&n, i - n.x_offset};
  return {nullptr, 0};
}

namespace {

/// A divergence found by the diagram itself, which names the block: reported as it is.
class Divergence : public RunError {
 public:
  using RunError::RunError;
};

}  // namespace

void Diagram::report_non_finite(double t) const {
  for (const Node& n : nodes_) {
    for (std::size_t i = 0; i < n.nx; ++i)
      if (!std::isfinite(x_[n.x_offset + i]))
        throw Divergence("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" +
                             n.type + ") state " + std::to_string(i) + " is " +
                             Params::show(x_[n.x_offset + i]),
                         n.id, t);
    for (std::size_t p = 0; p < n.out.size(); ++p)
      for (std::size_t i = 0; i < n.out[p].size(); ++i)
        if (!std::isfinite(n.out[p][i]))
          throw Divergence("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" +
                               n.type + ") output '" + n.block->output_ports()[p].name + "'[" +
                               std::to_string(i) + "] is " + Params::show(n.out[p][i]),
                           n.id, t);
  }
  throw Divergence("diverged at t = " + Params::show(t), "",
                   t);  // not reached: all_finite found one
}

/// A step the solver could not take, reported at the block of the worst state.
class SolverFailure : public RunError {
 public:
  using RunError::RunError;
};

void Diagram::run_fixed(const RunOptions& options, RunSummary& summary, std::int64_t& k,
                        double& t_reached, double& failing_t) {
  const BuildInfo& info = info_;
  EvaluationPlan& plan = *plan_;
  Timetable& clock = *timetable_;
  StageSystem system(plan);
  if (!plan.major_step(info.t_start, clock.due_at_step(0))) [[unlikely]]
    report_non_finite(info.t_start);
  const StageStepFunction solver_step = stage_step_function(*solver_, x_.size());
  const std::atomic<bool>* const stop = options.stop;
  const bool report_progress = options.progress && options.progress_every > 0;
  ErrorCheck& check = check_;
  std::fill(check.local.begin(), check.local.end(), 0.0);
  check.checks = 0;
  // The first check halfway to the second, or halfway through a run shorter than that.
  std::int64_t next_check =
      x_.empty() || !options.estimate_error ? -1 : std::min(check.every / 2, info.steps / 2);
  for (k = 0; k < info.steps; ++k) {
    const double t = info.t_start + static_cast<double>(k) * info.dt;
    const double t_next = info.t_start + static_cast<double>(k + 1) * info.dt;
    failing_t = t;  // the stages of the step from t
    const bool checking = k == next_check;
    if (checking) [[unlikely]]
      std::copy(x_.begin(), x_.end(), check.before.begin());
    if (!x_.empty()) solver_step(*solver_, system, x_, t, t_next - t);
    if (checking) [[unlikely]] {
      check_step(system, t, t_next - t);
      next_check += check.every;
    }
    failing_t = t_next;
    if (!plan.major_step(t_next, clock.due_at_step(k + 1))) [[unlikely]]
      report_non_finite(t_next);
    if (stop && stop->load(std::memory_order_relaxed)) [[unlikely]] {
      summary.status = RunStatus::kInterrupted;
      ++k;
      break;
    }
    if (report_progress && (k + 1) % options.progress_every == 0)
      options.progress(t_next, static_cast<double>(k + 1) / static_cast<double>(info.steps));
  }
  t_reached = info.t_start + static_cast<double>(k) * info.dt;
}

void Diagram::check_step(StageSystem& system, double t, double h) {
  // The same step as two of half the size, from the same state, through the generic entry
  // (the plan finds out where each stage is): the difference is the full step's local error
  // times 1 - 2^-p. Nothing of the run's own state changes; the major step that follows
  // evaluates everything it needs again.
  ErrorCheck& check = check_;
  std::copy(check.before.begin(), check.before.end(), check.half.begin());
  solver_->step(system, check.half, t, h / 2);
  solver_->step(system, check.half, t + h / 2, h / 2);
  const double gain = 1 / (1 - std::ldexp(1.0, -solver_->order()));
  for (std::size_t i = 0; i < x_.size(); ++i) {
    // What rounding alone makes of the two is not an error of the step.
    const double e = std::max(std::abs(x_[i] - check.half[i]) - check.floor[i], 0.0) * gain;
    // The error a run keeps from its steps: local errors summed over the steps of the state's
    // memory (or of the whole run), from the largest seen.
    // Relative to the state's size at this step (at least 1), not its largest: a state that
    // peaked in a transient must not hide the errors it has once it has settled.
    const double steps = std::min(static_cast<double>(info_.steps), check.memory[i] / h);
    check.local[i] =
        std::max(check.local[i], e * std::max(steps, 1.0) / std::max(1.0, std::abs(x_[i])));
  }
  ++check.checks;
}

void Diagram::run_variable(const RunOptions& options, RunSummary& summary, std::int64_t& k,
                           double& t, double& failing_t) {
  const BuildInfo& info = info_;
  EvaluationPlan& plan = *plan_;
  Timetable& clock = *timetable_;
  StageSystem system(plan);
  t = info.t_start;
  if (!plan.major_step(t, clock.due_at_time(t, false, true))) [[unlikely]]
    report_non_finite(t);
  if (variable_) variable_->start(system, x_, t);
  const std::atomic<bool>* const stop = options.stop;
  const bool report_progress = options.progress && options.progress_every > 0;
  const double span = info.t_end - info.t_start;
  std::vector<double> at_end(x_.size());
  for (k = 0; t < info.t_end; ++k) {
    failing_t = t;
    // Without states there is no dense output: the samples end steps too.
    const double t_limit =
        std::min({info.t_end, clock.next_step_end(), variable_ ? HUGE_VAL : clock.next_sample()});
    double t_new = t_limit;
    if (variable_) {
      try {
        t_new = variable_->step(system, x_, t, t_limit, plan.major_changed());
      } catch (const StepFailure& f) {
        const auto [node, state] = state_owner(f.state);
        failing_t = f.t;
        throw SolverFailure(
            settings_.name + " could not meet its tolerance (rtol " + Params::show(settings_.rtol) +
                ", atol " + Params::show(settings_.atol) + ") at t = " + Params::show(f.t) + ": " +
                f.what + "; the worst state is block '" + node->id + "' (" + node->type +
                ") state " + std::to_string(state) + ". Loosen rtol/atol, or try " +
                (settings_.name == "rk45" ? "bdf (a stiff diagram?)" : "rk45"),
            node->id, f.t);
      }
    } else if (std::isfinite(max_step_)) {
      t_new = std::min(t_limit, t + max_step_);
    }
    // The samples inside the step, from the dense output; those at its end go with the major
    // step below.
    if (clock.next_sample() < t_new && variable_) {
      bool moved = false;  // x_ holds a dense-output state, not the step's end
      for (double ts; (ts = clock.next_sample()) < t_new;) {
        if (ts < t) ts = t;  // a sample due at the step's start (rounding): there
        const auto due = clock.due_at_time(ts, true);
        if (plan.sample_reads_states(due)) {
          if (!moved) std::copy(x_.begin(), x_.end(), at_end.begin());
          moved = true;
          variable_->dense(ts, x_.data());
        }
        failing_t = ts;
        plan.sample(ts, due);
      }
      if (moved) std::copy(at_end.begin(), at_end.end(), x_.begin());
    }
    failing_t = t_new;
    const auto due = clock.due_at_time(t_new, false, true);
    if (!plan.major_step(t_new, due)) [[unlikely]]
      report_non_finite(t_new);
    if (variable_)
      for (const std::uint32_t i : due)
        if (!plan.periodic()[i].update.samples_only) {
          variable_->discontinuity();
          break;
        }
    t = t_new;
    if (stop && stop->load(std::memory_order_relaxed)) [[unlikely]] {
      summary.status = RunStatus::kInterrupted;
      ++k;
      break;
    }
    if (report_progress && (k + 1) % options.progress_every == 0)
      options.progress(t, (t - info.t_start) / span);
  }
}

void Diagram::report_accuracy(RunSummary& summary) const {
  SolverReport& r = summary.accuracy;
  r.solver = settings_.name;
  r.variable_step = !solver_;
  r.steps = summary.steps;
  if (variable_) {
    variable_->report(r);
    r.rtol = settings_.rtol;
    r.atol = settings_.atol;
    if (const auto [node, state] = state_owner(variable_->worst_state()); node) {
      r.worst_block = node->id;
      r.worst_state = state;
    }
    return;
  }
  if (!solver_ || x_.empty()) return;  // no states: nothing to integrate
  // Fixed step: stages per step, and the checks' two half steps each.
  const std::int64_t stages = solver_->stages();
  r.evaluations = summary.steps * stages + check_.checks * 2 * stages;
  std::size_t worst = 0;
  double largest = 0;
  for (std::size_t i = 0; i < x_.size(); ++i) {
    const double rel = check_.local[i];
    if (!(rel <= largest)) largest = rel, worst = i;
  }
  r.error_estimate = largest;
  if (x_.empty()) return;
  const auto [node, state] = state_owner(worst);
  r.worst_block = node->id;
  r.worst_state = state;
  if (!(largest > kAccuracyWarning)) return;
  // The error goes as dt^p: the step that brings it to a tenth of the threshold.
  r.suggested_dt = info_.dt * std::pow(0.1 * kAccuracyWarning / largest, 1.0 / solver_->order());
  char text[64];
  std::snprintf(text, sizeof text, "%.3g", largest);
  char dt[32];
  std::snprintf(dt, sizeof dt, "%.2g", r.suggested_dt);
  summary.accuracy_warning = "warning: " + settings_.name + " at dt = " + Params::show(info_.dt) +
                             " may be inaccurate: block '" + node->id + "' (" + node->type +
                             ") state " + std::to_string(state) + " has an estimated error of " +
                             text + " of its scale (over " + Params::show(kAccuracyWarning) +
                             "); dt = " + dt +
                             " would do, or \"solver\": \"rk45\" (or \"bdf\" if stiff) "
                             "with an rtol";
}

json accuracy_json(const SolverReport& r) {
  json j = {{"solver", r.solver},
            {"variable_step", r.variable_step},
            {"steps", r.steps},
            {"rejected_steps", r.rejected},
            {"evaluations", r.evaluations},
            {"jacobians", r.jacobians},
            {"error_estimate", r.error_estimate},
            {"error_kind", r.variable_step ? "achieved tolerance: the largest error norm of a step "
                                             "(1 = rtol/atol exactly)"
                                           : "estimated global error relative to the state's "
                                             "scale (step doubling)"},
            {"worst_block", r.worst_block.empty() ? json() : json(r.worst_block)},
            {"worst_state", r.worst_block.empty() ? json() : json(r.worst_state)}};
  if (r.variable_step) {
    j["rtol"] = r.rtol;
    j["atol"] = r.atol;
  } else if (r.suggested_dt > 0) {
    j["suggested_dt"] = r.suggested_dt;
  }
  return j;
}

std::string accuracy_line(const SolverReport& r) {
  char text[96];
  std::string line = r.solver;
  if (r.variable_step)
    line += " (rtol " + Params::show(r.rtol) + ", atol " + Params::show(r.atol) + ")";
  line += ": " + std::to_string(r.steps) + " steps";
  if (r.variable_step) line += ", " + std::to_string(r.rejected) + " rejected";
  line += ", " + std::to_string(r.evaluations) + " evaluations";
  if (r.jacobians > 0) line += ", " + std::to_string(r.jacobians) + " Jacobians";
  if (r.worst_block.empty()) return line;
  if (r.variable_step) {
    std::snprintf(text, sizeof text, "%.2g", r.error_estimate);
    line += "; achieved " + std::string(text) + " of the tolerance";
  } else {
    std::snprintf(text, sizeof text, "%.2g", r.error_estimate);
    line += "; estimated error " + std::string(text) + " of the state's scale";
  }
  return line + " (worst: block '" + r.worst_block + "' state " + std::to_string(r.worst_state) +
         ")";
}

RunSummary Diagram::run(const RunOptions& options) {
  RunSummary summary;
  const auto wall0 = std::chrono::steady_clock::now();
  const BuildInfo& info = info_;
  EvaluationPlan& plan = *plan_;
  // The node a failure is reported for: the call that threw, or the initialisation or finish
  // of node `current`.
  std::size_t current = 0;
  bool in_plan = false;
  std::int64_t k = 0;
  double t_reached = info.t_start;
  auto finish_all = [&](RunStatus status) {
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      try {
        if (status == RunStatus::kCompleted) {
          current = i;
          in_plan = false;
        }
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
    const Node& n = nodes_[in_plan ? plan.failing_node() : current];
    return RunError("block '" + n.id + "' (" + n.type + ", " + n.origin +
                        ") failed at t = " + Params::show(failing_t) + ": " + what,
                    n.id, failing_t);
  };
  try {
    std::fill(x_.begin(), x_.end(), 0.0);
    std::fill(signals_.begin(), signals_.end(), 0.0);
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      Node& n = nodes_[i];
      current = i;
      n.block->initialize(info.t_start, Vec(x_.data() + n.x_offset, n.nx));
    }
    in_plan = true;
    plan.restart();
    timetable_->restart();
    summary.status = RunStatus::kCompleted;
    if (solver_) {
      run_fixed(options, summary, k, t_reached, failing_t);
    } else {
      run_variable(options, summary, k, t_reached, failing_t);
    }
    finish_all(summary.status);
  } catch (const Divergence&) {  // names its block already
    finish_all(RunStatus::kFailed);
    throw;
  } catch (const SolverFailure&) {  // ... and so does this
    finish_all(RunStatus::kFailed);
    throw;
  } catch (...) {  // the block's failure, whatever it threw: a plugin's `throw 42;` too
    finish_all(RunStatus::kFailed);
    throw failure(what_was_thrown());
  }
  summary.steps = k;
  summary.t_final = t_reached;
  summary.wall_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  report_accuracy(summary);
  for (const std::size_t i : graph_order_) {
    const Node& n = nodes_[i];
    if (const auto* sink = capability<Sink>(*n.block))
      for (auto& f : sink->output_files())
        summary.output_files.push_back(f);
    if (const auto* reporter = capability<Reporter>(*n.block))
      if (json r = reporter->summary(); !r.is_null())
        summary.reports.emplace_back(n.id, std::move(r));
  }
  return summary;
}

}  // namespace blockflow
