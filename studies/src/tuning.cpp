// Tuning: the searches and minimize.csv (tuning.hpp).
#include "tuning.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include <boost/math/tools/minima.hpp>

#include "blockflow/csv.hpp"
#include "study_files.hpp"

namespace blockflow::study {

Found brent_search(const Minimize& z, const std::function<double(double)>& mean) {
  // The search runs on t in [0, 1] across the interval; its ends are the bounds exactly (10^x
  // of log10(hi) may be hi + 1 ulp), every value clamped to them.
  const double a = z.log ? std::log10(z.lo) : z.lo, b = z.log ? std::log10(z.hi) : z.hi;
  auto value = [&](double t) {
    if (t <= 0) return z.lo;
    if (t >= 1) return z.hi;
    const double u = a + t * (b - a);
    return std::clamp(z.log ? std::pow(10.0, u) : u, z.lo, z.hi);
  };
  // Brent's tolerance is relative to the argument: on [1, 2] it is about tol of the interval.
  const int bits = static_cast<int>(std::ceil(1 - std::log2(z.tol)));
  // Boost evaluates once, then once an iteration, and leaves in `iterations` how many it made:
  // fewer than the cap when it met its tolerance. A value past max_evaluations is not run (it
  // counts as the worst), and then the search did not converge.
  std::size_t calls = 0;
  auto f = [&](double x) {
    return calls++ < z.max_evaluations ? mean(value(x - 1)) : std::numeric_limits<double>::max();
  };
  std::uintmax_t iterations = z.max_evaluations;
  const auto [t, fmin] = boost::math::tools::brent_find_minima(f, 1.0, 2.0, bits, iterations);
  return {.argmin = value(t - 1), .minimum = fmin, .converged = iterations < z.max_evaluations};
}

Found integer_search(const Minimize& z, const std::function<double(std::int64_t)>& mean) {
  using Int = std::int64_t;
  auto at = [&](Int n) {
    return z.log ? std::log10(static_cast<double>(n)) : static_cast<double>(n);
  };
  auto from = [&](double u) {
    return static_cast<Int>(std::llround(z.log ? std::pow(10.0, u) : u));
  };
  Int lo = static_cast<Int>(std::ceil(z.lo)), hi = static_cast<Int>(std::floor(z.hi));
  const double width = at(hi) - at(lo);
  std::map<Int, double> tried;
  bool capped = false;
  // f(n), once per n; +inf, and capped, once max_evaluations values are tried.
  auto f = [&](Int n) {
    if (const auto it = tried.find(n); it != tried.end()) return it->second;
    if (tried.size() == z.max_evaluations) {
      capped = true;
      return std::numeric_limits<double>::infinity();
    }
    return tried[n] = mean(n);
  };
  constexpr double kGolden = 0.3819660112501051;  // (3 - sqrt 5) / 2
  // The bracket [lo, hi] holds the minimum of a unimodal f; x inside it is the best value yet.
  Int x = std::clamp(from(at(lo) + kGolden * width), lo + 1, std::max(lo + 1, hi - 1));
  if (hi - lo >= 4) {
    double fx = f(x);
    while (!capped && hi - lo > 4 && at(hi) - at(lo) > z.tol * width) {
      // The next value: in the larger part, at the golden section from x (an integer strictly
      // inside that part).
      const bool left = at(x) - at(lo) > at(hi) - at(x) ? x - lo >= 2 : hi - x < 2;
      const Int y = left ? std::clamp(from(at(x) - kGolden * (at(x) - at(lo))), lo + 1, x - 1)
                         : std::clamp(from(at(x) + kGolden * (at(hi) - at(x))), x + 1, hi - 1);
      const double fy = f(y);
      if (capped) break;
      if (fy < fx) {
        (y < x ? hi : lo) = x;
        x = y;
        fx = fy;
      } else {
        (y < x ? lo : hi) = y;
      }
    }
  }
  // The scan: the whole bracket when it is small, else outwards from the best value while the
  // next integer is better.
  if (!capped) {
    if (hi - lo <= 4) {
      for (Int n = lo; n <= hi && !capped; ++n)
        f(n);
    } else {
      for (const Int step : {Int{-1}, Int{1}})
        for (Int n = x + step; n >= lo && n <= hi && !capped && f(n) < f(n - step); n += step) {
        }
    }
  }
  // The best value tried (the smallest of equals); the search tries at least one.
  auto best = tried.begin();
  for (auto it = tried.begin(); it != tried.end(); ++it)
    if (it->second < best->second) best = it;
  return {
      .argmin = static_cast<double>(best->first), .minimum = best->second, .converged = !capped};
}

json write_minimize(const StudySpec& s, const std::vector<MinimizeResult>& minima,
                    const std::filesystem::path& out_dir,
                    std::vector<std::filesystem::path>& files) {
  const Minimize& z = *s.minimize;
  std::vector<std::string> h;
  for (const std::string& k : s.varied_keys())
    h.push_back(csv::field(k));
  h.insert(h.end(), {csv::field(z.key + ".argmin"), csv::field(z.metric + ".minimum"),
                     "evaluations", "converged"});
  std::string text = csv::line(h);
  json minimize = {{"metric", z.metric},
                   {"key", z.key},
                   {"bounds", {z.lo, z.hi}},
                   {"scale", z.log ? "log" : "linear"},
                   {"tol", z.tol},
                   {"integer", z.integer},
                   {"max_evaluations", z.max_evaluations},
                   {"not_converged", 0},
                   {"points", json::array()}};
  for (const MinimizeResult& m : minima) {
    std::vector<std::string> f;
    json keys = json::object();
    for (const auto& [key, value] : s.point(m.point)) {
      f.push_back(csv::value_field(value));
      keys[key] = value;
    }
    const json argmin = std::isnan(m.argmin) ? json(nullptr)
                        : z.integer          ? json(static_cast<std::int64_t>(m.argmin))
                                             : json(m.argmin);
    f.insert(f.end(), {argmin.is_null() ? "" : csv::value_field(argmin), csv::number(m.minimum),
                       std::to_string(m.evaluations), m.converged ? "true" : "false"});
    text += csv::line(f);
    minimize["not_converged"] = minimize["not_converged"].get<std::size_t>() + !m.converged;
    minimize["points"].push_back({{"point", m.point},
                                  {"keys", keys},
                                  {"argmin", argmin},
                                  {"minimum", m.minimum},
                                  {"evaluations", m.evaluations},
                                  {"converged", m.converged}});
  }
  files.push_back(write_file(out_dir, "minimize.csv", text));
  return minimize;
}

}  // namespace blockflow::study
