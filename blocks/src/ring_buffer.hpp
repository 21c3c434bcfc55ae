// The input history of the delay blocks (transport_delay, variable_delay): a ring buffer of the
// samples of width w taken at the major steps, with linear and 4-point Lagrange (cubic)
// interpolation at a fractional position. Everything is inline: transport_delay's outputs are on
// the hot path, and bench/fused.hpp repeats this arithmetic to compare with it bit for bit.
#pragma once

#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "blockflow/params.hpp"

namespace blockflow::builtin {

/// Samples 0, 1, ... of width w, the newest `capacity` of them kept: sample k at slot k & mask.
class RingHistory {
 public:
  /// Allocates `capacity` (a power of two) zero samples of width `width`, and empties.
  void assign(std::uint64_t capacity, std::size_t width) {
    w_ = width;
    mask_ = capacity - 1;
    data_.assign(capacity * width, 0.0);
    count_ = 0;
  }
  void clear() { count_ = 0; }
  /// Appends u (width w) as sample count().
  void push(std::span<const double> u) {
    std::copy(u.begin(), u.end(), &data_[(count_ & mask_) * w_]);
    ++count_;
  }

  std::uint64_t count() const { return count_; }
  /// Sample k (one of the newest `capacity`): w values.
  const double* sample(std::int64_t k) const {
    return &data_[(static_cast<std::uint64_t>(k) & mask_) * w_];
  }
  void copy_sample(std::int64_t k, double* out) const {
    const double* h = sample(k);
    std::copy(h, h + w_, out);
  }

  /// out = the 4-point Lagrange interpolation at position s on samples j0..j0+3.
  void cubic(double s, std::int64_t j0, double* out) const {
    const Weights w = weights(s - static_cast<double>(j0));
    const double* h0 = sample(j0);
    const double* h1 = sample(j0 + 1);
    const double* h2 = sample(j0 + 2);
    const double* h3 = sample(j0 + 3);
    for (std::size_t e = 0; e < w_; ++e)
      out[e] = w.w0 * h0[e] + w.w1 * h1[e] + w.w2 * h2[e] + w.w3 * h3[e];
  }
  /// Element e of cubic(s, j0).
  double cubic(double s, std::int64_t j0, std::size_t e) const {
    const Weights w = weights(s - static_cast<double>(j0));
    return w.w0 * sample(j0)[e] + w.w1 * sample(j0 + 1)[e] + w.w2 * sample(j0 + 2)[e] +
           w.w3 * sample(j0 + 3)[e];
  }

  /// out = the linear interpolation at position s on samples i, i + 1.
  void linear(double s, std::int64_t i, double* out) const {
    const double f = s - static_cast<double>(i);
    const double* h0 = sample(i);
    const double* h1 = sample(i + 1);
    for (std::size_t e = 0; e < w_; ++e)
      out[e] = h0[e] + f * (h1[e] - h0[e]);
  }
  /// Element e of linear(s, i).
  double linear(double s, std::int64_t i, std::size_t e) const {
    const double f = s - static_cast<double>(i);
    const double h0 = sample(i)[e], h1 = sample(i + 1)[e];
    return h0 + f * (h1 - h0);
  }

 private:
  struct Weights {
    double w0, w1, w2, w3;
  };
  /// The Lagrange weights of samples j0..j0+3 at x = s - j0.
  static Weights weights(double x) {
    const double a = x, b = x - 1, c = x - 2, d = x - 3;
    return {-(b * c * d) * (1.0 / 6), a * c * d * 0.5, -(a * b * d) * 0.5, a * b * c * (1.0 / 6)};
  }

  std::size_t w_ = 0;
  std::uint64_t mask_ = 0, count_ = 0;
  std::vector<double> data_;
};

/// The capacity (the next power of two) for `need` samples of width w. Fails parameter `key`
/// (the delay that sized the buffer, `samples` = key/dt) when that history would take more than
/// max_bytes. A `need` beyond any integer type is refused on its lower bound need * 8 w.
inline std::uint64_t history_capacity(const Params& p, const std::string& key, double need,
                                      double samples, std::size_t w, std::size_t max_bytes) {
  const double width = static_cast<double>(w), limit = static_cast<double>(max_bytes);
  double bytes = need * 8.0 * width;  // at least this: capacity >= need
  std::uint64_t capacity = 0;
  if (need < 0x1p62) {
    capacity = std::bit_ceil(static_cast<std::uint64_t>(need));
    bytes = static_cast<double>(capacity) * 8.0 * width;
  }
  const double mib = bytes / 1048576.0;
  if (!(bytes <= limit))
    p.fail(key, "needs a history buffer of " +
                    (mib < 1e12 ? std::to_string(mib) : Params::show(mib)) + " MiB (" + key +
                    "/dt = " + Params::show(samples) + " samples x width " + std::to_string(w) +
                    "), more than the " + std::to_string(max_bytes / 1048576.0) + " MiB limit");
  return capacity;
}

}  // namespace blockflow::builtin
