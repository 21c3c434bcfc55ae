// Where the replicates of a tuning study are scheduled: each value a point's search tries is a
// batch of runs, one a replicate, run by the search's own thread and by every thread of the
// process that has no task of its own, so that a study of fewer points than threads still takes
// every core.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <vector>

#include "run_maker.hpp"

namespace blockflow::study {

class ReplicatePool {
 public:
  /// How a run of a batch is made (or kept from before) and recorded: false when the study
  /// stopped it.
  using RunFn = std::function<bool(const Plan& plan, RunResult& r)>;

  /// `stopped`: true once the study stops; polled by the threads that wait for a batch.
  ReplicatePool(RunFn run, const std::atomic<bool>& stopped)
      : run_(std::move(run)), stopped_(stopped) {}

  /// Runs `plans`, with whichever threads are free, and waits until each of them is done: their
  /// results in the order of `plans`, and whether none was stopped.
  std::pair<std::vector<RunResult>, bool> run_batch(std::vector<Plan> plans);

  /// A thread that has a task: runs one run of some batch; false when no batch has a run left
  /// to hand out.
  bool help_once();

  /// A search is under way (from before its task is asked for, so that no thread takes the lack
  /// of searches for the end while another one is asking) / is over, or its task never came.
  void begin_search();
  void end_search();

  /// A thread without a task of its own: waits a while for a batch to help with; false once no
  /// search is under way (nothing more will come) or the study stops.
  bool wait_for_batch();

 private:
  struct Batch {
    std::vector<Plan> plans;
    std::vector<RunResult> results;
    std::size_t next = 0, finished = 0;  // handed out, done (under mutex_)
    bool complete = true;                // no run of it was stopped
  };

  /// Under the lock: the next run of `b` to hand out; the batch leaves batches_ with its last.
  std::size_t claim(Batch& b);
  /// Runs run `i` of batch `b`, which the caller claimed.
  void run_claimed(Batch& b, std::size_t i);

  const RunFn run_;
  const std::atomic<bool>& stopped_;
  std::mutex mutex_;                    // guards what follows
  std::deque<Batch*> batches_;          // the batches with runs not yet handed out
  std::size_t searches_ = 0;            // searches under way
  std::condition_variable batch_done_;  // a batch's last run is done
  std::condition_variable batch_work_;  // a batch came, or a search ended
};

}  // namespace blockflow::study
