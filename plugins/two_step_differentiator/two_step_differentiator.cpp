// two_step_differentiator: eqs. (3)-(4), with the Delta + Delta_g correction of eqs. (17)-(18).
// Stage 1 is the high-gain chain (D = 0); stage 2 is the same chain with gains shifted by
// D = Delta + Delta_g and driven by stage 1's error, so x_{i,2} -> v^(i-1)(t), the present, or,
// with Delta_g > 0, v^(i-1)(t + Delta_g): a lead that a following filter of delay Delta_g (the
// "high-order integral chain" of Remark 2) takes back.
//
// Stage 2 is computed, by default, as what eq. (4) makes it: with z = x_2 - exp(D A) x_1,
// eqs. (3)-(4) give dz/dt = A z (the gains g(D) = exp(D A) g(0), and exp(D A) commutes with the
// chain A), so from z(0) = 0 stage 2 is exactly exp(D A) x_1, the Taylor shift of stage 1, at
// every t, the schedule R(t) included. Integrating eq. (4) as written (stage2: "integrate") adds
// n states whose difference z has no damping at all: A is nilpotent, so the rounding each step
// leaves in z grows as a polynomial of degree n - 1 in t (at n = 6, R = 100, t = 200 it is 1e-2
// in v, 1e6 times the steady-state error).
//
// delta_g is one of
//   a number                                  Delta_g itself, s;
//   {"group_delay_of": "<id>" | ["<id>", ...]} the sum of those blocks' LinearFilter::group_delay()
//                                             (linear filters such as lowpass: m*tau);
//   {"tune": {"omega": w, "filter": ..., ...}} chosen at build time, see tune_delta_g().
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <vector>

#include "blockflow/differentiator/chain.hpp"
#include "blockflow/differentiator/delay_spec.hpp"
#include "blockflow/plugin.hpp"

namespace blockflow::differentiator {
namespace {

using cplx = std::complex<double>;

class TwoStepDifferentiator : public Block, public KnownModes, public Reporter {
 public:
  explicit TwoStepDifferentiator(const Params& p)
      : params_(p), cfg_(parse_chain(p)), delta_(p.number("delta")) {
    n_ = static_cast<std::size_t>(cfg_.order);
    integrate_ = p.is("stage2", "integrate");
    parse_delta_g(p.raw("delta_g"));
    stage1_ = ShiftedGains(cfg_.k, 0.0);  // eq. (3) / (17)
    if (mode_ == Mode::kNumber) set_delta_g(delta_g_, "delta_g");
    g_.assign(integrate_ ? 2 * n_ : n_, 0.0);
    declare_states(integrate_ ? 2 * n_ : n_);
    declare_output_states("stage1", 0);                   // x_{.,1}
    if (integrate_) declare_output_states("stage2", n_);  // x_{.,2}, eq. (4) integrated
    declare_state_scales(chain_state_scales(cfg_, integrate_ ? 2 : 1));
  }

  std::vector<std::complex<double>> eigenvalues() const override { return chain_eigenvalues(cfg_); }

  json summary() const override {
    if (mode_ == Mode::kNumber) return nullptr;
    json r = {{"type", "two_step_differentiator"},
              {"delta", delta_},
              {"delta_g", delta_g_},
              {"delta_g_from", mode_ == Mode::kGroupDelay ? "group_delay_of" : "tune"}};
    if (mode_ == Mode::kGroupDelay) r["blocks"] = delay_g_spec_.blocks();
    if (mode_ == Mode::kTune) {
      r["omega"] = omega_;
      r["filter"] = ids_;
      r["element"] = element_;
      r["steady_state_error"] = tune_error(delta_g_);
      r["steady_state_error_uncorrected"] = tune_error(0.0);
    }
    return r;
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (mode_ == Mode::kGroupDelay) {
      set_delta_g(delay_g_spec_.resolve(c, params_, this, "differentiator"),
                  "delta_g/group_delay_of");
    } else if (mode_ == Mode::kTune) {
      filter_ = 1.0;
      filter_delay_ = 0;
      for (std::size_t i = 0; i < ids_.size(); ++i) {
        const LinearFilter* f = linear_block(c, ids_[i], ids_at(i));
        filter_ *= f->frequency_response(omega_);
        filter_delay_ += f->group_delay();
      }
      const double dg = tune_delta_g();
      if (!std::isfinite(tune_error(dg)))
        params_.fail_at("delta_g/tune/omega",
                        "gives no finite steady-state error to minimise (at omega = " +
                            Params::show(omega_) + " the responses overflow)");
      set_delta_g(dg, "delta_g/tune");
    }
  }
  /// Stage 1 is its states; stage 2 is its own states (integrate) or exp(D A) x_{.,1}, eq. (4)'s
  /// exact solution from rest (shift).
  template <class Size>
  void stage_outputs(ConstVec x, Outputs y, Size n) const {
    std::copy_n(x.data(), n, y[0].data());
    if (integrate_)
      std::copy_n(x.data() + n, n, y[1].data());
    else
      taylor_shift(shift_.data(), x.data(), y[1].data(), n);
  }
  void do_outputs(double, ConstVec x, Inputs, Outputs y) override { stage_outputs(x, y, n_); }
  /// The derivatives of stage 1 (and of stage 2 when it is integrated) for order N = n.
  template <class Size>
  void chain_step(double t, ConstVec x, Inputs u, Vec dx, Size n) {
    // Once R is R0 for good, its gains are in g_: the common case tests that and calls nothing
    // (so it saves no registers); the rest (pow, the gains) is out of line.
    if (!(cfg_.R.constant_at(t) && R_ == cfg_.R.R0)) [[unlikely]]
      return ramp_step(t, x.data(), u[0][0], dx.data(), n);
    stages(x.data(), u[0][0], dx.data(), n);
  }

 private:
  template <class Size>
  [[gnu::noinline]] void ramp_step(double t, const double* x, double u, double* dx, Size n) {
    if (const double R = cfg_.R(t); R != R_) {
      stage1_.evaluate(R, g_.data(), n);
      if (integrate_) stage2_.evaluate(R, g_.data() + n, n);  // the shift needs no gains
      R_ = R;
    }
    stages(x, u, dx, n);
  }
  template <class Size>
  void stages(const double* x, double u, double* dx, Size n) const {
    const double e = u - x[0];                  // v(t - Delta) - x_{1,1}: drives both stages
    chain_derivatives(x, g_.data(), e, dx, n);  // eq. (17)
    if (integrate_) chain_derivatives(x + n, g_.data() + n, e, dx + n, n);  // eq. (18)
  }

  enum class Mode { kNumber, kGroupDelay, kTune };

  void parse_delta_g(const json& v) {
    const Params& p = params_;
    if (delay_g_spec_.parse(p, "delta_g")) {  // a number, or group_delay_of
      mode_ = delay_g_spec_.from_blocks() ? Mode::kGroupDelay : Mode::kNumber;
      delta_g_ = delay_g_spec_.value();
      return;
    }
    const std::string expected =
        "must be a number, {\"group_delay_of\": \"<block id>\" or [ids]} or {\"tune\": "
        "{\"omega\": w}}";
    if (!v.is_object() || v.size() != 1) p.fail("delta_g", expected + ", got " + v.dump());
    if (!v.contains("tune"))
      p.fail_at("delta_g/" + json_pointer_token(v.begin().key()),
                "unknown key '" + v.begin().key() + "': delta_g " + expected);
    mode_ = Mode::kTune;
    const json& t = v["tune"];
    if (!t.is_object())
      p.fail_at("delta_g/tune",
                "must be an object {\"omega\": w, \"filter\": \"<id>\"}, got " + t.dump());
    for (const auto& [key, val] : t.items())
      if (key != "omega" && key != "filter" && key != "element" && key != "range")
        p.fail_at("delta_g/tune/" + json_pointer_token(key),
                  "unknown key '" + key + "' (expected omega, filter, element, range)");
    Params s(t, p.file(), p.pointer() + "/delta_g/tune");
    omega_ = s.positive("omega");
    if (s.has("filter")) {
      list_ = t["filter"].is_array();
      ids_ = block_ids(p, "delta_g/tune/filter", t["filter"]);
    }
    if (s.has("element"))
      element_ = static_cast<std::size_t>(s.integer("element", 0, cfg_.order - 1));
    if (s.has("range")) {
      const auto r = s.numbers("range");
      if (r.size() != 2 || !(r[0] < r[1]))
        s.fail("range", "must be [lo, hi] with lo < hi, got " + t["range"].dump());
      if (r[0] < -delta_)
        s.fail_at("range/0",
                  "must be >= -delta (" + Params::show(-delta_) + "), got " + Params::show(r[0]));
      range_ = {r[0], r[1]};
      has_range_ = true;
    }
  }

  std::string ids_at(std::size_t i) const {
    return list_ ? "delta_g/tune/filter/" + std::to_string(i) : "delta_g/tune/filter";
  }

  /// The tune filter `id`, checked to be a linear filter.
  const LinearFilter* linear_block(const Configuration& c, const std::string& id,
                                   const std::string& at) const {
    const Block* b = c.find_block ? c.find_block(id) : nullptr;
    if (!b) params_.fail_at(at, "no block '" + id + "' in the graph");
    if (b == this) params_.fail_at(at, "'" + id + "' is this differentiator itself");
    const auto* filter = capability<LinearFilter>(*b);
    if (!filter)
      params_.fail_at(
          at, "block '" + id + "' is not a linear filter: it reports no frequency response");
    return filter;
  }

  void set_delta_g(double dg, const std::string& at) {
    if (!(delta_ + dg >= 0))
      params_.fail_at(at, "delta + delta_g must be >= 0, got " + Params::show(delta_ + dg) +
                              " (delta_g = " + Params::show(dg) + ")");
    delta_g_ = dg;
    stage2_ = ShiftedGains(cfg_.k, delta_ + delta_g_);  // eq. (4) / (18): D = Delta + Delta_g
    taylor_coefficients(delta_ + delta_g_, n_, shift_.data());  // exp(D A)
    // Stage 2's gains are stage 1's plus terms in D >= 0: stage 1 first, for the message.
    check_gains_finite(params_, stage1_, cfg_.R);
    check_gains_finite(params_, stage2_, cfg_.R, delta_ + delta_g_,
                       delta_g_ > delta_ ? at : std::string("delta"));
    R_ = std::nan("");
  }

  /// The steady-state error amplitude that tune minimises, at s = j omega and the final gain
  /// R0 (the end of a schedule, eq. 16):
  ///   | X_{i,2}(s)/V(s) * F(s) - s^i |,
  ///   X_{i,2}(s)/V(s) = chain_response(g(Delta + Delta_g), l, i, s) * e^{-s Delta},
  /// i = element (0: x_{1,2}, the estimate of v), F the product of the named filters' frequency
  /// responses (1 without a filter): the amplitude of the steady-state error of the (filtered)
  /// estimate against the present v^(i)(t) for a unit sine v = sin(omega t).
  double tune_error(double dg) const {
    const double R = cfg_.R.R0;
    const auto l = ShiftedGains(cfg_.k, 0.0).evaluate(R);
    const auto g = ShiftedGains(cfg_.k, delta_ + dg).evaluate(R);
    const cplx s(0, omega_);
    const cplx est = chain_response(g, l, element_, s) * std::exp(-s * delta_) * filter_;
    return std::abs(est - std::pow(s, static_cast<int>(element_)));
  }

  /// Delta_g minimising tune_error over [lo, hi] (default: the window lo = -Delta, hi = Delta +
  /// 4 |tau_F| + 2 pi/omega, tau_F the filters' group delay, one period beyond the filter's
  /// delay). The scan steps a 2000th of that window whatever the range: every step over the
  /// window's width from lo on, then steps that double, so that a wide range costs a few hundred
  /// points more, not the resolution near the window. Then scans of 20 intervals between the best
  /// point's neighbours, each a tenth as wide as the last, until they are 1e-12 (1 + |Delta_g|)
  /// wide. A point where the error overflows is never the best one. Beyond the window a minimum
  /// narrower than the doubling steps there can be stepped over.
  double tune_delta_g() const {
    const double w_lo = -delta_;
    const double w_hi = delta_ + 4 * std::abs(filter_delay_) + 2 * std::numbers::pi / omega_;
    const double lo = has_range_ ? range_[0] : w_lo;
    const double hi = has_range_ ? range_[1] : w_hi;
    const double step = (w_hi - w_lo) / 2000;
    const double uniform_end = std::max(w_hi, lo + (w_hi - w_lo));
    std::vector<double> points{lo};
    for (double p = lo, gap = step; p < hi;) {
      p = std::min(hi, std::max(p + gap, std::nextafter(p, hi)));
      points.push_back(p);
      if (p >= uniform_end) gap *= 2;
    }
    std::size_t i_best = 0;
    double best = lo, best_err = tune_error(lo);
    for (std::size_t i = 1; i < points.size(); ++i)
      if (const double e = tune_error(points[i]); e < best_err)
        i_best = i, best = points[i], best_err = e;
    double a = points[i_best > 0 ? i_best - 1 : 0];
    double b = points[std::min(i_best + 1, points.size() - 1)];
    while (b - a > 1e-12 * (1 + std::abs(best))) {
      const double h = (b - a) / 20;
      for (int k = 1; k < 20; ++k) {
        const double d = a + h * k;
        if (const double e = tune_error(d); e < best_err) best = d, best_err = e;
      }
      // On to the intervals around the best point, at this scan's resolution.
      const double next_a = std::max(a, best - h), next_b = std::min(b, best + h);
      if (!(next_b - next_a < b - a)) break;  // no progress at the resolution of doubles
      a = next_a, b = next_b;
    }
    return best;
  }

  Params params_;
  ChainConfig cfg_;
  double delta_;
  Mode mode_ = Mode::kNumber;
  double delta_g_ = 0;
  DelaySpec delay_g_spec_;        // delta_g as a number or group_delay_of
  std::vector<std::string> ids_;  // the tune filters
  bool list_ = false;             // ids_ was given as a list (for error locations)
  double omega_ = 0;
  std::size_t element_ = 0;
  bool has_range_ = false;
  std::array<double, 2> range_{};
  cplx filter_ = 1.0;
  double filter_delay_ = 0;
  std::size_t n_ = 0;
  bool integrate_ = false;                 // stage 2 as eq. (4)'s own states, not exp(D A) x_{.,1}
  std::array<double, kMaxOrder> shift_{};  // D^m / m!: exp(D A)
  ShiftedGains stage1_, stage2_;
  std::vector<double> g_;  // stage-1 gains, then (integrate) stage-2 gains
  double R_ = std::nan("");
};

/// The block for order N: the derivatives with the loops unrolled.
template <std::size_t N>
class TwoStepOfOrder : public TwoStepDifferentiator {
 public:
  using TwoStepDifferentiator::TwoStepDifferentiator;

 protected:
  void do_outputs(double, ConstVec x, Inputs, Outputs y) override {
    this->stage_outputs(x, y, Order<N>{});
  }
  void do_derivatives(double t, ConstVec x, Inputs u, Vec dx) override {
    this->chain_step(t, x, u, dx, Order<N>{});
  }
};

void register_blocks(Registry& r) {
  std::vector<ParamSpec> params = chain_param_specs();
  params.push_back(param::number("delta", nullptr, "the measurement delay Delta, s", kPositive));
  params.push_back(param::any(
      "delta_g", 0.0,
      "extra delay Delta_g of a following filter, s (eq. 18): a number; {\"group_delay_of\": "
      "\"<id>\"} (or a list of ids) for the sum of those linear blocks' group delays; or "
      "{\"tune\": {\"omega\": w, \"filter\": \"<id>\"}} for the Delta_g minimising, at the final "
      "R (R0), the steady-state error |F(jw) X_{1,2}(jw)/V(jw) - 1| of the stage-2 estimate of "
      "v (through the filter F, or unfiltered without one) against the present v = sin(w t), "
      "from the transfer functions; optional \"element\": i compares x_{i+1,2} with v^(i) "
      "(error |F X_{i+1,2}/V - (jw)^i|), \"range\": [lo, hi] the search interval (default "
      "[-delta, delta + 4|tau_F| + 2pi/w]); the chosen value is reported in the run summary"));
  params.push_back(param::choice(
      "stage2", "shift",
      "how stage 2 is computed: \"shift\" (default), x_2 = exp(D A) x_1 = sum_j D^(j-i)/(j-i)! "
      "x_{j,1}, D = delta + delta_g: the exact solution of eq. (4) from rest, n states, free of "
      "drift; \"integrate\", eq. (4) integrated as written, 2n states, whose difference from "
      "the shift has no damping (A is nilpotent): the rounding of each step grows in it as "
      "t^(n-1), visibly over long runs at high orders",
      {"shift", "integrate"}));
  r.add({.name = "two_step_differentiator",
         .doc = "Two-step differentiator, eqs. (3)-(4) and (17)-(18): estimates the present "
                "v, v', ... from the delayed measurement v(t - Delta); Delta_g compensates the "
                "delay of a filter after it.",
         .params = std::move(params),
         .inputs = {measured_input(false)},
         .outputs = {{"stage1", "order", "step 1: v, v', ... at t - Delta (high-gain)"},
                     {"stage2", "order",
                      "step 2: estimates of the present v(t), v'(t), ... (of v(t + Delta_g), "
                      "... with Delta_g)"}},
         .factory = [](const Params& p) {
           return with_order(chain_order(p),
                             [&]<std::size_t N>() { return make_block<TwoStepOfOrder<N>>(p); });
         }});
}

}  // namespace
}  // namespace blockflow::differentiator

BLOCKFLOW_PLUGIN(blockflow::differentiator::register_blocks)
