// `blockflow plot` and the graphs' "plots": figures from a run's CSV, drawn by gnuplot.
//
// A csv_sink names its columns after the outputs that drive it: "t", then "delay.y" for a
// width-1 signal and "diff.stage2[0]", "diff.stage2[1]", ... for wider ones. A figure has one
// panel per index i (for the differentiators' outputs and the muxed truths, the derivative order):
// panel i shows every column with index i; width-1 columns go to panel 0.
#include "blockflow/app/plots.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

#include <fcntl.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "blockflow/capabilities.hpp"
#include "blockflow/csv.hpp"
#include "blockflow/file_descriptor.hpp"
#include "blockflow/output_file.hpp"
#include "blockflow/text.hpp"

namespace blockflow::app {

namespace {

struct Column {
  std::string name, group;   // "diff.stage2[1]", "diff.stage2"
  int index = -1;            // 1; -1 for a width-1 column
  std::size_t position = 0;  // 1-based column number for gnuplot's `using`
};

Column parse_column(const std::string& name, std::size_t position) {
  Column c{name, name, -1, position};
  if (name.size() >= 4 && name.back() == ']') {
    const auto open = name.rfind('[');
    if (open != std::string::npos && open > 0 && open + 2 < name.size()) {
      const std::string digits = name.substr(open + 1, name.size() - open - 2);
      if (digits.find_first_not_of("0123456789") == std::string::npos && digits.size() < 6) {
        c.group = name.substr(0, open);
        c.index = std::stoi(digits);
      }
    }
  }
  return c;
}

/// A gnuplot double-quoted string (single-quoted ones with '' break inside `set multiplot`).
/// Backquotes are escaped too: gnuplot runs `...` as a shell command even inside a string, and
/// titles, column names (block ids) and paths come from the graph.
std::string gp_quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\' || c == '`') out += '\\';
    out += c == '\n' || c == '\r' ? ' ' : c;
  }
  return out + "\"";
}

[[noreturn]] void bad(const PlotRequest& r, const std::string& sub, const std::string& message) {
  if (!r.graph_file.empty()) throw GraphError(r.graph_file, r.pointer + sub, message);
  throw GraphError("", "", message);
}

/// A file name as gnuplot must be given it: absolute, so that a name beginning with '<' or '|'
/// (which gnuplot would run as a shell command) or one that is "-" or "+" (its special files) is
/// read as the file it names. A line break would not survive the script: refused.
std::string gp_file(const PlotRequest& r, const std::filesystem::path& file) {
  const std::string name = std::filesystem::absolute(file).lexically_normal().string();
  if (name.find_first_of("\n\r") != std::string::npos)
    bad(r, "/csv", "cannot draw a file whose name holds a line break: '" + file.string() + "'");
  return gp_quote(name);
}

/// Runs gnuplot on `script` with its standard output (where it draws, as no `set output` names
/// a file) going to `image_fd`; returns its exit status and its messages, on one line.
std::pair<int, std::string> run_gnuplot(const std::string& gnuplot, const std::string& script,
                                        int image_fd) {
  char log_name[] = "/tmp/blockflow-gnuplot-XXXXXX";
  FileDescriptor log{::mkstemp(log_name)};
  if (log.get() < 0)
    throw RunError(std::string("cannot create a temporary file: ") + std::strerror(errno));
  ::unlink(log_name);  // open and private: nobody else can reach it by name
  int in[2];
  if (::pipe2(in, O_CLOEXEC) != 0)
    throw RunError(std::string("cannot start gnuplot: ") + std::strerror(errno));
  FileDescriptor read_end{in[0]}, write_end{in[1]};
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, read_end.get(), STDIN_FILENO);
  posix_spawn_file_actions_adddup2(&actions, image_fd, STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, log.get(), STDERR_FILENO);
  char* argv[] = {const_cast<char*>(gnuplot.c_str()), nullptr};
  pid_t pid = 0;
  const int err = ::posix_spawn(&pid, gnuplot.c_str(), &actions, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&actions);
  if (err != 0) throw RunError("cannot start gnuplot '" + gnuplot + "': " + std::strerror(err));
  read_end.close();
  // gnuplot may stop reading (an error), which would raise SIGPIPE here: ignored for the write.
  struct sigaction ignore {
  }, previous{};
  ignore.sa_handler = SIG_IGN;
  ::sigaction(SIGPIPE, &ignore, &previous);
  for (std::size_t done = 0; done < script.size();) {
    const ssize_t n = ::write(write_end.get(), script.data() + done, script.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    done += static_cast<std::size_t>(n);
  }
  write_end.close();
  ::sigaction(SIGPIPE, &previous, nullptr);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  // One line: runs of white space (gnuplot pads its messages) become one space, and bytes that
  // are not printable are dropped.
  std::string line;
  ::lseek(log.get(), 0, SEEK_SET);
  char buf[4096];
  for (ssize_t n; (n = ::read(log.get(), buf, sizeof buf)) > 0 && line.size() < 4096;)
    for (ssize_t i = 0; i < n; ++i) {
      const auto u = static_cast<unsigned char>(buf[i]);
      if (std::isspace(u)) {
        if (!line.empty() && line.back() != ' ') line += ' ';
      } else if (std::isprint(u)) {
        line += buf[i];
      }
    }
  while (!line.empty() && line.back() == ' ')
    line.pop_back();
  return {status, line};
}

std::string panel_label(int index) {
  if (index <= 0) return "[0] value";
  static const char* suffix[] = {"th", "st", "nd", "rd"};
  const int mod100 = index % 100, mod10 = index % 10;
  const char* s = (mod100 >= 11 && mod100 <= 13) || mod10 > 3 ? suffix[0] : suffix[mod10];
  return "[" + std::to_string(index) + "] " + std::to_string(index) + s + " derivative";
}

/// The columns of `names` ("t" first) that `r` draws: every one, or those it names (a name or a
/// group name, in the given order). @throws GraphError for a name that is no column.
std::vector<Column> choose_columns(const PlotRequest& r, const std::vector<std::string>& names) {
  std::vector<Column> all;
  for (std::size_t i = 1; i < names.size(); ++i)
    all.push_back(parse_column(names[i], i + 1));
  if (r.columns.empty()) return all;
  std::vector<Column> chosen;
  for (std::size_t k = 0; k < r.columns.size(); ++k) {
    const std::string& want = r.columns[k];
    bool found = false;
    for (const Column& c : all)
      if (c.name == want || c.group == want) {
        bool dup = false;
        for (const Column& d : chosen)
          dup = dup || d.position == c.position;
        if (!dup) chosen.push_back(c);
        found = true;
      }
    if (!found) {
      std::vector<std::string> known;
      for (const Column& c : all)
        known.push_back(c.name);
      bad(r, "/columns/" + std::to_string(k),
          "no column '" + want + "' in '" + r.csv.string() + "'" + did_you_mean(want, known) +
              " (columns: " + join(known) + ")");
    }
  }
  return chosen;
}

/// The most panels one figure holds: a panel is 250 pixels high, and cairo draws no image above
/// 32 767 pixels.
constexpr std::size_t kMaxPanels = 100;

/// The panels the columns `chosen` make, in their order: one per signal index, width-1 columns
/// in panel 0. @throws GraphError when there are more than a figure can hold.
std::map<int, std::vector<Column>> panels_of(const PlotRequest& r,
                                             const std::vector<Column>& chosen) {
  std::map<int, std::vector<Column>> panels;
  for (const Column& c : chosen)
    panels[std::max(c.index, 0)].push_back(c);
  if (panels.size() > kMaxPanels)
    bad(r, r.columns.empty() ? "/csv" : "/columns",
        "the figure would have " + std::to_string(panels.size()) +
            " panels (one per signal index), more than " + std::to_string(kMaxPanels) +
            " fit in one image: name fewer in \"columns\"");
  return panels;
}

}  // namespace

std::string find_gnuplot() {
  if (const char* env = std::getenv("BLOCKFLOW_GNUPLOT"); env && *env)
    return ::access(env, X_OK) == 0 ? env : "";
  const char* path = std::getenv("PATH");
  for (const std::string& dir : split(path ? path : "/usr/bin:/bin", ':')) {
    const auto candidate = std::filesystem::path(dir.empty() ? "." : dir) / "gnuplot";
    if (::access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  return "";
}

std::string why_no_gnuplot() {
  if (const char* env = std::getenv("BLOCKFLOW_GNUPLOT"); env && *env)
    return "BLOCKFLOW_GNUPLOT='" + std::string(env) +
           "' is not an executable file (unset, gnuplot is looked up on PATH)";
  return "gnuplot is not installed (Debian: apt-get install gnuplot-nox; or set "
         "BLOCKFLOW_GNUPLOT)";
}

void render_plot(const PlotRequest& r) {
  std::ifstream in(r.csv);
  if (!in) bad(r, "/csv", "cannot read '" + r.csv.string() + "': " + std::strerror(errno));
  // The records as csv_source reads them: blank and comment lines skipped, a quoted field's line
  // breaks inside its record. The header is the first.
  std::size_t lineno = 0, record_line = 0;
  std::string record;
  std::vector<std::string_view> fields;
  const auto next_record = [&] {
    do {
      if (!std::getline(in, record)) return false;
      if (++lineno == 1) csv::drop_byte_order_mark(record);
    } while (csv::blank_or_comment(record));
    record_line = lineno;
    for (std::string more; !csv::record_complete(record) && std::getline(in, more); ++lineno)
      record += '\n' + more;
    if (const std::string_view wrong = csv::split_fields(record, fields); !wrong.empty())
      bad(r, "/csv",
          "'" + r.csv.string() + "' line " + std::to_string(record_line) + ": " +
              std::string(wrong));
    return true;
  };
  if (!next_record()) bad(r, "/csv", "'" + r.csv.string() + "' has no header line \"t,...\"");
  const std::vector<std::string> names(fields.begin(), fields.end());
  if (names.size() < 2)
    bad(r, "/csv", "'" + r.csv.string() + "' has no signal columns besides '" + names[0] + "'");
  // Every row is read as csv_source reads it: gnuplot would draw through a cell that is not a
  // number, or a short row, without a word.
  std::size_t rows = 0;
  while (next_record()) {
    const std::string where = "'" + r.csv.string() + "' line " + std::to_string(record_line);
    if (fields.size() != names.size())
      bad(r, "/csv",
          where + " has " + std::to_string(fields.size()) + " columns, the header " +
              std::to_string(names.size()));
    for (std::size_t k = 0; k < fields.size(); ++k) {
      double v = 0;
      if (!csv::parse_number(fields[k], v) || !std::isfinite(v))
        bad(r, "/csv",
            where + ", column '" + names[k] + "': expected a finite number, got " +
                csv::quoted(fields[k]));
    }
    ++rows;
  }
  if (rows < 2) bad(r, "/csv", "'" + r.csv.string() + "' has fewer than two rows to draw");

  std::vector<Column> chosen = choose_columns(r, names);
  // References ("truth...") are drawn dashed and last, on top of the estimates.
  auto is_reference = [](const Column& c) { return c.group.rfind("truth", 0) == 0; };
  std::stable_partition(chosen.begin(), chosen.end(),
                        [&](const Column& c) { return !is_reference(c); });
  const std::map<int, std::vector<Column>> panels = panels_of(r, chosen);
  std::map<std::string, std::size_t> group_color;  // one colour per signal across all panels
  std::size_t longest = 0;
  for (const Column& c : chosen) {
    group_color.try_emplace(c.group, group_color.size());
    longest = std::max(longest, c.name.size());
  }
  // matplotlib's "tab10" colours
  static const char* palette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                  "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};

  const std::string ext = r.out.extension().string();
  if (ext != ".png" && ext != ".svg")
    bad(r, "/out", "the figure must end in .png or .svg, got '" + r.out.string() + "'");

  const int n = static_cast<int>(panels.size());
  std::ostringstream gp;
  gp << "set datafile separator ','\n"
     << "set datafile columnheaders\n"
     << "set grid\n"
     << "set key outside right top\n"
     // fixed margins keep the panels' time axes aligned; the legend sits right of them
     << "set lmargin 12\nset rmargin " << std::min<std::size_t>(60, longest + 10) << "\n"
     << "set multiplot layout " << n << ",1 title "
     << gp_quote(r.title.empty() ? r.csv.filename().string() : r.title) << "\n";
  const std::string xlabel = names[0] == "t" ? "t [s]" : names[0];
  const std::string data = gp_file(r, r.csv);
  int k = 0;
  for (const auto& [index, cols] : panels) {
    gp << "set ylabel " << gp_quote(panel_label(index)) << "\n";
    if (++k == n)
      gp << "set xlabel " << gp_quote(xlabel) << "\n";
    else
      gp << "unset xlabel\n";
    gp << "plot ";
    for (std::size_t j = 0; j < cols.size(); ++j) {
      const bool reference = is_reference(cols[j]);
      gp << (j ? ", " : "") << (j ? gp_quote("") : data) << " using 1:" << cols[j].position
         << " with lines linecolor rgb '"
         << palette[group_color.at(cols[j].group) % std::size(palette)] << "'"
         << (reference ? " dashtype 2" : "") << " title " << gp_quote(cols[j].name);
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  draw_figure(r.out, gp.str(), 900, std::max(420, 70 + 250 * n));
}

void draw_figure(const std::filesystem::path& out, const std::string& body, int width, int height) {
  const std::string gnuplot = find_gnuplot();
  if (gnuplot.empty()) throw RunError("cannot draw '" + out.string() + "': " + why_no_gnuplot());
  std::ostringstream gp;
  if (out.extension() == ".png")
    gp << "set terminal pngcairo size " << width << "," << height
       << " noenhanced font 'sans,10' linewidth 1.5\n";
  else
    gp << "set terminal svg size " << width << "," << height
       << " noenhanced font 'sans,10' linewidth 1.5 background '#ffffff'\n";
  gp << body;

  // The figure is drawn into a .partial that blockflow made itself (never through a link left
  // at its name), then renamed into place: a link at the figure's own name is replaced, not
  // followed.
  OutputFile image(out);
  const auto [status, log] = run_gnuplot(gnuplot, gp.str(), image.fd());
  struct stat written {};
  const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0 &&
                  ::fstat(image.fd(), &written) == 0 && written.st_size > 0 &&
                  ::fsync(image.fd()) == 0;
  if (!ok) {
    image.discard();
    throw RunError("gnuplot failed to draw '" + out.string() + "'" +
                   (log.empty() ? std::string() : ": " + log));
  }
  image.commit();
}

std::vector<std::filesystem::path> render_study_plots(const study::StudySpec& spec,
                                                      const study::StudyResult& result,
                                                      const std::filesystem::path& out_dir) {
  static const char* palette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                  "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
  std::vector<std::filesystem::path> files;
  for (const study::StudyPlot& plot : spec.plots) {
    const std::vector<study::PlotLine> lines = study::plot_lines(spec, result, plot);
    std::ostringstream gp;
    gp << "set grid\nset key outside right top\nset bars small\n"
       << "set title " << gp_quote(plot.title.empty() ? plot.y + " against " + plot.x : plot.title)
       << "\nset xlabel " << gp_quote(plot.x) << "\nset ylabel "
       << gp_quote(plot.y + " (mean, 95% interval)") << "\n";
    if (plot.log_x) gp << "set logscale x\n";
    if (plot.log_y) gp << "set logscale y\n";
    // The numbers inline, as data blocks: no file names for gnuplot to read.
    for (std::size_t l = 0; l < lines.size(); ++l) {
      gp << "$line" << l << " << EOD\n";
      char buf[128];
      for (const auto& [x, mean, low, high] : lines[l].points) {
        std::snprintf(buf, sizeof buf, "%.17g %.17g %.17g %.17g\n", x, mean, low, high);
        gp << buf;
      }
      gp << "EOD\n";
    }
    gp << "plot ";
    for (std::size_t l = 0; l < lines.size(); ++l)
      gp << (l ? ", " : "") << "$line" << l
         << " using 1:2:3:4 with yerrorlines pointtype 7 pointsize 0.6 linecolor rgb '"
         << palette[l % std::size(palette)] << "' title " << gp_quote(lines[l].label);
    gp << "\n";
    const auto file = out_dir / plot.out;
    draw_figure(file, gp.str(), 900, 560);
    files.push_back(file);
  }
  return files;
}

void check_graph_plots(const Diagram& d, const std::string& graph,
                       const std::filesystem::path& out_dir) {
  for (const PlotSpec& p : d.plots()) {
    const PlotRequest r{out_dir / p.csv, out_dir / p.out, p.columns, p.title, graph, p.pointer};
    panels_of(r, choose_columns(r, recorded_columns_of(d.block(p.sink))));
  }
}

std::vector<std::filesystem::path> render_graph_plots(const Diagram& d, const std::string& graph,
                                                      const std::filesystem::path& out_dir) {
  std::vector<std::filesystem::path> written;
  for (const PlotSpec& p : d.plots()) {
    PlotRequest r{out_dir / p.csv, out_dir / p.out, p.columns, p.title, graph, p.pointer};
    std::error_code ec;
    if (!std::filesystem::is_regular_file(r.csv, ec))
      throw GraphError(graph, p.pointer + "/csv",
                       "no file '" + p.csv + "' in '" + out_dir.string() +
                           "' after the run: name the \"path\" of one of the graph's csv_sinks");
    if (r.out.has_parent_path()) std::filesystem::create_directories(r.out.parent_path(), ec);
    render_plot(r);
    written.push_back(r.out);
  }
  return written;
}

}  // namespace blockflow::app
