// One run of a study from its plan: the run graph with the point's values, the value a search
// tries and the run's seeds set, built into its own Diagram and run.
#pragma once

#include <cstddef>
#include <string>
#include <unordered_map>

#include "blockflow/study.hpp"
#include "graph_keys.hpp"
#include "run_index.hpp"

namespace blockflow::study {

/// What one run is: its number, its point and replicate, and with minimize the value tried.
struct Plan {
  std::size_t run = 0, point = 0, replicate = 0;
  json over;
};

class RunMaker {
 public:
  RunMaker(const StudySpec& study, const Registry& registry, const StudyOptions& options);

  /// Makes the run of `plan` into `r`; false when the study was stopped while it ran (then `r`
  /// is no result). A run that fails is a result: its status and error say why.
  bool make(const Plan& plan, RunResult& r) const;

 private:
  const StudySpec& study_;
  const Registry& registry_;
  const StudyOptions& options_;
  const RunIndex index_;
  GraphSpec graph_;  // the run graph, before the run's keys are set
  // The varied keys in the order of StudySpec::point, then the key minimised over, then the
  // seed keys.
  GraphKeys keys_;
  std::unordered_map<std::string, std::size_t> metric_index_;  // metric column -> its place
};

}  // namespace blockflow::study
