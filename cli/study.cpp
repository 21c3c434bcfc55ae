// `blockflow study STUDY`: the study's runs through the application layer (app::StudyJob), on a
// pool of threads, and under mpirun (or srun) over several ranks; rank 0 writes and prints.
#include <cstdio>
#include <iostream>

#include "commands.hpp"

namespace blockflow::cli {
namespace {

/// What rank 0 prints of a study's outcome, and the exit status.
int report(const StudyArgs& a, const app::StudyJob& job, const app::StudyOutcome& o) {
  const study::StudySpec& spec = job.spec();
  const study::StudyResult& r = o.result;
  const std::string& file = a.request.file;
  const std::string out = job.out_dir().string();
  if (a.json) {
    json j = job.outcome_json(o);
    if (j.contains("error")) j["error"] = cli_text(j["error"]);
    std::cout << app::dump_for_output(j) << "\n";
  } else if (r.complete_before) {
    if (!a.quiet)
      std::cout << file << ": the study in " << out << " is complete (" << r.done << " runs, "
                << r.failed << " failed): nothing to resume\n";
  } else if (!a.quiet) {
    if (spec.minimize)
      std::cout << file << ": minimised " << spec.minimize->metric << " over " << spec.minimize->key
                << " at " << spec.points() << " points in " << r.done << " runs ("
                << spec.replicates << " a value) in " << r.seconds << " s, " << r.failed
                << " failed";
    else
      std::cout << file << ": " << r.done << " of " << spec.runs() << " runs (" << spec.points()
                << " points x " << spec.replicates << ") in " << r.seconds << " s, " << r.failed
                << " failed";
    std::cout << (r.resumed ? ", " + std::to_string(r.resumed) + " kept from before" : "") << "\n";
    for (const auto& f : r.files)
      std::cout << "wrote " << f.string() << "\n";
    for (const auto& f : o.figures)
      std::cout << "wrote " << f.string() << "\n";
  }
  if (r.complete_before) return 0;
  if (!o.plot_error.empty()) {
    std::cerr << "blockflow: " << cli_text(o.plot_error) << "\n";
    return kExitRunFailed;
  }
  if (r.interrupted) {
    std::cerr << "blockflow: study interrupted after " << r.done << " runs; they are in "
              << (job.out_dir() / "runs.csv.partial").string()
              << " (--resume goes on from there)\n";
    return kExitRunFailed;
  }
  if (r.failed) {
    if (r.first_failure)
      std::cerr << "blockflow: run " << r.first_failure->run << " " << r.first_failure->status
                << ": " << r.first_failure->error << "\n";
    std::cerr << "blockflow: " << r.failed << " of " << r.done
              << " runs failed (study.json lists them)\n";
    return kExitRunFailed;
  }
  return 0;
}

}  // namespace

int study_command(StudyArgs args, const Registry& registry, int& argc, char**& argv) {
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
    args.request.stop = &stop_on_signals();
    app::StudyJob job(args.request, registry, mpi.get());
    const bool bar = job.writes() && !args.quiet && !args.json && stderr_is_terminal();
    const app::StudyOutcome o =
        job.run(bar ? std::function<void(const study::Progress&)>(print_study_progress) : nullptr);
    if (!job.writes()) return 0;  // rank 0 reports
    if (bar) std::fputs("\r\033[K", stderr);
    return report(args, job, o);
  } catch (const app::FailedOnAnotherRank&) {
    return kExitRunFailed;  // that rank reports, and its abort ends this one
  } catch (const study::CheckInterrupted&) {
    std::cerr << "blockflow: study interrupted while it was being checked; nothing was run\n";
    return kExitRunFailed;
  } catch (const std::exception& e) {
    return fail(error_line(e), exit_status(e));
  }
}

}  // namespace blockflow::cli
