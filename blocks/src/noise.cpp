// gaussian_noise: y = u + sigma * w, w ~ N(0, 1); uniform_noise: y = u + a * w, w uniform on
// [-1, 1). Both share SampledNoise: one draw per element per sample period (default: every
// major step), held until the next draw. With a period, the draws happen at t_start + j*period
// whatever dt is, so refining the step does not change the noise realisation.
//
// Reproducible everywhere: the uniform stream is std::mt19937_64, whose output the C++ standard
// fixes, and the normal transform is our own (Marsaglia's polar method, using only sqrt and log),
// not std::normal_distribution, whose algorithm varies between standard libraries.
#include <cmath>
#include <random>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {

/// Standard normal draws from a seeded mt19937_64, identical on every conforming platform.
class NormalStream {
 public:
  void seed(std::uint64_t s) {
    engine_.seed(s);
    have_spare_ = false;
  }
  double next() {
    if (have_spare_) {
      have_spare_ = false;
      return spare_;
    }
    double a, b, r;
    do {
      a = 2.0 * uniform() - 1.0;
      b = 2.0 * uniform() - 1.0;
      r = a * a + b * b;
    } while (r >= 1.0 || r == 0.0);
    const double f = std::sqrt(-2.0 * std::log(r) / r);
    spare_ = b * f;
    have_spare_ = true;
    return a * f;
  }

 private:
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }  // [0, 1)
  std::mt19937_64 engine_;
  double spare_ = 0;
  bool have_spare_ = false;
};

namespace {

/// What gaussian_noise and uniform_noise share: y = u + scale .* w, with w drawn from a seeded
/// stream once per sample period (default: every major step) and held in between. Subclasses
/// only say how one standard draw is made (draw_one) and name their scale parameter.
class SampledNoise : public Block {
 public:
  SampledNoise(const Params& p, const std::string& scale_key)
      : params_(p),
        scale_key_(scale_key),
        scale_(p.numbers(scale_key)),
        seed_(static_cast<std::uint64_t>(p.integer("seed"))),
        period_(p.number("period")) {
    declare_update();
  }

 protected:
  void do_configure(const Configuration& c) override {
    scale_ = fit_width(params_, scale_key_, scale_, static_cast<std::size_t>(c.output_widths[0]));
    w_.assign(scale_.size(), 0.0);
    // Draw j holds on (t_start + j period, t_start + (j+1) period]: draw 0 is made at the
    // start, draw j at the hit t_start + j period, after the outputs there.
    if (period_ > 0) {
      declare_periodic_update({.period = period_, .offset = period_});
    } else if (c.build->variable_step) {
      require_fixed_step(
          "with period 0 it draws at every step: give `period`, the time each "
          "draw holds in s");
    }
  }
  void do_initialize(double, Vec) override {
    reseed(seed_);
    first_ = true;
    draw();
  }
  // With a period the runtime calls at its hits only; without, at every major step, where the
  // value for the coming step (t_k, t_k+1] is drawn (draw 0 also holds at t_start).
  void do_update(double, ConstVec, Inputs) override {
    if (period_ == 0 && first_) {
      first_ = false;
      return;
    }
    draw();
  }
  void do_outputs(double, ConstVec, Inputs u, Outputs y) override {
    const double* in = u[0].data();
    double* out = y[0].data();
    for (std::size_t i = 0, n = w_.size(); i < n; ++i)
      out[i] = in[i] + scale_[i] * w_[i];
  }

  virtual void reseed(std::uint64_t seed) = 0;
  /// One standard draw (N(0,1), or uniform on [-1, 1)).
  virtual double draw_one() = 0;

 private:
  void draw() {
    for (double& w : w_)
      w = draw_one();
  }
  Params params_;
  std::string scale_key_;
  std::vector<double> scale_;
  std::uint64_t seed_;
  double period_;
  bool first_ = true;  // period 0: the update at t_start, which keeps draw 0
  std::vector<double> w_;
};

class GaussianNoise : public SampledNoise {
 public:
  explicit GaussianNoise(const Params& p) : SampledNoise(p, "sigma") {}

 protected:
  void reseed(std::uint64_t seed) override { stream_.seed(seed); }
  double draw_one() override { return stream_.next(); }

 private:
  NormalStream stream_;
};

/// w = 2 U - 1 with U = (mt19937_64 >> 11) * 2^-53 in [0, 1): uniform on [-1, 1), so the noise
/// a*w lies in [-a, a). Like the normal stream, identical on every conforming platform.
class UniformNoise : public SampledNoise {
 public:
  explicit UniformNoise(const Params& p) : SampledNoise(p, "a") {}

 protected:
  void reseed(std::uint64_t seed) override { engine_.seed(seed); }
  double draw_one() override {
    return 2.0 * (static_cast<double>(engine_() >> 11) * 0x1.0p-53) - 1.0;
  }

 private:
  std::mt19937_64 engine_;
};

const ParamSpec kSeedParam =
    param::integer("seed", 1, "seed of the mt19937_64 stream", 0, 9007199254740992.0);
const ParamSpec kPeriodParam =
    param::number("period", 0.0,
                  "sample period of the draws, s (0: every step, under a fixed "
                  "step only)",
                  kNonNegative);

}  // namespace

void register_noise(Registry& r) {
  r.add<GaussianNoise>(
      {.name = "gaussian_noise",
       .doc = "Additive Gaussian noise: y = u + sigma*w, w ~ N(0,1) drawn once per period and "
              "held; reproducible from the seed.",
       .params = {param::numbers("sigma", 1.0, "standard deviation, one per element or one for all",
                                 kNonNegative),
                  kSeedParam, kPeriodParam},
       .inputs = {{"u", "inherited", "the clean signal"}},
       .outputs = {{"y", "as u", "u plus noise"}}});
  r.add<UniformNoise>(
      {.name = "uniform_noise",
       .doc = "Additive bounded noise: y = u + a*w, w uniform on [-1, 1) drawn once per period "
              "and held (so |y - u| <= a); reproducible from the seed.",
       .params = {param::numbers("a", 1.0, "bound of the noise, one per element or one for all",
                                 kNonNegative),
                  kSeedParam, kPeriodParam},
       .inputs = {{"u", "inherited", "the clean signal"}},
       .outputs = {{"y", "as u", "u plus noise in [-a, a)"}}});
}

}  // namespace blockflow::builtin
