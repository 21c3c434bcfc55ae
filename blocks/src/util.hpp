// Small helpers shared by the built-in blocks.
#pragma once

#include <algorithm>
#include <bit>
#include <cstdint>
#include <string>
#include <vector>

#include "blockflow/block.hpp"
#include "blockflow/params.hpp"
#include "blockflow/text.hpp"

namespace blockflow::builtin {

/// Charges `bytes` to the run's buffers (BuildInfo::budget) before they are allocated, or fails
/// parameter `key` with `need` ("needs a history buffer of 24 MiB (...)") and why they do not
/// fit: more than the limit, or more than the signals and the blocks before leave of it.
inline void charge_buffer(const Params& p, const std::string& key, const BuildInfo& b, double bytes,
                          const std::string& need) {
  if (const std::string why = b.buffer_refusal(bytes); !why.empty()) p.fail(key, need + ", " + why);
  b.charge_buffer(bytes);
}

/// The same from a block's constructor, with the build its Params belong to (Params::build();
/// a block made outside a build is held to BuildInfo's default limit alone).
inline void charge_buffer(const Params& p, const std::string& key, double bytes,
                          const std::string& need) {
  charge_buffer(p, key, p.build() ? *p.build() : BuildInfo{}, bytes, need);
}

/// Broadcasts a vector parameter of length 1 to `width`, or checks that its length is `width`.
inline std::vector<double> fit_width(const Params& p, const std::string& key, std::vector<double> v,
                                     std::size_t width) {
  if (v.size() == width) return v;
  if (v.size() == 1) return std::vector<double>(width, v[0]);
  p.fail(key, "has " + std::to_string(v.size()) + " elements but the signal has width " +
                  std::to_string(width) + " (give one value or " + std::to_string(width) + ")");
}

/// The width that a set of vector parameters implies: the longest; others must be 1 or equal.
inline std::size_t common_length(const Params& p, const std::vector<std::string>& keys) {
  std::size_t w = 1;
  for (const auto& k : keys)
    w = std::max(w, p.numbers(k).size());
  for (const auto& k : keys) {
    std::size_t n = p.numbers(k).size();
    if (n != 1 && n != w)
      p.fail(k, "has " + std::to_string(n) + " elements; other parameters have " +
                    std::to_string(w) + " (give one value or " + std::to_string(w) + ")");
  }
  return w;
}

/// The capacity (the next power of two) for `need` samples of width w, charged to the run's
/// buffers (BuildInfo::budget). Fails parameter `key` (the delay that sized the buffer, `samples`
/// = key/dt) when that history does not fit in what is left of the limit. A `need` beyond any
/// integer type is refused on its lower bound need * 8 w.
inline std::uint64_t history_capacity(const Params& p, const std::string& key, double need,
                                      double samples, std::size_t w, const BuildInfo& b) {
  const double width = static_cast<double>(w);
  double bytes = need * 8.0 * width;  // at least this: capacity >= need
  std::uint64_t capacity = 0;
  if (need < 0x1p62) {
    capacity = std::bit_ceil(static_cast<std::uint64_t>(need));
    bytes = static_cast<double>(capacity) * 8.0 * width;
  }
  charge_buffer(p, key, b, bytes,
                "needs a history buffer of " + mebibytes(bytes) + " (" + key + "/dt = " +
                    Params::show(samples) + " samples x width " + std::to_string(w) + ")");
  return capacity;
}

}  // namespace blockflow::builtin
