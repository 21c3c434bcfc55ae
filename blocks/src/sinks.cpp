// Sinks: csv_sink streams rows to a file, memory_sink keeps them for the C++ API. Both record
// every `every`-th major step of the inputs named in `inputs`.
#include <algorithm>
#include <array>
#include <cerrno>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <system_error>
#include <thread>

#include <dragonbox/dragonbox_to_chars.h>

#include "blockflow/block.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// What both sinks share: the input ports, the column names and the decimation.
class RecordingSink : public Block {
 public:
  explicit RecordingSink(const Params& p)
      : params_(p), every_(p.integer("every", 1, std::int64_t{1} << 40)) {
    const auto names = p.strings("inputs");
    if (names.empty()) p.fail("inputs", "must name at least one input port");
    for (std::size_t i = 0; i < names.size(); ++i) {
      if (names[i].empty() || names[i].find('.') != std::string::npos)
        p.fail_at("inputs/" + std::to_string(i), "must be a port name without '.'");
      for (std::size_t j = 0; j < i; ++j)
        if (names[j] == names[i])
          p.fail_at("inputs/" + std::to_string(i), "names '" + names[i] + "' twice");
      declare_input(names[i], kInherit, /*feedthrough=*/false);
    }
    declare_update();
  }

 protected:
  void do_configure(const Configuration& c) override {
    columns_ = {"t"};
    for (std::size_t p = 0; p < c.input_widths.size(); ++p) {
      if (c.input_widths[p] == 1) {
        columns_.push_back(c.input_sources[p]);
      } else {
        for (int i = 0; i < c.input_widths[p]; ++i)
          columns_.push_back(c.input_sources[p] + "[" + std::to_string(i) + "]");
      }
    }
    rows_expected_ = static_cast<std::size_t>(c.build->steps / every_ + 1);
    configure_sink(c);
  }
  void do_initialize(double, Vec) override {
    step_ = 0;
    until_row_ = 0;
    start_sink();
  }
  void do_update(double t, ConstVec, Inputs u) override {
    // Rows at steps 0, every, 2*every, ...: a countdown instead of a division per step.
    ++step_;
    if (until_row_-- != 0) return;
    until_row_ = every_ - 1;
    write_row(t, u);
  }
  void do_outputs(double, ConstVec, Inputs, Outputs) override {}

  virtual void configure_sink(const Configuration&) {}
  virtual void start_sink() {}
  virtual void write_row(double t, Inputs u) = 0;

  Params params_;
  std::int64_t every_;
  std::int64_t step_ = 0;
  std::int64_t until_row_ = 0;  // major steps left before the next recorded row
  std::vector<std::string> columns_;
  std::size_t rows_expected_ = 0;
};

/// Formats and writes csv_sink's rows on a thread of its own, so that the stepping loop only copies
/// numbers: shortest round-trip formatting costs about 20 ns a number (Dragonbox; std::to_chars
/// takes 40), a fifth of a step of the paper's diagram. Rows travel in two chunks of raw doubles:
/// the loop fills one while the writer formats and writes the other. A full chunk waits until the
/// writer is done with the previous one, so the loop runs at most one chunk ahead and memory stays
/// at two chunks whatever the run length. The file is the writer's alone between start() and
/// finish().
class RowWriter {
 public:
  RowWriter() = default;
  RowWriter(const RowWriter&) = delete;
  RowWriter& operator=(const RowWriter&) = delete;
  ~RowWriter() { finish(); }

  /// Starts writing rows of `columns` numbers to `file`.
  void start(std::FILE* file, std::size_t columns) {
    finish();
    file_ = file;
    columns_ = columns;
    rows_per_chunk_ = std::max<std::size_t>(1, kChunkValues / columns);
    for (Chunk& c : chunks_) {
      c.values.resize(rows_per_chunk_ * columns);
      c.rows = 0;
    }
    text_.resize(std::max<std::size_t>(kTextBytes, 2 * row_bytes()));
    current_ = 0;
    queued_ = -1;
    stopping_ = false;
    error_ = 0;
    thread_ = std::thread([this] { loop(); });
  }

  /// Room for the next row's `columns` numbers; commit() adds it.
  double* row() { return chunks_[current_].values.data() + chunks_[current_].rows * columns_; }
  /// False once writing has failed (the disk is full, say): error() says why.
  bool commit() {
    if (++chunks_[current_].rows == rows_per_chunk_) [[unlikely]]
      return hand_off();
    return true;
  }
  /// The errno of the first failed write, 0 if none; valid when commit() or finish() said so.
  int error() const { return error_; }

  /// Writes every committed row and stops the thread; the errno of the first failed write, or 0
  /// when all went out (and when nothing was started).
  int finish() {
    if (!thread_.joinable()) return 0;
    if (chunks_[current_].rows > 0) hand_off();
    {
      std::unique_lock lock(mutex_);
      idle_.wait(lock, [&] { return queued_ < 0; });
      stopping_ = true;
    }
    work_.notify_one();
    thread_.join();
    return error_;
  }

 private:
  // 64 KiB a chunk: small enough that the rows still to format when the run ends (at most two
  // chunks, formatted while finish() waits) take well under a millisecond; large enough that a
  // hand-off, a few microseconds, comes once per ~10^4 rows of a few numbers.
  static constexpr std::size_t kChunkValues = std::size_t{1} << 13;
  static constexpr std::size_t kTextBytes = std::size_t{1} << 16;

  struct Chunk {
    std::vector<double> values;
    std::size_t rows = 0;
  };

  /// Longest text of one row: the longest shortest double is 24 characters
  /// (-2.2250738585072014E-308), then ',' or '\n'.
  std::size_t row_bytes() const { return 25 * columns_; }

  /// Queues the current chunk for the writer and switches to the other one, which the writer is
  /// done with. False when writing has failed (the rows are dropped then).
  bool hand_off() {
    std::unique_lock lock(mutex_);
    idle_.wait(lock, [&] { return queued_ < 0; });
    if (error_ != 0) {             // the writer sets it before going idle
      chunks_[current_].rows = 0;  // the rows are dropped, and the loop keeps room for more
      return false;
    }
    queued_ = current_;
    lock.unlock();
    work_.notify_one();
    current_ ^= 1;
    chunks_[current_].rows = 0;
    return true;
  }

  void loop() {
    for (;;) {
      int k = 0;
      {
        std::unique_lock lock(mutex_);
        work_.wait(lock, [&] { return queued_ >= 0 || stopping_; });
        if (queued_ < 0) return;
        k = queued_;
      }
      write(chunks_[static_cast<std::size_t>(k)]);
      {
        std::lock_guard lock(mutex_);
        queued_ = -1;
      }
      idle_.notify_one();
    }
  }

  /// Formats a chunk into text_ and writes it; on failure, records errno and stops writing.
  /// Allocates nothing and cannot throw.
  void write(const Chunk& c) noexcept {
    char* const begin = text_.data();
    char* const end = begin + text_.size();
    char* p = begin;
    auto flush = [&] {
      const auto n = static_cast<std::size_t>(p - begin);
      if (std::fwrite(begin, 1, n, file_) != n) {
        error_ = errno != 0 ? errno : EIO;
        return false;
      }
      p = begin;
      return true;
    };
    const double* v = c.values.data();
    for (std::size_t r = 0; r < c.rows; ++r) {
      if (static_cast<std::size_t>(end - p) < row_bytes() && !flush()) return;
      for (std::size_t i = 0; i < columns_; ++i) {
        // Shortest round-trip digits in Dragonbox's own layout, 1.25E-3, -3.5E0, 0E0: every
        // CSV reader takes it, and laying the digits out as std::to_chars does (fixed where
        // shorter) costs 10 ns a number more.
        p = jkj::dragonbox::to_chars_n(*v++, p);
        *p++ = ',';
      }
      p[-1] = '\n';
    }
    flush();
  }

  std::FILE* file_ = nullptr;
  std::size_t columns_ = 0, rows_per_chunk_ = 1;
  std::array<Chunk, 2> chunks_;
  std::vector<char> text_;  // the writer's
  int current_ = 0;         // the chunk the loop fills; the stepping thread's
  std::mutex mutex_;
  std::condition_variable work_, idle_;
  int queued_ = -1;  // the chunk the writer holds, -1 none (under mutex_)
  bool stopping_ = false;
  int error_ = 0;  // errno of the first failed write; set by the writer, read once it is idle
  std::thread thread_;
};

class CsvSink final : public RecordingSink {
 public:
  explicit CsvSink(const Params& p) : RecordingSink(p) {}  // path: checked in configure_sink
  ~CsvSink() override { close(); }

  std::vector<std::filesystem::path> output_files() const override { return {written_}; }

 protected:
  void configure_sink(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    target_ = params_.path_inside("path", b.output_dir, b.allow_outside_paths, "the output folder");
    partial_ = target_;
    partial_ += ".partial";
    // Two writers of one file would mix their rows (and the second rename would fail).
    for (const auto* file : {&target_, &partial_})
      if (const std::string other = c.claim_output ? c.claim_output(*file) : ""; !other.empty())
        params_.fail("path", "'" + params_.string("path") + "' is also written by " + other);
  }

  void start_sink() override {
    close();
    std::error_code ec;
    // Before the first step, not after the last: the file could never be moved into place.
    if (std::filesystem::is_directory(target_, ec))
      throw RunError("cannot write '" + target_.string() + "': it is a folder");
    if (target_.has_parent_path()) std::filesystem::create_directories(target_.parent_path(), ec);
    file_ = std::fopen(partial_.c_str(), "wb");
    if (!file_) throw write_error(errno);
    // Unbuffered: the writer hands over 64 KiB of text at a time, and stdio would only copy it.
    std::setvbuf(file_, nullptr, _IONBF, 0);
    written_ = partial_;
    const std::string header = join(columns_, ",") + "\n";
    if (std::fwrite(header.data(), 1, header.size(), file_) != header.size())
      throw write_error(errno);
    writer_.start(file_, columns_.size());
  }

  void write_row(double t, Inputs u) override {
    double* row = writer_.row();
    *row++ = t;
    for (std::size_t k = 0; k < u.size(); ++k)
      row = std::copy(u[k].begin(), u[k].end(), row);
    if (!writer_.commit()) [[unlikely]]
      throw write_error(writer_.error());
  }

  void do_finish(RunStatus status) override {
    if (!file_) return;
    int error = writer_.finish();
    if (error == 0 && (std::fflush(file_) != 0 || std::ferror(file_))) error = errno ? errno : EIO;
    close();
    std::error_code ec;
    if (status == RunStatus::kCompleted && error == 0) {
      std::filesystem::rename(partial_, target_, ec);
      if (ec) throw RunError("cannot move '" + partial_.string() + "' into place: " + ec.message());
      written_ = target_;
      return;
    }
    // Nothing stale may look complete: the rows so far stay in the .partial file only.
    std::filesystem::remove(target_, ec);
    if (error != 0) throw write_error(error);
  }

 private:
  RunError write_error(int err) const {
    return RunError("cannot write '" + partial_.string() +
                    "': " + std::generic_category().message(err));
  }
  /// Stops the writer (the rows it still holds go to the file) and closes the file.
  void close() {
    writer_.finish();
    if (file_) std::fclose(file_);
    file_ = nullptr;
  }

  std::filesystem::path target_, partial_, written_;
  std::FILE* file_ = nullptr;
  RowWriter writer_;  // the file is the writer's between writer_.start() and close()
};

class MemorySink final : public RecordingSink {
 public:
  explicit MemorySink(const Params& p) : RecordingSink(p) {}
  const Recording* recording() const override { return &rec_; }

 protected:
  void configure_sink(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    const double bytes = static_cast<double>(rows_expected_) * columns_.size() * 8.0;
    if (bytes > static_cast<double>(b.max_buffer_bytes))
      params_.fail("every", "recording would need " + std::to_string(bytes / 1048576.0) +
                                " MiB, more than the " +
                                std::to_string(b.max_buffer_bytes / 1048576.0) +
                                " MiB limit: record less often");
    rec_.columns = columns_;
  }
  void start_sink() override {
    rec_.data.clear();
    rec_.data.reserve(rows_expected_ * columns_.size());
  }
  void write_row(double t, Inputs u) override {
    rec_.data.push_back(t);
    for (std::size_t k = 0; k < u.size(); ++k)
      rec_.data.insert(rec_.data.end(), u[k].begin(), u[k].end());
  }

 private:
  Recording rec_;
};

const std::vector<ParamSpec> recording_params = {
    {"every", 1, "record every N-th major step (1 = every step)"},
    {"inputs", json::array({"u"}), "names of the input ports, one column group each"}};

std::vector<ParamSpec> with(std::vector<ParamSpec> extra) {
  extra.insert(extra.end(), recording_params.begin(), recording_params.end());
  return extra;
}

}  // namespace

void register_sinks(Registry& r) {
  r.add({.name = "csv_sink",
         .doc = "Writes t and its inputs to a CSV file (shortest round-trip numbers, as 1.25E-3), "
                "formatted on a thread of its own; written as <path>.partial and renamed into "
                "place when the "
                "run completes.",
         .params = with({{"path", "out.csv", "file, relative to the run's output folder"}}),
         .inputs = {{"<inputs>", "inherited", "one port per name in `inputs`"}},
         .outputs = {},
         .factory = [](const Params& p) { return make_block<CsvSink>(p); },
         .variable_ports = "inputs"});
  r.add({.name = "memory_sink",
         .doc = "Keeps t and its inputs in memory, for the C++ API (Diagram::recording).",
         .params = with({}),
         .inputs = {{"<inputs>", "inherited", "one port per name in `inputs`"}},
         .outputs = {},
         .factory = [](const Params& p) { return make_block<MemorySink>(p); },
         .variable_ports = "inputs"});
}

}  // namespace blockflow::builtin
