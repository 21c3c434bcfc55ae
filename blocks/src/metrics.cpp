// metrics: compares an estimate with a reference over a time window and reports, per element,
// max |error|, RMSE and mean error (bias), error = estimate - reference; with max_lag also the
// lag, the time shift that best aligns the two:
//
//   lag = argmin over tau in [-max_lag, max_lag] of  mean over t in the window of
//         (estimate(t) - reference(t - tau))^2,
//
// so lag > 0 means the estimate runs late. The mean is taken over the estimate's samples at
// t in [max(t_from, t_start + max_lag), min(t_to, t_end - max_lag)] (the same samples for every
// shift, whose partners then all exist), at shifts tau_j = j*h, h = lag_step (a multiple of the
// sample period: `period`, or dt when the metric samples every major step),
// accumulated from two ring buffers holding the last max_lag of both inputs: at major step n,
// shifts tau >= 0 pair estimate_n with reference_{n - tau/period}, shifts tau < 0 pair
// estimate_{n - |tau|/period} with reference_n. The grid minimum is refined to sub-step resolution
// by the vertex of the parabola through it and its neighbours.
// Memory: 2 * max_lag/period samples plus (2 max_lag/h + 1) sums per element, whatever the window.
#include <bit>
#include <cmath>
#include <limits>

#include "blockflow/block.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// A sum of squares that neither overflows nor underflows, whatever the terms' size: terms from
/// 2^250 on are squared scaled by 2^-600, terms below 2^-250 scaled by 2^600, so that no square
/// leaves the range of a double (2^-1022 .. 2^1024).
struct SquareSum {
  static constexpr double kBig = 0x1p250, kSmall = 0x1p-250;
  double sq = 0, large = 0, small = 0;  // of e^2, (e 2^-600)^2, (e 2^600)^2
  void add(double e) {
    const double a = std::abs(e);
    if (a >= kBig) [[unlikely]] {
      large += (e * 0x1p-600) * (e * 0x1p-600);
    } else if (a < kSmall) [[unlikely]] {
      small += (e * 0x1p600) * (e * 0x1p600);
    } else {
      sq += e * e;
    }
  }
  /// sqrt(sum / n).
  double rms(double n) const {
    if (large != 0) return std::sqrt(large / n + sq / n * 0x1p-600 * 0x1p-600) * 0x1p600;
    if (sq != 0) return std::sqrt(sq / n + small / n * 0x1p-600 * 0x1p-600);
    return std::sqrt(small / n) * 0x1p-600;
  }
};

/// The sums behind an element's RMSE and bias; errors from 2^250 on are summed scaled by 2^-600,
/// so that their sum cannot overflow either.
struct ErrorSums {
  double sum = 0, sum_large = 0;  // of e, of e 2^-600
  SquareSum squares;
  void add(double e) {
    if (std::abs(e) >= SquareSum::kBig) [[unlikely]]
      sum_large += e * 0x1p-600;
    else
      sum += e;
    squares.add(e);
  }
  double mean(double n) const {
    return sum_large == 0 ? sum / n : (sum_large / n + sum / n * 0x1p-600) * 0x1p600;
  }
  double rms(double n) const { return squares.rms(n); }
};

class Metrics : public Block, public Reporter {
 public:
  explicit Metrics(const Params& p)
      : params_(p),
        t_to_(p.has("t_to") ? p.number("t_to") : std::numeric_limits<double>::infinity()),
        max_lag_(p.has("max_lag") ? p.number("max_lag") : 0.0),
        period_(p.number("period")) {
    if (p.has("lag_step")) {
      if (!p.has("max_lag")) p.fail("lag_step", "needs max_lag");
      lag_step_ = p.number("lag_step");
    }
    declare_update();
  }

  json summary() const override {
    json elements = json::array();
    for (std::size_t i = 0; i < w_; ++i) {
      const double n = static_cast<double>(count_);
      json e = {{"estimate", name(0, i)},
                {"reference", name(1, i)},
                {"max_abs_error", count_ ? json(max_abs_[i]) : json()},
                {"rmse", count_ ? json(sums_[i].rms(n)) : json()},
                {"bias", count_ ? json(sums_[i].mean(n)) : json()}};
      if (K_ > 0) add_lag(e, i);
      elements.push_back(std::move(e));
    }
    json r = {{"type", "metrics"},
              {"t_from", t_from_},
              {"t_to", std::isfinite(t_to_) ? json(t_to_) : json("end")},
              {"samples", count_},
              {"elements", elements}};
    if (K_ > 0) r["max_lag"] = max_lag_;
    return r;
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (c.input_widths[0] != c.input_widths[1])
      c.fail_input(params_.file(), 1,
                   "estimate (" + c.input_sources[0] + ", width " +
                       std::to_string(c.input_widths[0]) + ") and reference (" +
                       c.input_sources[1] + ", width " + std::to_string(c.input_widths[1]) +
                       ") must have equal widths");
    // Without t_from the window starts with the run, which may be before t = 0.
    const bool given = params_.has("t_from");
    t_from_ = given ? params_.number("t_from") : c.build->t_start;
    if (!(t_to_ > t_from_))
      params_.fail("t_to",
                   (given ? "must be > t_from (" : "must be > the start of the run (t_start = ") +
                       Params::show(t_from_) + "), got " + Params::show(t_to_));
    if (t_from_ > c.build->t_end)
      params_.fail("t_from",
                   "is after the end of the run (t_end = " + Params::show(c.build->t_end) + ")");
    // Samples at every major step, or at t_start + j period on the runtime's clock.
    if (period_ > 0) {
      declare_periodic_update({.period = period_, .offset = 0, .samples_only = true});
    } else if (c.build->variable_step) {
      require_fixed_step(
          "without `period` it samples at every major step: give `period`, the "
          "time between its samples in s");
    }
    h_sample_ = period_ > 0 ? period_ : c.build->dt;
    // 1e-9 of a sample period, or a few of the doubles' spacing where the run's times are large.
    const double t_far = std::max(std::abs(c.build->t_start), std::abs(c.build->t_end));
    tolerance_ = std::max(1e-9 * h_sample_, 4 * (std::nextafter(t_far, HUGE_VAL) - t_far));
    w_ = static_cast<std::size_t>(c.input_widths[0]);
    sources_.assign(c.input_sources.begin(), c.input_sources.end());
    if (max_lag_ > 0) configure_lag(*c.build);
  }
  void do_initialize(double, Vec) override {
    count_ = 0;
    max_abs_.assign(w_, 0.0);
    sums_.assign(w_, ErrorSums{});
    step_ = 0;
    lag_sum_.assign((2 * K_ + 1) * w_, SquareSum{});
    lag_count_.assign(2 * K_ + 1, 0);
  }
  void do_update(double t, ConstVec, Inputs u) override {
    // Grid times t_start + k dt differ from their decimal values by rounding (3 x 0.1 >
    // 0.3): the window's ends take the grid points within tolerance_ of them.
    const bool in_window = t >= t_from_ - tolerance_ && t <= t_to_ + tolerance_;
    if (K_ > 0) update_lag(t >= lag_from_ - tolerance_ && t <= lag_to_ + tolerance_, u);
    if (!in_window) return;
    ++count_;
    for (std::size_t i = 0; i < w_; ++i) {
      const double e = u[0][i] - u[1][i];
      max_abs_[i] = std::max(max_abs_[i], std::abs(e));
      sums_[i].add(e);
    }
  }
  void do_outputs(double, ConstVec, Inputs, Outputs) override {}

 private:
  std::string name(std::size_t port, std::size_t i) const {
    return w_ == 1 ? sources_[port] : sources_[port] + "[" + std::to_string(i) + "]";
  }

  void configure_lag(const BuildInfo& b) {
    const auto need = [&](double bytes) {
      return "needs lag buffers of " + mebibytes(bytes) +
             " (max_lag/period = " + Params::show(max_lag_ / h_sample_) + " samples x width " +
             std::to_string(w_) + ")";
    };
    // Two rings of max_lag/period samples at the least: refused before the counts below become
    // integers, which a huge max_lag or lag_step would overflow.
    const double least = 2 * (max_lag_ / h_sample_) * (8.0 * static_cast<double>(w_) + 1);
    if (const std::string why = b.buffer_refusal(least); !why.empty())
      params_.fail("max_lag", need(least) + ", " + why);
    std::int64_t stride;  // h / the sample period
    if (lag_step_ > 0) {
      if (lag_step_ > max_lag_)
        params_.fail("max_lag", "must be >= lag_step (" + Params::show(lag_step_) + "), got " +
                                    Params::show(max_lag_));
      const double ratio = lag_step_ / h_sample_;
      if (std::abs(ratio - std::round(ratio)) > 1e-9 * ratio || ratio < 0.5)
        params_.fail("lag_step", "must be a whole multiple of the sample period (" +
                                     Params::show(h_sample_) + "), got " + Params::show(lag_step_));
      stride = static_cast<std::int64_t>(std::round(ratio));
    } else {  // about 50 shifts on each side
      stride = std::max<std::int64_t>(1, std::llround(max_lag_ / h_sample_ / 50));
    }
    const double k = std::floor(max_lag_ / (static_cast<double>(stride) * h_sample_) + 1e-9);
    if (k < 1)
      params_.fail("max_lag", "must be >= lag_step (" +
                                  Params::show(static_cast<double>(stride) * h_sample_) +
                                  "), got " + Params::show(max_lag_));
    const double span = k * static_cast<double>(stride) + 1;  // samples per ring
    const double bytes = 2 * static_cast<double>(std::bit_ceil(static_cast<std::uint64_t>(span))) *
                             (8.0 * static_cast<double>(w_) + 1) +
                         (2 * k + 1) * 8.0 * static_cast<double>(w_ + 1);
    charge_buffer(params_, "max_lag", b, bytes, need(bytes));
    // Shifts reach max_lag on both sides: keep the estimate's samples whose partners exist.
    const double margin = k * static_cast<double>(stride) * h_sample_ * (1 - 1e-12);
    lag_from_ = std::max(t_from_, b.t_start + margin);
    lag_to_ = std::min(t_to_, b.t_end - margin);
    if (!(lag_to_ >= lag_from_))
      params_.fail("max_lag",
                   "leaves no samples: the lag is computed over [max(t_from, t_start + "
                   "max_lag), min(t_to, t_end - max_lag)], here [" +
                       Params::show(lag_from_) + ", " + Params::show(lag_to_) + "]");
    K_ = static_cast<std::size_t>(k);
    stride_ = static_cast<std::size_t>(stride);
    h_ = static_cast<double>(stride) * h_sample_;
    ring_ = std::bit_ceil(static_cast<std::uint64_t>(span));
    est_ring_.assign(ring_ * w_, 0.0);
    ref_ring_.assign(ring_ * w_, 0.0);
    win_ring_.assign(ring_, 0);
  }

  // Shift index j in [-K, K] is stored at slot j + K.
  void update_lag(bool in_lag_window, Inputs u) {
    const std::uint64_t n = step_++, mask = ring_ - 1;
    std::copy(u[0].begin(), u[0].end(), &est_ring_[(n & mask) * w_]);
    std::copy(u[1].begin(), u[1].end(), &ref_ring_[(n & mask) * w_]);
    win_ring_[n & mask] = in_lag_window;
    const double* e_now = &est_ring_[(n & mask) * w_];
    const double* r_now = &ref_ring_[(n & mask) * w_];
    for (std::size_t j = 0; j <= K_; ++j) {
      const std::uint64_t back = j * stride_;
      if (back > n) break;
      const std::uint64_t k = (n - back) & mask;
      if (in_lag_window) {  // tau = +j h: estimate_n - reference_{n-back}
        const double* r = &ref_ring_[k * w_];
        SquareSum* acc = &lag_sum_[(K_ + j) * w_];
        for (std::size_t i = 0; i < w_; ++i)
          acc[i].add(e_now[i] - r[i]);
        ++lag_count_[K_ + j];
      }
      if (j > 0 && win_ring_[k]) {  // tau = -j h: estimate_{n-back} - reference_n
        const double* e = &est_ring_[k * w_];
        SquareSum* acc = &lag_sum_[(K_ - j) * w_];
        for (std::size_t i = 0; i < w_; ++i)
          acc[i].add(e[i] - r_now[i]);
        ++lag_count_[K_ - j];
      }
    }
  }

  void add_lag(json& e, std::size_t i) const {
    // RMS values (their squares could overflow); the same minimum as the mean squares'.
    auto rms = [&](std::size_t slot) {
      return lag_sum_[slot * w_ + i].rms(static_cast<double>(lag_count_[slot]));
    };
    std::size_t best = 0;
    bool found = false;
    // (Before a run, summary() is asked for its keys: nothing is counted yet.)
    for (std::size_t slot = 0; slot < lag_count_.size(); ++slot)
      if (lag_count_[slot] > 0 && (!found || rms(slot) < rms(best))) best = slot, found = true;
    if (!found) {
      e["lag"] = nullptr;
      e["rmse_at_lag"] = nullptr;
      return;
    }
    double offset = 0;  // parabolic refinement, in steps of h
    if (best > 0 && best < 2 * K_ && lag_count_[best - 1] > 0 && lag_count_[best + 1] > 0) {
      // The vertex of the parabola through the mean squares, which scaling all three by
      // 1/rms(best)^2 does not move.
      const double r1 = rms(best);
      const auto m = [&](std::size_t slot) {
        const double r = r1 > 0 ? rms(slot) / r1 : rms(slot);
        return r * r;
      };
      const double m0 = m(best - 1), m1 = m(best), m2 = m(best + 1);
      const double curv = m0 - 2 * m1 + m2;
      if (curv > 0) offset = std::clamp(0.5 * (m0 - m2) / curv, -0.5, 0.5);
    }
    e["lag"] = (static_cast<double>(best) - static_cast<double>(K_) + offset) * h_;
    e["rmse_at_lag"] = rms(best);
    e["lag_at_limit"] = best == 0 || best == 2 * K_;
  }

  Params params_;
  double t_from_ = 0, t_to_;  // t_from_: set in configure
  double tolerance_ = 0;      // of the window's ends
  double max_lag_ = 0, lag_step_ = 0;
  double lag_from_ = 0, lag_to_ = 0;  // the estimate's times used for the lag
  std::size_t K_ = 0, stride_ = 1;    // shifts j in [-K, K], tau_j = j*h, h = stride*sample period
  double h_ = 0;
  double period_;        // the parameter: 0, every major step
  double h_sample_ = 0;  // the time between samples: period, or dt
  std::uint64_t ring_ = 0, step_ = 0;
  std::vector<double> est_ring_, ref_ring_;
  std::vector<SquareSum> lag_sum_;
  std::vector<char> win_ring_;
  std::vector<std::int64_t> lag_count_;
  std::size_t w_ = 0;
  std::vector<std::string> sources_;
  std::int64_t count_ = 0;
  std::vector<double> max_abs_;
  std::vector<ErrorSums> sums_;
};

}  // namespace

void register_metrics(Registry& r) {
  r.add<Metrics>(
      {.name = "metrics",
       .doc = "Compares estimate with reference over [t_from, t_to]: per element max |error|, "
              "RMSE and bias (mean error), error = estimate - reference; with max_lag also the "
              "lag that best aligns them and the RMSE at that lag.",
       .params = {param::number("t_from", param::kOptional,
                                "start of the window, s (default: the start of the run)"),
                  param::number("t_to", param::kOptional,
                                "end of the window, s (default: the end of the run)"),
                  param::number("max_lag", param::kOptional,
                                "also report lag, argmin over tau in [-max_lag, max_lag] of the "
                                "RMS of estimate(t) - reference(t - tau) over t in [max(t_from, "
                                "t_start + max_lag), min(t_to, t_end - max_lag)], s (lag > 0: "
                                "the estimate is late), refined between grid points by a "
                                "parabola; and rmse_at_lag",
                                kPositive),
                  param::number("lag_step", param::kOptional,
                                "grid of tau, s: a multiple of the sample period (default: "
                                "about max_lag/50)",
                                kPositive),
                  param::number("period", 0.0,
                                "time between samples, s, from t_start on (0: every major "
                                "step, under a fixed step only)",
                                kNonNegative)},
       .inputs = {{"estimate", "inherited", "the estimate", false},
                  {"reference", "as estimate", "the truth it is compared with", false}},
       .outputs = {}});
}

}  // namespace blockflow::builtin
