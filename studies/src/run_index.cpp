// Where a run is in a study (run_index.hpp).
#include "run_index.hpp"

namespace blockflow::study {

RunIndex::RunIndex(std::size_t points, std::size_t replicates, std::size_t evaluations)
    : points_(points),
      replicates_(replicates),
      evaluations_(evaluations ? evaluations : 1),
      tuning_(evaluations > 0) {}

RunIndex::RunIndex(const StudySpec& study)
    : RunIndex(study.points(), static_cast<std::size_t>(study.replicates),
               study.minimize ? study.minimize->max_evaluations : 0) {}

std::size_t StudySpec::runs() const {
  return RunIndex(*this).runs();
}

}  // namespace blockflow::study
