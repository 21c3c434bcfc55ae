// Running a study: a pool of threads takes runs by index, each builds its own Diagram from the
// graph parsed once, and the results go to runs.csv, summary.csv and study.json.
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include <dragonbox/dragonbox_to_chars.h>
#include <boost/math/distributions/students_t.hpp>
#include <boost/math/tools/minima.hpp>

#include "blockflow/file_descriptor.hpp"
#include "blockflow/study.hpp"

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// A number as csv_sink writes it: the shortest digits that read back to the same double.
std::string number(double v) {
  if (!std::isfinite(v)) return std::isnan(v) ? "" : v > 0 ? "inf" : "-inf";
  char buf[jkj::dragonbox::max_output_string_length<jkj::dragonbox::ieee754_binary64> + 1];
  return std::string(buf, jkj::dragonbox::to_chars_n(v, buf));
}

/// A CSV field: quoted (RFC 4180) when it holds a comma, a quote or a line break.
std::string field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (const char c : s)
    out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

/// A key's value in a CSV cell: numbers as numbers, strings as themselves, the rest as JSON.
std::string value_field(const json& v) {
  if (v.is_number_integer()) return v.dump();
  if (v.is_number()) return number(v.get<double>());
  if (v.is_string()) return field(v.get<std::string>());
  return field(v.dump());
}

std::string csv_line(const std::vector<std::string>& fields) {
  std::string line;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    if (i) line += ',';
    line += fields[i];
  }
  return line + "\n";
}

/// The fields of one CSV line (RFC 4180 quoting; `line` without its line break).
std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  return out;
}

/// Writes `text` to `<dir>/<name>.partial` and renames it to `<dir>/<name>`.
fs::path write_file(const fs::path& dir, const std::string& name, const std::string& text) {
  const fs::path file = dir / name, tmp = dir / (name + ".partial");
  fs::remove(tmp);
  FileDescriptor fd(
      ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0644));
  if (!fd) throw RunError("cannot write '" + tmp.string() + "': " + std::strerror(errno));
  for (std::size_t done = 0; done < text.size();) {
    const ssize_t n = ::write(fd.get(), text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw RunError("cannot write '" + tmp.string() + "': " + std::strerror(errno));
    }
    done += static_cast<std::size_t>(n);
  }
  fd = FileDescriptor();
  fs::rename(tmp, file);
  return file;
}

/// runs.csv.partial, a row appended as each run finishes, whole rows at a time.
class RowLog {
 public:
  /// A new log that starts with `kept`: the header, and when resuming the rows kept from the
  /// earlier log.
  RowLog(const fs::path& file, const std::string& kept) : file_(file) {
    fs::remove(file);
    fd_ = FileDescriptor(::open(
        file.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_NOFOLLOW | O_CLOEXEC, 0644));
    if (!fd_) throw RunError("cannot write '" + file.string() + "': " + std::strerror(errno));
    append(kept);
  }
  void append(const std::string& row) {
    // One write of the whole row: O_APPEND places it after every earlier row, never inside one.
    if (::write(fd_.get(), row.data(), row.size()) != static_cast<ssize_t>(row.size()))
      throw RunError("cannot write '" + file_.string() + "': " + std::strerror(errno));
  }

 private:
  fs::path file_;
  FileDescriptor fd_;
};

/// What one run is: its index, its point and replicate, and with minimize the value tried.
struct Plan {
  std::size_t run = 0, point = 0, replicate = 0;
  json over;
};

class Runner {
 public:
  Runner(const StudySpec& s, const Registry& registry, const StudyOptions& o)
      : s_(s), registry_(registry), o_(o), graph_(s.run_graph()) {}

  /// Runs `plan`; false when the study was stopped while it ran (then it is not a result).
  bool run(const Plan& plan, RunResult& r) const {
    const auto t0 = std::chrono::steady_clock::now();
    r = RunResult{.run = plan.run,
                  .point = plan.point,
                  .replicate = plan.replicate,
                  .over = plan.over,
                  .metrics = std::vector<double>(s_.metric_columns.size(), kNaN)};
    try {
      GraphSpec g = graph_;
      for (const auto& [key, value] : s_.point(plan.point))
        apply_override(g, key + "=" + value.dump(), &registry_);
      if (s_.minimize) apply_override(g, s_.minimize->key + "=" + plan.over.dump(), &registry_);
      for (std::size_t k = 0; k < s_.seeds.size(); ++k)
        apply_override(g, s_.seeds[k] + "=" + std::to_string(seed(plan, k)), &registry_);
      BuildOptions build{.output_dir = o_.out_dir, .max_buffer_bytes = o_.max_buffer_bytes};
      if (s_.keep_outputs) {
        build.output_dir = o_.out_dir / "runs" / std::to_string(plan.run);
        fs::create_directories(build.output_dir);
      }
      const auto d = Diagram::build(g, registry_, build);
      const RunSummary summary = d->run({.stop = o_.stop});
      if (summary.status == RunStatus::kInterrupted) return false;
      r.status = "ok";
      r.steps = summary.steps;
      for (const auto& [id, report] : summary.reports)
        for_each_metric(id, report, [&](const std::string& column, const json& v) {
          const auto at = std::find(s_.metric_columns.begin(), s_.metric_columns.end(), column);
          if (at != s_.metric_columns.end() && v.is_number())
            r.metrics[static_cast<std::size_t>(at - s_.metric_columns.begin())] = v.get<double>();
        });
    } catch (const RunError& e) {
      if (o_.stop && o_.stop->load()) return false;
      r.status = std::string_view(e.what()).starts_with("diverged") ? "diverged" : "failed";
      r.error = e.what();
    } catch (const std::exception& e) {  // a combination of values the graph refuses
      r.status = "failed";
      r.error = e.what();
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return true;
  }

  /// Seed key k of a run: the same for every value a minimisation tries at its point and
  /// replicate (common random numbers: the values are compared on the same noise).
  std::uint64_t seed(const Plan& plan, std::size_t k) const {
    return s_.run_seed(plan.point * static_cast<std::size_t>(s_.replicates) + plan.replicate, k);
  }

  std::vector<std::string> header() const {
    std::vector<std::string> h = {"run", "point", "replicate"};
    for (const std::string& k : s_.varied_keys())
      h.push_back(field(k));
    if (s_.minimize) h.push_back(field(s_.minimize->key));
    for (const std::string& k : s_.seeds)
      h.push_back(field(k));
    h.insert(h.end(), {"status", "steps"});
    for (const std::string& m : s_.metric_columns)
      h.push_back(field(m));
    h.push_back("error");
    return h;
  }

  std::string row(const RunResult& r) const {
    std::vector<std::string> f = {std::to_string(r.run), std::to_string(r.point),
                                  std::to_string(r.replicate)};
    for (const auto& [key, value] : s_.point(r.point))
      f.push_back(value_field(value));
    if (s_.minimize) f.push_back(value_field(r.over));
    for (std::size_t k = 0; k < s_.seeds.size(); ++k)
      f.push_back(std::to_string(seed({.point = r.point, .replicate = r.replicate}, k)));
    f.insert(f.end(), {r.status, std::to_string(r.steps)});
    for (const double m : r.metrics)
      f.push_back(number(m));
    f.push_back(field(r.error));
    return csv_line(f);
  }

  /// The rows of an earlier runs.csv.partial of this study, by run index, to use again where
  /// this study writes exactly the same row for that run (a row of a changed study, or one cut
  /// short by a kill, runs again).
  std::map<std::size_t, std::pair<std::string, RunResult>> earlier(const fs::path& file) const {
    std::map<std::size_t, std::pair<std::string, RunResult>> rows;
    std::ifstream in(file, std::ios::binary);
    if (!in) return rows;
    std::string line;
    if (!std::getline(in, line) || line + "\n" != csv_line(header()))
      throw GraphError(file.string(), "",
                       "is not from this study (its columns differ): remove it, or run without "
                       "--resume");
    const std::size_t metrics = s_.metric_columns.size();
    while (std::getline(in, line)) {
      if (in.eof()) break;  // no line break: a row cut short
      const std::vector<std::string> f = split_csv(line);
      if (f.size() < metrics + 6) continue;
      RunResult r;
      char* end = nullptr;
      r.run = std::strtoull(f[0].c_str(), &end, 10);
      if (f[0].empty() || *end) continue;
      r.point = std::strtoull(f[1].c_str(), nullptr, 10);
      r.replicate = std::strtoull(f[2].c_str(), nullptr, 10);
      const std::size_t at = f.size() - metrics - 3;  // status, steps, metrics, error
      r.status = f[at];
      r.steps = std::strtoll(f[at + 1].c_str(), nullptr, 10);
      for (std::size_t m = 0; m < metrics; ++m) {
        const std::string& cell = f[at + 2 + m];
        r.metrics.push_back(cell.empty() ? kNaN : std::strtod(cell.c_str(), nullptr));
      }
      r.error = f.back();
      rows.emplace(r.run, std::pair{line + "\n", std::move(r)});
    }
    return rows;
  }

  /// summary.csv: one row per point (with minimize, per value tried at a point, in run order),
  /// the statistics over the replicates of `groups`, each a list of runs.
  std::string summary(const std::vector<std::vector<const RunResult*>>& groups) const {
    std::vector<std::string> h;
    for (const std::string& k : s_.varied_keys())
      h.push_back(field(k));
    if (s_.minimize) h.push_back(field(s_.minimize->key));
    h.push_back("n");
    for (const std::string& m : s_.metric_columns)
      for (const char* stat : {".mean", ".std", ".ci95_low", ".ci95_high"})
        h.push_back(field(m + stat));
    std::string text = csv_line(h);
    for (const auto& group : groups) {
      std::vector<std::string> f;
      for (const auto& [key, value] : s_.point(group.front()->point))
        f.push_back(value_field(value));
      if (s_.minimize) f.push_back(value_field(group.front()->over));
      std::size_t ok = 0;
      for (const RunResult* r : group)
        ok += r->status == "ok";
      f.push_back(std::to_string(ok));
      for (std::size_t m = 0; m < s_.metric_columns.size(); ++m) {
        const Statistics st = statistics(values(group, m));
        const bool spread = st.n >= 2;
        f.push_back(st.n ? number(st.mean) : "");
        f.push_back(spread ? number(st.std) : "");
        f.push_back(spread ? number(st.ci95_low) : "");
        f.push_back(spread ? number(st.ci95_high) : "");
      }
      text += csv_line(f);
    }
    return text;
  }

  /// Metric m of the runs of `group` that completed with a finite value.
  static std::vector<double> values(const std::vector<const RunResult*>& group, std::size_t m) {
    std::vector<double> v;
    for (const RunResult* r : group)
      if (r->status == "ok" && std::isfinite(r->metrics[m])) v.push_back(r->metrics[m]);
    return v;
  }

 private:
  const StudySpec& s_;
  const Registry& registry_;
  const StudyOptions& o_;
  GraphSpec graph_;
};

}  // namespace

Statistics statistics(const std::vector<double>& values) {
  Statistics st;
  st.n = values.size();
  if (st.n == 0) return st;
  double sum = 0;
  for (const double v : values)
    sum += v;
  st.mean = sum / static_cast<double>(st.n);
  if (st.n < 2) {
    st.std = st.ci95_low = st.ci95_high = kNaN;
    return st;
  }
  double squares = 0;  // about the mean: no cancellation of large sums
  for (const double v : values)
    squares += (v - st.mean) * (v - st.mean);
  st.std = std::sqrt(squares / static_cast<double>(st.n - 1));
  const boost::math::students_t t(static_cast<double>(st.n - 1));
  const double half = boost::math::quantile(boost::math::complement(t, 0.025)) * st.std /
                      std::sqrt(static_cast<double>(st.n));
  st.ci95_low = st.mean - half;
  st.ci95_high = st.mean + half;
  return st;
}

StudyResult run_study(const StudySpec& s, const Registry& registry, const StudyOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  fs::create_directories(o.out_dir);
  const Runner runner(s, registry, o);
  StudyResult result;
  const fs::path partial = o.out_dir / "runs.csv.partial";
  auto earlier = o.resume ? runner.earlier(partial)
                          : std::map<std::size_t, std::pair<std::string, RunResult>>();
  RowLog log(partial, csv_line(runner.header()));
  const auto reps = static_cast<std::size_t>(s.replicates);

  std::mutex mutex;  // guards results, earlier, log, progress and the counts
  std::map<std::size_t, RunResult> results;  // by run index
  std::atomic<bool> stopped{false};
  Progress progress{.total = s.minimize ? s.points() * reps : s.runs()};
  std::exception_ptr failure;
  // Runs `plan` (or takes its row of an earlier study), logs it; false when stopped.
  auto one = [&](const Plan& plan, RunResult& r) {
    bool reused = false;
    {
      const std::lock_guard lock(mutex);
      if (const auto it = earlier.find(plan.run); it != earlier.end()) {
        RunResult candidate = it->second.second;
        candidate.over = plan.over;
        if (runner.row(candidate) == it->second.first) {
          r = std::move(candidate);
          reused = true;
          ++result.resumed;
        }
        earlier.erase(it);
      }
    }
    if (!reused && (stopped || (o.stop && o.stop->load()) || !runner.run(plan, r))) {
      stopped = true;
      return false;
    }
    const std::string row = runner.row(r);
    const std::lock_guard lock(mutex);
    try {
      log.append(row);
    } catch (...) {
      if (!failure) failure = std::current_exception();
      stopped = true;
    }
    ++progress.done;
    progress.failed += r.status != "ok";
    progress.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    results[r.run] = r;
    if (o.progress) o.progress(progress);
    return !stopped.load();
  };

  // A grid study: every run, in any order. With minimize, every point: Brent's method over the
  // key, each value tried being the mean of the metric over the replicates.
  const std::size_t tasks = s.minimize ? s.points() : s.runs();
  std::vector<std::optional<MinimizeResult>> minima(s.minimize ? s.points() : 0);
  std::atomic<std::size_t> next{0};
  auto work = [&] {
    for (std::size_t i; !stopped && (i = next++) < tasks;) {
      if (!s.minimize) {
        RunResult r;
        one({.run = i, .point = i / reps, .replicate = i % reps}, r);
        continue;
      }
      const Minimize& z = *s.minimize;
      std::size_t evaluations = 0;
      bool complete = true;
      // The search runs on t in [0, 1] across the interval (of log10 of the key for log).
      const double a = z.log ? std::log10(z.lo) : z.lo, b = z.log ? std::log10(z.hi) : z.hi;
      auto value = [&](double t) {
        const double u = t <= 0 ? a : t >= 1 ? b : a + t * (b - a);
        return z.log ? std::pow(10.0, u) : u;
      };
      auto f = [&](double t) {
        if (!complete || evaluations == z.max_evaluations) {
          complete = false;
          return std::numeric_limits<double>::max();
        }
        const std::size_t e = evaluations++;
        std::vector<RunResult> runs(reps);
        std::vector<const RunResult*> group;
        for (std::size_t r = 0; r < reps && complete; ++r) {
          complete = one({.run = (i * z.max_evaluations + e) * reps + r,
                          .point = i,
                          .replicate = r,
                          .over = value(t)},
                         runs[r]);
          group.push_back(&runs[r]);
        }
        const std::vector<double> v = Runner::values(group, z.metric_index);
        if (!complete || v.empty()) return std::numeric_limits<double>::max();
        return statistics(v).mean;
      };
      // Brent's tolerance is relative to the argument: on [1, 2] it is about tol of the interval.
      const int bits = static_cast<int>(std::ceil(1 - std::log2(z.tol)));
      std::uintmax_t iterations = z.max_evaluations;
      const auto [t, fmin] = boost::math::tools::brent_find_minima(
          [&](double x) { return f(x - 1); }, 1.0, 2.0, bits, iterations);
      if (!complete) continue;
      minima[i] = MinimizeResult{
          .point = i, .argmin = value(t - 1), .minimum = fmin, .evaluations = evaluations};
    }
  };
  const std::size_t jobs = std::max<std::size_t>(
      1, std::min<std::size_t>(o.jobs ? o.jobs : std::thread::hardware_concurrency(), tasks));
  std::vector<std::thread> threads;
  for (std::size_t j = 1; j < jobs; ++j)
    threads.emplace_back(work);
  work();
  for (std::thread& t : threads)
    t.join();
  if (failure) std::rethrow_exception(failure);

  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (auto& [run, r] : results) {
    result.failed += r.status != "ok";
    result.runs.push_back(std::move(r));
  }
  result.interrupted = s.minimize ? std::any_of(minima.begin(), minima.end(),
                                                [](const auto& m) { return !m.has_value(); })
                                  : result.runs.size() != s.runs();
  if (result.interrupted) return result;  // runs.csv.partial keeps every finished run
  for (const auto& m : minima)
    result.minima.push_back(*m);

  // Complete: the files in run order, so that they are the same however the runs were spread.
  std::string table = csv_line(runner.header());
  std::vector<std::vector<const RunResult*>> groups;
  for (const RunResult& r : result.runs) {
    table += runner.row(r);
    if (groups.empty() || groups.back().front()->run / reps != r.run / reps) groups.emplace_back();
    groups.back().push_back(&r);
  }
  // (runs.csv.partial, the log, is replaced by the sorted table, then renamed into place.)
  result.files.push_back(write_file(o.out_dir, "runs.csv", table));
  result.files.push_back(write_file(o.out_dir, "summary.csv", runner.summary(groups)));
  json minimize = nullptr;
  if (s.minimize) {
    const Minimize& z = *s.minimize;
    std::vector<std::string> h;
    for (const std::string& k : s.varied_keys())
      h.push_back(field(k));
    h.insert(h.end(), {field(z.key + ".argmin"), field(z.metric + ".minimum"), "evaluations"});
    std::string text = csv_line(h);
    minimize = {{"metric", z.metric},     {"key", z.key},
                {"bounds", {z.lo, z.hi}}, {"scale", z.log ? "log" : "linear"},
                {"tol", z.tol},           {"points", json::array()}};
    for (const MinimizeResult& m : result.minima) {
      std::vector<std::string> f;
      json keys = json::object();
      for (const auto& [key, value] : s.point(m.point)) {
        f.push_back(value_field(value));
        keys[key] = value;
      }
      f.insert(f.end(), {number(m.argmin), number(m.minimum), std::to_string(m.evaluations)});
      text += csv_line(f);
      minimize["points"].push_back({{"point", m.point},
                                    {"keys", keys},
                                    {"argmin", m.argmin},
                                    {"minimum", m.minimum},
                                    {"evaluations", m.evaluations}});
    }
    result.files.push_back(write_file(o.out_dir, "minimize.csv", text));
  }

  json axes = json::array();
  for (const Axis& a : s.axes) {
    json values = json::array();
    for (const auto& v : a.values)
      values.push_back(a.keys.size() == 1 ? v.front() : json(v));
    axes.push_back({{"keys", a.keys}, {"values", values}});
  }
  json failures = json::array(), seconds = json::array();
  for (const RunResult& r : result.runs) {
    seconds.push_back(r.seconds);
    if (r.status != "ok")
      failures.push_back({{"run", r.run}, {"status", r.status}, {"error", r.error}});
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
                       {"sinks_left_out", s.keep_outputs ? json::array() : json(s.sinks)},
                       {"points", s.points()},
                       {"runs", result.runs.size()},
                       {"failed", result.failed},
                       {"failures", failures},
                       {"minimize", minimize},
                       {"jobs", jobs},
                       {"seconds", result.seconds},
                       {"run_seconds", seconds}};
  result.files.push_back(write_file(o.out_dir, "study.json", report.dump(2) + "\n"));
  return result;
}

std::vector<PlotLine> plot_lines(const StudySpec& s, const StudyResult& result,
                                 const StudyPlot& plot) {
  const auto reps = static_cast<std::size_t>(s.replicates);
  const auto metric =
      static_cast<std::size_t>(std::find(s.metric_columns.begin(), s.metric_columns.end(), plot.y) -
                               s.metric_columns.begin());
  std::vector<std::vector<const RunResult*>> by_point(s.points());
  for (const RunResult& r : result.runs)
    by_point[r.run / reps].push_back(&r);
  std::vector<PlotLine> lines;
  std::map<std::string, std::size_t> line_of;  // the series value's JSON -> its line
  for (std::size_t p = 0; p < s.points(); ++p) {
    double x = 0;
    std::string series;
    for (const auto& [key, value] : s.point(p)) {
      if (key == plot.x) x = value.get<double>();
      if (key == plot.series) series = value.dump();
    }
    const auto [it, added] = line_of.try_emplace(series, lines.size());
    if (added)
      lines.push_back({.label = plot.series.empty() ? plot.y : plot.series + " = " + series});
    const Statistics st = statistics(Runner::values(by_point[p], metric));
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
