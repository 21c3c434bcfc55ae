// The report of a completed study (study_report.hpp; plot_lines of blockflow/study.hpp).
#include "study_report.hpp"

#include <algorithm>
#include <map>

#include "blockflow/csv.hpp"
#include "blockflow/output_file.hpp"

namespace blockflow::study {

namespace fs = std::filesystem;

fs::path write_report(const StudySpec& s, const StudyOptions& o, const StudyResult& result,
                      const json& identity, const json& minimize, const json& failures,
                      const std::vector<double>& seconds, std::size_t jobs) {
  json axes = json::array();
  for (const Axis& a : s.axes) {
    json values = json::array();
    for (const auto& v : a.values)
      values.push_back(a.keys.size() == 1 ? v.front() : json(v));
    axes.push_back({{"keys", a.keys}, {"values", values}});
  }
  const json report = {{"format", "blockflow-study-result/1"},
                       {"version", BLOCKFLOW_VERSION},
                       {"study", s.file},
                       {"graph", s.graph_path},
                       {"set", s.doc.value("set", json::object())},
                       {"axes", axes},
                       {"replicates", s.replicates},
                       {"seed", s.seed},
                       {"seeds", s.seeds},
                       {"identity", identity},
                       {"sinks_left_out", s.keep_outputs ? json::array() : json(s.sinks)},
                       {"points", s.points()},
                       {"runs", result.done},
                       {"failed", result.failed},
                       {"failures", failures},
                       {"minimize", minimize},
                       {"jobs", jobs},
                       {"ranks", o.distribution ? o.distribution->ranks() : 1},
                       {"runs_by_rank", result.runs_by_rank},
                       {"seconds", result.seconds}};
  // Each run's seconds, one number a line, go to the file as they are formatted: as JSON values,
  // or in one text, they would take several times their 8 bytes a run. They are the last key.
  const std::string text = report.dump(2);  // "{\n  ...\n}"
  OutputFile out(o.out_dir / "study.json");
  out.write(std::string_view(text).substr(0, text.size() - 2));
  out.write(",\n  \"run_seconds\": [");
  for (std::size_t i = 0; i < seconds.size(); ++i) {
    out.write(i ? ",\n    " : "\n    ");
    out.write(csv::number(seconds[i]));
  }
  out.write(seconds.empty() ? "]\n}\n" : "\n  ]\n}\n");
  return out.commit();
}

std::vector<PlotLine> plot_lines(const StudySpec& s, const StudyResult& result,
                                 const StudyPlot& plot) {
  const auto metric =
      static_cast<std::size_t>(std::find(s.metric_columns.begin(), s.metric_columns.end(), plot.y) -
                               s.metric_columns.begin());
  std::vector<PlotLine> lines;
  std::map<std::string, std::size_t> line_of;  // the series value's JSON -> its line
  for (const PointSummary& point : result.points) {
    double x = 0;
    std::string series;
    for (const auto& [key, value] : s.point(point.point)) {
      if (key == plot.x) x = value.get<double>();
      if (key == plot.series) series = value.dump();
    }
    const auto [it, added] = line_of.try_emplace(series, lines.size());
    if (added)
      lines.push_back({.label = plot.series.empty() ? plot.y : plot.series + " = " + series});
    const Statistics& st = point.metrics[metric];
    if (st.n == 0) continue;
    const bool spread = st.n >= 2;
    lines[it->second].points.push_back(
        {x, st.mean, spread ? st.ci95_low : st.mean, spread ? st.ci95_high : st.mean});
  }
  for (PlotLine& l : lines)
    std::sort(l.points.begin(), l.points.end());
  return lines;
}

}  // namespace blockflow::study
