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
// A fixed-step run reads the history by position (samples since sample 0, which is t_start):
// the samples are a grid of dt. A variable-step run's samples are at the ends of the solver's
// steps, wherever they fall, so a history made `timed` keeps each sample's time too and is read
// by time (interpolate_time), with the same rule on a grid of any spacing.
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
#include <stdexcept>
#include <string>
#include <vector>

namespace blockflow {

/// Samples 0, 1, ... of width w, the newest `capacity` of them kept: sample k at slot k & mask.
class InputHistory {
 public:
  /// Allocates `capacity` (a power of two) zero samples of width `width`, and empties. A block
  /// sizes its history in configure() and charges it to the run's budget (BuildInfo::budget).
  /// With `span` > 0 the history is timed: it keeps each sample's time, is read by time, and
  /// its readers look back at most `span` seconds from the newest time (push() checks that the
  /// capacity holds them).
  void assign(std::uint64_t capacity, std::size_t width, double span = 0) {
    w_ = width;
    mask_ = capacity - 1;
    data_.assign(capacity * width, 0.0);
    times_.assign(span > 0 ? capacity : 0, 0.0);
    span_ = span;
    clear();
  }
  /// Empties the history (the runtime, at the start of each run).
  void clear() {
    count_ = 0;
    hint_ = 0;
    read_newest_ = false;
  }
  bool timed() const { return !times_.empty(); }
  /// Appends u (width w) as sample count(), taken at time t (the runtime, at each major step,
  /// after the updates). @throws std::length_error when a timed history would drop a sample
  /// that its readers may still need: more samples in `span` than its capacity.
  void push(double t, std::span<const double> u) {
    if (!times_.empty()) {
      // Kept after this push: samples count_ + 1 - capacity on; the oldest two of them must be
      // at or before t - span for the reads of the window (a cubic stencil around its start).
      const std::uint64_t capacity = mask_ + 1;
      if (count_ + 1 > capacity && times_[(count_ + 2 - capacity) & mask_] > t - span_) [[unlikely]]
        throw std::length_error(
            "its input's history holds " + std::to_string(capacity) +
            " samples, fewer than the solver's steps over the span it reads: give "
            "simulation.dt (which sizes the histories of variable-step runs, 4 samples per dt) "
            "a smaller value, or raise --max-buffer-mb");
      times_[count_ & mask_] = t;
    }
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
  /// The time of sample k of a timed history.
  double time(std::int64_t k) const { return times_[static_cast<std::uint64_t>(k) & mask_]; }

  /// out = a timed history at time `t`, by the rule of interpolate() on the samples' own times:
  /// `initial` before sample 0 (or while empty), the newest sample at or past it, else 4-point
  /// Lagrange on the samples around t (at their unequal times) when `cubic` and there are 4, or
  /// linear between the two neighbours.
  void interpolate_time(double t, bool cubic, const double* initial, double* out) const {
    fill_time(locate_time(t, cubic), t, initial, out, 0, w_);
  }
  /// Element e only of interpolate_time(t, cubic, initial, out): writes out[e].
  void interpolate_time(double t, bool cubic, const double* initial, double* out,
                        std::size_t e) const {
    fill_time(locate_time(t, cubic), t, initial, out, e, e + 1);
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

  /// The stencil of interpolate_time() for time t: what locate() finds for a position, with
  /// the samples' times in place of their indices.
  Stencil locate_time(double t, bool cubic) const {
    const auto n = static_cast<std::int64_t>(count_);
    if (n == 0) {
      read_newest_ = true;
      return {Stencil::kInitial, 0};
    }
    if (!(t == t)) {
      read_newest_ = true;
      return {Stencil::kNotANumber, 0};
    }
    const std::int64_t last = n - 1;
    const std::int64_t first =
        n > static_cast<std::int64_t>(mask_ + 1) ? n - static_cast<std::int64_t>(mask_ + 1) : 0;
    // Before sample 0 (t_start), up to rounding of the times.
    const double t0 = time(first);
    if (first == 0 && t < t0 - 1e-12 * (std::abs(t0) + span_)) return {Stencil::kInitial, 0};
    if (t >= time(last)) {
      read_newest_ = true;
      return {Stencil::kSample, last};
    }
    // j: the last sample at or before t. Reads move little between calls, so from the last one.
    std::int64_t j = std::clamp<std::int64_t>(static_cast<std::int64_t>(hint_), first, last - 1);
    while (j + 1 < last && time(j + 1) <= t)
      ++j;
    while (j > first && time(j) > t)
      --j;
    hint_ = static_cast<std::uint64_t>(j);
    if (cubic && last - first >= 3) {
      if (j + 2 > last) read_newest_ = true;
      return {Stencil::kCubic, std::clamp<std::int64_t>(j - 1, first, last - 3)};
    }
    if (cubic) read_newest_ = true;  // linear until there are four samples
    return {Stencil::kLinear, j};
  }
  void fill_time(Stencil at, double t, const double* initial, double* out, std::size_t first,
                 std::size_t last) const {
    if (at.kind == Stencil::kCubic) {
      const double x0 = time(at.j), x1 = time(at.j + 1), x2 = time(at.j + 2), x3 = time(at.j + 3);
      const double a = t - x0, b = t - x1, c = t - x2, d = t - x3;
      const Weights w{b * c * d / ((x0 - x1) * (x0 - x2) * (x0 - x3)),
                      a * c * d / ((x1 - x0) * (x1 - x2) * (x1 - x3)),
                      a * b * d / ((x2 - x0) * (x2 - x1) * (x2 - x3)),
                      a * b * c / ((x3 - x0) * (x3 - x1) * (x3 - x2))};
      const double* h0 = sample(at.j);
      const double* h1 = sample(at.j + 1);
      const double* h2 = sample(at.j + 2);
      const double* h3 = sample(at.j + 3);
      for (std::size_t e = first; e < last; ++e)
        out[e] = w(h0[e], h1[e], h2[e], h3[e]);
      return;
    }
    if (at.kind == Stencil::kLinear) {
      const double f = (t - time(at.j)) / (time(at.j + 1) - time(at.j));
      const double* h0 = sample(at.j);
      const double* h1 = sample(at.j + 1);
      for (std::size_t e = first; e < last; ++e)
        out[e] = h0[e] + f * (h1[e] - h0[e]);
      return;
    }
    fill(at, 0, initial, out, first, last);  // a sample, the initial value or NaN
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
  std::vector<double> times_;  // timed histories: each sample's time, at its slot
  double span_ = 0;
  mutable std::uint64_t hint_ = 0;    // timed: the sample the last read found
  mutable bool read_newest_ = false;  // see take_read_newest()
};

}  // namespace blockflow
