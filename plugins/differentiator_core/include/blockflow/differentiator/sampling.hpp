// The sample clock of the discrete estimators (savitzky_golay, kalman, levant "discrete"): a
// `period` parameter (0: every major step), a whole multiple of the diagram's dt, and the
// samples t_j = t_start + j period that the estimator takes as the run goes.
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
  return {"period", 0.0, "sample period, s, a whole multiple of dt (0: every dt)"};
}

class SampleClock {
 public:
  /// The period from parameter "period" (`period`, already read) and the build's dt.
  /// @throws GraphError at "period" when it is not a whole multiple of dt.
  void configure(const Params& p, double period, const BuildInfo& b) {
    t0_ = b.t_start;
    h_ = period > 0 ? period : b.dt;
    const double ratio = h_ / b.dt;
    if (!(std::abs(ratio - std::round(ratio)) <= 1e-9 * ratio) || ratio < 1 || ratio > 0x1p40)
      p.fail("period", "must be a whole multiple of dt (" + Params::show(b.dt) + "), got " +
                           Params::show(period));
    stride_ = static_cast<std::size_t>(std::llround(ratio));
    next_ = 0;
  }
  /// At the start of a run: no sample taken.
  void restart() { next_ = 0; }

  double period() const { return h_; }
  /// Major steps per sample.
  std::size_t stride() const { return stride_; }
  double time(std::int64_t j) const { return t0_ + static_cast<double>(j) * h_; }
  /// The index of the last sample time at or before t (up to rounding).
  std::int64_t last_at(double t) const {
    return static_cast<std::int64_t>(std::floor((t - t0_) / h_ + 1e-9));
  }
  /// The next sample not taken yet, and whether t is its time (up to rounding).
  std::int64_t next() const { return next_; }
  bool due(double t) const { return t >= time(next_) - 1e-9 * h_; }
  /// The time from the last sample taken to t.
  double since_last(double t) const { return t - time(next_ - 1); }
  /// The next sample is taken.
  void advance() { ++next_; }

 private:
  double t0_ = 0, h_ = 0;
  std::size_t stride_ = 1;
  std::int64_t next_ = 0;
};

}  // namespace blockflow::differentiator
