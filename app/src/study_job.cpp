// A study's run for every front end (study_job.hpp): read and checked on every rank, readied
// by rank 0 (gnuplot for its figures, the folder's lock), run, figures drawn, summary made.
#include "blockflow/app/study_job.hpp"

#include <exception>
#include <optional>

#include "blockflow/app/plots.hpp"
#include "blockflow/text.hpp"

namespace blockflow::app {
namespace {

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

/// The study of `r`, read and checked; `out` is the output folder that rank 0 checks as a
/// graph's run checks its own ("" on the other ranks).
study::StudySpec read_study(const StudyRequest& r, const Registry& registry,
                            const std::filesystem::path& out) {
  const study::StudyOptions checks{.out_dir = out,
                                   .max_buffer_bytes = max_buffer_bytes(r.buffer_mb),
                                   .allow_outside_paths = r.allow_outside,
                                   .stop = r.stop};
  return r.text.empty() ? study::load_study(r.file, registry, checks)
                        : study::parse_study(r.text, r.file, registry, checks);
}

/// What rank 0 checks before the study runs: gnuplot for its figures, then the folder's lock.
std::unique_ptr<OutputLock> ready(const StudyRequest& r, const study::StudySpec& spec,
                                  const std::filesystem::path& out) {
  if (r.plots && !spec.plots.empty() && find_gnuplot().empty())
    throw RunError("the study draws " + std::to_string(spec.plots.size()) + " figures, but " +
                   why_no_gnuplot());
  return std::make_unique<OutputLock>(out);
}

}  // namespace

StudyJob::StudyJob(StudyRequest request, const Registry& registry, study::Distribution* mpi)
    : request_(std::move(request)),
      registry_(registry),
      mpi_(mpi),
      out_(request_.out.empty() ? default_output_dir(request_.file)
                                : std::filesystem::path(request_.out)) {
  const bool root = writes();
  // Every rank reads the study, and rank 0 checks and readies the output folder. Where any of
  // them cannot, the lowest such rank says why, the others end without a word.
  std::exception_ptr error;
  std::string identity;
  try {
    // Rank 0 checks what the study writes as a graph's run checks its output folder.
    spec_ = std::make_unique<study::StudySpec>(
        read_study(request_, registry, root ? out_ : std::filesystem::path()));
    if (mpi_) identity = study::study_identity(*spec_, registry).dump();
  } catch (const study::CheckInterrupted&) {
    if (!mpi_) throw;  // asked to stop: nothing is wrong, nothing written
    error = std::current_exception();
  } catch (...) {
    error = std::current_exception();
  }
  if (mpi_) {
    // Every rank must have read the same study, graph and plugins: a stale copy on one node
    // would mix the results of two studies.
    const std::string first = mpi_->broadcast(identity);
    if (!error && !root && !first.empty()) try {
        study::check_same_study(*spec_, json::parse(first), json::parse(identity),
                                "the study that rank 0 read",
                                "every rank must read the same study, graph and plugins");
      } catch (...) {
        error = std::current_exception();
      }
  }
  try {
    if (!error && root) lock_ = ready(request_, *spec_, out_);  // the other ranks only run
  } catch (...) {
    error = std::current_exception();
  }
  if (mpi_)
    if (const int first = mpi_->first_failed(error != nullptr); first >= 0 && first != mpi_->rank())
      throw FailedOnAnotherRank{};  // that rank reports, and its abort ends this one
  if (error) std::rethrow_exception(error);
}

StudyJob::~StudyJob() = default;

StudyOutcome StudyJob::run(std::function<void(const study::Progress&)> progress) {
  StudyOutcome o;
  o.result = study::run_study(*spec_, registry_,
                              {.jobs = request_.jobs,
                               .out_dir = out_,
                               .max_buffer_bytes = max_buffer_bytes(request_.buffer_mb),
                               .allow_outside_paths = request_.allow_outside,
                               .resume = request_.resume,
                               .stop = request_.stop,
                               .progress = std::move(progress),
                               .distribution = mpi_});
  const study::StudyResult& r = o.result;
  if (writes() && request_.plots && !r.interrupted && !r.complete_before && !spec_->plots.empty())
    try {
      o.figures = render_study_plots(*spec_, r, out_);
    } catch (const std::exception& e) {
      o.plot_error = printable_line(e.what());
    }
  return o;
}

json StudyJob::outcome_json(const StudyOutcome& o) const {
  const study::StudySpec& spec = *spec_;
  const study::StudyResult& r = o.result;
  if (r.complete_before)
    return {{"study", request_.file}, {"status", "complete before"}, {"runs", r.done}, {"done", 0},
            {"failed", r.failed},     {"out", out_.string()}};
  json files = json::array();
  for (const auto& f : r.files)
    files.push_back(f.string());
  for (const auto& f : o.figures)
    files.push_back(f.string());
  json j = {{"study", request_.file},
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
  if (!o.plot_error.empty()) {
    j["status"] = "plot_failed";
    j["error"] = o.plot_error;
  }
  return j;
}

}  // namespace blockflow::app
