// Running a study (blockflow/study.hpp's run_study): a study found complete before is left as
// it is (--resume); otherwise this process's part of it runs (StudyProcess), and rank 0, or the
// process alone, writes minimize.csv and study.json once every run is done.
#include <chrono>
#include <filesystem>
#include <optional>

#include "blockflow/study.hpp"
#include "resume.hpp"
#include "study_files.hpp"
#include "study_process.hpp"
#include "study_report.hpp"
#include "tuning.hpp"

namespace blockflow::study {

namespace fs = std::filesystem;

StudyResult run_study(const StudySpec& s, const Registry& registry, const StudyOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const bool worker = o.distribution && o.distribution->rank() != 0;
  json identity;
  if (!worker) {
    fs::create_directories(o.out_dir);
    identity = study_identity(s, registry);
    // No runs.csv.partial beside a runs.csv: the study completed, and is not made again.
    if (o.resume)
      if (std::optional<StudyResult> done = completed_before(s, o, identity)) {
        if (o.distribution && o.distribution->ranks() > 1) {  // the other ranks ask for work
          int finished = 0;
          o.distribution->serve([&](int, const std::string& message) {
            if (json::parse(message).contains("want"))
              return std::pair{json{{"task", nullptr}, {"earlier", json::array()}}.dump(), true};
            return std::pair{std::string("{}"), ++finished < o.distribution->ranks() - 1};
          });
        }
        return *done;
      }
  }
  StudyProcess process(s, registry, o);
  StudyResult result = process.run(t0, identity);
  if (worker) return result;  // rank 0 writes the files
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (result.interrupted) return result;  // runs.csv.partial keeps every finished run

  const json minimize =
      s.minimize ? write_minimize(s, result.minima, o.out_dir, result.files) : json(nullptr);
  result.files.push_back(write_report(s, o, result, identity, minimize, process.failures(),
                                      process.run_seconds(), process.jobs()));
  // Every file is in place: only now do the finished runs' log and its record go.
  fs::remove(o.out_dir / kPartial);
  fs::remove(o.out_dir / kPartialRecord);
  return result;
}

}  // namespace blockflow::study
