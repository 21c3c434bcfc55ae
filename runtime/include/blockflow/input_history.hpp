// InputHistory: an input of a block at the major steps, kept by the runtime (Block::record_input)
// in a ring buffer of samples of width w, with linear and 4-point Lagrange (cubic) interpolation
// at a fractional position. The delays (transport_delay, variable_delay) are built on it, and any
// block that needs its input's past can be.
//
// The runtime appends the sample, so the block needs no update() for it; and the history notes
// whether a read depended on how many samples there were (a stencil clamped at the newest
// sample), which is exactly when appending one changes what the read gives. The runtime reads
// that note to decide whether the step's first solver stage, at the time the sample was taken,
// must evaluate the block again (evaluation_plan.cpp): nothing for the block to declare.
//
// Everything is inline: transport_delay's outputs are on the hot path, and bench/fused.hpp
// repeats this arithmetic to compare with it bit for bit.
#pragma once

#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

namespace blockflow {

/// Samples 0, 1, ... of width w, the newest `capacity` of them kept: sample k at slot k & mask.
class InputHistory {
 public:
  /// Allocates `capacity` (a power of two) zero samples of width `width`, and empties. A block
  /// sizes its history in configure() and charges it to the run's budget (BuildInfo::budget).
  void assign(std::uint64_t capacity, std::size_t width) {
    w_ = width;
    mask_ = capacity - 1;
    data_.assign(capacity * width, 0.0);
    clear();
  }
  /// Empties the history (the runtime, at the start of each run).
  void clear() {
    count_ = 0;
    read_newest_ = false;
  }
  /// Appends u (width w) as sample count() (the runtime, at each major step, after the updates).
  void push(std::span<const double> u) {
    double* to = &data_[(count_ & mask_) * w_];
    if (w_ == 1) [[likely]] {
      *to = u[0];  // a scalar signal, the usual case: no call to copy one value
    } else {
      std::copy(u.begin(), u.end(), to);
    }
    ++count_;
  }

  std::uint64_t count() const { return count_; }
  std::size_t width() const { return w_; }
  std::uint64_t capacity() const { return data_.empty() ? 0 : mask_ + 1; }
  /// Whether a read since the last call may give another value once one more sample is pushed:
  /// its stencil reached the newest sample (clamped there, or held it), or the history was too
  /// short for the stencil. Clears the note. The runtime calls it when it pushes.
  bool take_read_newest() {
    const bool r = read_newest_;
    read_newest_ = false;
    return r;
  }
  /// Sample k (one of the newest `capacity`): w values.
  const double* sample(std::int64_t k) const {
    return &data_[(static_cast<std::uint64_t>(k) & mask_) * w_];
  }

  /// out = the history at position s (in samples since sample 0), by the one rule of both
  /// delays: `initial` (w values) before sample 0 or while empty; the newest sample at or past
  /// it, since later values are not known yet; otherwise 4-point Lagrange on samples j0..j0+3,
  /// centred on [floor s, floor s + 1] where the history allows (when `cubic` and there are 4
  /// samples), or linear between the two neighbours.
  void interpolate(double s, bool cubic, const double* initial, double* out) const {
    const Stencil at = locate(s, cubic);
    if (at.kind == Stencil::kCubic && w_ == 1) [[likely]] {
      // A scalar signal inside the history, the usual case, inline; the rest out of line, so
      // that this path saves no registers.
      const Weights w = weights(s - static_cast<double>(at.j));
      *out = w(*sample(at.j), *sample(at.j + 1), *sample(at.j + 2), *sample(at.j + 3));
      return;
    }
    interpolate_at(at, s, initial, out);
  }
  /// Element e only of interpolate(s, cubic, initial, out): writes out[e].
  void interpolate(double s, bool cubic, const double* initial, double* out, std::size_t e) const {
    fill(locate(s, cubic), s, initial, out, e, e + 1);
  }

 private:
  /// Which samples interpolate() reads: j0 of the cubic stencil, the first of the linear pair,
  /// or the one sample.
  struct Stencil {
    enum Kind { kCubic, kLinear, kSample, kInitial, kNotANumber } kind;
    std::int64_t j;
  };

  /// interpolate() at the stencil `at` found for s: every case but the common one.
  [[gnu::noinline]] void interpolate_at(Stencil at, double s, const double* initial,
                                        double* out) const {
    fill(at, s, initial, out, 0, w_);
  }
  /// out[e] for the elements e in [first, last) at the stencil `at` found for s.
  void fill(Stencil at, double s, const double* initial, double* out, std::size_t first,
            std::size_t last) const {
    switch (at.kind) {
      case Stencil::kCubic: {
        const Weights w = weights(s - static_cast<double>(at.j));
        const double* h0 = sample(at.j);
        const double* h1 = sample(at.j + 1);
        const double* h2 = sample(at.j + 2);
        const double* h3 = sample(at.j + 3);
        for (std::size_t e = first; e < last; ++e)
          out[e] = w(h0[e], h1[e], h2[e], h3[e]);
        return;
      }
      case Stencil::kLinear: {
        const double f = s - static_cast<double>(at.j);
        const double* h0 = sample(at.j);
        const double* h1 = sample(at.j + 1);
        for (std::size_t e = first; e < last; ++e)
          out[e] = h0[e] + f * (h1[e] - h0[e]);
        return;
      }
      case Stencil::kSample:
        std::copy(sample(at.j) + first, sample(at.j) + last, out + first);
        return;
      case Stencil::kInitial:
        std::copy(initial + first, initial + last, out + first);
        return;
      case Stencil::kNotANumber:
        std::fill(out + first, out + last, std::numeric_limits<double>::quiet_NaN());
        return;
    }
  }
  Stencil locate(double s, bool cubic) const {
    const auto n = static_cast<std::int64_t>(count_);
    if (cubic && s >= 1) {
      // The common case first: the stencil i-1..i+2 lies inside the history, so no clamping and
      // no special case applies (the general code below finds the same).
      const auto i = static_cast<std::int64_t>(s);
      if (i + 2 < n) [[likely]]
        return {Stencil::kCubic, i - 1};
    }
    // Below, every case whose stencil depends on n notes so (read_newest_): the empty history,
    // the newest sample held, a cubic stencil clamped at the newest sample, a linear pair for
    // want of four samples. Before sample 0, or inside the history, a new sample changes nothing.
    if (s < -1e-9) return {Stencil::kInitial, 0};
    if (n == 0) {
      read_newest_ = true;
      return {Stencil::kInitial, 0};
    }
    // A NaN position (a NaN delay input) gives NaN, which the run's finiteness check reports.
    if (!(s >= -1e-9)) {
      read_newest_ = true;
      return {Stencil::kNotANumber, 0};
    }
    const std::int64_t last = n - 1;
    const auto i = static_cast<std::int64_t>(std::max(s, 0.0));
    if (i >= last) {  // at the newest sample, up to rounding
      read_newest_ = true;
      return {Stencil::kSample, last};
    }
    if (cubic && last >= 3) {
      if (i + 2 > last) read_newest_ = true;
      return {Stencil::kCubic, std::clamp<std::int64_t>(i - 1, 0, last - 3)};
    }
    if (cubic) read_newest_ = true;  // linear until there are four samples
    return {Stencil::kLinear, i};
  }

  struct Weights {
    double w0, w1, w2, w3;
    /// The cubic through the values of samples j0..j0+3.
    double operator()(double h0, double h1, double h2, double h3) const {
      return w0 * h0 + w1 * h1 + w2 * h2 + w3 * h3;
    }
  };
  /// The Lagrange weights of samples j0..j0+3 at x = s - j0.
  static Weights weights(double x) {
    const double a = x, b = x - 1, c = x - 2, d = x - 3;
    return {-(b * c * d) * (1.0 / 6), a * c * d * 0.5, -(a * b * d) * 0.5, a * b * c * (1.0 / 6)};
  }

  std::size_t w_ = 0;
  std::uint64_t mask_ = 0, count_ = 0;
  std::vector<double> data_;
  mutable bool read_newest_ = false;  // see take_read_newest()
};

}  // namespace blockflow
