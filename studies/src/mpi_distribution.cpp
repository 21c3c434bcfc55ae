// The distribution of a study over MPI ranks (blockflow/study.hpp's Distribution), with Debian's
// OpenMPI: JSON messages over MPI_COMM_WORLD, rank 0 serving the others. Built when CMake finds
// MPI; otherwise mpi_distribution() says how to get it.
#include <chrono>
#include <cstdlib>
#include <mutex>
#include <string>
#include <thread>

#include "blockflow/study.hpp"

#ifdef BLOCKFLOW_HAVE_MPI
#include <mpi.h>
#endif

namespace blockflow::study {

bool launched_by_mpi() {
  // What OpenMPI's mpirun, MPICH's Hydra (PMI) and Slurm's srun set in each rank's environment.
  for (const char* size : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"})
    if (const char* v = std::getenv(size); v && std::atoi(v) > 1) return true;
  const char* step = std::getenv("SLURM_STEP_ID");  // srun, not the batch script's own shell
  const char* tasks = std::getenv("SLURM_STEP_NUM_TASKS");
  return step && tasks && std::atoi(tasks) > 1;
}

#ifdef BLOCKFLOW_HAVE_MPI
namespace {

constexpr int kTag = 7;

void check(int code, const char* what) {
  if (code == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int n = 0;
  MPI_Error_string(code, text, &n);
  throw RunError(std::string("MPI: ") + what + " failed: " + std::string(text, n));
}

/// The next message for this rank from `from` (MPI_ANY_SOURCE: from anyone), and its sender.
/// Polls with short sleeps instead of a blocking receive, which OpenMPI makes a busy wait that
/// would take a core from the runs.
std::pair<std::string, int> receive(int from) {
  MPI_Status status;
  for (int idle = 0;; ++idle) {
    int ready = 0;
    check(MPI_Iprobe(from, kTag, MPI_COMM_WORLD, &ready, &status), "MPI_Iprobe");
    if (ready) break;
    // Replies come in microseconds; a rank waiting for work waits for a run.
    std::this_thread::sleep_for(std::chrono::microseconds(idle < 100 ? 20 : 500));
  }
  int count = 0;
  MPI_Get_count(&status, MPI_CHAR, &count);
  std::string message(static_cast<std::size_t>(count), '\0');
  check(MPI_Recv(message.data(), count, MPI_CHAR, status.MPI_SOURCE, kTag, MPI_COMM_WORLD,
                 MPI_STATUS_IGNORE),
        "MPI_Recv");
  return {std::move(message), status.MPI_SOURCE};
}

void send(const std::string& message, int to) {
  if (message.size() > static_cast<std::size_t>(INT32_MAX))
    throw RunError("MPI: a message of " + std::to_string(message.size()) + " bytes is too long");
  check(MPI_Send(message.data(), static_cast<int>(message.size()), MPI_CHAR, to, kTag,
                 MPI_COMM_WORLD),
        "MPI_Send");
}

class MpiDistribution final : public Distribution {
 public:
  MpiDistribution(int rank, int ranks) : rank_(rank), ranks_(ranks) {}
  ~MpiDistribution() override { MPI_Finalize(); }
  int rank() const override { return rank_; }
  int ranks() const override { return ranks_; }
  void serve(const Handler& handler) override {
    for (bool more = true; more;) {
      auto [message, from] = receive(MPI_ANY_SOURCE);
      std::string reply;
      std::tie(reply, more) = handler(from, message);
      send(reply, from);
    }
  }
  std::string ask(const std::string& message) override {
    // One question at a time from this rank, so the reply that comes is this thread's.
    const std::lock_guard lock(mutex_);
    send(message, 0);
    return receive(0).first;
  }
  std::string broadcast(const std::string& text) override {
    unsigned long long size = text.size();
    check(MPI_Bcast(&size, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD), "MPI_Bcast");
    if (size > static_cast<unsigned long long>(INT32_MAX))
      throw RunError("MPI: a broadcast of " + std::to_string(size) + " bytes is too long");
    std::string out = rank_ == 0 ? text : std::string(static_cast<std::size_t>(size), '\0');
    check(MPI_Bcast(out.data(), static_cast<int>(size), MPI_CHAR, 0, MPI_COMM_WORLD), "MPI_Bcast");
    return out;
  }
  int first_failed(bool failed) override {
    int mine = failed ? rank_ : ranks_, lowest = ranks_;
    check(MPI_Allreduce(&mine, &lowest, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD), "MPI_Allreduce");
    return lowest == ranks_ ? -1 : lowest;
  }
  [[noreturn]] void abort(int code) override {
    MPI_Abort(MPI_COMM_WORLD, code);
    std::_Exit(code);  // MPI_Abort does not return; should it, this process still ends
  }

 private:
  int rank_, ranks_;
  std::mutex mutex_;
};

}  // namespace

std::unique_ptr<Distribution> mpi_distribution(int* argc, char*** argv) {
  int provided = 0;
  check(MPI_Init_thread(argc, argv, MPI_THREAD_SERIALIZED, &provided), "MPI_Init_thread");
  int rank = 0, ranks = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &ranks);
  if (provided < MPI_THREAD_SERIALIZED) {
    MPI_Finalize();
    throw RunError(
        "MPI: this MPI library cannot be called from several threads "
        "(MPI_THREAD_SERIALIZED)");
  }
  auto d = std::make_unique<MpiDistribution>(rank, ranks);
  if (ranks == 1) return nullptr;  // a single rank: the study runs as without MPI
  return d;
}
#else
std::unique_ptr<Distribution> mpi_distribution(int*, char***) {
  throw Error(
      "this blockflow was built without MPI: install libopenmpi-dev and openmpi-bin "
      "(scripts/setup-deps) and build again");
}
#endif

}  // namespace blockflow::study
