// Sinks: csv_sink streams rows to a file, memory_sink keeps them for the C++ API. Both record
// every `every`-th major step of the inputs named in `inputs`.
#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <system_error>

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

/// Streams the rows to <path>.partial as text, formatted as they are recorded into a buffer that
/// goes to the file when the next row might not fit, so memory stays the same whatever the run
/// length; renamed to <path> when the run completes.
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
    // An earlier run's file goes now rather than when this run's is renamed over it: while the
    // run goes only its .partial is there, as after a run that stops, and the rename replaces
    // nothing (ext4 writes a file renamed over another out at once: about 0.2 ms per 2 MB here).
    std::filesystem::remove(target_, ec);
    if (target_.has_parent_path()) std::filesystem::create_directories(target_.parent_path(), ec);
    file_ = std::fopen(partial_.c_str(), "wb");
    if (!file_) throw write_error(errno);
    // Unbuffered: text_ is the buffer, and stdio would only copy it.
    std::setvbuf(file_, nullptr, _IONBF, 0);
    written_ = partial_;
    row_bytes_ = 25 * columns_.size();
    // Room for the header (column names have no length limit) and for any one row.
    const std::string header = join(columns_, ",") + "\n";
    text_.resize(std::max({kTextBytes, row_bytes_, header.size()}));
    p_ = std::copy(header.begin(), header.end(), text_.data());
  }

  /// Formats the row at the end of text_, which goes to the file when the next row might not
  /// fit. Shortest round-trip digits in Dragonbox's own layout (1.25E-3, -3.5E0, 0E0), which
  /// every CSV reader takes: 20 ns a number, against 40 for std::to_chars and 30 for Dragonbox's
  /// digits laid out as std::to_chars lays them out (fixed where shorter).
  void write_row(double t, Inputs u) override {
    if (static_cast<std::size_t>(text_.data() + text_.size() - p_) < row_bytes_) [[unlikely]]
      if (const int error = flush(); error != 0) throw write_error(error);
    char* p = jkj::dragonbox::to_chars_n(t, p_);
    for (std::size_t k = 0; k < u.size(); ++k)
      for (double v : u[k]) {
        *p++ = ',';
        p = jkj::dragonbox::to_chars_n(v, p);
      }
    *p++ = '\n';
    p_ = p;
  }

  void do_finish(RunStatus status) override {
    if (!file_) return;
    // The rows so far reach the file whatever the status: a run that stops keeps them in the
    // .partial file.
    int error = flush();
    // Some file systems report a failed write only when the file is closed.
    if (const int closing = close(); error == 0) error = closing;
    std::error_code ec;
    if (status == RunStatus::kCompleted && error == 0) {
      std::filesystem::rename(partial_, target_, ec);
      if (ec) throw RunError("cannot move '" + partial_.string() + "' into place: " + ec.message());
      written_ = target_;
      return;
    }
    // The rows so far stay in the .partial file only: start_sink() removed any earlier file, so
    // nothing stale looks complete.
    if (error != 0) throw write_error(error);
  }

 private:
  // 64 KiB of text, about 550 rows of 6 numbers, a write() each.
  static constexpr std::size_t kTextBytes = std::size_t{1} << 16;

  RunError write_error(int err) const {
    return RunError("cannot write '" + partial_.string() +
                    "': " + std::generic_category().message(err));
  }
  /// Writes the text so far; the errno of a failed write, or 0.
  int flush() noexcept {
    const auto n = static_cast<std::size_t>(p_ - text_.data());
    p_ = text_.data();
    errno = 0;
    if (std::fwrite(text_.data(), 1, n, file_) != n) return errno != 0 ? errno : EIO;
    return 0;
  }
  /// Closes the file; the errno of a failed close, or 0.
  int close() noexcept {
    int error = 0;
    if (file_ && std::fclose(file_) != 0) error = errno != 0 ? errno : EIO;
    file_ = nullptr;
    return error;
  }

  std::filesystem::path target_, partial_, written_;
  std::FILE* file_ = nullptr;
  std::vector<char> text_;  // rows formatted and not yet written: [text_.data(), p_)
  char* p_ = nullptr;
  /// Room a row may take: the longest shortest double is 24 characters
  /// (-2.2250738585072014E-308), then ',' or '\n'.
  std::size_t row_bytes_ = 0;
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
                "formatted as they are recorded; written as <path>.partial and renamed into "
                "place when the run completes.",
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
