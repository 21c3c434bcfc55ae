// Where the threads of a study take their tasks (a run of a grid study, a point of a tuning
// study): in this process (alone, or rank 0 of a distribution, which hands tasks out to the other
// ranks too), or from rank 0 over the Distribution (the other ranks, which send their results
// back the same way).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <mutex>
#include <optional>

#include "blockflow/study.hpp"
#include "resume.hpp"

namespace blockflow::study {

class TaskSource {
 public:
  virtual ~TaskSource() = default;
  /// The next task for a thread of this process, or nullopt when none is left or the study
  /// stops.
  virtual std::optional<std::size_t> next() = 0;
};

/// The tasks 0, 1, ... in order. Memory stays flat: no task is handed out further than `window`
/// ahead of the first one whose results are not written yet (a thread descheduled in the middle
/// of a run would otherwise let the others pile up results behind it).
class LocalTasks final : public TaskSource {
 public:
  /// `stopped`: the study's own stop; `stop`: the caller's (a signal), polled, or nullptr.
  LocalTasks(std::size_t tasks, std::size_t window, const std::atomic<bool>& stopped,
             const std::atomic<bool>* stop)
      : tasks_(tasks), window_(window), stopped_(stopped), stop_(stop) {}

  /// Waits while the window is full.
  std::optional<std::size_t> next() override;
  /// next() for another rank, from rank 0's serving thread, which must not wait: nullopt and
  /// `retry` when the window is full.
  std::optional<std::size_t> next_for_rank(bool& retry);
  /// The results of the tasks before `task` are written: the window moves on.
  void written_up_to(std::size_t task);
  /// The study stops: the threads that wait for room are woken.
  void wake();

 private:
  bool stopping() const { return stopped_ || (stop_ && stop_->load()); }

  const std::size_t tasks_, window_;
  const std::atomic<bool>& stopped_;
  const std::atomic<bool>* stop_;
  std::mutex mutex_;              // guards what follows
  std::size_t next_ = 0;          // the next task to hand out
  std::size_t written_ = 0;       // the first task whose results are not written
  std::condition_variable room_;  // the window has room again, or the study stops
};

/// The tasks that rank 0 hands out, for another rank of a distribution, with the rows of their
/// runs that --resume may keep (into `earlier`); and the way back for this rank's results.
class RankTasks final : public TaskSource {
 public:
  RankTasks(Distribution& distribution, EarlierRows& earlier, const std::atomic<bool>& stopped)
      : distribution_(distribution), earlier_(earlier), stopped_(stopped) {}

  /// Asks rank 0, again shortly while its window is full.
  std::optional<std::size_t> next() override;
  /// Sends a result to rank 0: whether the study goes on.
  bool send_result(const RunResult& r, bool reused);
  /// Sends what a point's search found to rank 0.
  void send_minimum(const MinimizeResult& m);
  /// Tells rank 0 that this rank's threads are done.
  void send_finished();

 private:
  Distribution& distribution_;
  EarlierRows& earlier_;
  const std::atomic<bool>& stopped_;
};

/// A MinimizeResult as send_minimum sends it, read back on rank 0.
MinimizeResult minimum_from_json(const json& z);

}  // namespace blockflow::study
