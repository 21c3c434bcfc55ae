// Running a study: a pool of threads takes runs by index, each builds its own Diagram from the
// graph parsed once, and the results go to runs.csv, summary.csv and study.json.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <system_error>
#include <thread>
#include <unordered_map>

#include <boost/math/tools/minima.hpp>

#include "blockflow/file_descriptor.hpp"
#include "blockflow/study.hpp"
#include "csv.hpp"
#include "row_schema.hpp"
#include "run_index.hpp"
#include "run_maker.hpp"
#include "study_files.hpp"

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The rows of an earlier runs.csv.partial that --resume may keep, by run index. On rank 0 (or
/// alone) an index of the file, whose rows are read again when their run comes: 16 bytes a row
/// in memory, not the row. On another rank, the few rows that rank 0 sent with its tasks.
class EarlierRows {
 public:
  /// Indexes the rows of `fd` (runs.csv.partial, `file` in messages), a regular file open for
  /// reading and appending, whose first line must be `header`; a row cut short at its end (a
  /// kill in the middle of a write) is cut off, so that the rows appended after it are whole.
  /// @throws GraphError for a file of another study, RunError when it cannot be read.
  void open(FileDescriptor fd, const fs::path& file, const std::string& header) {
    fd_ = std::move(fd);
    file_ = file;
    std::uint64_t at = 0, line_start = 0, whole = 0;  // whole: the end of the last whole line
    std::string line;
    bool first = true, too_long = false;
    char buf[1 << 16];
    for (;;) {
      const ssize_t n = ::pread(fd_.get(), buf, sizeof buf, static_cast<off_t>(at));
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) throw RunError("cannot read '" + file.string() + "': " + std::strerror(errno));
      if (n == 0) break;
      for (ssize_t i = 0; i < n; ++i) {
        const char c = buf[i];
        if (c != '\n') {
          // A row longer than any this study writes is none of its rows; only its length counts.
          if (line.size() < kLongestRow)
            line += c;
          else
            too_long = true;
          continue;
        }
        const std::uint64_t next = at + static_cast<std::uint64_t>(i) + 1;
        if (first) {
          if (too_long || line + "\n" != header) throw other_study();
          first = false;
        } else if (const auto run = run_of(line); run && !too_long) {
          index_.push_back({*run, line_start});
        }
        line.clear();
        too_long = false;
        line_start = whole = next;
      }
      at += static_cast<std::uint64_t>(n);
    }
    if (first && at > 0 && !header.starts_with(line)) throw other_study();
    if (whole != at && ::ftruncate(fd_.get(), static_cast<off_t>(whole)) != 0)
      throw RunError("cannot cut the row cut short off '" + file.string() +
                     "': " + std::strerror(errno));
    // Every row of a run, in the file's order (a run may have two: one of an earlier study, and
    // the one made again after it).
    std::stable_sort(index_.begin(), index_.end(),
                     [](const At& a, const At& b) { return a.run < b.run; });
    header_missing_ = whole == 0;
  }
  /// True when the file held no whole header line (empty, or cut short in it).
  bool header_missing() const { return header_missing_; }
  /// A row that rank 0 sent (its line break included).
  void add(std::string row) {
    if (const auto run = run_of(row)) rows_.emplace(*run, std::move(row));
  }
  /// The rows of `run` (each with its line break), once; none when there is none.
  std::vector<std::string> take(std::size_t run) {
    std::vector<std::string> rows;
    for (auto [it, end] = rows_.equal_range(run); it != end; it = rows_.erase(it))
      rows.push_back(std::move(it->second));
    for (auto it = first_of(run); it != index_.end() && it->run == run; ++it)
      if (it->offset != kTaken) rows.push_back(read_at(*it));
    return rows;
  }
  /// The rows of runs [first, last), each once.
  std::vector<std::string> take(std::size_t first, std::size_t last) {
    std::vector<std::string> rows;
    for (auto it = first_of(first); it != index_.end() && it->run < last; ++it)
      if (it->offset != kTaken) rows.push_back(read_at(*it));
    return rows;
  }

 private:
  struct At {
    std::size_t run;
    std::uint64_t offset;
  };
  static constexpr std::uint64_t kTaken = ~std::uint64_t{0};
  static constexpr std::size_t kLongestRow = std::size_t{1} << 20;
  GraphError other_study() const {
    return GraphError(file_.string(), "",
                      "is not from this study (its columns differ): remove it, or run without "
                      "--resume");
  }
  std::vector<At>::iterator first_of(std::size_t run) {
    return std::lower_bound(index_.begin(), index_.end(), run,
                            [](const At& a, std::size_t r) { return a.run < r; });
  }
  /// The row `at` points to (with its line break), taken: it is not handed out again.
  std::string read_at(At& at) {
    std::string line;
    char buf[4096];
    for (std::uint64_t pos = at.offset;;) {
      const ssize_t n = ::pread(fd_.get(), buf, sizeof buf, static_cast<off_t>(pos));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;  // cannot be: the index holds whole lines only
      const auto end = static_cast<std::size_t>(n);
      const char* nl = static_cast<const char*>(std::memchr(buf, '\n', end));
      line.append(buf, nl ? static_cast<std::size_t>(nl - buf) : end);
      if (nl) break;
      pos += end;
    }
    at.offset = kTaken;
    return line + "\n";
  }
  /// The run index that starts a row, or nullopt for a line that is no row.
  static std::optional<std::size_t> run_of(const std::string& line) {
    std::size_t run = 0;
    const auto [end, ec] = std::from_chars(line.data(), line.data() + line.size(), run);
    if (ec != std::errc() || end == line.data() || end == line.data() + line.size() || *end != ',')
      return std::nullopt;
    return run;
  }

  FileDescriptor fd_;
  fs::path file_;
  bool header_missing_ = false;
  std::vector<At> index_;
  std::multimap<std::size_t, std::string> rows_;
};

/// Adds replicate `r` to `p`, the summary of its point (with minimize, of one value tried at a
/// point) as it grows: its moments per metric, over the runs that completed with a finite value.
void add_replicate(PointSummary& p, std::vector<Moments>& moments, const RunResult& r,
                   std::size_t metrics) {
  if (moments.empty()) {
    p = PointSummary{.point = r.point, .over = r.over};
    moments.assign(metrics, Moments{});
  }
  if (r.status != "ok") return;
  ++p.n;
  for (std::size_t m = 0; m < moments.size(); ++m)
    if (std::isfinite(r.metrics[m])) moments[m].add(r.metrics[m]);
}

/// Metric m of the runs of `group` that completed with a finite value.
std::vector<double> completed_values(const std::vector<RunResult>& group, std::size_t m) {
  std::vector<double> v;
  for (const RunResult& r : group)
    if (r.status == "ok" && std::isfinite(r.metrics[m])) v.push_back(r.metrics[m]);
  return v;
}

/// A result as the messages between ranks carry it: what a row of runs.csv holds, exactly (the
/// numbers as JSON numbers, which read back to the same doubles; those that JSON has no number
/// for as text), and the run's time.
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

/// What a search at one point found: the best value it tried, the metric's mean there, and
/// whether it met its tolerance within max_evaluations.
struct Found {
  double argmin = 0, minimum = 0;
  bool converged = true;
};

/// Brent's method (boost/math/tools/minima.hpp) over the key's interval, or that of its log10,
/// at most max_evaluations values of `mean`, each within [lo, hi].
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

/// The search over an integer key: golden-section search on the integers of [lo, hi] (on log10
/// of them for "log"), each integer tried once, until the bracket holds four integers or is
/// within tol of the interval, then a scan of the bracket's integers near the best one. At most
/// max_evaluations values of `mean`.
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

/// One execution of a study, in this process: the tasks (a run of a grid study, a point of a
/// tuning study) taken by a pool of threads. Alone, or as rank 0 of a distribution, it hands
/// out the tasks and records every result (runs.csv.partial, the progress); as another rank it
/// takes its tasks from rank 0 and sends each result there as it finishes.
class Execution {
 public:
  Execution(const StudySpec& s, const Registry& registry, const StudyOptions& o)
      : s_(s),
        o_(o),
        index_(s),
        maker_(s, registry, o),
        rows_(s),
        reps_(index_.replicates()),
        tasks_(index_.tasks()),
        worker_(o.distribution && o.distribution->rank() != 0),
        minima_(s.minimize ? s.points() : 0),
        progress_{.total = s.minimize ? index_.progress_total() : index_.runs()},
        runs_by_rank_(o.distribution ? static_cast<std::size_t>(o.distribution->ranks()) : 1) {}

  /// Runs the study; `identity` (on rank 0, or alone) is what runs.csv.partial's record holds.
  StudyResult run(std::chrono::steady_clock::time_point t0, const json& identity) {
    t0_ = t0;
    const std::size_t cores = o_.jobs ? o_.jobs : std::thread::hardware_concurrency();
    // A tuning point's replicates run on several threads: up to one thread a run.
    jobs_ = std::max<std::size_t>(
        1, std::min<std::size_t>(cores, s_.minimize ? tasks_ * reps_ : tasks_));
    const std::size_t ranks =
        o_.distribution ? static_cast<std::size_t>(o_.distribution->ranks()) : 1;
    window_ = 256 + 64 * jobs_ * ranks;
    std::vector<std::thread> threads;
    // Rank 0 of a distribution serves the other ranks from this thread; otherwise this thread
    // works too.
    const bool serving = o_.distribution && !worker_ && o_.distribution->ranks() > 1;
    // The threads wait until the files are open: a thread that cannot be started, or a file that
    // cannot be opened, ends the study before any run, and no file is left behind.
    auto stop_threads = [&] {
      {
        const std::lock_guard lock(mutex_);
        stopped_ = true;
        go_ = true;
      }
      go_cv_.notify_all();
      for (std::thread& t : threads)
        t.join();
    };
    try {
      for (std::size_t j = serving ? 0 : 1; j < jobs_; ++j)
        threads.emplace_back([this] {
          if (wait_to_go()) work();
        });
    } catch (const std::system_error& e) {
      const std::size_t started = threads.size() + (serving ? 0 : 1);
      stop_threads();
      throw RunError("cannot start the study's " + std::to_string(jobs_) + " threads (" +
                     std::to_string(started) + " could be): " + e.what() +
                     "; ask for fewer with --jobs");
    }
    try {
      if (!worker_) open_files(identity);
    } catch (...) {
      stop_threads();
      throw;
    }
    {
      const std::lock_guard lock(mutex_);
      go_ = true;
    }
    go_cv_.notify_all();
    if (serving) {
      o_.distribution->serve(
          [this](int from, const std::string& message) { return answer(from, message); });
    } else {
      work();
    }
    for (std::thread& t : threads)
      t.join();
    if (worker_) o_.distribution->ask(json{{"finished", true}}.dump());
    if (failure_) std::rethrow_exception(failure_);

    StudyResult result;
    result.worker = worker_;
    result.done = progress_.done;
    result.failed = progress_.failed;
    result.first_failure = first_failure_;
    result.resumed = resumed_;
    result.runs_by_rank = runs_by_rank_;
    result.interrupted = next_flush_ != tasks_;
    if (worker_) return result;
    if (!result.interrupted) {
      sorted_->close();
      summary_->close();
    }
    sorted_.reset();
    summary_.reset();
    if (result.interrupted) {  // runs.csv.partial keeps every finished run; these go
      fs::remove(o_.out_dir / "runs.csv.sorted.partial");
      fs::remove(o_.out_dir / "summary.csv.partial");
      return result;
    }
    result.points = std::move(points_);
    for (const auto& m : minima_)
      result.minima.push_back(*m);
    // runs.csv goes beside the log of the runs as they finished, which stays until study.json
    // is written too (run_study).
    fs::rename(o_.out_dir / "runs.csv.sorted.partial", o_.out_dir / "runs.csv");
    fs::rename(o_.out_dir / "summary.csv.partial", o_.out_dir / "summary.csv");
    result.files = {o_.out_dir / "runs.csv", o_.out_dir / "summary.csv"};
    return result;
  }

  /// study.json's seconds of each run, and its failed runs, in run order.
  const std::vector<double>& run_seconds() const { return seconds_; }
  const json& failures() const { return failures_; }

  std::size_t jobs() const { return jobs_; }

 private:
  /// A thread of the pool waits here until the files are open; false when the study ended
  /// before it began.
  bool wait_to_go() {
    std::unique_lock lock(mutex_);
    go_cv_.wait(lock, [&] { return go_; });
    return !stopped_;
  }

  /// runs.csv.partial (new, or with --resume the earlier one, appended to in place, so that its
  /// rows are never lost whatever ends this study), and runs.csv and summary.csv as they grow.
  void open_files(const json& identity) {
    const std::string header = rows_.header();
    const fs::path partial = o_.out_dir / kPartial;
    if (!(o_.resume && resume_log(partial, header, identity))) {
      // An earlier study's rows go first, then the record of what the new rows are of, then
      // they: never may a record stand beside rows of another study.
      fs::remove(partial);
      write_file(o_.out_dir, kPartialRecord, identity.dump() + "\n");
      log_.emplace(partial, header);
    }
    // runs.csv and summary.csv grow in run order as the runs before each are done, so that
    // what is held in memory does not grow with the number of runs.
    sorted_.emplace(o_.out_dir / "runs.csv.sorted.partial", header, true);
    summary_.emplace(o_.out_dir / "summary.csv.partial", rows_.summary_header(), true);
  }

  /// --resume: indexes the rows of runs.csv.partial, to keep, and appends the new ones to it;
  /// false when there is none. @throws GraphError for anything but a regular file, or one of
  /// another study (its record says what changed).
  bool resume_log(const fs::path& partial, const std::string& header, const json& identity) {
    struct stat st {};
    if (::lstat(partial.c_str(), &st) != 0) {
      if (errno == ENOENT) return false;
      throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
    }
    const std::string fix = "remove it, or run without --resume";
    auto refuse_kind = [&](mode_t mode) {
      if (S_ISREG(mode)) return;
      const char* kind = S_ISDIR(mode)    ? "a folder"
                         : S_ISLNK(mode)  ? "a symbolic link"
                         : S_ISFIFO(mode) ? "a FIFO"
                         : S_ISSOCK(mode) ? "a socket"
                                          : "a device";
      throw GraphError(
          partial.string(), "",
          std::string("is ") + kind + ", not the regular file of a study's rows: " + fix);
    };
    refuse_kind(st.st_mode);
    const json record = read_record(o_.out_dir / kPartialRecord);
    check_same_study(s_, record, identity, "the study of '" + partial.string() + "'", fix);
    // O_NOFOLLOW and O_NONBLOCK: what was put there since lstat is not followed or waited for.
    FileDescriptor fd(
        ::open(partial.c_str(), O_RDWR | O_APPEND | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC));
    if (!fd) throw RunError("cannot open '" + partial.string() + "': " + std::strerror(errno));
    if (::fstat(fd.get(), &st) != 0)
      throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
    refuse_kind(st.st_mode);
    FileDescriptor reading(::dup(fd.get()));
    if (!reading) throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
    earlier_.open(std::move(reading), partial, header);
    log_.emplace(partial, std::move(fd));
    if (earlier_.header_missing()) log_->append(header);
    return true;
  }

  /// The next task, or nullopt when there is none left or the study stops.
  std::optional<std::size_t> take() {
    if (worker_) {
      // Counted as a search before it is one, so that no thread of this rank takes the lack of
      // searches for the end while this one is asking.
      if (s_.minimize) {
        const std::lock_guard lock(mutex_);
        ++searches_;
      }
      json reply;
      for (;;) {  // rank 0's window of unflushed tasks may be full: ask again shortly
        reply = json::parse(o_.distribution->ask(json{{"want", true}}.dump()));
        if (!reply.value("retry", false) || stopped_) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      const std::lock_guard lock(mutex_);
      if (reply.at("task").is_null()) {
        searches_ -= s_.minimize.has_value();
        batch_work_.notify_all();
        return std::nullopt;
      }
      for (const json& line : reply.at("earlier"))
        earlier_.add(line.get<std::string>());
      return reply.at("task").get<std::size_t>();
    }
    // Memory stays flat: no task is handed out further than window_ ahead of the first one not
    // flushed (a thread descheduled in the middle of a run would otherwise let the others pile
    // up results behind it).
    std::unique_lock lock(mutex_);
    while (!(stopped_ || next_ < next_flush_ + window_ || next_ >= tasks_ ||
             (o_.stop && o_.stop->load())))
      room_.wait_for(lock, std::chrono::milliseconds(50));  // a signal's stop is polled too
    if (stopped_ || (o_.stop && o_.stop->load())) return std::nullopt;
    if (next_ >= tasks_) return std::nullopt;
    searches_ += s_.minimize.has_value();
    return next_++;
  }

  /// take() for another rank, from rank 0's serving thread, which must not wait: nullopt and
  /// `retry` when the window is full.
  std::optional<std::size_t> take_for_rank(bool& retry) {
    const std::lock_guard lock(mutex_);
    retry = false;
    if (stopped_ || (o_.stop && o_.stop->load()) || next_ >= tasks_) return std::nullopt;
    if (next_ >= next_flush_ + window_) {
      retry = true;
      return std::nullopt;
    }
    return next_++;
  }

  /// The runs of task i: [first, last) of run indices.
  std::pair<std::size_t, std::size_t> runs_of(std::size_t task) const {
    return index_.runs_of(task);
  }

  /// Rank 0's answer to a message of another rank.
  std::pair<std::string, bool> answer(int from, const std::string& message) {
    const json m = json::parse(message);
    if (m.contains("want")) {
      bool retry = false;
      const std::optional<std::size_t> task = take_for_rank(retry);
      if (retry) return {json{{"task", nullptr}, {"retry", true}}.dump(), true};
      json earlier = json::array();
      if (task) {  // the rows of its runs that --resume may keep go with it
        const auto [first, last] = runs_of(*task);
        const std::lock_guard lock(mutex_);
        earlier = earlier_.take(first, last);
      }
      return {json{{"task", task ? json(*task) : json(nullptr)}, {"earlier", earlier}}.dump(),
              true};
    }
    if (m.contains("result")) {
      const bool go = record(result_from_json(m.at("result")), m.at("reused").get<bool>(), from);
      return {json{{"go", go}}.dump(), true};
    }
    if (m.contains("minimum")) {
      const json& z = m.at("minimum");
      minimum({.point = z.at("point"),
               .argmin = z.at("argmin").is_number() ? z.at("argmin").get<double>() : kNaN,
               .minimum = z.at("minimum").is_number() ? z.at("minimum").get<double>() : kNaN,
               .evaluations = z.at("evaluations"),
               .converged = z.at("converged")});
      return {"{}", true};
    }
    // "finished": that rank's threads are done.
    return {"{}", ++finished_ < o_.distribution->ranks() - 1};
  }

  /// Records a result: rank 0 logs it, counts it and reports progress; another rank sends it to
  /// rank 0. False when the study is to stop.
  bool record(RunResult r, bool reused, int rank = 0) {
    if (worker_) {
      const json reply = json::parse(
          o_.distribution->ask(json{{"result", result_json(r)}, {"reused", reused}}.dump()));
      const std::lock_guard lock(mutex_);
      ++progress_.done;
      progress_.failed += r.status != "ok";
      if (!reply.at("go").get<bool>()) stopped_ = true;
      return !stopped_;
    }
    const std::string row = reused ? std::string() : rows_.row(r);
    const std::lock_guard lock(mutex_);
    try {
      if (!reused) log_->append(row);  // a kept row is in the file already
    } catch (...) {
      if (!failure_) failure_ = std::current_exception();
      stopped_ = true;
    }
    resumed_ += reused;
    if (!reused) ++runs_by_rank_[static_cast<std::size_t>(rank)];
    ++progress_.done;
    progress_.failed += r.status != "ok";
    progress_.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    if (r.status != "ok" && (!first_failure_ || r.run < first_failure_->run)) first_failure_ = r;
    pending_[task_of(r.run)].push_back(std::move(r));
    if (o_.progress) o_.progress(progress_);
    flush();
    if (o_.stop && o_.stop->load()) stopped_ = true;
    return !stopped_;
  }

  void minimum(const MinimizeResult& m) {
    if (worker_)
      o_.distribution->ask(json{{"minimum",
                                 {{"point", m.point},
                                  {"argmin", m.argmin},
                                  {"minimum", m.minimum},
                                  {"evaluations", m.evaluations},
                                  {"converged", m.converged}}}}
                               .dump());
    const std::lock_guard lock(mutex_);
    minima_[m.point] = m;
    if (!worker_) flush();
  }

  std::size_t task_of(std::size_t run) const { return index_.task_of(run); }

  /// Writes the rows of the tasks that are done, in order, up to the first that is not (under
  /// the lock, on rank 0): their runs in runs.csv, a row in summary.csv for each group of
  /// replicates. Only the tasks finished out of order wait here, a few per thread.
  void flush() {
    try {
      while (!pending_.empty() && pending_.begin()->first == next_flush_ &&
             (!s_.minimize || minima_[next_flush_])) {
        std::vector<RunResult> runs = std::move(pending_.begin()->second);
        pending_.erase(pending_.begin());
        std::sort(runs.begin(), runs.end(),
                  [](const RunResult& a, const RunResult& b) { return a.run < b.run; });
        for (RunResult& r : runs) {
          sorted_->append(rows_.row(r));
          seconds_.push_back(r.seconds);
          if (r.status != "ok")
            failures_.push_back({{"run", r.run}, {"status", r.status}, {"error", r.error}});
          add_replicate(point_, moments_, r, s_.metric_columns.size());
          if (++in_point_ == reps_) {  // a point's replicates (or a value tried) complete
            for (const Moments& m : moments_)
              point_.metrics.push_back(m.statistics());
            summary_->append(rows_.summary_row(point_));
            points_.push_back(std::move(point_));
            moments_.clear();
            in_point_ = 0;
          }
        }
        ++next_flush_;
      }
    } catch (...) {
      if (!failure_) failure_ = std::current_exception();
      stopped_ = true;
    }
    room_.notify_all();
  }

  /// Runs `plan` (or takes its row of an earlier study) and records it; false when stopped.
  bool one(const Plan& plan, RunResult& r) {
    bool reused = false;
    std::vector<std::string> rows;
    {
      const std::lock_guard lock(mutex_);
      rows = earlier_.take(plan.run);
    }
    // Kept where it is the run's (its point and replicate those of the run's index, and so its
    // values and seeds) and this study writes exactly the same row for it: any other, or one
    // cut short by a kill, runs again.
    for (const std::string& row : rows)
      if (std::optional<RunResult> kept = rows_.parse_row(row.substr(0, row.size() - 1))) {
        kept->over = plan.over;
        if (kept->run == plan.run && kept->point == plan.point &&
            kept->replicate == plan.replicate && rows_.row(*kept) == row) {
          r = std::move(*kept);
          reused = true;
          break;
        }
      }
    if (!reused && (stopped_ || (o_.stop && o_.stop->load()) || !maker_.make(plan, r))) {
      const std::lock_guard lock(mutex_);
      stopped_ = true;
      room_.notify_all();  // the threads that wait for room: nothing comes
      return false;
    }
    return record(r, reused);
  }

  /// The replicates of one value that a tuning point's search tries: run by the search's thread
  /// and by every thread that has no task of its own, so that a study of fewer points than
  /// threads still takes every core.
  struct Batch {
    std::vector<Plan> plans;
    std::vector<RunResult> results;
    std::size_t next = 0, finished = 0;  // handed out, done (under mutex_)
    bool complete = true;                // no run of it was stopped
  };

  /// Runs run `i` of batch `b`, which the caller took under the lock.
  void run_of_batch(Batch& b, std::size_t i) {
    const bool ok = one(b.plans[i], b.results[i]);
    const std::lock_guard lock(mutex_);
    b.complete = b.complete && ok;
    if (++b.finished == b.plans.size()) batch_done_.notify_all();
  }

  /// Under the lock: the next run of `b` to hand out; the batch leaves batches_ with its last.
  std::size_t claim(Batch& b) {
    const std::size_t i = b.next++;
    if (b.next == b.plans.size()) std::erase(batches_, &b);
    return i;
  }

  /// Takes the next run of some batch and runs it; false when there is none to take.
  bool help() {
    std::unique_lock lock(mutex_);
    if (batches_.empty()) return false;
    Batch& b = *batches_.front();
    const std::size_t i = claim(b);
    lock.unlock();
    run_of_batch(b, i);
    return true;
  }

  /// Runs batch `b`, with whichever threads are free, and waits until every run of it is done.
  void run_batch(Batch& b) {
    {
      const std::lock_guard lock(mutex_);
      batches_.push_back(&b);
    }
    batch_work_.notify_all();
    std::unique_lock lock(mutex_);
    while (b.next < b.plans.size()) {
      const std::size_t i = claim(b);
      lock.unlock();
      run_of_batch(b, i);
      lock.lock();
    }
    batch_done_.wait(lock, [&] { return b.finished == b.plans.size(); });
  }

  /// A thread without a task of its own: waits for a batch to help with; false once no search
  /// is under way (nothing more will come) or the study stops.
  bool wait_for_batch() {
    std::unique_lock lock(mutex_);
    batch_work_.wait_for(lock, std::chrono::milliseconds(50),
                         [&] { return !batches_.empty() || searches_ == 0 || stopped_; });
    return !stopped_ && (!batches_.empty() || searches_ > 0);
  }

  /// A thread of the pool: tasks until none is left, helping with the searches' batches
  /// first. A grid study's task is one run; a tuning study's is a point: Brent's method over
  /// the key, each value tried being the mean of the metric over the replicates.
  void work() {
    bool tasks_left = true;
    while (!stopped_) {
      if (help()) continue;
      if (tasks_left) {
        if (const std::optional<std::size_t> task = take()) {
          perform(*task);
          continue;
        }
        tasks_left = false;
      }
      if (!s_.minimize || !wait_for_batch()) return;
    }
  }

  void perform(std::size_t i) {
    if (!s_.minimize) {
      RunResult r;
      const RunIndex::Place at = index_.place(i);
      one({.run = i, .point = at.point, .replicate = at.replicate}, r);
      return;
    }
    const Minimize& z = *s_.minimize;
    std::size_t evaluations = 0;
    bool complete = true;  // no run of the search was stopped
    // The metric's mean over the replicates at `value`: the largest double where no run
    // completed with a value, and without runs once the study stops.
    auto mean = [&](const json& value) {
      if (!complete) return std::numeric_limits<double>::max();
      const std::size_t e = evaluations++;  // < max_evaluations: the searches stop there
      Batch batch{.results = std::vector<RunResult>(reps_)};
      for (std::size_t r = 0; r < reps_; ++r)
        batch.plans.push_back({.run = index_.run({.point = i, .evaluation = e, .replicate = r}),
                               .point = i,
                               .replicate = r,
                               .over = value});
      run_batch(batch);
      complete = batch.complete;
      const std::vector<double> v = completed_values(batch.results, z.metric_index);
      if (!complete || v.empty()) return std::numeric_limits<double>::max();
      return statistics(v).mean;
    };
    const Found found = z.integer ? integer_search(z, [&](std::int64_t n) { return mean(json(n)); })
                                  : brent_search(z, [&](double x) { return mean(json(x)); });
    {
      const std::lock_guard lock(mutex_);
      --searches_;
    }
    batch_work_.notify_all();  // the threads that wait for batches: maybe none will come
    if (!complete) return;
    // Reaching max_evaluations is a result, the best value found, marked not converged; where
    // no value tried had a completed run there is none.
    const bool none = found.minimum == std::numeric_limits<double>::max();
    minimum({.point = i,
             .argmin = none ? kNaN : found.argmin,
             .minimum = none ? kNaN : found.minimum,
             .evaluations = evaluations,
             .converged = found.converged});
  }

  const StudySpec& s_;
  const StudyOptions& o_;
  const RunIndex index_;
  const RunMaker maker_;
  const RowSchema rows_;
  const std::size_t reps_, tasks_;
  const bool worker_;
  std::chrono::steady_clock::time_point t0_;
  std::size_t jobs_ = 1;
  std::optional<RowLog> log_;     // rank 0 (or alone) only
  std::size_t next_ = 0;          // the next task to hand out (under the lock)
  std::size_t window_ = 0;        // how far ahead of next_flush_ tasks are handed out
  std::condition_variable room_;  // the window has room again, or the study stops
  std::atomic<bool> stopped_{false};
  bool go_ = false;                // the files are open: the threads may start (under the lock)
  std::condition_variable go_cv_;  // ... it changed
  int finished_ = 0;               // other ranks done (rank 0)
  std::mutex mutex_;               // guards what follows
  EarlierRows earlier_;
  std::deque<Batch*> batches_;  // the searches' batches with runs not yet handed out
  std::size_t searches_ = 0;    // tuning points taken and not yet searched
  std::condition_variable batch_done_, batch_work_;
  std::optional<RowLog> sorted_, summary_;  // runs.csv and summary.csv as they grow (rank 0)
  std::map<std::size_t, std::vector<RunResult>> pending_;  // the runs of tasks not flushed, by task
  std::size_t next_flush_ = 0;                             // the first task not flushed
  PointSummary point_;                // the point being flushed, its replicates so far
  std::vector<Moments> moments_;      // ... their moments, per metric
  std::size_t in_point_ = 0;          // ... how many
  std::vector<PointSummary> points_;  // summary.csv's rows
  std::vector<double> seconds_;       // each flushed run's seconds
  json failures_ = json::array();     // the flushed runs that failed
  std::optional<RunResult> first_failure_;
  std::vector<std::optional<MinimizeResult>> minima_;
  Progress progress_;
  std::size_t resumed_ = 0;
  std::vector<std::size_t> runs_by_rank_;  // runs made (not kept from before) by each rank
  std::exception_ptr failure_;
};

}  // namespace

StudyResult run_study(const StudySpec& s, const Registry& registry, const StudyOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const bool worker = o.distribution && o.distribution->rank() != 0;
  json identity;
  if (!worker) {
    fs::create_directories(o.out_dir);
    identity = study_identity(s, registry);
    if (o.resume) {
      // No runs.csv.partial beside a runs.csv: the study completed, and is not made again.
      std::error_code ec;
      const fs::path runs = o.out_dir / "runs.csv";
      if (!fs::exists(fs::symlink_status(o.out_dir / kPartial, ec)) && fs::exists(runs, ec)) {
        const json report = read_record(o.out_dir / "study.json");
        const json was = report.is_object() ? report.value("identity", json()) : json();
        check_same_study(s, was, identity, "the study of '" + runs.string() + "'",
                         "run without --resume to make it again");
        StudyResult done{.complete_before = true};
        done.done = done.resumed = report.value("runs", std::size_t{0});
        done.failed = report.value("failed", std::size_t{0});
        for (const char* f : {"runs.csv", "summary.csv", "minimize.csv", "study.json"})
          if (fs::exists(o.out_dir / f, ec)) done.files.push_back(o.out_dir / f);
        if (o.distribution && o.distribution->ranks() > 1) {  // the other ranks ask for work
          int finished = 0;
          o.distribution->serve([&](int, const std::string& message) {
            if (json::parse(message).contains("want"))
              return std::pair{json{{"task", nullptr}, {"earlier", json::array()}}.dump(), true};
            return std::pair{std::string("{}"), ++finished < o.distribution->ranks() - 1};
          });
        }
        return done;
      }
    }
  }
  Execution execution(s, registry, o);
  StudyResult result = execution.run(t0, identity);
  const std::size_t jobs = execution.jobs();
  if (worker) return result;  // rank 0 writes the files
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (result.interrupted) return result;  // runs.csv.partial keeps every finished run

  json minimize = nullptr;
  if (s.minimize) {
    const Minimize& z = *s.minimize;
    std::vector<std::string> h;
    for (const std::string& k : s.varied_keys())
      h.push_back(csv::field(k));
    h.insert(h.end(), {csv::field(z.key + ".argmin"), csv::field(z.metric + ".minimum"),
                       "evaluations", "converged"});
    std::string text = csv::line(h);
    minimize = {{"metric", z.metric},
                {"key", z.key},
                {"bounds", {z.lo, z.hi}},
                {"scale", z.log ? "log" : "linear"},
                {"tol", z.tol},
                {"integer", z.integer},
                {"max_evaluations", z.max_evaluations},
                {"not_converged", 0},
                {"points", json::array()}};
    for (const MinimizeResult& m : result.minima) {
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
    result.files.push_back(write_file(o.out_dir, "minimize.csv", text));
  }

  json axes = json::array();
  for (const Axis& a : s.axes) {
    json values = json::array();
    for (const auto& v : a.values)
      values.push_back(a.keys.size() == 1 ? v.front() : json(v));
    axes.push_back({{"keys", a.keys}, {"values", values}});
  }
  const json& failures = execution.failures();
  const std::vector<double>& seconds = execution.run_seconds();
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
  const fs::path file = o.out_dir / "study.json", tmp = o.out_dir / "study.json.partial";
  {
    RowLog out(tmp, text.substr(0, text.size() - 2) + ",\n  \"run_seconds\": [", /*buffered=*/true);
    for (std::size_t i = 0; i < seconds.size(); ++i)
      out.append((i ? ",\n    " : "\n    ") + csv::number(seconds[i]));
    out.append(seconds.empty() ? "]\n}\n" : "\n  ]\n}\n");
    out.close();
  }
  fs::rename(tmp, file);
  result.files.push_back(file);
  // Every file is in place: only now do the finished runs' log and its record go.
  fs::remove(o.out_dir / kPartial);
  fs::remove(o.out_dir / kPartialRecord);
  return result;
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
