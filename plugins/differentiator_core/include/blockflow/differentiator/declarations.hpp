// The declarations that the estimator and differentiator plugins share: the measured input, the
// estimates output and the order parameter, so that each type states only what is its own.
#pragma once

#include <string>

#include "blockflow/registry.hpp"

namespace blockflow::differentiator {

/// Input `u`, the measurement v(t - Delta) (width 1). `feedthrough`: whether the estimates
/// read it at the same instant (a continuous chain does not).
inline PortDecl measured_input(bool feedthrough) {
  return {.name = "u",
          .width = "1",
          .doc = "the measured signal v(t - Delta)",
          .feedthrough = feedthrough};
}

/// Output `x`, of width `order`: the estimates of v, v', ..., v^(order-1) `when` (" at t -
/// Delta").
inline PortDecl estimates_output(const std::string& when) {
  return {.name = "x", .width = "order", .doc = "estimates of v, v', ..., v^(order-1)" + when};
}

/// Parameter `order`, the number of estimates, from `lo` to `hi`.
inline ParamSpec order_param(int default_order, int lo, int hi,
                             std::string doc =
                                 "the number of estimates: v, v', ..., "
                                 "v^(order-1)") {
  return param::integer("order", default_order, std::move(doc), lo, hi);
}

}  // namespace blockflow::differentiator
