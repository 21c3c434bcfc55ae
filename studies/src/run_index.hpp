// Where a run is in a study, in one place: its number <-> its point, its evaluation (the value a
// tuning search tries, 0 in a grid study), its replicate, and the run whose seeds it takes.
//
// Run (point evaluations + evaluation) replicates + replicate is replicate `replicate` of
// evaluation `evaluation` at point `point`; a grid study has one evaluation a point. A task is
// what one thread takes at a time: a run of a grid study, a point (its whole search) of a
// tuning study.
#pragma once

#include <cstddef>
#include <utility>

#include "blockflow/study.hpp"

namespace blockflow::study {

class RunIndex {
 public:
  /// What a run number stands for.
  struct Place {
    std::size_t point = 0, evaluation = 0, replicate = 0;
    bool operator==(const Place&) const = default;
  };

  /// `evaluations`: a tuning study's max_evaluations, 0 for a grid study.
  RunIndex(std::size_t points, std::size_t replicates, std::size_t evaluations);
  explicit RunIndex(const StudySpec& study);

  std::size_t points() const { return points_; }
  std::size_t replicates() const { return replicates_; }
  bool tuning() const { return tuning_; }

  /// Every run number the study may use: with tuning, as if every search used max_evaluations.
  std::size_t runs() const { return points_ * evaluations_ * replicates_; }
  /// The tasks: the runs of a grid study, the points of a tuning study.
  std::size_t tasks() const { return tuning_ ? points_ : runs(); }
  /// The runs a study's progress counts toward: with tuning, one evaluation's replicates a
  /// point (how long a search goes is not known before it ends).
  std::size_t progress_total() const { return points_ * replicates_; }

  std::size_t run(const Place& p) const {
    return (p.point * evaluations_ + p.evaluation) * replicates_ + p.replicate;
  }
  Place place(std::size_t run) const {
    const std::size_t evaluation = run / replicates_;
    return {.point = evaluation / evaluations_,
            .evaluation = evaluation % evaluations_,
            .replicate = run % replicates_};
  }

  /// The run number that gives a run its seeds (StudySpec::run_seed): the same for every value
  /// a search tries at its point and replicate (common random numbers: the values are compared
  /// on the same noise), and the run's own number in a grid study.
  std::size_t seed_run(std::size_t point, std::size_t replicate) const {
    return point * replicates_ + replicate;
  }

  /// The task that run `run` belongs to.
  std::size_t task_of(std::size_t run) const {
    return tuning_ ? run / (evaluations_ * replicates_) : run;
  }
  /// The runs of task `task`: [first, last) of run numbers.
  std::pair<std::size_t, std::size_t> runs_of(std::size_t task) const {
    const std::size_t per = tuning_ ? evaluations_ * replicates_ : 1;
    return {task * per, (task + 1) * per};
  }

 private:
  std::size_t points_, replicates_, evaluations_;
  bool tuning_;
};

}  // namespace blockflow::study
