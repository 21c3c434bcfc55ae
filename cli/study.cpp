// `blockflow study STUDY`: a study's runs on a pool of threads, and under mpirun (or srun) over
// several ranks, rank 0 handing out the work and writing the files (studies/, blockflow/study.hpp).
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

int run(const StudyArgs& a, const Registry& registry, study::Distribution* mpi) {
  const bool root = !mpi || mpi->rank() == 0;
  // Every rank reads the study, and rank 0 readies the output folder. Where any of them cannot,
  // the lowest such rank says why (study_command), the others end without a word.
  std::optional<study::StudySpec> read;
  std::filesystem::path out;
  std::optional<OutputLock> lock;
  std::exception_ptr error;
  try {
    read.emplace(study::load_study(a.file, registry));
    out = a.out.empty() ? "out/" + read->name : a.out;
    if (root) {  // the other ranks only run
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
  const double bytes = a.buffer_mb * 1048576.0;
  const study::StudyResult r = study::run_study(
      spec, registry,
      {.jobs = a.jobs,
       .out_dir = out,
       .max_buffer_bytes = bytes < 0x1p64 ? static_cast<std::size_t>(bytes) : SIZE_MAX,
       .resume = a.resume,
       .stop = &stop,
       .progress =
           bar ? std::function<void(const study::Progress&)>(print_study_progress) : nullptr,
       .distribution = mpi});
  if (!root) return 0;  // rank 0 reports
  if (bar) std::fputs("\r\033[K", stderr);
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
    std::cout << dump_for_output({{"study", a.file},
                                  {"status", r.interrupted ? "interrupted"
                                             : r.failed    ? "failed"
                                                           : "completed"},
                                  {"runs", spec.runs()},
                                  {"done", r.done},
                                  {"failed", r.failed},
                                  {"seconds", r.seconds},
                                  {"files", files}})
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
