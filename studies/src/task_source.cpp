// Where the threads of a study take their tasks (task_source.hpp).
#include "task_source.hpp"

#include <chrono>
#include <thread>

#include "rank_messages.hpp"

namespace blockflow::study {

std::optional<std::size_t> LocalTasks::next() {
  std::unique_lock lock(mutex_);
  while (!(stopped_ || next_ < written_ + window_ || next_ >= tasks_ || (stop_ && stop_->load())))
    room_.wait_for(lock, std::chrono::milliseconds(50));  // a signal's stop is polled too
  if (stopping()) return std::nullopt;
  if (next_ >= tasks_) return std::nullopt;
  return next_++;
}

std::optional<std::size_t> LocalTasks::next_for_rank(bool& retry) {
  const std::lock_guard lock(mutex_);
  retry = false;
  if (stopping() || next_ >= tasks_) return std::nullopt;
  if (next_ >= written_ + window_) {
    retry = true;
    return std::nullopt;
  }
  return next_++;
}

void LocalTasks::written_up_to(std::size_t task) {
  {
    const std::lock_guard lock(mutex_);
    written_ = task;
  }
  room_.notify_all();
}

void LocalTasks::wake() {
  // Under the lock, so that no thread between its check and its wait misses it.
  { const std::lock_guard lock(mutex_); }
  room_.notify_all();
}

std::optional<std::size_t> RankTasks::next() {
  json reply;
  for (;;) {  // rank 0's window of unwritten tasks may be full: ask again shortly
    reply = json::parse(distribution_.ask(json{{"want", true}}.dump()));
    if (!reply.value("retry", false) || stopped_) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  if (reply.at("task").is_null()) return std::nullopt;
  for (const json& line : reply.at("earlier"))
    earlier_.add(line.get<std::string>());
  return reply.at("task").get<std::size_t>();
}

bool RankTasks::send_result(const RunResult& r, bool reused) {
  const json reply =
      json::parse(distribution_.ask(json{{"result", result_json(r)}, {"reused", reused}}.dump()));
  return reply.at("go").get<bool>();
}

void RankTasks::send_minimum(const MinimizeResult& m) {
  distribution_.ask(json{{"minimum",
                          {{"point", m.point},
                           {"argmin", m.argmin},
                           {"minimum", m.minimum},
                           {"evaluations", m.evaluations},
                           {"converged", m.converged}}}}
                        .dump());
}

void RankTasks::send_finished() {
  distribution_.ask(json{{"finished", true}}.dump());
}

MinimizeResult minimum_from_json(const json& z) {
  return {.point = z.at("point"),
          .argmin = z.at("argmin").is_number() ? z.at("argmin").get<double>() : kRunNaN,
          .minimum = z.at("minimum").is_number() ? z.at("minimum").get<double>() : kRunNaN,
          .evaluations = z.at("evaluations"),
          .converged = z.at("converged")};
}

}  // namespace blockflow::study
