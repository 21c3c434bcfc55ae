// The results in the messages between ranks (rank_messages.hpp).
#include "rank_messages.hpp"

#include <cmath>
#include <cstdlib>

namespace blockflow::study {

json result_json(const RunResult& r) {
  json metrics = json::array();
  for (const double m : r.metrics)
    metrics.push_back(std::isfinite(m) ? json(m)
                                       : json(std::isnan(m) ? "nan"
                                              : m > 0       ? "inf"
                                                            : "-inf"));
  return {{"run", r.run},
          {"point", r.point},
          {"replicate", r.replicate},
          {"over", r.over},
          {"status", r.status},
          {"steps", r.steps},
          {"rejected_steps", r.rejected},
          {"evaluations", r.evaluations},
          {"error_estimate", std::isfinite(r.error_estimate) ? json(r.error_estimate) : json()},
          {"metrics", metrics},
          {"error", r.error},
          {"seconds", r.seconds}};
}

RunResult result_from_json(const json& j) {
  RunResult r{.run = j.at("run"),
              .point = j.at("point"),
              .replicate = j.at("replicate"),
              .over = j.at("over"),
              .status = j.at("status"),
              .steps = j.at("steps"),
              .rejected = j.value("rejected_steps", std::int64_t{0}),
              .evaluations = j.value("evaluations", std::int64_t{0}),
              .error = j.at("error"),
              .seconds = j.at("seconds")};
  if (const auto e = j.find("error_estimate"); e != j.end() && e->is_number())
    r.error_estimate = e->get<double>();
  for (const json& m : j.at("metrics"))
    r.metrics.push_back(m.is_number() ? m.get<double>()
                                      : std::strtod(m.get<std::string>().c_str(), nullptr));
  return r;
}

}  // namespace blockflow::study
