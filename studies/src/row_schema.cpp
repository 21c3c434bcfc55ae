// The columns of runs.csv and summary.csv and the text of their rows (row_schema.hpp).
#include "row_schema.hpp"

#include <cstdlib>

#include "blockflow/csv.hpp"

namespace blockflow::study {

std::string RowSchema::header() const {
  std::vector<std::string> h = {"run", "point", "replicate"};
  for (const std::string& k : study_.varied_keys())
    h.push_back(csv::field(k));
  if (study_.minimize) h.push_back(csv::field(study_.minimize->key));
  for (const std::string& k : study_.seeds)
    h.push_back(csv::field(k));
  h.insert(h.end(), {"status", "steps", "rejected_steps", "evaluations", "error_estimate"});
  for (const std::string& m : study_.metric_columns)
    h.push_back(csv::field(m));
  h.push_back("error");
  return csv::line(h);
}

std::string RowSchema::row(const RunResult& r) const {
  std::vector<std::string> f = {std::to_string(r.run), std::to_string(r.point),
                                std::to_string(r.replicate)};
  for (const auto& [key, value] : study_.point(r.point))
    f.push_back(csv::value_field(value));
  if (study_.minimize) f.push_back(csv::value_field(r.over));
  const std::size_t seed_run = index_.seed_run(r.point, r.replicate);
  for (std::size_t k = 0; k < study_.seeds.size(); ++k)
    f.push_back(std::to_string(study_.run_seed(seed_run, k)));
  f.insert(f.end(), {r.status, std::to_string(r.steps), std::to_string(r.rejected),
                     std::to_string(r.evaluations), csv::number(r.error_estimate)});
  for (const double m : r.metrics)
    f.push_back(csv::number(m));
  f.push_back(csv::field(r.error));
  return csv::line(f);
}

std::optional<RunResult> RowSchema::parse_row(const std::string& line) const {
  const std::size_t metrics = study_.metric_columns.size();
  std::string record = line;
  std::vector<std::string_view> fields;
  if (!csv::split_fields(record, fields).empty()) return std::nullopt;
  const std::vector<std::string> f(fields.begin(), fields.end());
  if (f.size() < metrics + 9) return std::nullopt;
  RunResult r;
  char* end = nullptr;
  r.run = std::strtoull(f[0].c_str(), &end, 10);
  if (f[0].empty() || *end) return std::nullopt;
  r.point = std::strtoull(f[1].c_str(), nullptr, 10);
  r.replicate = std::strtoull(f[2].c_str(), nullptr, 10);
  // status, steps, rejected_steps, evaluations, error_estimate, metrics, error
  const std::size_t at = f.size() - metrics - 6;
  r.status = f[at];
  r.steps = std::strtoll(f[at + 1].c_str(), nullptr, 10);
  r.rejected = std::strtoll(f[at + 2].c_str(), nullptr, 10);
  r.evaluations = std::strtoll(f[at + 3].c_str(), nullptr, 10);
  r.error_estimate = f[at + 4].empty() ? kRunNaN : std::strtod(f[at + 4].c_str(), nullptr);
  for (std::size_t m = 0; m < metrics; ++m) {
    const std::string& cell = f[at + 5 + m];
    r.metrics.push_back(cell.empty() ? kRunNaN : std::strtod(cell.c_str(), nullptr));
  }
  r.error = f.back();
  return r;
}

std::string RowSchema::summary_header() const {
  std::vector<std::string> h;
  for (const std::string& k : study_.varied_keys())
    h.push_back(csv::field(k));
  if (study_.minimize) h.push_back(csv::field(study_.minimize->key));
  h.push_back("n");
  for (const std::string& m : study_.metric_columns)
    for (const char* stat : {".mean", ".std", ".ci95_low", ".ci95_high"})
      h.push_back(csv::field(m + stat));
  return csv::line(h);
}

std::string RowSchema::summary_row(const PointSummary& p) const {
  std::vector<std::string> f;
  for (const auto& [key, value] : study_.point(p.point))
    f.push_back(csv::value_field(value));
  if (study_.minimize) f.push_back(csv::value_field(p.over));
  f.push_back(std::to_string(p.n));
  for (const Statistics& st : p.metrics) {
    const bool spread = st.n >= 2;
    f.push_back(st.n ? csv::number(st.mean) : "");
    f.push_back(spread ? csv::number(st.std) : "");
    f.push_back(spread ? csv::number(st.ci95_low) : "");
    f.push_back(spread ? csv::number(st.ci95_high) : "");
  }
  return csv::line(f);
}

}  // namespace blockflow::study
