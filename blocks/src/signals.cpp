// Analytic sources: step, ramp, polynomial, chirp and sum_of_sines. Like sine, each is an
// AnalyticSource (analytic_source.hpp): it can also output its exact time derivatives 1..m on a
// port dy (param `derivatives` = m), derivative-major: dy[(d-1)*w + i] = d^d y_i / dt^d.
#include <cmath>
#include <complex>
#include <numbers>

#include "analytic_source.hpp"
#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// y = before for t < time, after for t >= time (Simulink's Step). Its derivatives are 0 at
/// every t != time (the jump's impulse is not represented).
class Step : public AnalyticSource {
 public:
  explicit Step(const Params& p) : AnalyticSource(p) {
    const std::size_t w = common_length(p, {"time", "before", "after"});
    time_ = fit_width(p, "time", p.numbers("time"), w);
    before_ = fit_width(p, "before", p.numbers("before"), w);
    after_ = fit_width(p, "after", p.numbers("after"), w);
    declare_ports(w);
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    for (std::size_t i = 0; i < w_; ++i) {
      y[0][i] = t < time_[i] ? before_[i] : after_[i];
      for (int d = 1; d <= m_; ++d)
        dy(y, d, i) = 0;
    }
  }

 private:
  std::vector<double> time_, before_, after_;
};

/// y = initial + slope * max(0, t - start_time) (Simulink's Ramp).
class Ramp : public AnalyticSource {
 public:
  explicit Ramp(const Params& p) : AnalyticSource(p) {
    const std::size_t w = common_length(p, {"slope", "start_time", "initial"});
    slope_ = fit_width(p, "slope", p.numbers("slope"), w);
    start_ = fit_width(p, "start_time", p.numbers("start_time"), w);
    initial_ = fit_width(p, "initial", p.numbers("initial"), w);
    declare_ports(w);
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    for (std::size_t i = 0; i < w_; ++i) {
      const bool on = t >= start_[i];
      y[0][i] = initial_[i] + (on ? slope_[i] * (t - start_[i]) : 0.0);
      for (int d = 1; d <= m_; ++d)
        dy(y, d, i) = d == 1 && on ? slope_[i] : 0.0;
    }
  }

 private:
  std::vector<double> slope_, start_, initial_;
};

/// y_i = c_0 t^n + c_1 t^(n-1) + ... + c_n (coefficients highest power first, as MATLAB's
/// polyval); an array of arrays gives one polynomial per element.
class Polynomial : public AnalyticSource {
 public:
  explicit Polynomial(const Params& p) : AnalyticSource(p) {
    const json& c = p.raw("coefficients");
    std::vector<std::vector<double>> rows;
    if (c.is_array() && !c.empty() && c[0].is_array()) {
      for (std::size_t i = 0; i < c.size(); ++i) {
        const std::string at = "coefficients/" + std::to_string(i);
        if (!c[i].is_array() || c[i].empty())
          p.fail_at(at, "must be a non-empty array of numbers, got " + c[i].dump());
        std::vector<double> row;
        for (std::size_t j = 0; j < c[i].size(); ++j) {
          const json& v = c[i][j];
          if (!v.is_number() || !std::isfinite(v.get<double>()))
            p.fail_at(at + "/" + std::to_string(j), "must be a finite number, got " + v.dump());
          row.push_back(v.get<double>());
        }
        rows.push_back(std::move(row));
      }
    } else {
      rows.push_back(p.numbers("coefficients"));
    }
    // Derivative d of each row, highest power first, padded to one stride: coef_[(i*(m+1)+d)*L].
    for (const auto& r : rows)
      len_ = std::max(len_, r.size());
    // Checked before the padding: one long row among many short ones would multiply the graph.
    const double bytes =
        8.0 * static_cast<double>(rows.size()) * (m_ + 1) * static_cast<double>(len_);
    charge_buffer(p, "coefficients", bytes,
                  "needs a table of " + mebibytes(bytes) + " (" + std::to_string(rows.size()) +
                      " rows padded to the longest, " + std::to_string(len_) + " coefficients, x " +
                      std::to_string(m_ + 1) + " for the derivatives)");
    coef_.assign(rows.size() * static_cast<std::size_t>(m_ + 1) * len_, 0.0);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      std::vector<double> q = rows[i];
      for (int d = 0; d <= m_; ++d) {
        double* dst =
            &coef_[(i * static_cast<std::size_t>(m_ + 1) + static_cast<std::size_t>(d)) * len_];
        std::copy(q.begin(), q.end(), dst + (len_ - q.size()));  // right-aligned: same Horner
        if (q.size() > 1) {                                      // q' of q
          const std::size_t n = q.size() - 1;                    // degree
          std::vector<double> dq(n);
          for (std::size_t k = 0; k < n; ++k)
            dq[k] = q[k] * static_cast<double>(n - k);
          q = std::move(dq);
        } else {
          q = {0.0};
        }
      }
    }
    declare_ports(rows.size());
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    for (std::size_t i = 0; i < w_; ++i)
      for (int d = 0; d <= m_; ++d) {
        const double* c =
            &coef_[(i * static_cast<std::size_t>(m_ + 1) + static_cast<std::size_t>(d)) * len_];
        double h = 0;
        for (std::size_t k = 0; k < len_; ++k)
          h = h * t + c[k];
        if (d == 0)
          y[0][i] = h;
        else
          dy(y, d, i) = h;
      }
  }

 private:
  std::size_t len_ = 0;
  std::vector<double> coef_;
};

/// Linear chirp: y = amplitude * sin(phi(t)) + bias with instantaneous angular frequency
/// phi'(t) = omega0 + (omega1 - omega0) t / duration on [0, duration]; omega0 before t = 0 and,
/// after the sweep, omega1 ("hold", phase-continuous) or the sweep continued ("continue").
class Chirp : public AnalyticSource {
 public:
  explicit Chirp(const Params& p) : AnalyticSource(p) {
    const bool hz = p.has("f0") || p.has("f1");
    const bool rad = p.has("omega0") || p.has("omega1");
    if (hz && rad)
      p.fail(p.has("omega0") ? "omega0" : "omega1",
             "give either f0 and f1 (Hz) or omega0 and omega1 (rad/s), not both");
    if (!hz && !rad) p.fail("f0", "give f0 and f1 (Hz) or omega0 and omega1 (rad/s)");
    const std::string k0 = hz ? "f0" : "omega0", k1 = hz ? "f1" : "omega1";
    if (!p.has(k0)) p.fail(k0, "is required with " + k1);
    if (!p.has(k1)) p.fail(k1, "is required with " + k0);
    const std::size_t w = common_length(p, {"amplitude", "phase", "bias", "duration", k0, k1});
    a_ = fit_width(p, "amplitude", p.numbers("amplitude"), w);
    phase_ = fit_width(p, "phase", p.numbers("phase"), w);
    bias_ = fit_width(p, "bias", p.numbers("bias"), w);
    duration_ = fit_width(p, "duration", p.numbers("duration"), w);
    const double scale = hz ? 2 * std::numbers::pi : 1.0;
    w0_ = fit_width(p, k0, p.numbers(k0), w);
    w1_ = fit_width(p, k1, p.numbers(k1), w);
    for (std::size_t i = 0; i < w; ++i) {
      w0_[i] *= scale;
      w1_[i] *= scale;
    }
    hold_ = p.is("after", "hold");
    declare_ports(w);
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    for (std::size_t i = 0; i < w_; ++i) {
      const double T = duration_[i], c0 = (w1_[i] - w0_[i]) / T;
      double phi, omega, c;  // phi(t), phi'(t), phi''(t) on the current piece
      if (t < 0) {
        phi = phase_[i] + w0_[i] * t, omega = w0_[i], c = 0;
      } else if (t < T || !hold_) {
        phi = phase_[i] + w0_[i] * t + 0.5 * c0 * t * t, omega = w0_[i] + c0 * t, c = c0;
      } else {
        phi = phase_[i] + w0_[i] * T + 0.5 * c0 * T * T + w1_[i] * (t - T), omega = w1_[i], c = 0;
      }
      y[0][i] = a_[i] * std::sin(phi) + bias_[i];
      if (m_ == 0) continue;
      // d^d/dt^d e^{j phi(t)} = e^{j phi} b_d with b_0 = 1, b_1 = j omega and, since phi is
      // quadratic on the piece, b_{k+1} = j omega b_k + j c k b_{k-1}.
      const std::complex<double> z = std::polar(a_[i], phi), jw(0, omega), jc(0, c);
      std::complex<double> prev = 0, b = 1;
      for (int d = 1; d <= m_; ++d) {
        const std::complex<double> next = jw * b + jc * static_cast<double>(d - 1) * prev;
        prev = b;
        b = next;
        dy(y, d, i) = std::imag(z * b);
      }
    }
  }

 private:
  std::vector<double> a_, phase_, bias_, duration_, w0_, w1_;
  bool hold_ = true;
};

/// y = bias + sum_k amplitudes_k sin(omegas_k t + phases_k): one scalar signal.
class SumOfSines : public AnalyticSource {
 public:
  explicit SumOfSines(const Params& p) : AnalyticSource(p) {
    const std::size_t n = common_length(p, {"amplitudes", "omegas", "phases"});
    a_ = fit_width(p, "amplitudes", p.numbers("amplitudes"), n);
    omega_ = fit_width(p, "omegas", p.numbers("omegas"), n);
    phase_ = fit_width(p, "phases", p.numbers("phases"), n);
    bias_ = p.number("bias");
    declare_ports(1);
  }

 protected:
  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    double sum = bias_;
    for (int d = 1; d <= m_; ++d)
      dy(y, d, 0) = 0;
    for (std::size_t k = 0; k < a_.size(); ++k) {
      const double arg = omega_[k] * t + phase_[k];
      const double s = std::sin(arg);
      sum += a_[k] * s;
      if (m_ == 0) continue;
      const double c = std::cos(arg);
      const double cycle[4] = {c, -s, -c, s};
      double scale = a_[k];
      for (int d = 1; d <= m_; ++d) {
        scale *= omega_[k];
        dy(y, d, 0) += scale * cycle[(d - 1) % 4];
      }
    }
    y[0][0] = sum;
  }

 private:
  std::vector<double> a_, omega_, phase_;
  double bias_ = 0;
};

const PortDecl kDy = {"dy", "m*w", "exact derivatives, dy[(d-1)*w + i] = d^d y_i/dt^d (m > 0)"};

}  // namespace

void register_signals(Registry& r) {
  r.add<Step>({.name = "step",
               .doc = "Step: y = before for t < time, after for t >= time (arrays give a vector); "
                      "derivatives are 0 (the impulse at the jump is not represented).",
               .params = {param::numbers("time", 1.0, "step time, s"),
                          param::numbers("before", 0.0, "output before the step"),
                          param::numbers("after", 1.0, "output from the step time on"),
                          derivatives_param()},
               .inputs = {},
               .outputs = {{"y", "longest parameter (w)", "the step"}, kDy}});
  r.add<Ramp>(
      {.name = "ramp",
       .doc = "Ramp: y = initial + slope*(t - start_time) for t >= start_time, initial before.",
       .params = {param::numbers("slope", 1.0, "slope, units/s"),
                  param::numbers("start_time", 0.0, "time the ramp starts, s"),
                  param::numbers("initial", 0.0, "output up to the start time"),
                  derivatives_param()},
       .inputs = {},
       .outputs = {{"y", "longest parameter (w)", "the ramp"}, kDy}});
  r.add<Polynomial>(
      {.name = "polynomial",
       .doc = "Polynomial of time: y = c_0 t^n + c_1 t^(n-1) + ... + c_n (highest power first, "
              "as MATLAB's polyval).",
       .params = {param::any("coefficients", nullptr,
                             "c_0..c_n, highest power first; an array of arrays gives one "
                             "polynomial per element"),
                  derivatives_param()},
       .inputs = {},
       .outputs = {{"y", "number of polynomials (w)", "p(t)"}, kDy}});
  r.add<Chirp>(
      {.name = "chirp",
       .doc = "Linear chirp: y = amplitude*sin(phi(t)) + bias, instantaneous frequency "
              "phi'(t) = omega0 + (omega1 - omega0) t/duration for 0 <= t <= duration (omega0 "
              "before 0; after the sweep omega1, or the sweep continued with after = "
              "\"continue\"); phi(0) = phase. Give f0, f1 in Hz or omega0, omega1 in rad/s.",
       .params = {param::numbers("f0", param::kOptional, "start frequency, Hz (with f1)"),
                  param::numbers("f1", param::kOptional, "frequency at t = duration, Hz (with f0)"),
                  param::numbers("omega0", param::kOptional,
                                 "start angular frequency, rad/s (with omega1)"),
                  param::numbers("omega1", param::kOptional,
                                 "angular frequency at t = duration, rad/s (with omega0)"),
                  param::numbers("duration", 10.0, "length of the sweep, s", kPositive),
                  param::choice("after", "hold",
                                "after the sweep: stay at omega1 (hold) or keep sweeping",
                                {"hold", "continue"}),
                  param::numbers("amplitude", 1.0, "peak amplitude"),
                  param::numbers("phase", 0.0, "phase at t = 0, rad"),
                  param::numbers("bias", 0.0, "offset added to the wave"), derivatives_param()},
       .inputs = {},
       .outputs = {{"y", "longest parameter (w)", "the chirp"}, kDy}});
  r.add<SumOfSines>(
      {.name = "sum_of_sines",
       .doc = "Sum of sines: y = bias + sum_k amplitudes_k*sin(omegas_k*t + phases_k), one "
              "scalar signal.",
       .params = {param::numbers("amplitudes", 1.0, "amplitude of each component"),
                  param::numbers("omegas", 1.0, "angular frequency of each component, rad/s"),
                  param::numbers("phases", 0.0, "phase of each component at t = 0, rad"),
                  param::number("bias", 0.0, "offset added to the sum"), derivatives_param()},
       .inputs = {},
       .outputs = {{"y", "1", "the sum"}, {"dy", "m", "exact derivatives, dy[d-1] = d^d y/dt^d"}}});
}

}  // namespace blockflow::builtin
