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
#include <mutex>
#include <thread>

#include <dragonbox/dragonbox_to_chars.h>
#include <boost/math/distributions/students_t.hpp>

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

/// The graph without the blocks that record (and their connections and plots).
GraphSpec without_sinks(GraphSpec g, const std::vector<std::string>& sinks) {
  if (sinks.empty()) return g;
  json& blocks = g.doc["blocks"];
  for (const std::string& id : sinks)
    blocks.erase(id);
  json kept = json::array();
  for (const json& c : g.doc.value("connections", json::array())) {
    const std::string to = c.value("to", "");
    const bool into_sink = std::any_of(sinks.begin(), sinks.end(), [&](const std::string& id) {
      return to.size() > id.size() && to.compare(0, id.size(), id) == 0 && to[id.size()] == '.';
    });
    if (!into_sink) kept.push_back(c);
  }
  g.doc["connections"] = std::move(kept);
  g.doc.erase("plots");
  return g;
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

class Runner {
 public:
  Runner(const StudySpec& s, const Registry& registry, const StudyOptions& o)
      : s_(s),
        registry_(registry),
        o_(o),
        graph_(s.keep_outputs ? s.graph : without_sinks(s.graph, s.sinks)) {}

  /// Run `run`; false when the study was stopped while it ran (then it is not a result).
  bool run(std::size_t run, RunResult& r) const {
    const auto t0 = std::chrono::steady_clock::now();
    r = RunResult{.run = run, .metrics = std::vector<double>(s_.metric_columns.size(), kNaN)};
    try {
      GraphSpec g = graph_;
      for (const auto& [key, value] : s_.point(run / static_cast<std::size_t>(s_.replicates)))
        apply_override(g, key + "=" + value.dump(), &registry_);
      for (std::size_t k = 0; k < s_.seeds.size(); ++k)
        apply_override(g, s_.seeds[k] + "=" + std::to_string(s_.run_seed(run, k)), &registry_);
      BuildOptions build{.output_dir = o_.out_dir, .max_buffer_bytes = o_.max_buffer_bytes};
      if (s_.keep_outputs) {
        build.output_dir = o_.out_dir / "runs" / std::to_string(run);
        fs::create_directories(build.output_dir);
      }
      const auto d = Diagram::build(g, registry_, build);
      const RunSummary summary = d->run({.stop = o_.stop});
      if (summary.status == RunStatus::kInterrupted) return false;
      r.status = "ok";
      r.steps = summary.steps;
      for (const auto& [id, report] : summary.reports) {
        if (report.value("type", "") != "metrics") continue;
        for (const json& e : report.value("elements", json::array()))
          for (const auto& [stat, v] : e.items()) {
            const std::string column = id + "." + e.value("estimate", "") + "." + stat;
            const auto at = std::find(s_.metric_columns.begin(), s_.metric_columns.end(), column);
            if (at != s_.metric_columns.end() && v.is_number())
              r.metrics[static_cast<std::size_t>(at - s_.metric_columns.begin())] = v.get<double>();
          }
      }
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

  std::vector<std::string> header() const {
    std::vector<std::string> h = {"run", "point", "replicate"};
    for (const std::string& k : s_.varied_keys())
      h.push_back(field(k));
    for (const std::string& k : s_.seeds)
      h.push_back(field(k));
    h.insert(h.end(), {"status", "steps"});
    for (const std::string& m : s_.metric_columns)
      h.push_back(field(m));
    h.push_back("error");
    return h;
  }

  std::string row(const RunResult& r) const {
    const auto reps = static_cast<std::size_t>(s_.replicates);
    std::vector<std::string> f = {std::to_string(r.run), std::to_string(r.run / reps),
                                  std::to_string(r.run % reps)};
    for (const auto& [key, value] : s_.point(r.run / reps))
      f.push_back(value_field(value));
    for (std::size_t k = 0; k < s_.seeds.size(); ++k)
      f.push_back(std::to_string(s_.run_seed(r.run, k)));
    f.insert(f.end(), {r.status, std::to_string(r.steps)});
    for (const double m : r.metrics)
      f.push_back(number(m));
    f.push_back(field(r.error));
    return csv_line(f);
  }

  /// The runs of an earlier runs.csv.partial of this study, by run index, and the text to keep:
  /// its header and every complete row that this study writes exactly so (a row of another
  /// study, or one cut short by a kill, is left to run again).
  std::string resume(const fs::path& file, std::vector<RunResult>& runs,
                     std::vector<char>& done) const {
    const std::string header = csv_line(this->header());
    std::ifstream in(file, std::ios::binary);
    if (!in) return header;
    std::string line;
    if (!std::getline(in, line) || line + "\n" != header)
      throw GraphError(file.string(), "",
                       "is not from this study (its columns differ): remove it, or run without "
                       "--resume");
    std::string kept = header;
    while (std::getline(in, line)) {
      if (in.eof()) break;  // no line break: a row cut short
      const std::vector<std::string> f = split_csv(line);
      const std::size_t metrics = s_.metric_columns.size();
      if (f.size() < metrics + 4) continue;
      char* end = nullptr;
      const unsigned long long run = std::strtoull(f[0].c_str(), &end, 10);
      if (f[0].empty() || *end || run >= runs.size() || done[run]) continue;
      const std::size_t at = f.size() - metrics - 3;  // status, steps, metrics, error
      RunResult r{.run = run, .status = f[at]};
      r.steps = std::strtoll(f[at + 1].c_str(), nullptr, 10);
      for (std::size_t m = 0; m < metrics; ++m) {
        const std::string& cell = f[at + 2 + m];
        r.metrics.push_back(cell.empty() ? kNaN : std::strtod(cell.c_str(), nullptr));
      }
      r.error = f.back();
      if (row(r) != line + "\n") continue;  // not what this study writes for that run
      kept += line + "\n";
      runs[run] = std::move(r);
      done[run] = 1;
    }
    return kept;
  }

  std::string summary(const std::vector<RunResult>& runs) const {
    std::vector<std::string> h;
    for (const std::string& k : s_.varied_keys())
      h.push_back(field(k));
    h.push_back("n");
    for (const std::string& m : s_.metric_columns)
      for (const char* stat : {".mean", ".std", ".ci95_low", ".ci95_high"})
        h.push_back(field(m + stat));
    std::string text = csv_line(h);
    const auto reps = static_cast<std::size_t>(s_.replicates);
    for (std::size_t p = 0; p < s_.points(); ++p) {
      std::vector<std::string> f;
      for (const auto& [key, value] : s_.point(p))
        f.push_back(value_field(value));
      std::size_t ok = 0;
      for (std::size_t i = p * reps; i < (p + 1) * reps; ++i)
        ok += runs[i].status == "ok";
      f.push_back(std::to_string(ok));
      for (std::size_t m = 0; m < s_.metric_columns.size(); ++m) {
        std::vector<double> values;
        for (std::size_t i = p * reps; i < (p + 1) * reps; ++i)
          if (runs[i].status == "ok" && std::isfinite(runs[i].metrics[m]))
            values.push_back(runs[i].metrics[m]);
        const Statistics st = statistics(values);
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
  const std::size_t total = s.runs();
  std::vector<RunResult> runs(total);
  std::vector<char> done(total, 0);
  const fs::path partial = o.out_dir / "runs.csv.partial";
  const std::string kept =
      o.resume ? runner.resume(partial, runs, done) : csv_line(runner.header());
  result.resumed = static_cast<std::size_t>(std::count(done.begin(), done.end(), 1));
  RowLog log(partial, kept);
  std::vector<std::size_t> todo;  // the runs not done yet, in order
  for (std::size_t i = 0; i < total; ++i)
    if (!done[i]) todo.push_back(i);

  std::mutex mutex;  // guards runs, done, log, progress and the counts
  std::atomic<std::size_t> next{0};
  std::atomic<bool> stopped{false};
  Progress progress{.done = result.resumed, .total = total};
  std::exception_ptr failure;
  auto work = [&] {
    for (std::size_t n; !stopped && (n = next++) < todo.size();) {
      const std::size_t i = todo[n];
      if (o.stop && o.stop->load()) {
        stopped = true;
        break;
      }
      RunResult r;
      if (!runner.run(i, r)) {
        stopped = true;
        break;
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
      progress.seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      runs[i] = std::move(r);
      done[i] = 1;
      if (o.progress) o.progress(progress);
    }
  };
  const std::size_t jobs = std::max<std::size_t>(
      1, std::min<std::size_t>(o.jobs ? o.jobs : std::thread::hardware_concurrency(), todo.size()));
  std::vector<std::thread> threads;
  for (std::size_t j = 1; j < jobs; ++j)
    threads.emplace_back(work);
  work();
  for (std::thread& t : threads)
    t.join();
  if (failure) std::rethrow_exception(failure);

  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  result.interrupted = std::find(done.begin(), done.end(), 0) != done.end();
  for (std::size_t i = 0; i < total; ++i)
    if (done[i]) {
      result.failed += runs[i].status != "ok";
      result.runs.push_back(runs[i]);
    }
  if (result.interrupted) return result;  // runs.csv.partial keeps every finished run

  // Complete: the files in run order, so that they are the same however the runs were spread.
  std::string table = csv_line(runner.header());
  for (const RunResult& r : runs)
    table += runner.row(r);
  // (runs.csv.partial, the log, is replaced by the sorted table, then renamed into place.)
  result.files.push_back(write_file(o.out_dir, "runs.csv", table));
  result.files.push_back(write_file(o.out_dir, "summary.csv", runner.summary(runs)));

  json axes = json::array();
  for (const Axis& a : s.axes) {
    json values = json::array();
    for (const auto& v : a.values)
      values.push_back(a.keys.size() == 1 ? v.front() : json(v));
    axes.push_back({{"keys", a.keys}, {"values", values}});
  }
  json failures = json::array(), seconds = json::array();
  for (const RunResult& r : runs) {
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
                       {"runs", total},
                       {"failed", result.failed},
                       {"failures", failures},
                       {"jobs", jobs},
                       {"seconds", result.seconds},
                       {"run_seconds", seconds}};
  result.files.push_back(write_file(o.out_dir, "study.json", report.dump(2) + "\n"));
  return result;
}

}  // namespace blockflow::study
