// metrics: compares an estimate with a reference over a time window and reports, per element,
// max |error|, RMSE and mean error (bias), error = estimate - reference.
#include <cmath>
#include <limits>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

class Metrics final : public Block {
 public:
  explicit Metrics(const Params& p)
      : params_(p),
        t_from_(p.number("t_from")),
        t_to_(p.has("t_to") ? p.number("t_to") : std::numeric_limits<double>::infinity()) {
    if (!(t_to_ > t_from_))
      p.fail("t_to",
             "must be > t_from (" + Params::show(t_from_) + "), got " + Params::show(t_to_));
    declare_input("estimate", kInherit, /*feedthrough=*/false);
    declare_input("reference", kInherit, /*feedthrough=*/false);
    declare_update();
  }

  json summary() const override {
    json elements = json::array();
    for (std::size_t i = 0; i < w_; ++i) {
      const double n = static_cast<double>(count_);
      elements.push_back({{"estimate", name(0, i)},
                          {"reference", name(1, i)},
                          {"max_abs_error", count_ ? json(max_abs_[i]) : json()},
                          {"rmse", count_ ? json(std::sqrt(sum_sq_[i] / n)) : json()},
                          {"bias", count_ ? json(sum_[i] / n) : json()}});
    }
    return {{"type", "metrics"},
            {"t_from", t_from_},
            {"t_to", std::isfinite(t_to_) ? json(t_to_) : json("end")},
            {"samples", count_},
            {"elements", elements}};
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (c.input_widths[0] != c.input_widths[1])
      params_.fail("t_from", "estimate (" + c.input_sources[0] + ", width " +
                                 std::to_string(c.input_widths[0]) + ") and reference (" +
                                 c.input_sources[1] + ", width " +
                                 std::to_string(c.input_widths[1]) + ") must have equal widths");
    if (t_from_ > c.build->t_end)
      params_.fail("t_from",
                   "is after the end of the run (t_end = " + Params::show(c.build->t_end) + ")");
    w_ = static_cast<std::size_t>(c.input_widths[0]);
    sources_.assign(c.input_sources.begin(), c.input_sources.end());
  }
  void do_initialize(double, Vec) override {
    count_ = 0;
    max_abs_.assign(w_, 0.0);
    sum_.assign(w_, 0.0);
    sum_sq_.assign(w_, 0.0);
  }
  void do_update(double t, ConstVec, Inputs u) override {
    if (t < t_from_ || t > t_to_) return;
    ++count_;
    for (std::size_t i = 0; i < w_; ++i) {
      const double e = u[0][i] - u[1][i];
      max_abs_[i] = std::max(max_abs_[i], std::abs(e));
      sum_[i] += e;
      sum_sq_[i] += e * e;
    }
  }
  void do_outputs(double, ConstVec, Inputs, Outputs) override {}

 private:
  std::string name(std::size_t port, std::size_t i) const {
    return w_ == 1 ? sources_[port] : sources_[port] + "[" + std::to_string(i) + "]";
  }

  Params params_;
  double t_from_, t_to_;
  std::size_t w_ = 0;
  std::vector<std::string> sources_;
  std::int64_t count_ = 0;
  std::vector<double> max_abs_, sum_, sum_sq_;
};

}  // namespace

void register_metrics(Registry& r) {
  r.add({.name = "metrics",
         .doc = "Compares estimate with reference over [t_from, t_to]: per element max |error|, "
                "RMSE and bias (mean error), error = estimate - reference.",
         .params = {{"t_from", 0.0, "start of the window, s"},
                    {"t_to", nullptr, "end of the window, s (default: the end of the run)", true}},
         .inputs = {{"estimate", "inherited", "the estimate"},
                    {"reference", "as estimate", "the truth it is compared with"}},
         .outputs = {},
         .factory = [](const Params& p) { return make_block<Metrics>(p); }});
}

}  // namespace blockflow::builtin
