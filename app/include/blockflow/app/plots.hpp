// Figures drawn with gnuplot: `blockflow plot RUN.csv`, a graph's "plots" after its run and a
// study's figures. Each figure is written whole or not at all (a .partial renamed into place).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "blockflow/diagram.hpp"
#include "blockflow/study.hpp"

namespace blockflow::app {

struct PlotRequest {
  std::filesystem::path csv;         ///< a CSV written by csv_sink: "t" first, then the signals
  std::filesystem::path out;         ///< .png or .svg
  std::vector<std::string> columns;  ///< names ("diff.stage2[0]") or groups ("diff.stage2")
  std::string title;                 ///< empty: the CSV file's name
  /// Where a bad column is reported: file and JSON pointer of a graph's plot entry, if any.
  std::string graph_file, pointer;
};

/// Renders one figure with gnuplot: one panel per signal index (width-1 columns in panel 0).
/// The figure is written to "<out>.partial" and renamed when gnuplot succeeded.
/// @throws GraphError for a bad CSV or an unknown column, RunError when gnuplot fails.
void render_plot(const PlotRequest& request);

/// The gnuplot executable ($BLOCKFLOW_GNUPLOT, else "gnuplot" on PATH); "" when there is none.
std::string find_gnuplot();
/// Why find_gnuplot() finds none, for messages: not installed, or $BLOCKFLOW_GNUPLOT names no
/// executable file.
std::string why_no_gnuplot();

/// Checks, before the run, that every column the graph's "plots" name is one their sinks record,
/// and that each figure has no more panels than one image holds.
/// @throws GraphError.
void check_graph_plots(const Diagram& d, const std::string& graph,
                       const std::filesystem::path& out_dir);

/// Draws the graph's "plots" after a completed run into `out_dir`; returns the files written.
std::vector<std::filesystem::path> render_graph_plots(const Diagram& d, const std::string& graph,
                                                      const std::filesystem::path& out_dir);

/// Draws the figures of a completed study (its "plots") into `out_dir`; returns the files.
std::vector<std::filesystem::path> render_study_plots(const study::StudySpec& spec,
                                                      const study::StudyResult& result,
                                                      const std::filesystem::path& out_dir);

/// Draws `body` (a gnuplot script without its terminal) into `out` (.png or .svg): into a
/// .partial made by blockflow, renamed when gnuplot succeeded. @throws RunError.
void draw_figure(const std::filesystem::path& out, const std::string& body, int width, int height);

}  // namespace blockflow::app
