// Tuning: the 1-D searches of a tuning study's points (Brent's method, or golden sections on the
// integers), and minimize.csv, what they found.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <vector>

#include "blockflow/study.hpp"

namespace blockflow::study {

/// What a search at one point found: the best value it tried, the metric's mean there, and
/// whether it met its tolerance within max_evaluations.
struct Found {
  double argmin = 0, minimum = 0;
  bool converged = true;
};

/// Brent's method (boost/math/tools/minima.hpp) over the key's interval, or that of its log10,
/// at most max_evaluations values of `mean`, each within [lo, hi].
Found brent_search(const Minimize& z, const std::function<double(double)>& mean);

/// The search over an integer key: golden-section search on the integers of [lo, hi] (on log10
/// of them for "log"), each integer tried once, until the bracket holds four integers or is
/// within tol of the interval, then a scan of the bracket's integers near the best one. At most
/// max_evaluations values of `mean`.
Found integer_search(const Minimize& z, const std::function<double(std::int64_t)>& mean);

/// Writes minimize.csv into `out_dir` (its path added to `files`): a row a point, its keys and
/// what its search found. Returns study.json's "minimize": the search and its points.
/// @pre study.minimize.
json write_minimize(const StudySpec& study, const std::vector<MinimizeResult>& minima,
                    const std::filesystem::path& out_dir,
                    std::vector<std::filesystem::path>& files);

}  // namespace blockflow::study
