// A study's "minimize" object (docs/study-format.md, "Tuning"): what it minimises, over which
// key and interval, how finely.
#include <algorithm>
#include <cmath>

#include "study_reader.hpp"

namespace blockflow::study {

Minimize read_minimize(const Reader& r, const json& m, const ClaimKey& claim) {
  if (!m.is_object()) r.fail("/minimize", "must be an object: metric, over, scale, tol");
  static const std::vector<std::string> keys = {"metric", "over", "scale", "tol",
                                                "max_evaluations"};
  for (const auto& [key, v] : m.items())
    if (std::find(keys.begin(), keys.end(), key) == keys.end())
      r.fail("/minimize/" + token(key),
             "unknown key '" + key + "' (known: " + join(keys) + ")" + did_you_mean(key, keys));
  Minimize z;
  if (!m.contains("metric") || !m["metric"].is_string())
    r.fail("/minimize/metric", "is required: a metric column, e.g. \"metrics.diff.x[1].rmse\"");
  z.metric = m["metric"].get<std::string>();
  if (!m.contains("over") || !m["over"].is_object() || m["over"].size() != 1)
    r.fail("/minimize/over", "must name one key and its bounds, e.g. {\"diff.R\": [1, 1000]}");
  const auto over = m["over"].items().begin();
  z.key = over.key();
  const json& bounds = over.value();
  const std::string at = "/minimize/over/" + token(z.key);
  claim(z.key, at);
  if (!bounds.is_array() || bounds.size() != 2 || !bounds[0].is_number() ||
      !bounds[1].is_number() || !(bounds[0].get<double>() < bounds[1].get<double>()))
    r.fail(at, "must be [low, high], two numbers with low < high");
  z.lo = bounds[0].get<double>();
  z.hi = bounds[1].get<double>();
  // The search steps across the interval: its width must be a number too.
  if (!std::isfinite(z.hi - z.lo))
    r.fail(at, "must be [low, high] with high - low a finite number, got " + Params::show(z.hi) +
                   " - " + Params::show(z.lo) + " = " + Params::show(z.hi - z.lo));
  const json scale = m.value("scale", json("linear"));
  if (scale != "linear" && scale != "log")
    r.fail("/minimize/scale", "must be \"linear\" or \"log\"");
  z.log = scale == "log";
  if (z.log && !(z.lo > 0)) r.fail(at + "/0", "must be > 0 for \"scale\": \"log\"");
  if (m.contains("tol")) {
    if (!m["tol"].is_number() || !(m["tol"].get<double>() >= 1e-12) ||
        !(m["tol"].get<double>() <= 0.5))
      r.fail("/minimize/tol", "must be a number from 1e-12 to 0.5 (a fraction of the interval)");
    z.tol = m["tol"].get<double>();
  }
  if (m.contains("max_evaluations")) {
    const json& v = m["max_evaluations"];
    if (!v.is_number_integer() || v.get<std::int64_t>() < 3 || v.get<std::int64_t>() > 1000)
      r.fail("/minimize/max_evaluations", "must be a whole number from 3 to 1000");
    z.max_evaluations = v.get<std::size_t>();
  }
  return z;
}

}  // namespace blockflow::study
