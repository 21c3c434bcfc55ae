// Where the replicates of a tuning study are scheduled (replicate_pool.hpp).
#include "replicate_pool.hpp"

#include <chrono>

namespace blockflow::study {

std::pair<std::vector<RunResult>, bool> ReplicatePool::run_batch(std::vector<Plan> plans) {
  Batch b{.plans = std::move(plans)};
  b.results.resize(b.plans.size());
  {
    const std::lock_guard lock(mutex_);
    batches_.push_back(&b);
  }
  batch_work_.notify_all();
  std::unique_lock lock(mutex_);
  while (b.next < b.plans.size()) {
    const std::size_t i = claim(b);
    lock.unlock();
    run_claimed(b, i);
    lock.lock();
  }
  batch_done_.wait(lock, [&] { return b.finished == b.plans.size(); });
  return {std::move(b.results), b.complete};
}

bool ReplicatePool::help_once() {
  std::unique_lock lock(mutex_);
  if (batches_.empty()) return false;
  Batch& b = *batches_.front();
  const std::size_t i = claim(b);
  lock.unlock();
  run_claimed(b, i);
  return true;
}

void ReplicatePool::begin_search() {
  const std::lock_guard lock(mutex_);
  ++searches_;
}

void ReplicatePool::end_search() {
  {
    const std::lock_guard lock(mutex_);
    --searches_;
  }
  batch_work_.notify_all();  // the threads that wait for batches: maybe none will come
}

bool ReplicatePool::wait_for_batch() {
  std::unique_lock lock(mutex_);
  batch_work_.wait_for(lock, std::chrono::milliseconds(50),
                       [&] { return !batches_.empty() || searches_ == 0 || stopped_; });
  return !stopped_ && (!batches_.empty() || searches_ > 0);
}

std::size_t ReplicatePool::claim(Batch& b) {
  const std::size_t i = b.next++;
  if (b.next == b.plans.size()) std::erase(batches_, &b);
  return i;
}

void ReplicatePool::run_claimed(Batch& b, std::size_t i) {
  const bool ok = run_(b.plans[i], b.results[i]);
  const std::lock_guard lock(mutex_);
  b.complete = b.complete && ok;
  if (++b.finished == b.plans.size()) batch_done_.notify_all();
}

}  // namespace blockflow::study
