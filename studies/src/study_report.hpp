// The report of a completed study: study.json, and the lines of its plots.
#pragma once

#include <cstddef>
#include <filesystem>
#include <vector>

#include "blockflow/study.hpp"

namespace blockflow::study {

/// Writes study.json into options.out_dir and returns its path: the study, its identity, the
/// counts of `result`, `minimize` (write_minimize's, or null), the failed runs and each run's
/// seconds in run order, and the threads and ranks it ran on. @throws RunError.
std::filesystem::path write_report(const StudySpec& study, const StudyOptions& options,
                                   const StudyResult& result, const json& identity,
                                   const json& minimize, const json& failures,
                                   const std::vector<double>& seconds, std::size_t jobs);

}  // namespace blockflow::study
