// Sinks: csv_sink streams rows to a file, memory_sink keeps them for the C++ API. Both record
// every `every`-th major step of the inputs named in `inputs`.
#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>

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
    configure_sink(*c.build);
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

  virtual void configure_sink(const BuildInfo&) {}
  virtual void start_sink() {}
  virtual void write_row(double t, Inputs u) = 0;

  Params params_;
  std::int64_t every_;
  std::int64_t step_ = 0;
  std::int64_t until_row_ = 0;  // major steps left before the next recorded row
  std::vector<std::string> columns_;
  std::size_t rows_expected_ = 0;
};

class CsvSink final : public RecordingSink {
 public:
  explicit CsvSink(const Params& p) : RecordingSink(p) {}  // path: checked in configure_sink
  ~CsvSink() override { close(); }

  std::vector<std::filesystem::path> output_files() const override { return {written_}; }

 protected:
  void configure_sink(const BuildInfo& b) override {
    target_ = params_.path_inside("path", b.output_dir, b.allow_outside_paths, "the output folder");
    partial_ = target_;
    partial_ += ".partial";
    line_.resize(32 * columns_.size() + 2);
  }

  void start_sink() override {
    close();
    std::error_code ec;
    if (target_.has_parent_path()) std::filesystem::create_directories(target_.parent_path(), ec);
    file_ = std::fopen(partial_.c_str(), "wb");
    if (!file_) throw RunError("cannot write '" + partial_.string() + "': " + std::strerror(errno));
    std::setvbuf(file_, nullptr, _IOFBF, 1 << 20);
    written_ = partial_;
    std::string header = join(columns_, ",") + "\n";
    put(header.data(), header.size());
  }

  void write_row(double t, Inputs u) override {
    char* p = line_.data();
    char* end = line_.data() + line_.size();
    p = std::to_chars(p, end, t).ptr;
    for (std::size_t k = 0; k < u.size(); ++k)
      for (double v : u[k]) {
        *p++ = ',';
        p = std::to_chars(p, end, v).ptr;
      }
    *p++ = '\n';
    put(line_.data(), static_cast<std::size_t>(p - line_.data()));
  }

  void do_finish(RunStatus status) override {
    if (!file_) return;
    const bool flushed = std::fflush(file_) == 0 && !std::ferror(file_);
    const int err = errno;
    close();
    std::error_code ec;
    if (status == RunStatus::kCompleted && flushed) {
      std::filesystem::rename(partial_, target_, ec);
      if (ec) throw RunError("cannot move '" + partial_.string() + "' into place: " + ec.message());
      written_ = target_;
      return;
    }
    // Nothing stale may look complete: the rows so far stay in the .partial file only.
    std::filesystem::remove(target_, ec);
    if (!flushed) throw RunError("cannot write '" + partial_.string() + "': " + std::strerror(err));
  }

 private:
  void put(const char* data, std::size_t n) {
    if (std::fwrite(data, 1, n, file_) != n) [[unlikely]]
      throw RunError("cannot write '" + partial_.string() + "': " + std::strerror(errno));
  }
  void close() {
    if (file_) std::fclose(file_);
    file_ = nullptr;
  }

  std::filesystem::path target_, partial_, written_;
  std::FILE* file_ = nullptr;
  std::vector<char> line_;
};

class MemorySink final : public RecordingSink {
 public:
  explicit MemorySink(const Params& p) : RecordingSink(p) {}
  const Recording* recording() const override { return &rec_; }

 protected:
  void configure_sink(const BuildInfo& b) override {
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
         .doc = "Writes t and its inputs to a CSV file (shortest round-trip numbers); written as "
                "<path>.partial and renamed into place when the run completes.",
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
