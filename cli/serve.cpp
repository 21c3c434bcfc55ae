// `blockflow serve`: the workbench, a local HTTP server (cpp-httplib) for the page under web/ and
// for scripts. It binds to 127.0.0.1 only and, as Jupyter does, prints a URL with a random token
// and refuses every request without it or with a Host header other than 127.0.0.1 or localhost
// (DNS rebinding). Every graph, run and study goes through the application layer as the CLI's
// own commands do (GraphRun, validate_graph, StudyJob, blocks_json, graph_schema), in the --root
// folder, which becomes the working folder: the output folders, the lock and the limits are
// those of `blockflow run`.
// docs/workbench.md describes the API.
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <condition_variable>
#include <csignal>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <thread>

#include <httplib.h>

#include "blockflow/app/block_docs.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/csv.hpp"
#include "blockflow/params.hpp"
#include "commands.hpp"

namespace blockflow::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using app::apply_sets;
using app::BuildFlags;
using app::dump_for_output;
using app::GraphRun;
using app::StudyJob;

constexpr double kPublishSeconds = 0.05;  // progress reaches the page at most 20 times a second

/// A random token of 32 hex digits (128 bits from the system's random device).
std::string make_token() {
  std::random_device rd;
  std::string t;
  for (int i = 0; i < 4; ++i) {
    char buf[9];
    std::snprintf(buf, sizeof buf, "%08x", static_cast<unsigned>(rd()));
    t += buf;
  }
  return t;
}

/// Compares in time independent of where the texts differ.
bool same_secret(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

/// The host part of a Host header: "127.0.0.1:8080" -> "127.0.0.1", "[::1]:80" -> "[::1]".
std::string host_of(const std::string& header) {
  if (header.starts_with('[')) return header.substr(0, header.find(']') + 1);
  return header.substr(0, header.find(':'));
}

void send_json(httplib::Response& res, const json& j, int status = 200) {
  res.status = status;
  res.set_content(dump_for_output(j), "application/json");
}

json error_json(const GraphError& e) {
  return {{"file", e.file()},
          {"pointer", cli_text(e.pointer())},
          {"message", cli_text(e.message())},
          {"line", cli_text(e.what())}};
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, {{"error", {{"message", message}}}}, status);
}

/// The request's body as a JSON object. @throws GraphError.
json body_of(const httplib::Request& req) {
  if (req.body.empty()) return json::object();
  json j = json::parse(req.body, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    throw GraphError("", "", "the request's body must be a JSON object");
  return j;
}

/// A path a request names, relative to the root (the working folder): refused when it is empty,
/// absolute, has a ".." part, or leads out of the root through a symbolic link.
/// @throws GraphError.
fs::path under_root(const std::string& text) {
  if (text.empty()) throw GraphError("", "", "the path is empty");
  if (text.find('\0') != std::string::npos) throw GraphError("", "", "the path holds a NUL byte");
  const fs::path p(text);
  if (p.is_absolute())
    throw GraphError("", "", "'" + text + "' is absolute: paths are relative to the root");
  for (const auto& part : p)
    if (part == "..") throw GraphError("", "", "'" + text + "' has a '..' part");
  std::error_code ec;
  const fs::path root = fs::current_path();
  const fs::path real = fs::weakly_canonical(root / p, ec);
  if (ec) throw GraphError("", "", "'" + text + "': " + ec.message());
  if (std::mismatch(root.begin(), root.end(), real.begin(), real.end()).first != root.end())
    throw GraphError("", "", "'" + text + "' leads out of the root through a symbolic link");
  return p.lexically_normal();
}

/// "set": {"delay.delay": 0.3} as the CLI's --set words.
std::vector<std::string> sets_of(const json& body) {
  std::vector<std::string> sets;
  if (!body.contains("set")) return sets;
  if (!body["set"].is_object())
    throw GraphError("", "/set", "must be an object: \"<block>.<param>\" -> JSON value");
  for (const auto& [key, value] : body["set"].items())
    sets.push_back(key + "=" + value.dump());
  return sets;
}

/// The graph a request names: "graph" (the document, or its text), else "path" (a file under
/// the root); "path" also names the graph for messages and its default output folder.
/// `raw_body` is the request's text. Returns the spec and that name.
std::pair<GraphSpec, std::string> graph_of(const json& body, const std::string& raw_body,
                                           const Registry& registry) {
  std::string name = "graph.json";
  if (body.contains("path")) {
    if (!body["path"].is_string()) throw GraphError("", "/path", "must be a string");
    name = under_root(body["path"].get<std::string>()).string();
  }
  GraphSpec spec;
  if (body.contains("graph")) {
    const json& g = body["graph"];
    // Text keeps what the file says (key order, repeated keys). A document is read again from
    // the request in its own order (`body` has its keys sorted) and written back as text, so
    // that both are parsed by the graph reader alike and the reports keep the blocks' order.
    const std::string text = g.is_string()
                                 ? g.get<std::string>()
                                 : nlohmann::ordered_json::parse(raw_body).at("graph").dump();
    spec = parse_graph(text, name);
  } else if (body.contains("path")) {
    spec = load_graph(name);
  } else {
    throw GraphError("", "", "the request names no graph: give \"graph\" or \"path\"");
  }
  apply_sets(spec, sets_of(body), registry);
  return {std::move(spec), name};
}

// ---- recordings -------------------------------------------------------------------------------

/// A sink's rows, row-major: "t" first, then one column per recorded scalar.
struct Table {
  std::vector<std::string> columns;
  std::vector<double> data;
  std::size_t rows() const { return columns.empty() ? 0 : data.size() / columns.size(); }
};

/// A CSV file that a sink wrote (FileFormat::kCsv): a header of names, then rows of numbers.
Table read_csv_table(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw RunError("cannot open '" + path.string() + "'");
  Table t;
  std::string line;
  std::vector<std::string_view> fields;
  // The header may quote a name (one with a comma, say), over more than one line.
  std::getline(in, line);
  for (std::string more; !csv::record_complete(line) && std::getline(in, more);)
    line += '\n' + more;
  csv::split_fields(line, fields);
  t.columns.assign(fields.begin(), fields.end());
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    csv::split_fields(line, fields);
    // A row cut short by a run that was killed mid-write is the last, and is left out.
    if (fields.size() != t.columns.size()) break;
    const std::size_t before = t.data.size();
    for (const std::string_view f : fields) {
      double v = 0;
      if (!csv::parse_number(f, v)) {
        if (in.peek() == std::char_traits<char>::eof()) break;
        throw RunError("'" + path.string() + "': a field is not a number");
      }
      t.data.push_back(v);
    }
    if (t.data.size() - before != t.columns.size()) {
      t.data.resize(before);
      break;
    }
  }
  return t;
}

/// A .npy file that a sink wrote (FileFormat::kNpy): a record of float64 fields per row;
/// `columns` names them.
Table read_npy_table(const fs::path& path, std::vector<std::string> columns) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw RunError("cannot open '" + path.string() + "'");
  char pre[12] = {};
  in.read(pre, 10);
  if (!in || std::memcmp(pre, "\x93NUMPY", 6) != 0)
    throw RunError("'" + path.string() + "' is not a .npy file");
  std::size_t header = 0;
  if (pre[6] == 1) {
    header = static_cast<unsigned char>(pre[8]) | static_cast<unsigned char>(pre[9]) << 8;
  } else {
    in.read(pre + 10, 2);
    for (int i = 0; i < 4; ++i)
      header |= static_cast<std::size_t>(static_cast<unsigned char>(pre[8 + i])) << (8 * i);
  }
  std::string dict(header, '\0');
  in.read(dict.data(), static_cast<std::streamsize>(header));
  const std::size_t shape = dict.find("'shape': (");
  if (shape == std::string::npos) throw RunError("'" + path.string() + "' has no shape");
  std::size_t rows = 0;
  std::from_chars(dict.data() + shape + 10, dict.data() + dict.size(), rows);
  Table t{.columns = std::move(columns)};
  t.data.resize(rows * t.columns.size());
  in.read(reinterpret_cast<char*>(t.data.data()),
          static_cast<std::streamsize>(t.data.size() * sizeof(double)));
  t.data.resize(static_cast<std::size_t>(in.gcount()) / sizeof(double) / t.columns.size() *
                t.columns.size());
  return t;
}

/// The columns `wanted` (all when empty) of rows [from, to) in at most `points` pixel columns:
/// where there are more rows than 2 x points, each pixel column gives two points, its first
/// row's time with each signal's minimum and its last row's time with its maximum, so that the
/// drawn line covers every sample's value. Returns {"columns", "rows", "decimated", "data"}
/// with data[0] the times (uPlot's layout).
json table_json(const Table& t, const std::vector<std::size_t>& wanted, std::size_t points,
                double t_from, double t_to) {
  const std::size_t ncol = t.columns.size();
  std::size_t lo = 0, hi = t.rows();
  while (lo < hi && t.data[lo * ncol] < t_from)
    ++lo;
  while (hi > lo && t.data[(hi - 1) * ncol] > t_to)
    --hi;
  const std::size_t n = hi - lo;
  json names = json::array({t.columns[0]});
  for (const std::size_t c : wanted)
    names.push_back(t.columns[c]);
  std::vector<std::vector<double>> data(wanted.size() + 1);
  const bool decimate = points > 0 && n > 2 * points;
  if (!decimate) {
    for (std::size_t r = lo; r < hi; ++r) {
      data[0].push_back(t.data[r * ncol]);
      for (std::size_t k = 0; k < wanted.size(); ++k)
        data[k + 1].push_back(t.data[r * ncol + wanted[k]]);
    }
  } else {
    for (std::size_t b = 0; b < points; ++b) {
      const std::size_t first = lo + n * b / points, last = lo + n * (b + 1) / points;
      data[0].push_back(t.data[first * ncol]);
      data[0].push_back(t.data[(last - 1) * ncol]);
      for (std::size_t k = 0; k < wanted.size(); ++k) {
        double mn = t.data[first * ncol + wanted[k]], mx = mn;
        for (std::size_t r = first + 1; r < last; ++r) {
          const double v = t.data[r * ncol + wanted[k]];
          mn = std::min(mn, v);
          mx = std::max(mx, v);
        }
        data[k + 1].push_back(mn);
        data[k + 1].push_back(mx);
      }
    }
  }
  return {{"columns", names}, {"rows", n}, {"decimated", decimate}, {"data", data}};
}

/// The table as a .npy file: a 2-D float64 array, rows x columns, C order.
std::string table_npy(const Table& t) {
  std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (" +
                     std::to_string(t.rows()) + ", " + std::to_string(t.columns.size()) + "), }";
  const std::size_t total = (10 + dict.size() + 1 + 63) / 64 * 64;
  dict.append(total - 10 - dict.size() - 1, ' ');
  dict += '\n';
  std::string out = "\x93NUMPY";
  out += '\x01';
  out += '\0';
  out += static_cast<char>(dict.size() & 0xff);
  out += static_cast<char>(dict.size() >> 8);
  out += dict;
  out.append(reinterpret_cast<const char*>(t.data.data()), t.data.size() * sizeof(double));
  return out;
}

/// A CSV file of a study (runs.csv): its header and rows, numbers as numbers, other fields as
/// text (RFC 4180 quoting).
json read_csv_rows(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw RunError("cannot open '" + path.string() + "'");
  std::vector<std::vector<std::string>> records(1);
  std::string field;
  bool quoted = false;
  for (char c; in.get(c);) {
    if (quoted) {
      if (c == '"') {
        if (in.peek() == '"') {
          field += '"';
          in.get();
        } else {
          quoted = false;
        }
      } else {
        field += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      records.back().push_back(std::move(field));
      field.clear();
    } else if (c == '\n') {
      records.back().push_back(std::move(field));
      field.clear();
      records.emplace_back();
    } else if (c != '\r') {
      field += c;
    }
  }
  if (!field.empty() || !records.back().empty()) records.back().push_back(field);
  if (records.back().empty()) records.pop_back();
  json rows = json::array();
  for (std::size_t i = 1; i < records.size(); ++i) {
    json row = json::array();
    for (const std::string& f : records[i]) {
      double v = 0;
      const auto r = std::from_chars(f.data(), f.data() + f.size(), v);
      if (!f.empty() && r.ec == std::errc() && r.ptr == f.data() + f.size() && std::isfinite(v))
        row.push_back(v);
      else
        row.push_back(f);
    }
    rows.push_back(std::move(row));
  }
  return {{"columns", records.empty() ? json::array() : json(records[0])}, {"rows", rows}};
}

// ---- runs and studies -------------------------------------------------------------------------

/// A run or a study started by a request: its thread, its stop flag, its progress so far, and
/// its summary once done. Its mutex guards progress, version, done and result.
struct Job {
  std::string id, kind;  // kind: "run" or "study"
  std::atomic<bool> stop{false};
  std::mutex m;
  std::condition_variable changed;
  json progress = json::object();
  std::uint64_t version = 0;  // counts the changes of progress and done
  bool done = false;
  json result;
  Clock::time_point started = Clock::now(), published{};
  std::unique_ptr<GraphRun> run;
  std::unique_ptr<StudyJob> study;
  std::map<std::string, std::shared_ptr<const Table>> tables;  // sinks read so far
  std::size_t kept_bytes = 0;  // what `tables` holds; written under the Workbench's jobs_m_
  bool let_go = false;         // its tables were dropped to keep the server in its budget
  std::thread thread;

  /// Whether kPublishSeconds have passed since the progress was last made. `published` is the
  /// job's thread's alone.
  bool due() const {
    return std::chrono::duration<double>(Clock::now() - published).count() >= kPublishSeconds;
  }
  /// Makes `p` the progress, at most every kPublishSeconds unless `force`.
  void publish(json p, bool force) {
    if (!force && !due()) return;
    {
      const std::lock_guard<std::mutex> lock(m);
      progress = std::move(p);
      ++version;
    }
    published = Clock::now();
    changed.notify_all();
  }
  void finish(json r) {
    {
      const std::lock_guard<std::mutex> lock(m);
      result = std::move(r);
      done = true;
      ++version;
    }
    changed.notify_all();
  }
  json status() {
    const std::lock_guard<std::mutex> lock(m);
    if (done) return result;
    return {{"id", id}, {"status", stop ? "stopping" : "running"}, {"progress", progress}};
  }
};

/// The sinks of a built diagram: id, type and columns, for the page's plots.
json sinks_json(const Diagram& d, const GraphSpec& spec) {
  json sinks = json::array();
  for (const auto& [id, block] : spec.doc["blocks"].items()) {
    (void)block;
    const std::vector<std::string> columns = recorded_columns_of(d.block(id));
    if (columns.empty()) continue;
    sinks.push_back({{"id", id}, {"type", d.block_type(id)}, {"columns", columns}});
  }
  return sinks;
}

/// The rows that sink `id` of a finished run recorded: its memory, or its file (the .partial of
/// a run that did not complete); null for a sink whose file blockflow cannot read.
std::shared_ptr<const Table> load_table(const GraphRun& run, const std::string& id) {
  const Diagram& d = run.diagram();
  const Block& b = d.block(id);
  auto t = std::make_shared<Table>();
  if (const Recording* rec = recording_of(b)) {
    t->columns = rec->columns;
    t->data = rec->data;
    return t;
  }
  // The sink says which file it wrote in the run (the .partial of one that did not complete)
  // and what it holds.
  const auto* sink = capability<Sink>(b);
  const std::vector<fs::path> files = sink ? sink->output_files() : std::vector<fs::path>{};
  if (files.empty() || !fs::exists(files.front())) return nullptr;
  switch (sink->file_format()) {
    case FileFormat::kCsv:
      *t = read_csv_table(files.front());
      return t;
    case FileFormat::kNpy:
      *t = read_npy_table(files.front(), recorded_columns_of(b));
      return t;
    case FileFormat::kNone:
      break;
  }
  return nullptr;
}

class Workbench {
 public:
  Workbench(const ServeArgs& args, const Registry& registry, std::string token)
      : args_(args), registry_(registry), token_(std::move(token)) {}

  /// Adds the routes to `svr`.
  void route(httplib::Server& svr);
  /// The port it listens on, known once bound.
  void set_port(int port) { port_ = port; }
  /// Stops every run and study and waits for them; their partial outputs stay.
  std::size_t stop_all();
  bool stopping() const { return stopping_; }

 private:
  bool authorised(const httplib::Request& req) const;
  /// The page's cookie, one per port: a browser sends 127.0.0.1's cookies to every port.
  std::string cookie_name() const { return "blockflow-token-" + std::to_string(port_); }
  std::shared_ptr<Job> find(const std::string& id);
  /// Gives `job` its id and starts `body` on its thread; false, with nothing started, once the
  /// server is stopping. Under the same lock as stop_all, so that every job started is joined.
  bool add(const std::shared_ptr<Job>& job, std::function<void()> body);
  /// Records that `newest` keeps `bytes` of recordings, and drops those of the oldest runs
  /// until all that are kept are within --max-buffer-mb (`newest`'s own are kept, whatever
  /// their size).
  void keep_within_budget(Job& newest, std::size_t bytes);
  void start_run(const httplib::Request& req, httplib::Response& res);
  void start_study(const httplib::Request& req, httplib::Response& res);
  void events(const std::shared_ptr<Job>& job, httplib::Response& res);
  void sink(const std::shared_ptr<Job>& job, std::string name, const httplib::Request& req,
            httplib::Response& res);
  void files(const httplib::Request& req, httplib::Response& res, bool put);

  const ServeArgs& args_;
  const Registry& registry_;
  std::string token_;
  std::mutex jobs_m_;
  std::map<std::string, std::shared_ptr<Job>> jobs_;
  std::size_t next_id_ = 1;
  std::atomic<bool> stopping_{false};
  int port_ = 0;
};

bool Workbench::authorised(const httplib::Request& req) const {
  if (req.has_param("token") && same_secret(req.get_param_value("token"), token_)) return true;
  const std::string auth = req.get_header_value("Authorization");
  if (auth.starts_with("Bearer ") && same_secret(auth.substr(7), token_)) return true;
  // The page's own files and requests, after it was opened with the token: its cookie.
  const std::string cookie = req.get_header_value("Cookie");
  const std::string name = cookie_name() + "=";
  for (std::size_t at = cookie.find(name); at != std::string::npos; at = cookie.find(name, at + 1))
    if (at == 0 || cookie[at - 1] == ' ' || cookie[at - 1] == ';') {
      const std::size_t start = at + name.size();
      if (same_secret(cookie.substr(start, cookie.find(';', start) - start), token_)) return true;
    }
  return false;
}

std::shared_ptr<Job> Workbench::find(const std::string& id) {
  const std::lock_guard<std::mutex> lock(jobs_m_);
  const auto it = jobs_.find(id);
  return it == jobs_.end() ? nullptr : it->second;
}

void Workbench::keep_within_budget(Job& newest, std::size_t bytes) {
  const auto budget = static_cast<std::size_t>(args_.max_buffer_mb * 1048576.0);
  const std::lock_guard<std::mutex> lock(jobs_m_);  // every job's kept_bytes is written under it
  newest.kept_bytes = bytes;
  std::vector<std::pair<std::size_t, Job*>> kept;  // by age: the number of the id
  std::size_t total = bytes;
  for (auto& [id, job] : jobs_) {
    if (job.get() == &newest || job->kept_bytes == 0) continue;
    kept.emplace_back(std::stoull(id), job.get());
    total += job->kept_bytes;
  }
  std::sort(kept.begin(), kept.end());
  for (const auto& [age, job] : kept) {
    if (total <= budget) break;
    const std::lock_guard<std::mutex> job_lock(job->m);
    job->tables.clear();
    total -= job->kept_bytes;
    job->kept_bytes = 0;
    job->let_go = true;
  }
}

bool Workbench::add(const std::shared_ptr<Job>& job, std::function<void()> body) {
  const std::lock_guard<std::mutex> lock(jobs_m_);
  if (stopping_) return false;
  job->id = std::to_string(next_id_++);
  jobs_[job->id] = job;
  job->thread = std::thread(std::move(body));
  return true;
}

std::size_t Workbench::stop_all() {
  std::vector<std::shared_ptr<Job>> all;
  {
    const std::lock_guard<std::mutex> lock(jobs_m_);
    stopping_ = true;
    for (auto& [id, job] : jobs_)
      all.push_back(job);
  }
  std::size_t stopped = 0;
  for (auto& job : all) {
    {
      const std::lock_guard<std::mutex> lock(job->m);
      if (!job->done) ++stopped;
    }
    job->stop = true;
    job->changed.notify_all();
  }
  // Every run has been told; they end at their next step, their partial outputs kept.
  std::cerr << "blockflow serve: stopping (" << stopped << " runs running)" << std::endl;
  for (auto& job : all)
    if (job->thread.joinable()) job->thread.join();
  return stopped;
}

void Workbench::start_run(const httplib::Request& req, httplib::Response& res) {
  const auto t0 = Clock::now();
  const json body = body_of(req);
  auto [spec, name] = graph_of(body, req.body, registry_);
  BuildFlags flags{.max_buffer_mb = args_.max_buffer_mb};
  if (body.contains("out")) {
    if (!body["out"].is_string()) throw GraphError("", "/out", "must be a string");
    flags.out_dir = under_root(body["out"].get<std::string>()).string();
  }
  auto job = std::make_shared<Job>();
  job->kind = "run";
  job->run = std::make_unique<GraphRun>(std::move(spec), registry_, flags, name,
                                        body.value("plots", false), t0);
  const BuildInfo info = job->run->diagram().info();
  const bool started = add(job, [this, job, info] {
    const auto start = Clock::now();
    RunOptions options{.stop = &job->stop};
    options.progress = [&job, info, start](double t, double fraction) {
      if (!job->due()) return;  // a clock read; the progress is made only when it is sent
      const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
      const double steps = fraction * static_cast<double>(info.steps);
      job->publish({{"t", t},
                    {"t_start", info.t_start},
                    {"t_end", info.t_end},
                    {"fraction", fraction},
                    {"steps", static_cast<std::int64_t>(steps)},
                    {"steps_per_second", elapsed > 0 ? json(steps / elapsed) : json(nullptr)},
                    {"elapsed", elapsed}},
                   false);
    };
    options.progress_every = std::clamp<std::int64_t>(info.steps / 10000, 1, 100);
    json result;
    try {
      const app::RunRecord& record = job->run->run(options);
      result = record_json(record);
      result["sinks"] = sinks_json(job->run->diagram(), job->run->spec());
      // The rows are read while the folder is still this run's: a later run may write it.
      std::size_t bytes = 0;
      for (const json& sink : result["sinks"]) {
        const std::string id = sink["id"];
        if (auto t = load_table(*job->run, id)) {
          bytes += t->data.size() * sizeof(double);
          job->tables[id] = std::move(t);
        }
      }
      keep_within_budget(*job, bytes);
    } catch (const RunError& e) {
      result = {{"graph", job->run->record().graph},
                {"status", "failed"},
                {"error", error_line(e)},
                {"out_dir", job->run->out_dir().string()}};
    } catch (const std::exception& e) {
      result = {{"graph", job->run->record().graph},
                {"status", "failed"},
                {"error", "blockflow: " + printable_line(cli_text(e.what()))}};
    }
    job->run->unlock();
    result["id"] = job->id;
    job->finish(std::move(result));
  });
  if (!started) return send_error(res, 503, "the server is stopping");
  send_json(res, {{"id", job->id}, {"out_dir", job->run->out_dir().string()}}, 201);
}

void Workbench::start_study(const httplib::Request& req, httplib::Response& res) {
  const json body = body_of(req);
  if (!body.contains("path") || !body["path"].is_string())
    throw GraphError("", "/path", "is required: the study file, under the root");
  app::StudyRequest a{.file = under_root(body["path"].get<std::string>()).string(),
                      .buffer_mb = args_.max_buffer_mb};
  if (body.contains("out")) {
    if (!body["out"].is_string()) throw GraphError("", "/out", "must be a string");
    a.out = under_root(body["out"].get<std::string>()).string();
  }
  if (body.contains("jobs")) {
    if (!body["jobs"].is_number_unsigned() || body["jobs"].get<std::size_t>() < 1 ||
        body["jobs"].get<std::size_t>() > 65536)
      throw GraphError("", "/jobs", "must be a whole number from 1 to 65536");
    a.jobs = body["jobs"].get<std::size_t>();
  }
  if (body.contains("resume")) {
    if (!body["resume"].is_boolean()) throw GraphError("", "/resume", "must be true or false");
    a.resume = body["resume"].get<bool>();
  }
  auto job = std::make_shared<Job>();
  job->kind = "study";
  a.stop = &job->stop;
  job->study = std::make_unique<StudyJob>(a, registry_);
  const bool started = add(job, [job] {
    json result;
    try {
      const app::StudyOutcome outcome = job->study->run([&job](const study::Progress& p) {
        job->publish({{"done", p.done},
                      {"failed", p.failed},
                      {"total", p.total},
                      {"fraction", p.total ? static_cast<double>(p.done) / p.total : 0.0},
                      {"seconds", p.seconds}},
                     p.done == p.total);
      });
      result = job->study->outcome_json(outcome);
      result["out"] = job->study->out_dir().string();
      if (result.contains("error")) result["error"] = cli_text(result["error"]);
    } catch (const std::exception& e) {
      result = {{"status", exit_status(e) == kExitBadInput ? "invalid" : "failed"},
                {"error", error_line(e)}};
    }
    result["id"] = job->id;
    job->finish(std::move(result));
  });
  if (!started) return send_error(res, 503, "the server is stopping");
  send_json(res, {{"id", job->id}, {"out_dir", job->study->out_dir().string()}}, 201);
}

/// Server-sent events: "progress" (the job's progress, each time it changes) until "done"
/// (its summary), then the stream ends.
void Workbench::events(const std::shared_ptr<Job>& job, httplib::Response& res) {
  res.set_header("Cache-Control", "no-store");
  auto seen = std::make_shared<std::uint64_t>(0);
  res.set_chunked_content_provider(
      "text/event-stream", [this, job, seen](std::size_t, httplib::DataSink& sink) {
        std::unique_lock<std::mutex> lock(job->m);
        // A second at most, so that a closed page or a stopping server is noticed.
        job->changed.wait_for(lock, std::chrono::seconds(1),
                              [&] { return job->version != *seen || stopping_; });
        if (!sink.is_writable()) return false;
        const bool done = job->done;
        std::string text;
        if (done)  // an event's data is one line: no indentation
          text = "event: done\ndata: " +
                 job->result.dump(-1, ' ', false, json::error_handler_t::replace) + "\n\n";
        else if (job->version != *seen)
          text = "event: progress\ndata: " + job->progress.dump() + "\n\n";
        else
          text = ": waiting\n\n";  // a comment, which finds a closed connection
        *seen = job->version;
        lock.unlock();
        if (!sink.write(text.data(), text.size())) return false;
        if (done) sink.done();
        return !stopping_ || done;
      });
}

void Workbench::sink(const std::shared_ptr<Job>& job, std::string name, const httplib::Request& req,
                     httplib::Response& res) {
  if (!job->run) return send_error(res, 404, "job " + job->id + " is a study, not a run");
  {
    const std::lock_guard<std::mutex> lock(job->m);
    if (!job->done) return send_error(res, 409, "run " + job->id + " has not finished");
  }
  const bool npy = name.ends_with(".npy");
  if (npy) name.resize(name.size() - 4);
  const Diagram& d = job->run->diagram();
  const GraphSpec& spec = job->run->spec();
  if (!spec.doc["blocks"].contains(name) || recorded_columns_of(d.block(name)).empty())
    return send_error(res, 404, "the graph has no sink '" + name + "'");
  std::shared_ptr<const Table> table;
  bool let_go = false;
  {
    const std::lock_guard<std::mutex> lock(job->m);
    if (const auto it = job->tables.find(name); it != job->tables.end()) table = it->second;
    let_go = job->let_go;
  }
  if (!table && let_go)
    return send_error(res, 410,
                      "run " + job->id +
                          "'s recordings were let go to keep the server within --max-buffer-mb "
                          "(newer runs' took their place); its files are in " +
                          job->run->out_dir().string());
  if (!table) return send_error(res, 404, "sink '" + name + "' keeps no rows to show");
  if (npy) {
    res.set_header("X-Blockflow-Columns", json(table->columns).dump());
    res.set_content(table_npy(*table), "application/octet-stream");
    return;
  }
  std::vector<std::size_t> wanted;
  if (req.has_param("columns") && !req.get_param_value("columns").empty()) {
    std::stringstream ss(req.get_param_value("columns"));
    for (std::string c; std::getline(ss, c, ',');) {
      const auto it = std::find(table->columns.begin() + 1, table->columns.end(), c);
      if (it == table->columns.end())
        return send_error(res, 404, "sink '" + name + "' records no column '" + c + "'");
      wanted.push_back(static_cast<std::size_t>(it - table->columns.begin()));
    }
  } else {
    for (std::size_t c = 1; c < table->columns.size(); ++c)
      wanted.push_back(c);
  }
  auto number = [&](const char* key, double fallback) {
    if (!req.has_param(key)) return fallback;
    const std::string v = req.get_param_value(key);
    double x = fallback;
    const auto r = std::from_chars(v.data(), v.data() + v.size(), x);
    if (r.ec != std::errc() || r.ptr != v.data() + v.size())
      throw GraphError("", "", std::string("the query's ") + key + " must be a number");
    return x;
  };
  const double points = number("points", 0);
  if (!(points >= 0 && points <= 1e6))
    throw GraphError("", "", "the query's points must be from 0 to 1000000");
  send_json(res, table_json(*table, wanted, static_cast<std::size_t>(points),
                            number("from", -HUGE_VAL), number("to", HUGE_VAL)));
}

void Workbench::files(const httplib::Request& req, httplib::Response& res, bool put) {
  const std::string rel = req.matches.size() > 1 ? req.matches[1].str() : "";
  if (rel.empty() || rel == "/") {
    if (put) return send_error(res, 400, "PUT needs a file's path");
  }
  const fs::path path = rel.empty() ? fs::path(".") : under_root(rel);
  std::error_code ec;
  if (put) {
    if (fs::is_directory(path, ec)) return send_error(res, 409, "'" + rel + "' is a folder");
    fs::create_directories(path.parent_path().empty() ? "." : path.parent_path(), ec);
    if (ec)
      return send_error(res, 500, "cannot create the folder of '" + rel + "': " + ec.message());
    const fs::path tmp = path.string() + ".blockflow-save";
    {
      std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
      out << req.body;
      if (!out.flush()) {
        fs::remove(tmp, ec);
        return send_error(res, 500, "cannot write '" + rel + "'");
      }
    }
    fs::rename(tmp, path, ec);
    if (ec) return send_error(res, 500, "cannot write '" + rel + "': " + ec.message());
    return send_json(res, {{"path", path.string()}, {"bytes", req.body.size()}});
  }
  if (fs::is_directory(path, ec)) {
    json entries = json::array();
    for (const auto& e : fs::directory_iterator(path, ec)) {
      const std::string n = e.path().filename().string();
      if (n.starts_with('.')) continue;
      const bool dir = e.is_directory(ec);
      json entry = {{"name", n}, {"type", dir ? "folder" : "file"}};
      if (!dir) entry["bytes"] = e.file_size(ec);
      entries.push_back(std::move(entry));
    }
    std::sort(entries.begin(), entries.end(), [](const json& a, const json& b) {
      return std::pair(a["type"] != "folder", a["name"].get<std::string>()) <
             std::pair(b["type"] != "folder", b["name"].get<std::string>());
    });
    return send_json(res, {{"path", path.string()}, {"entries", entries}});
  }
  if (!fs::exists(path, ec)) return send_error(res, 404, "no file '" + rel + "' under the root");
  const std::string text = read_document(path, "file");
  res.set_content(text, path.extension() == ".json" ? "application/json" : "text/plain");
}

void Workbench::route(httplib::Server& svr) {
  svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    const std::string host = host_of(req.get_header_value("Host"));
    if (host != "127.0.0.1" && host != "localhost") {
      send_error(res, 403, "the Host header must be 127.0.0.1 or localhost");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (!authorised(req)) {
      send_error(res, 403, "no valid token: open the URL that blockflow serve printed");
      return httplib::Server::HandlerResponse::Handled;
    }
    // Nothing is compressed: over the loopback it only costs time, and Debian's httplib picks
    // brotli at its slowest setting (2 s for the page's 0.5 MB). The request object is the
    // server's own, not const; the handler is only given it as const.
    const_cast<httplib::Request&>(req).headers.erase("Accept-Encoding");
    return httplib::Server::HandlerResponse::Unhandled;
  });
  // The page keeps the token as a cookie of its own, for its files and its event streams.
  svr.set_post_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    if (req.has_param("token") && same_secret(req.get_param_value("token"), token_))
      res.set_header("Set-Cookie",
                     cookie_name() + "=" + token_ + "; Path=/; HttpOnly; SameSite=Strict");
    res.set_header("X-Content-Type-Options", "nosniff");
  });
  svr.set_exception_handler(
      [](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
        try {
          std::rethrow_exception(ep);
        } catch (const GraphError& e) {
          send_json(res, {{"error", error_json(e)}}, 400);
        } catch (const std::exception& e) {
          send_error(res, 500, error_line(e));
        }
      });

  svr.Get("/api/blocks", [this](const httplib::Request&, httplib::Response& res) {
    send_json(res, app::blocks_json(registry_));
  });
  svr.Get("/api/schema", [this](const httplib::Request&, httplib::Response& res) {
    send_json(res, app::graph_schema(registry_));
  });
  svr.Post("/api/validate", [this](const httplib::Request& req, httplib::Response& res) {
    try {
      const json body = body_of(req);
      auto [spec, name] = graph_of(body, req.body, registry_);
      BuildFlags flags{.max_buffer_mb = args_.max_buffer_mb};
      const auto d = app::validate_graph(spec, registry_, flags, name);
      send_json(res,
                {{"ok", true},
                 {"line", app::validate_line(name, *d)},
                 {"blocks", d->num_blocks()},
                 {"states", d->num_states()},
                 {"steps", d->info().steps},
                 {"solver", d->solver_name()},
                 {"connections", [&] {
                    json c = json::array();
                    for (const ConnectionInfo& i : d->connections())
                      c.push_back(
                          {{"index", i.index}, {"width", i.width}, {"feedthrough", i.feedthrough}});
                    return c;
                  }()}});
    } catch (const GraphError& e) {
      send_json(res, {{"ok", false}, {"error", error_json(e)}});
    }
  });

  svr.Post("/api/runs", [this](const httplib::Request& req, httplib::Response& res) {
    if (stopping_) return send_error(res, 503, "the server is stopping");
    start_run(req, res);
  });
  svr.Post("/api/studies", [this](const httplib::Request& req, httplib::Response& res) {
    if (stopping_) return send_error(res, 503, "the server is stopping");
    start_study(req, res);
  });
  for (const std::string kind : {"runs", "studies"}) {
    const std::string one = kind == "runs" ? "run" : "study";
    auto job_of = [this, one](const httplib::Request& req, httplib::Response& res) {
      auto job = find(req.matches[1].str());
      if (!job || job->kind != one) {
        send_error(res, 404, "no " + one + " " + req.matches[1].str());
        return std::shared_ptr<Job>();
      }
      return job;
    };
    svr.Get("/api/" + kind, [this, one](const httplib::Request&, httplib::Response& res) {
      json list = json::array();
      std::vector<std::shared_ptr<Job>> all;
      {
        const std::lock_guard<std::mutex> lock(jobs_m_);
        for (auto& [id, job] : jobs_)
          if (job->kind == one) all.push_back(job);
      }
      for (auto& job : all) {
        json s = job->status();
        list.push_back({{"id", job->id},
                        {"status", s.value("status", "")},
                        {"graph", s.value("graph", s.value("study", ""))}});
      }
      send_json(res, list);
    });
    svr.Get("/api/" + kind + "/([0-9]+)",
            [job_of](const httplib::Request& req, httplib::Response& res) {
              if (auto job = job_of(req, res)) send_json(res, job->status());
            });
    svr.Delete("/api/" + kind + "/([0-9]+)",
               [job_of](const httplib::Request& req, httplib::Response& res) {
                 auto job = job_of(req, res);
                 if (!job) return;
                 job->stop = true;
                 job->changed.notify_all();
                 send_json(res, job->status(), 202);
               });
    svr.Get("/api/" + kind + "/([0-9]+)/events",
            [this, job_of](const httplib::Request& req, httplib::Response& res) {
              if (auto job = job_of(req, res)) events(job, res);
            });
  }
  svr.Get("/api/runs/([0-9]+)/sinks/([^/]+)",
          [this](const httplib::Request& req, httplib::Response& res) {
            auto job = find(req.matches[1].str());
            if (!job || job->kind != "run")
              return send_error(res, 404, "no run " + req.matches[1].str());
            sink(job, req.matches[2].str(), req, res);
          });
  auto study_part = [this](const httplib::Request& req, httplib::Response& res, bool runs) {
    auto job = find(req.matches[1].str());
    if (!job || job->kind != "study")
      return send_error(res, 404, "no study " + req.matches[1].str());
    json result;
    {
      const std::lock_guard<std::mutex> lock(job->m);
      if (!runs && !job->done)
        return send_error(res, 409, "study " + job->id + " has not finished");
      result = job->result;
    }
    if (!runs) return send_json(res, result.value("summary", json()));
    const fs::path out = job->study->out_dir();
    const fs::path file =
        fs::exists(out / "runs.csv") ? out / "runs.csv" : out / "runs.csv.partial";
    if (!fs::exists(file))
      return send_json(res, {{"columns", json::array()}, {"rows", json::array()}});
    send_json(res, read_csv_rows(file));
  };
  svr.Get("/api/studies/([0-9]+)/summary",
          [study_part](const httplib::Request& req, httplib::Response& res) {
            study_part(req, res, false);
          });
  svr.Get("/api/studies/([0-9]+)/runs",
          [study_part](const httplib::Request& req, httplib::Response& res) {
            study_part(req, res, true);
          });
  svr.Get("/api/files/?(.*)",
          [this](const httplib::Request& req, httplib::Response& res) { files(req, res, false); });
  svr.Put("/api/files/(.+)",
          [this](const httplib::Request& req, httplib::Response& res) { files(req, res, true); });

  // The page: the bundle that the build made from web/, beside the program as installed.
  if (!args_.web_dir.empty() && fs::is_regular_file(args_.web_dir / "index.html")) {
    svr.set_mount_point("/", args_.web_dir.string());
  } else {
    svr.Get("/", [](const httplib::Request&, httplib::Response& res) {
      res.set_content(
          "<!doctype html><meta charset=utf-8><title>blockflow workbench</title>"
          "<p>The workbench page was not built (the build found no npm). The HTTP API works: "
          "see docs/workbench.md.",
          "text/html");
    });
  }
}

/// Opens `url` with xdg-open, when there is one; says so when there is none.
void open_in_browser(const std::string& url) {
  pid_t pid = -1;
  const char* argv[] = {"xdg-open", url.c_str(), nullptr};
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  if (posix_spawnp(&pid, "xdg-open", &fa, nullptr, const_cast<char**>(argv), environ) != 0)
    std::cerr << "blockflow serve: --open: no xdg-open here; open the URL above\n";
  posix_spawn_file_actions_destroy(&fa);
}

}  // namespace

int serve_command(const ServeArgs& args, const Registry& registry) {
  std::error_code ec;
  const fs::path root = fs::canonical(args.root.empty() ? "." : args.root, ec);
  if (ec || !fs::is_directory(root)) {
    std::cerr << "blockflow: --root " << args.root << ": "
              << (ec ? ec.message() : std::string("not a folder")) << "\n";
    return 2;
  }
  fs::current_path(root);
  std::signal(SIGPIPE, SIG_IGN);
  std::atomic<bool>& stop = stop_on_signals();

  httplib::Server svr;
  // Event streams hold a thread each while they are open.
  svr.new_task_queue = [] { return new httplib::ThreadPool(32); };
  svr.set_payload_max_length(kMaxDocumentBytes);
  // An idle kept-alive connection holds a thread, which the server waits for when it stops.
  svr.set_keep_alive_timeout(1);
  const std::string token = make_token();
  Workbench bench(args, registry, token);
  bench.route(svr);
  int port = args.port;
  if (port == 0) {
    port = svr.bind_to_any_port("127.0.0.1");
    if (port < 0) {
      std::cerr << "blockflow: cannot listen on 127.0.0.1: " << std::strerror(errno) << "\n";
      return 1;
    }
  } else if (!svr.bind_to_port("127.0.0.1", port)) {
    std::cerr << "blockflow: cannot listen on 127.0.0.1:" << port << ": " << std::strerror(errno)
              << "\n";
    return 1;
  }
  bench.set_port(port);
  std::cout << "http://127.0.0.1:" << port << "/?token=" << token << std::endl;
  std::cerr << "blockflow serve: the workbench of " << root.string()
            << " (Ctrl-C stops it, and its runs)" << std::endl;
  if (args.open) open_in_browser("http://127.0.0.1:" + std::to_string(port) + "/?token=" + token);
  // Ctrl-C (or SIGTERM) sets the flag; this thread sees it, stops the runs (their event streams
  // then end with their summaries) and then the server. Server::stop acts only on a server that
  // is listening, which a signal right after the URL may find it not yet doing: it is called
  // again until listen_after_bind has returned.
  std::size_t stopped = 0;
  std::atomic<bool> listening_over{false};
  std::thread watcher([&] {
    while (!stop)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    stopped = bench.stop_all();
    while (!listening_over) {
      if (svr.is_running()) svr.stop();
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  });
  const bool listened = svr.listen_after_bind();
  listening_over = true;
  stop = true;
  watcher.join();
  std::cerr << "blockflow serve: stopped";
  if (stopped)
    std::cerr << " (" << stopped << " runs interrupted; their outputs are in .partial files)";
  std::cerr << std::endl;
  return listened ? 0 : 1;
}

}  // namespace blockflow::cli
