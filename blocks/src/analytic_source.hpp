// The base of the analytic sources (sine in sources.cpp; step, ramp, polynomial, chirp and
// sum_of_sines in signals.cpp): y of width w and, with param `derivatives` = m > 0, its exact
// time derivatives 1..m on a port dy of width m*w, derivative-major: dy[(d-1)*w + i] =
// d^d y_i / dt^d.
#pragma once

#include <cstddef>

#include "blockflow/block.hpp"
#include "blockflow/params.hpp"
#include "blockflow/registry.hpp"

namespace blockflow::builtin {

inline constexpr int kMaxDerivatives = 16;

/// The parameter `derivatives` of every analytic source.
inline ParamSpec derivatives_param() {
  return param::integer("derivatives", 0, "m: also output the exact derivatives 1..m on dy", 0,
                        kMaxDerivatives);
}

/// Reads `derivatives` and declares y (width w) and, when m > 0, dy (width m*w).
class AnalyticSource : public Block {
 protected:
  AnalyticSource(const Params& p) : m_(static_cast<int>(p.integer("derivatives"))) {}
  void declare_ports(std::size_t w) {
    w_ = w;
    set_output_width("y", static_cast<int>(w));
    set_output_width("dy", m_ > 0 ? m_ * static_cast<int>(w) : kNoPort);
  }
  /// Slot of d^d y_i / dt^d (d >= 1) in dy.
  double& dy(Outputs y, int d, std::size_t i) const {
    return y[1][static_cast<std::size_t>(d - 1) * w_ + i];
  }
  int m_;
  std::size_t w_ = 1;
};

}  // namespace blockflow::builtin
