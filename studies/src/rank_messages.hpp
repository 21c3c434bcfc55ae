// The results in the messages between the ranks of a distributed study (JSON): what a row of
// runs.csv holds, exactly, so that rank 0 writes the same row as the rank that made the run.
#pragma once

#include "blockflow/study.hpp"

namespace blockflow::study {

/// A result as the messages between ranks carry it: what a row of runs.csv holds, exactly (the
/// numbers as JSON numbers, which read back to the same doubles; those that JSON has no number
/// for as text), and the run's time.
json result_json(const RunResult& r);
/// The result that result_json made. @throws json::exception for a message of another shape.
RunResult result_from_json(const json& j);

}  // namespace blockflow::study
