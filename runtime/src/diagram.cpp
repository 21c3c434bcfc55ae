// The stepping loop. Per major step: outputs of every block in evaluation order, the discrete
// updates, then one solver step over the whole diagram's state vector, whose stages re-evaluate
// the outputs at each stage time. Nothing here allocates or looks anything up by name.
#include <cmath>

#include "blockflow/diagram.hpp"
#include "blockflow/solver.hpp"

namespace blockflow {

/// The diagram as one ODE system, for the solver.
class DiagramSystem final : public OdeSystem {
 public:
  explicit DiagramSystem(Diagram& d) : d_(d) {}
  void operator()(const State& x, State& dxdt, double t) override {
    d_.eval_outputs(t, x.data());
    d_.eval_derivatives(t, x.data(), dxdt.data());
  }

 private:
  Diagram& d_;
};

Diagram::~Diagram() = default;

std::size_t Diagram::index_of(const std::string& id) const {
  for (std::size_t k = 0; k < nodes_.size(); ++k)
    if (nodes_[k].id == id) return k;
  std::vector<std::string> ids = schedule();
  throw Error("no block '" + id + "'" + did_you_mean(id, ids) + " (blocks: " + join(ids) + ")");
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

const std::string& Diagram::block_type(const std::string& id) const {
  return nodes_[index_of(id)].type;
}

const Recording& Diagram::recording(const std::string& id) const {
  const Node& n = nodes_[index_of(id)];
  const Recording* r = n.block->recording();
  if (!r) throw Error("block '" + id + "' (" + n.type + ") keeps no recording in memory");
  return *r;
}

void Diagram::eval_outputs(double t, const double* x) {
  for (std::size_t k : output_nodes_) {
    Node& n = nodes_[k];
    current_ = k;
    n.block->outputs(t, ConstVec(x + n.x_offset, n.nx), Inputs(n.in.data(), n.in.size()),
                     Outputs(n.out.data(), n.out.size()));
  }
}

void Diagram::eval_derivatives(double t, const double* x, double* dx) {
  for (std::size_t k : state_nodes_) {
    Node& n = nodes_[k];
    current_ = k;
    n.block->derivatives(t, ConstVec(x + n.x_offset, n.nx), Inputs(n.in.data(), n.in.size()),
                         Vec(dx + n.x_offset, n.nx));
  }
}

void Diagram::major_step(double t) {
  const double* x = x_.data();
  eval_outputs(t, x);
  check_finite(t);
  for (std::size_t k : update_nodes_) {
    Node& n = nodes_[k];
    current_ = k;
    n.block->update(t, ConstVec(x + n.x_offset, n.nx), Inputs(n.in.data(), n.in.size()));
  }
}

void Diagram::check_finite(double t) const {
  // x * 0 is NaN exactly when x is NaN or infinite; the sum vectorises.
  double probe = 0;
  for (double v : x_)
    probe += v * 0.0;
  for (double v : signals_)
    probe += v * 0.0;
  if (probe == 0) [[likely]]
    return;
  for (const Node& n : nodes_) {
    for (std::size_t i = 0; i < n.nx; ++i)
      if (!std::isfinite(x_[n.x_offset + i]))
        throw RunError("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" + n.type +
                       ") state " + std::to_string(i) + " is " + Params::show(x_[n.x_offset + i]));
    for (std::size_t p = 0; p < n.out.size(); ++p)
      for (std::size_t i = 0; i < n.out[p].size(); ++i)
        if (!std::isfinite(n.out[p][i]))
          throw RunError("diverged at t = " + Params::show(t) + ": block '" + n.id + "' (" +
                         n.type + ") output '" + n.block->output_ports()[p].name + "'[" +
                         std::to_string(i) + "] is " + Params::show(n.out[p][i]));
  }
}

RunSummary Diagram::run(const RunOptions& options) {
  RunSummary summary;
  const auto wall0 = std::chrono::steady_clock::now();
  const BuildInfo& info = info_;
  DiagramSystem system(*this);
  std::int64_t k = 0;
  auto finish_all = [&](RunStatus status) {
    for (Node& n : nodes_) {
      try {
        n.block->finish(status);
      } catch (const std::exception&) {
        if (status == RunStatus::kCompleted) throw;  // a failed run reports its first error
      }
    }
  };
  try {
    std::fill(x_.begin(), x_.end(), 0.0);
    std::fill(signals_.begin(), signals_.end(), 0.0);
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      Node& n = nodes_[i];
      current_ = i;
      n.block->initialize(info.t_start, Vec(x_.data() + n.x_offset, n.nx));
    }
    major_step(info.t_start);
    summary.status = RunStatus::kCompleted;
    for (k = 0; k < info.steps; ++k) {
      const double t = info.t_start + static_cast<double>(k) * info.dt;
      if (!x_.empty()) solver_->step(system, x_, t, info.dt);
      major_step(info.t_start + static_cast<double>(k + 1) * info.dt);
      if (options.stop && options.stop->load(std::memory_order_relaxed)) [[unlikely]] {
        summary.status = RunStatus::kInterrupted;
        ++k;
        break;
      }
      if (options.progress && options.progress_every > 0 && (k + 1) % options.progress_every == 0)
        options.progress(info.t_start + static_cast<double>(k + 1) * info.dt,
                         static_cast<double>(k + 1) / static_cast<double>(info.steps));
    }
    finish_all(summary.status);
  } catch (const std::exception& e) {
    finish_all(RunStatus::kFailed);
    const double t = info.t_start + static_cast<double>(k) * info.dt;
    if (dynamic_cast<const RunError*>(&e)) throw;
    const Node& n = nodes_[current_];
    throw RunError("block '" + n.id + "' (" + n.type + ", " + n.origin +
                   ") failed at t = " + Params::show(t) + ": " + e.what());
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
