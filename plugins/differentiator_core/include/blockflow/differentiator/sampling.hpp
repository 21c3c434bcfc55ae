// The sample times of the discrete estimators (savitzky_golay, kalman, levant "discrete"): a
// `period` parameter (0: every major step of a fixed-step run). The runtime keeps the clock
// (Block::declare_periodic_update) and calls the estimator's update() at each sample
// t_j = t_start + j period: before its outputs there when they measure the input at t_j (kalman,
// savitzky_golay: direct feedthrough), after them when the outputs at t_j were computed at the
// sample before (levant: its input does not feed through). SampleClock only counts the samples
// the estimator has taken, for the time since the last one.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>

#include "blockflow/block.hpp"
#include "blockflow/params.hpp"
#include "blockflow/registry.hpp"

namespace blockflow::differentiator {

/// The most estimates a sampled estimator gives (its `order`).
inline constexpr int kMaxEstimates = 8;

/// The parameter's declaration, for the registration.
inline ParamSpec period_param() {
  return param::number("period", 0.0,
                       "sample period, s (0: every major step, under a fixed-step solver); a "
                       "fixed step must divide it",
                       kNonNegative);
}

class SampleClock {
 public:
  /// The period from parameter `period` (0: the build's dt). Returns the periodic update for
  /// the block to declare: its samples, before its outputs at each or after them. Under a
  /// variable-step solver a period of 0 has no steps to follow: `fixed_only` is then why not.
  PeriodicUpdate configure(double period, const BuildInfo& b, std::string& fixed_only,
                           bool before_outputs) {
    t0_ = b.t_start;
    h_ = period > 0 ? period : b.dt;
    next_ = 0;
    fixed_only.clear();
    if (period == 0 && b.variable_step)
      fixed_only =
          "with period 0 it samples at every step: give `period`, the time between "
          "its samples in s";
    return {.period = h_, .offset = 0, .before_outputs = before_outputs};
  }
  /// At the start of a run: no sample taken.
  void restart() { next_ = 0; }

  double period() const { return h_; }
  double time(std::int64_t j) const { return t0_ + static_cast<double>(j) * h_; }
  /// The samples taken so far.
  std::int64_t next() const { return next_; }
  /// The time from the last sample taken to t.
  double since_last(double t) const { return t - time(next_ - 1); }
  /// Whether t is the time of the next sample, not taken yet (up to rounding): an update after
  /// the outputs has yet to take it.
  bool due(double t) const { return t >= time(next_) - 1e-9 * h_; }
  /// Whether t is the time of the last sample taken, up to the rounding of the two ways of
  /// writing it (t_start + k dt and t_start + j period).
  bool at_last(double t) const { return std::abs(since_last(t)) <= 1e-9 * h_; }
  /// A sample is taken (the block's update at its time).
  void advance() { ++next_; }

 private:
  double t0_ = 0, h_ = 0;
  std::int64_t next_ = 0;
};

}  // namespace blockflow::differentiator
