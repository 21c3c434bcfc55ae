// The results of a study in run order (ordered_results.hpp).
#include "ordered_results.hpp"

#include <algorithm>
#include <cmath>

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;

/// Adds replicate `r` to `p`, the summary of its point (with minimize, of one value tried at a
/// point) as it grows: its moments per metric, over the runs that completed with a finite value.
void add_replicate(PointSummary& p, std::vector<Moments>& moments, const RunResult& r,
                   std::size_t metrics) {
  if (moments.empty()) {
    p = PointSummary{.point = r.point, .over = r.over};
    moments.assign(metrics, Moments{});
  }
  if (r.status != "ok") return;
  ++p.n;
  for (std::size_t m = 0; m < moments.size(); ++m)
    if (std::isfinite(r.metrics[m])) moments[m].add(r.metrics[m]);
}

}  // namespace

OrderedResults::OrderedResults(const StudySpec& s, const RowSchema& rows)
    : study_(s), rows_(rows), index_(s), minima_(s.minimize ? s.points() : 0) {}

void OrderedResults::open(const fs::path& out_dir) {
  // Not runs.csv.partial: that is the log of the runs as they finished (RowLog).
  sorted_ = OutputFile(out_dir / "runs.csv", {.partial = out_dir / "runs.csv.sorted.partial"});
  sorted_.write(rows_.header());
  summary_ = OutputFile(out_dir / "summary.csv");
  summary_.write(rows_.summary_header());
}

void OrderedResults::add(RunResult r) {
  pending_[index_.task_of(r.run)].push_back(std::move(r));
}

void OrderedResults::add_minimum(const MinimizeResult& m) {
  minima_[m.point] = m;
}

void OrderedResults::write_done() {
  while (!pending_.empty() && pending_.begin()->first == next_ &&
         (!study_.minimize || minima_[next_])) {
    std::vector<RunResult> runs = std::move(pending_.begin()->second);
    pending_.erase(pending_.begin());
    std::sort(runs.begin(), runs.end(),
              [](const RunResult& a, const RunResult& b) { return a.run < b.run; });
    for (RunResult& r : runs) {
      sorted_.write(rows_.row(r));
      seconds_.push_back(r.seconds);
      if (r.status != "ok")
        failures_.push_back({{"run", r.run}, {"status", r.status}, {"error", r.error}});
      add_replicate(point_, moments_, r, study_.metric_columns.size());
      if (++in_point_ == index_.replicates()) {  // a point's replicates (or a value tried)
        for (const Moments& m : moments_)
          point_.metrics.push_back(m.statistics());
        summary_.write(rows_.summary_row(point_));
        points_.push_back(std::move(point_));
        moments_.clear();
        in_point_ = 0;
      }
    }
    ++next_;
  }
}

std::vector<fs::path> OrderedResults::finish(bool complete) {
  if (!complete) {  // runs.csv.partial keeps every finished run; these go
    sorted_.discard();
    summary_.discard();
    return {};
  }
  // runs.csv goes beside the log of the runs as they finished, which stays until study.json
  // is written too (run_study).
  return {sorted_.commit(), summary_.commit()};
}

std::vector<MinimizeResult> OrderedResults::minima() const {
  std::vector<MinimizeResult> out;
  for (const auto& m : minima_)
    out.push_back(*m);
  return out;
}

}  // namespace blockflow::study
