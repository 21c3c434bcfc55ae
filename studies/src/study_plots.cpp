// A study's "plots" (docs/study-format.md, "Figures"): each figure's x, y and series checked
// against what the study varies and measures, before any run.
#include <algorithm>
#include <filesystem>

#include "study_reader.hpp"

namespace blockflow::study {

std::vector<StudyPlot> read_plots(const Reader& r, const json& plots, const StudySpec& s) {
  std::vector<StudyPlot> figures;
  if (!plots.is_array()) r.fail("/plots", "must be a list of figures");
  if (s.minimize && !plots.empty())
    r.fail("/plots", "a tuning study draws no figures (minimize.csv holds its results)");
  const std::vector<std::string> varied = s.varied_keys();
  // The axis of a varied key: its zip partners vary with it.
  auto axis_of = [&](const std::string& key) {
    for (std::size_t i = 0; i < s.axes.size(); ++i)
      if (std::find(s.axes[i].keys.begin(), s.axes[i].keys.end(), key) != s.axes[i].keys.end())
        return i;
    return s.axes.size();
  };
  for (std::size_t i = 0; i < plots.size(); ++i) {
    const json& p = plots[i];
    const std::string at = "/plots/" + std::to_string(i);
    if (!p.is_object()) r.fail(at, "must be an object: x, y, series, log, out, title");
    static const std::vector<std::string> keys = {"x", "y", "series", "log", "out", "title"};
    for (const auto& [key, v] : p.items()) {
      if (std::find(keys.begin(), keys.end(), key) == keys.end())
        r.fail(at + "/" + token(key),
               "unknown key '" + key + "' (known: " + join(keys) + ")" + did_you_mean(key, keys));
      if (!v.is_string()) r.fail(at + "/" + token(key), "must be a string");
    }
    StudyPlot plot{.x = p.value("x", ""),
                   .y = p.value("y", ""),
                   .series = p.value("series", ""),
                   .out = p.value("out", ""),
                   .title = p.value("title", ""),
                   .pointer = at};
    const std::size_t x_axis = axis_of(plot.x);
    if (x_axis == s.axes.size())
      r.fail(at + "/x", "must be a key the study varies (" + join(varied) + ")" +
                            did_you_mean(plot.x, varied));
    for (const auto& step : s.axes[x_axis].values) {
      const auto k = static_cast<std::size_t>(
          std::find(s.axes[x_axis].keys.begin(), s.axes[x_axis].keys.end(), plot.x) -
          s.axes[x_axis].keys.begin());
      if (!step[k].is_number())
        r.fail(at + "/x", "'" + plot.x + "' must take numbers to be an axis");
    }
    std::size_t series_axis = s.axes.size();
    if (!plot.series.empty()) {
      series_axis = axis_of(plot.series);
      if (series_axis == s.axes.size())
        r.fail(at + "/series", "must be a key the study varies (" + join(varied) + ")" +
                                   did_you_mean(plot.series, varied));
      if (series_axis == x_axis)
        r.fail(at + "/series", "varies with x ('" + plot.x + "'): choose another key");
    }
    for (std::size_t a = 0; a < s.axes.size(); ++a)
      if (a != x_axis && a != series_axis && s.axes[a].size() > 1)
        r.fail(at, "the study also varies '" + s.axes[a].keys.front() +
                       "': name it as \"series\", or give it one value");
    if (std::find(s.metric_columns.begin(), s.metric_columns.end(), plot.y) ==
        s.metric_columns.end())
      r.fail(at + "/y", "no metric '" + plot.y + "' (metrics: " + join(s.metric_columns) + ")" +
                            did_you_mean(plot.y, s.metric_columns));
    const std::string log = p.value("log", "");
    if (log != "" && log != "x" && log != "y" && log != "xy")
      r.fail(at + "/log", "must be \"x\", \"y\" or \"xy\"");
    plot.log_x = log.find('x') != std::string::npos;
    plot.log_y = log.find('y') != std::string::npos;
    const std::filesystem::path out(plot.out);
    if (plot.out.empty() || out.has_parent_path() || plot.out == "." || plot.out == ".." ||
        (out.extension() != ".png" && out.extension() != ".svg"))
      r.fail(at + "/out", "must be a file name ending in .png or .svg (in the output folder)");
    for (const char* name : {"runs.csv", "summary.csv", "study.json", "minimize.csv"})
      if (plot.out == name) r.fail(at + "/out", std::string("is the study's own ") + name);
    for (const StudyPlot& other : figures)
      if (other.out == plot.out) r.fail(at + "/out", "is drawn by " + other.pointer + " too");
    figures.push_back(std::move(plot));
  }
  return figures;
}

}  // namespace blockflow::study
