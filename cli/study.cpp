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

int run(const StudyArgs& a, const Registry& registry, study::Distribution* mpi) {
  const bool root = !mpi || mpi->rank() == 0;
  // Every rank reads the study, and rank 0 checks and readies the output folder. Where any of
  // them cannot, the lowest such rank says why (study_command), the others end without a word.
  std::optional<study::StudySpec> read;
  const std::filesystem::path out =
      a.out.empty() ? default_output_dir(a.file) : std::filesystem::path(a.out);
  const std::size_t max_buffer = max_buffer_bytes(a.buffer_mb);
  std::optional<OutputLock> lock;
  std::exception_ptr error;
  std::string identity;
  try {
    // Rank 0 checks what the study writes as `blockflow run` checks its output folder.
    read.emplace(study::load_study(a.file, registry,
                                   {.out_dir = root ? out : std::filesystem::path(),
                                    .max_buffer_bytes = max_buffer,
                                    .allow_outside_paths = a.allow_outside}));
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
    if (!error && root) {  // the other ranks only run
      if (!read->plots.empty() && find_gnuplot().empty())
        throw RunError("the study draws " + std::to_string(read->plots.size()) + " figures, but " +
                       why_no_gnuplot());
      lock.emplace(out);
    }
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
  const study::StudyResult r = study::run_study(
      spec, registry,
      {.jobs = a.jobs,
       .out_dir = out,
       .max_buffer_bytes = max_buffer,
       .allow_outside_paths = a.allow_outside,
       .resume = a.resume,
       .stop = &stop,
       .progress =
           bar ? std::function<void(const study::Progress&)>(print_study_progress) : nullptr,
       .distribution = mpi});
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
  std::string plot_error;
  if (!r.interrupted && !spec.plots.empty()) {
    try {
      figures = render_study_plots(spec, r, out);
    } catch (const std::exception& e) {
      plot_error = printable_line(e.what());
    }
  }
  if (a.json) {
    json files = json::array();
    for (const auto& f : r.files)
      files.push_back(f.string());
    for (const auto& f : figures)
      files.push_back(f.string());
    std::cout << dump_for_output(
                     {{"study", a.file},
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
                      {"summary", r.interrupted ? json(nullptr) : summary_json(spec, r)}})
              << "\n";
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
    return fail(e.what(), kBadInput);
  } catch (const RunError& e) {
    return fail(std::string("blockflow: ") + e.what(), kRunFailed);
  } catch (const std::exception& e) {  // not blockflow's own: its text is not checked
    return fail("blockflow: " + printable_line(e.what()), kRunFailed);
  }
}

}  // namespace blockflow::cli
