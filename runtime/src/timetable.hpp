// The runtime's clock for the blocks' periodic updates (Block::periodic_update): which of them
// are due at a major step, and, in variable-step runs, where the next steps must end. The blocks
// keep no clock of their own: the hits t_start + offset + j period are counted here only.
//
// On the grid of a fixed-step run a hit is a step index, phase + j stride, found by one integer
// compare a step; a period or offset that is not a whole number of steps is refused at build
// (on_grid). A variable-step run asks for the next hit by time: those that change the diagram
// end a step there, those that only read it (PeriodicUpdate::samples_only) are made between
// steps, at the solver's dense output.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "evaluation_plan.hpp"

namespace blockflow {

class Timetable {
 public:
  Timetable() = default;
  /// The events of `plan` (EvaluationPlan::periodic), for runs from t0 to t_end.
  Timetable(const EvaluationPlan& plan, double t0, double t_end) : t0_(t0) {
    for (const auto& p : plan.periodic()) {
      Event e{p.update.period, p.update.offset, p.update.samples_only};
      // An offset of whole periods counts in periods, so that hits of two events at one time
      // are one double: 0.01 + 6 x 0.01 is not 7 x 0.01.
      const double m = std::round(e.offset / e.period);
      if (m * e.period == e.offset) e.periods_before = m;
      events_.push_back(e);
    }
    due_.reserve(events_.size());
    span_ = t_end - t0;
    tolerance_ = 1e-12 * (std::abs(t0) + std::abs(t_end) + span_);
  }

  std::size_t size() const { return events_.size(); }

  /// Fixes the hits as steps of dt. Returns the index of the first event whose period or offset
  /// is not a whole number of steps (with `why` saying which), or size() when all are.
  /// A period or offset beyond the run is never hit (again): any value will do.
  std::size_t on_grid(double dt, std::string& why) {
    constexpr double kNever = 0x1p62;  // steps beyond any run (at most 1e12 steps)
    for (std::size_t i = 0; i < events_.size(); ++i) {
      Event& e = events_[i];
      double stride = std::round(e.period / dt), phase = std::round(e.offset / dt);
      if (e.period > span_ * (1 + 1e-12)) {
        stride = kNever;
      } else if (!(stride >= 1 && std::abs(stride * dt - e.period) <= 1e-9 * e.period)) {
        why = "period";
        return i;
      }
      if (e.offset > span_ * (1 + 1e-12)) {
        phase = kNever;
      } else if (!(std::abs(phase * dt - e.offset) <= 1e-9 * std::max(dt, e.offset))) {
        why = "offset";
        return i;
      }
      e.stride = static_cast<std::int64_t>(stride);
      e.phase = static_cast<std::int64_t>(phase);
    }
    return events_.size();
  }

  /// At the start of a run: every event's first hit next.
  void restart() {
    next_step_ = std::numeric_limits<std::int64_t>::max();
    for (Event& e : events_) {
      e.j = 0;
      e.next_step = e.phase;
      next_step_ = std::min(next_step_, e.next_step);
    }
  }

  /// Fixed step: the events due at major step k (indices, ascending), each moved to its next
  /// hit. Empty at most steps, at the cost of one compare.
  [[gnu::always_inline]] std::span<const std::uint32_t> due_at_step(std::int64_t k) {
    if (k != next_step_) [[likely]]
      return {};
    return collect_step(k);
  }

  /// Variable step: the time of the next hit that ends a step (infinity when none).
  double next_step_end() const { return next_time(false); }
  /// Variable step: the time of the next hit made between steps (samples_only).
  double next_sample() const { return next_time(true); }
  /// Variable step: the events of the kind asked (`samples`: samples_only, else the others)
  /// whose next hit is at t, up to rounding, each moved to its next hit; with `all`, both kinds.
  std::span<const std::uint32_t> due_at_time(double t, bool samples, bool all = false) {
    due_.clear();
    for (std::size_t i = 0; i < events_.size(); ++i) {
      Event& e = events_[i];
      if (!all && e.samples_only != samples) continue;
      if (time(e) > t + tolerance_) continue;
      due_.push_back(static_cast<std::uint32_t>(i));
      while (time(e) <= t + tolerance_)  // a hit passed (the first one, before the run) once only
        ++e.j;
    }
    return due_;
  }

 private:
  struct Event {
    double period = 0, offset = 0;
    bool samples_only = false;
    double periods_before = -1;          // the offset in periods when whole, else -1
    std::int64_t stride = 1, phase = 0;  // on the grid
    std::int64_t j = 0;                  // the next hit
    std::int64_t next_step = 0;          // ... on the grid
  };
  double time(const Event& e) const {
    if (e.periods_before >= 0)
      return t0_ + (static_cast<double>(e.j) + e.periods_before) * e.period;
    return t0_ + e.offset + static_cast<double>(e.j) * e.period;
  }
  double next_time(bool samples) const {
    double t = HUGE_VAL;
    for (const Event& e : events_)
      if (e.samples_only == samples) t = std::min(t, time(e));
    return t;
  }
  [[gnu::noinline]] std::span<const std::uint32_t> collect_step(std::int64_t k) {
    due_.clear();
    next_step_ = std::numeric_limits<std::int64_t>::max();
    for (std::size_t i = 0; i < events_.size(); ++i) {
      Event& e = events_[i];
      if (e.next_step == k) {
        due_.push_back(static_cast<std::uint32_t>(i));
        ++e.j;
        e.next_step = e.phase + e.j * e.stride;
      }
      next_step_ = std::min(next_step_, e.next_step);
    }
    return due_;
  }

  std::vector<Event> events_;
  std::vector<std::uint32_t> due_;
  double t0_ = 0, span_ = 0, tolerance_ = 0;
  std::int64_t next_step_ = std::numeric_limits<std::int64_t>::max();
};

}  // namespace blockflow
