// `blockflow study STUDY`: a study's runs on a pool of threads, and under mpirun (or srun) over
// several ranks, rank 0 handing out the work and writing the files (studies/, blockflow/study.hpp).
#include <cmath>
#include <cstdio>
#include <exception>
#include <iostream>
#include <optional>

#include "blockflow/study.hpp"
#include "blockflow/text.hpp"
#include "commands.hpp"

namespace blockflow::cli {
namespace {

constexpr int kRunFailed = 1;
constexpr int kBadInput = 2;

/// The summary of a completed study for --json: summary.csv's rows (and minimize.csv's). NaN
/// and infinities are written as null (nlohmann's dump), JSON having no number for them.
json summary_json(const study::StudySpec& spec, const study::StudyResult& r) {
  auto keys = [&](std::size_t point) {
    json k = json::object();
    for (const auto& [key, value] : spec.point(point))
      k[key] = value;
    return k;
  };
  json points = json::array();
  for (const study::PointSummary& p : r.points) {
    json metrics = json::object();
    for (std::size_t m = 0; m < p.metrics.size(); ++m) {
      const study::Statistics& st = p.metrics[m];
      metrics[spec.metric_columns[m]] = {{"n", st.n},
                                         {"mean", st.n ? json(st.mean) : json()},
                                         {"std", st.std},
                                         {"ci95_low", st.ci95_low},
                                         {"ci95_high", st.ci95_high}};
    }
    json row = {{"point", p.point}, {"keys", keys(p.point)}, {"n", p.n}, {"metrics", metrics}};
    if (spec.minimize) row[spec.minimize->key] = p.over;
    points.push_back(std::move(row));
  }
  json minima = json::array();
  for (const study::MinimizeResult& m : r.minima)
    minima.push_back({{"point", m.point},
                      {"keys", keys(m.point)},
                      {"argmin", m.argmin},
                      {"minimum", m.minimum},
                      {"evaluations", m.evaluations}});
  json out = {{"points", points}};
  if (spec.minimize) out["minimize"] = minima;
  return out;
}

/// The study of `a`, read and checked; `out` is the output folder that rank 0 checks as
/// `blockflow run` checks its own ("" on the other ranks).
study::StudySpec load_for(const StudyArgs& a, const Registry& registry,
                          const std::filesystem::path& out) {
  return study::load_study(a.file, registry,
                           {.out_dir = out,
                            .max_buffer_bytes = max_buffer_bytes(a.buffer_mb),
                            .allow_outside_paths = a.allow_outside});
}

/// What rank 0 checks before the study runs: gnuplot for its figures, then the folder's lock.
std::unique_ptr<OutputLock> ready(const study::StudySpec& spec, const std::filesystem::path& out) {
  if (!spec.plots.empty() && find_gnuplot().empty())
    throw RunError("the study draws " + std::to_string(spec.plots.size()) + " figures, but " +
                   why_no_gnuplot());
  return std::make_unique<OutputLock>(out);
}

study::StudyResult execute(const StudyArgs& a, const study::StudySpec& spec,
                           const Registry& registry, const std::filesystem::path& out,
                           const std::atomic<bool>* stop,
                           std::function<void(const study::Progress&)> progress,
                           study::Distribution* mpi) {
  return study::run_study(spec, registry,
                          {.jobs = a.jobs,
                           .out_dir = out,
                           .max_buffer_bytes = max_buffer_bytes(a.buffer_mb),
                           .allow_outside_paths = a.allow_outside,
                           .resume = a.resume,
                           .stop = stop,
                           .progress = std::move(progress),
                           .distribution = mpi});
}

/// Draws a finished study's figures into `figures`; the error's text, "" when none.
std::string draw(const study::StudySpec& spec, const study::StudyResult& r,
                 const std::filesystem::path& out, std::vector<std::filesystem::path>& figures) {
  if (r.interrupted || r.complete_before || spec.plots.empty()) return "";
  try {
    figures = render_study_plots(spec, r, out);
  } catch (const std::exception& e) {
    return printable_line(cli_text(e.what()));
  }
  return "";
}

json study_json(const std::string& file, const study::StudySpec& spec, const study::StudyResult& r,
                const std::vector<std::filesystem::path>& figures) {
  json files = json::array();
  for (const auto& f : r.files)
    files.push_back(f.string());
  for (const auto& f : figures)
    files.push_back(f.string());
  return {{"study", file},
          {"status", r.interrupted ? "interrupted"
                     : r.failed    ? "failed"
                                   : "completed"},
          // A tuning study's runs are known once it is done.
          {"runs", !spec.minimize  ? json(spec.runs())
                   : r.interrupted ? json(nullptr)
                                   : json(r.done)},
          {"done", r.done},
          {"resumed", r.resumed},
          {"failed", r.failed},
          {"seconds", r.seconds},
          {"files", files},
          {"summary", r.interrupted ? json(nullptr) : summary_json(spec, r)}};
}

int run(const StudyArgs& a, const Registry& registry, study::Distribution* mpi) {
  const bool root = !mpi || mpi->rank() == 0;
  // Every rank reads the study, and rank 0 checks and readies the output folder. Where any of
  // them cannot, the lowest such rank says why (study_command), the others end without a word.
  std::optional<study::StudySpec> read;
  const std::filesystem::path out =
      a.out.empty() ? default_output_dir(a.file) : std::filesystem::path(a.out);
  std::unique_ptr<OutputLock> lock;
  std::exception_ptr error;
  std::string identity;
  try {
    // Rank 0 checks what the study writes as `blockflow run` checks its output folder.
    read.emplace(load_for(a, registry, root ? out : std::filesystem::path()));
    if (mpi) identity = study::study_identity(*read, registry).dump();
  } catch (...) {
    error = std::current_exception();
  }
  if (mpi) {
    // Every rank must have read the same study, graph and plugins: a stale copy on one node
    // would mix the results of two studies.
    const std::string first = mpi->broadcast(identity);
    if (!error && !root && !first.empty()) try {
        study::check_same_study(*read, json::parse(first), json::parse(identity),
                                "the study that rank 0 read",
                                "every rank must read the same study, graph and plugins");
      } catch (...) {
        error = std::current_exception();
      }
  }
  try {
    if (!error && root) lock = ready(*read, out);  // the other ranks only run
  } catch (...) {
    error = std::current_exception();
  }
  if (mpi)
    if (const int first = mpi->first_failed(error != nullptr); first >= 0 && first != mpi->rank())
      return kRunFailed;  // that rank reports, and its abort ends this one
  if (error) std::rethrow_exception(error);
  const study::StudySpec& spec = *read;
  std::atomic<bool>& stop = stop_on_signals();
  const bool bar = root && !a.quiet && !a.json && stderr_is_terminal();
  const study::StudyResult r = execute(
      a, spec, registry, out, &stop,
      bar ? std::function<void(const study::Progress&)>(print_study_progress) : nullptr, mpi);
  if (!root) return 0;  // rank 0 reports
  if (bar) std::fputs("\r\033[K", stderr);
  if (r.complete_before) {
    if (a.json)
      std::cout << dump_for_output({{"study", a.file},
                                    {"status", "complete before"},
                                    {"runs", r.done},
                                    {"done", 0},
                                    {"failed", r.failed},
                                    {"out", out.string()}})
                << "\n";
    else if (!a.quiet)
      std::cout << a.file << ": the study in " << out.string() << " is complete (" << r.done
                << " runs, " << r.failed << " failed): nothing to resume\n";
    return 0;
  }
  std::vector<std::filesystem::path> figures;
  const std::string plot_error = draw(spec, r, out, figures);
  if (a.json) {
    std::cout << dump_for_output(study_json(a.file, spec, r, figures)) << "\n";
  } else if (!a.quiet) {
    if (spec.minimize)
      std::cout << a.file << ": minimised " << spec.minimize->metric << " over "
                << spec.minimize->key << " at " << spec.points() << " points in " << r.done
                << " runs (" << spec.replicates << " a value) in " << r.seconds << " s, "
                << r.failed << " failed";
    else
      std::cout << a.file << ": " << r.done << " of " << spec.runs() << " runs (" << spec.points()
                << " points x " << spec.replicates << ") in " << r.seconds << " s, " << r.failed
                << " failed";
    std::cout << (r.resumed ? ", " + std::to_string(r.resumed) + " kept from before" : "") << "\n";
    for (const auto& f : r.files)
      std::cout << "wrote " << f.string() << "\n";
    for (const auto& f : figures)
      std::cout << "wrote " << f.string() << "\n";
  }
  if (!plot_error.empty()) {
    std::cerr << "blockflow: " << plot_error << "\n";
    return kRunFailed;
  }
  if (r.interrupted) {
    std::cerr << "blockflow: study interrupted after " << r.done << " runs; they are in "
              << (out / "runs.csv.partial").string() << " (--resume goes on from there)\n";
    return kRunFailed;
  }
  if (r.failed) {
    if (r.first_failure)
      std::cerr << "blockflow: run " << r.first_failure->run << " " << r.first_failure->status
                << ": " << r.first_failure->error << "\n";
    std::cerr << "blockflow: " << r.failed << " of " << r.done
              << " runs failed (study.json lists them)\n";
    return kRunFailed;
  }
  return 0;
}

}  // namespace

StudyJob::StudyJob(StudyArgs args, const Registry& registry)
    : args_(std::move(args)),
      registry_(registry),
      out_(args_.out.empty() ? default_output_dir(args_.file) : std::filesystem::path(args_.out)),
      spec_(std::make_unique<study::StudySpec>(load_for(args_, registry, out_))),
      lock_(ready(*spec_, out_)) {}

StudyJob::~StudyJob() = default;

json StudyJob::run(const std::atomic<bool>* stop,
                   std::function<void(const study::Progress&)> progress) {
  const study::StudyResult r =
      execute(args_, *spec_, registry_, out_, stop, std::move(progress), nullptr);
  std::vector<std::filesystem::path> figures;
  const std::string plot_error = draw(*spec_, r, out_, figures);
  json j = study_json(args_.file, *spec_, r, figures);
  j["out"] = out_.string();
  if (!plot_error.empty()) {
    j["status"] = "plot_failed";
    j["error"] = plot_error;
  }
  return j;
}

int study_command(const StudyArgs& args, const Registry& registry, int& argc, char**& argv) {
  std::unique_ptr<study::Distribution> mpi;
  // What went wrong, its exit status, and which rank says so: rank 0, or the rank that failed
  // alone (one rank failing while the others wait for it ends them all).
  auto fail = [&](const std::string& line, int status) {
    const int rank = mpi ? mpi->rank() : 0;
    std::cerr << (rank == 0 ? line
                            : "blockflow: rank " + std::to_string(rank) + ": " +
                                  line.substr(line.starts_with("blockflow: ") ? 11 : 0))
              << "\n";
    if (mpi) mpi->abort(status);
    return status;
  };
  try {
    if (study::launched_by_mpi()) mpi = study::mpi_distribution(&argc, &argv);
    return run(args, registry, mpi.get());
  } catch (const GraphError& e) {
    return fail(cli_text(e.what()), kBadInput);
  } catch (const RunError& e) {
    return fail(std::string("blockflow: ") + cli_text(e.what()), kRunFailed);
  } catch (const std::exception& e) {  // not blockflow's own: its text is not checked
    return fail("blockflow: " + printable_line(cli_text(e.what())), kRunFailed);
  }
}

}  // namespace blockflow::cli
