// The stepping loop. Per major step: outputs of every block in evaluation order, the discrete
// updates, then one solver step over the whole diagram's state vector, whose stages evaluate
// again the outputs that the derivatives depend on at each stage time. Which calls each place
// makes is the evaluation plan's (evaluation_plan.hpp); the loop here runs it. Nothing here
// allocates or looks anything up by name.
#include <cmath>

#include "blockflow/diagram.hpp"

#include "block_arena.hpp"
#include "evaluation_plan.hpp"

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
  const Recording* r = n.block->recording();
  if (!r) throw Error("block '" + id + "' (" + n.type + ") keeps no recording in memory");
  return *r;
}

void Diagram::plan() {
  std::vector<PlanNode> nodes;
  nodes.reserve(nodes_.size());
  for (const Node& n : nodes_)
    nodes.push_back({n.block.get(), n.in, n.out, n.x_offset, n.nx});
  plan_ = std::make_unique<EvaluationPlan>(nodes, signals_, x_);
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

RunSummary Diagram::run(const RunOptions& options) {
  RunSummary summary;
  const auto wall0 = std::chrono::steady_clock::now();
  const BuildInfo& info = info_;
  EvaluationPlan& plan = *plan_;
  StageSystem system(plan);
  // The node a failure is reported for: the call that threw, or the initialisation or finish
  // of node `current`.
  std::size_t current = 0;
  bool in_plan = false;
  std::int64_t k = 0;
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
    if (!plan.major_step(info.t_start)) [[unlikely]]
      report_non_finite(info.t_start);
    summary.status = RunStatus::kCompleted;
    const StageStepFunction solver_step = stage_step_function(*solver_, x_.size());
    const std::atomic<bool>* const stop = options.stop;
    const bool report_progress = options.progress && options.progress_every > 0;
    for (k = 0; k < info.steps; ++k) {
      const double t = info.t_start + static_cast<double>(k) * info.dt;
      const double t_next = info.t_start + static_cast<double>(k + 1) * info.dt;
      failing_t = t;  // the stages of the step from t
      if (!x_.empty()) solver_step(*solver_, system, x_, t, t_next - t);
      failing_t = t_next;
      if (!plan.major_step(t_next)) [[unlikely]]
        report_non_finite(t_next);
      if (stop && stop->load(std::memory_order_relaxed)) [[unlikely]] {
        summary.status = RunStatus::kInterrupted;
        ++k;
        break;
      }
      if (report_progress && (k + 1) % options.progress_every == 0)
        options.progress(t_next, static_cast<double>(k + 1) / static_cast<double>(info.steps));
    }
    finish_all(summary.status);
  } catch (const Divergence&) {  // names its block already
    finish_all(RunStatus::kFailed);
    throw;
  } catch (...) {  // the block's failure, whatever it threw: a plugin's `throw 42;` too
    finish_all(RunStatus::kFailed);
    throw failure(what_was_thrown());
  }
  summary.steps = k;
  summary.t_final = info.t_start + static_cast<double>(k) * info.dt;
  summary.wall_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  for (const std::size_t i : graph_order_) {
    const Node& n = nodes_[i];
    for (auto& f : n.block->output_files())
      summary.output_files.push_back(f);
    if (json r = n.block->summary(); !r.is_null()) summary.reports.emplace_back(n.id, std::move(r));
  }
  return summary;
}

}  // namespace blockflow
