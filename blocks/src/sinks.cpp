// Sinks: csv_sink and npy_sink stream rows to a file, memory_sink keeps them for the C++ API. All
// three record every `every`-th major step of the inputs named in `inputs`; in a diagram built
// in_memory (the Python module's runs), every one of them keeps its rows as memory_sink does.
#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cstdio>
#include <cstring>
#include <limits>
#include <span>
#include <string_view>
#include <system_error>
#include <unordered_set>

#include <unistd.h>

#include "blockflow/block.hpp"
#include "blockflow/capabilities.hpp"
#include "blockflow/csv.hpp"
#include "blockflow/output_file.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

/// What every sink shares: the input ports, the column names, the decimation, and the rows kept
/// in memory (memory_sink, or any sink in a diagram built in_memory).
class RecordingSink : public Block, public Sink {
 public:
  explicit RecordingSink(const Params& p)
      : params_(p), every_(p.has("every") ? p.integer("every") : 1), period_(p.number("period")) {
    if (period_ > 0 && p.has("every"))
      p.fail("period",
             "and `every` both say when to record: give one (period, in s, under any "
             "solver; every, in steps, under a fixed step)");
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

  std::vector<std::string> recorded_columns() const override { return columns_; }
  const Recording* recording() const override { return in_memory_ ? &rec_ : nullptr; }

 protected:
  void do_configure(const Configuration& c) override {
    // The columns' names are counted before they are made: a wide signal has millions of them.
    double columns = 1, text = 1;  // "t"
    for (std::size_t p = 0; p < c.input_widths.size(); ++p) {
      const double w = c.input_widths[p], n = static_cast<double>(c.input_sources[p].size());
      columns += w;
      text += c.input_widths[p] == 1 ? n : w * (n + 2) + index_digits(c.input_widths[p]);
    }
    in_memory_ = keeps_in_memory() || c.build->in_memory;
    // Beside the names: in memory the recording's copy of them, for a file its header and buffer.
    const double names = columns * (sizeof(std::string) + 1) + text;
    const double bytes = names + (in_memory_ ? names : buffer_bytes(columns, text));
    charge_buffer(params_, "inputs", *c.build, bytes,
                  "its " + std::to_string(static_cast<std::uint64_t>(columns)) +
                      " columns' names and buffers need " + mebibytes(bytes));
    columns_ = {"t"};
    for (std::size_t p = 0; p < c.input_widths.size(); ++p) {
      if (c.input_widths[p] == 1) {
        columns_.push_back(c.input_sources[p]);
      } else {
        for (int i = 0; i < c.input_widths[p]; ++i)
          columns_.push_back(c.input_sources[p] + "[" + std::to_string(i) + "]");
      }
    }
    const BuildInfo& build = *c.build;
    if (period_ > 0) {  // rows at t_start + j period, on the runtime's clock
      declare_periodic_update({.period = period_, .offset = 0, .samples_only = true});
      rows_expected_ =
          static_cast<std::size_t>(std::min((build.t_end - build.t_start) / period_ + 1, 0x1p52));
    } else if (build.variable_step) {
      require_fixed_step(
          params_.has("every")
              ? "`every` counts fixed steps: give `period`, the time between rows in s, instead "
                "(every x dt = " +
                    Params::show(static_cast<double>(every_) * build.dt) + " here)"
              : "without `period` it records at every major step: give `period`, the time "
                "between rows in s");
    } else {
      rows_expected_ = static_cast<std::size_t>(build.steps / every_ + 1);
    }
    configure_sink(c);  // a file sink checks its path even when it writes no file
    if (!in_memory_) return;
    const BuildInfo& b = *c.build;
    const double kept = static_cast<double>(rows_expected_) * columns_.size() * 8.0;
    if (const std::string why = b.buffer_refusal(kept); !why.empty())
      params_.fail(period_ > 0 ? "period" : "every",
                   "recording would need " + mebibytes(kept) + ", " + why + ": record less often");
    b.charge_buffer(kept);
    rec_.columns = columns_;
  }
  void do_initialize(double, Vec) override {
    until_row_ = 0;
    if (!in_memory_) return start_sink();
    rec_.data.clear();
    rec_.data.reserve(rows_expected_ * columns_.size());
  }
  void do_update(double t, ConstVec, Inputs u) override {
    // With a period, the runtime calls at the rows' times only; otherwise rows at steps 0,
    // every, 2*every, ...: a countdown instead of a division per step.
    if (period_ == 0) {
      if (until_row_-- != 0) return;
      until_row_ = every_ - 1;
    }
    if (!in_memory_) return write_row(t, u);
    rec_.data.push_back(t);
    for (std::size_t k = 0; k < u.size(); ++k)
      rec_.data.insert(rec_.data.end(), u[k].begin(), u[k].end());
  }
  void do_outputs(double, ConstVec, Inputs, Outputs) override {}

  /// The bytes the sink keeps for `columns` columns whose names have `text` bytes in all, beyond
  /// the names themselves (a header, a row buffer).
  virtual double buffer_bytes(double /*columns*/, double /*text*/) const { return 0; }
  virtual void configure_sink(const Configuration&) {}
  /// Whether the sink keeps its rows in memory in every diagram (memory_sink).
  virtual bool keeps_in_memory() const { return false; }
  /// A file sink's file, opened at the start of each run that is not in memory, and its rows.
  virtual void start_sink() {}
  virtual void write_row(double /*t*/, Inputs /*u*/) {}

  /// The digits of 0, 1, ..., w - 1 in all: the indices of a width-w signal's column names.
  static double index_digits(int w) {
    double digits = 0;
    for (double lo = 0, hi = 10, d = 1; lo < w; lo = hi, hi *= 10, ++d)
      digits += (std::min(hi, static_cast<double>(w)) - lo) * d;
    return digits;
  }

  Params params_;
  std::int64_t every_;
  double period_;
  std::int64_t until_row_ = 0;  // major steps left before the next recorded row
  std::vector<std::string> columns_;
  std::size_t rows_expected_ = 0;
  bool in_memory_ = false;
  Recording rec_;  // in memory: the columns, and the rows so far
};

/// What both file sinks share: the rows go into a buffer that goes to <path>.partial when the next
/// row might not fit, so memory stays the same whatever the run length; the file is renamed to
/// <path> when the run completes. A run that stops leaves every row recorded in the .partial; a
/// run that is killed or fails to write leaves the rows of its last whole write.
class FileSink : public RecordingSink {
 public:
  std::vector<std::filesystem::path> output_files() const override {
    if (written_.empty()) return {};  // in memory
    return {written_};
  }

 protected:
  /// `column_bytes`: the most bytes one column of a row takes.
  FileSink(const Params& p, std::size_t column_bytes)
      : RecordingSink(p), column_bytes_(column_bytes) {}  // path: checked in configure_sink

  /// The bytes the file starts with, before any row.
  virtual std::string file_header() const = 0;

  /// The header (at most the names and a separator each) and the row buffer.
  double buffer_bytes(double columns, double text) const override {
    return text + columns +
           std::max(static_cast<double>(kBufferBytes),
                    static_cast<double>(column_bytes_) * columns);
  }

  /// A header that counts its rows is written again from its count on after each flush: the
  /// count's text for `rows` rows and the rest of the header, into `out`. Its place in the file
  /// and its length, 0 for a header that does not count its rows. Such a sink writes rows of
  /// exactly row_bytes_, so that the rows on disk can be counted after a failed write.
  static constexpr std::size_t kCountBytes = 128;
  struct CountText {
    std::size_t offset = 0, size = 0;
  };
  virtual CountText row_count(std::int64_t /*rows*/,
                              std::span<char, kCountBytes> /*out*/) const noexcept {
    return {};
  }

  void configure_sink(const Configuration& c) override {
    const BuildInfo& b = *c.build;
    target_ = params_.path_inside("path", b.output_dir, b.allow_outside_paths, "the output folder");
    partial_ = target_;
    partial_ += ".partial";
    // The .partial's name is the longer one: refused now, not when the run starts.
    if (const std::size_t n = partial_.filename().native().size(); n > NAME_MAX)
      params_.fail("path", "names a file too long" +
                               std::string(n - 8 > NAME_MAX ? "" : " for its .partial") + ": '" +
                               partial_.filename().string() + "' is " + std::to_string(n) +
                               " bytes, over the " + std::to_string(NAME_MAX) +
                               " a file name may have");
    // Two writers of one file would mix their rows (and the second rename would fail).
    for (const auto* file : {&target_, &partial_})
      if (const std::string other = c.claim_output ? c.claim_output(*file) : ""; !other.empty())
        params_.fail("path", "'" + params_.string("path") + "' is also written by " + other);
  }

  void start_sink() override {
    file_ = OutputFile();  // an earlier run's, closed
    std::error_code ec;
    // Before the first step, not after the last: the file could never be moved into place.
    if (std::filesystem::is_directory(target_, ec))
      throw RunError("cannot write '" + target_.string() + "': it is a folder");
    if (target_.has_parent_path()) std::filesystem::create_directories(target_.parent_path(), ec);
    // An earlier run's file goes now rather than when this run's is renamed over it: while the
    // run goes only its .partial is there, as after a run that stops, and the rename replaces
    // nothing (ext4 writes a file renamed over another out at once: about 0.2 ms per 2 MB here).
    // Unbuffered: buffer_ is the buffer, and the file's would only copy it.
    file_ = OutputFile(target_, {.partial = partial_, .remove_earlier = true, .buffer_bytes = 0});
    written_ = partial_;
    rows_in_file_ = 0;
    rows_in_buffer_ = 0;
    bytes_in_file_ = 0;
    error_ = 0;
    std::array<char, kCountBytes> count;
    counts_rows_ = row_count(0, count).size != 0;
    row_bytes_ = column_bytes_ * columns_.size();
    buffer_.resize(std::max(kBufferBytes, row_bytes_));
    p_ = buffer_.data();
    // The header goes now, so that the file is one of its kind from the start (a CSV file with
    // its column names, a .npy file of no rows), even after a run that is killed.
    const std::string header = file_header();
    header_size_ = header.size();
    if (const OutputFile::Written w = file_.write_now(header); w.error != 0)
      throw write_error(error_ = w.error);
  }

  /// Where the next row goes: room for row_bytes_ from there on. The row ends with end_row().
  char* row_start() {
    if (static_cast<std::size_t>(buffer_.data() + buffer_.size() - p_) < row_bytes_) [[unlikely]]
      if (const int error = flush(); error != 0) throw write_error(error);
    return p_;
  }
  void end_row(char* end) {
    p_ = end;
    ++rows_in_buffer_;
  }

  void do_finish(RunStatus status) override {
    if (!file_) return;
    // The rows so far reach the file whatever the status: a run that stops keeps them in the
    // .partial file.
    if (const int error = flush(); error != 0) {
      const RunError failed = write_error(error);
      file_ = OutputFile();  // closed, the rows of its last whole write in the .partial
      throw failed;
    }
    // The rows so far stay in the .partial file only when the run did not complete:
    // start_sink() removed any earlier file, so nothing stale looks complete. The close may
    // fail too: some file systems report a failed write only then.
    if (status == RunStatus::kCompleted)
      written_ = file_.commit();
    else
      file_.keep_partial();
  }

 private:
  // 64 KiB, about 550 CSV rows of 6 numbers or 1365 binary ones, a write() each.
  static constexpr std::size_t kBufferBytes = std::size_t{1} << 16;

  RunError write_error(int err) const { return RunError(file_.write_error(err)); }
  /// Writes the rows so far, then the header's row count if it has one, so that after every
  /// flush the file holds whole rows and says how many. Once a write has failed nothing more
  /// goes to the file: the errno of that failure, or 0.
  int flush() noexcept {
    if (error_ != 0) return error_;
    const auto n = static_cast<std::size_t>(p_ - buffer_.data());
    p_ = buffer_.data();
    const std::int64_t rows = rows_in_buffer_;
    rows_in_buffer_ = 0;
    const OutputFile::Written w = file_.write_now({buffer_.data(), n});
    if (w.error == 0) {
      rows_in_file_ += rows;
      bytes_in_file_ += n;
      error_ = write_row_count();
      return error_;
    }
    error_ = w.error;
    // Some of the rows may have reached the file, the last of them perhaps in part: the file is
    // cut back to its last whole row, and a count says how many whole ones there are.
    const std::size_t before = header_size_ + bytes_in_file_;
    const std::size_t reached = w.bytes;
    std::size_t whole = 0;
    std::int64_t whole_rows = 0;
    if (counts_rows_) {  // rows of exactly row_bytes_
      whole_rows = static_cast<std::int64_t>(reached / row_bytes_);
      whole = static_cast<std::size_t>(whole_rows) * row_bytes_;
    } else {  // text rows, each ending in '\n'
      for (std::size_t i = 0; i < reached; ++i)
        if (buffer_[i] == '\n') {
          whole = i + 1;
          ++whole_rows;
        }
    }
    if (whole < reached) {
      const int cut = ::ftruncate(file_.fd(), static_cast<off_t>(before + whole));
      (void)cut;  // if even that fails, the count (when there is one) still says how many rows
    }
    bytes_in_file_ += whole;
    rows_in_file_ += whole_rows;
    write_row_count();
    return error_;
  }
  /// Writes the header's row count, if it has one, in place; the errno of a failure, or 0.
  int write_row_count() noexcept {
    std::array<char, kCountBytes> text;
    const CountText c = row_count(rows_in_file_, text);
    if (c.size == 0) return 0;
    errno = 0;
    const auto written = ::pwrite(file_.fd(), text.data(), c.size, static_cast<off_t>(c.offset));
    return written == static_cast<ssize_t>(c.size) ? 0 : errno != 0 ? errno : EIO;
  }

  std::size_t column_bytes_;
  std::filesystem::path target_, partial_, written_;
  OutputFile file_;           // the .partial being written
  std::vector<char> buffer_;  // rows made and not yet written: [buffer_.data(), p_)
  char* p_ = nullptr;
  std::size_t row_bytes_ = 0;  // room a row may take
  std::size_t header_size_ = 0;
  std::int64_t rows_in_file_ = 0, rows_in_buffer_ = 0;
  std::size_t bytes_in_file_ = 0;  // of rows, after the header
  bool counts_rows_ = false;       // a header with a row count: rows of exactly row_bytes_
  int error_ = 0;                  // of the first write that failed
};

/// Rows as text, "t" and the columns' names first.
class CsvSink : public FileSink {
 public:
  /// A column takes at most 25 bytes: the longest shortest double is 24 characters
  /// (-2.2250738585072014E-308), then ',' or '\n'.
  explicit CsvSink(const Params& p) : FileSink(p, csv::kNumberChars + 1) {}
  FileFormat file_format() const override { return FileFormat::kCsv; }

 protected:
  /// The columns' names as CSV fields (quoted when a name holds a comma, say).
  std::string file_header() const override {
    std::string header;
    for (const std::string& name : columns_)
      (header += header.empty() ? "" : ",") += csv::field(name);
    return header + "\n";
  }

  /// Shortest round-trip digits in Dragonbox's own layout (1.25E-3, -3.5E0, 0E0), which every
  /// CSV reader takes: 20 ns a number, against 40 for std::to_chars and 30 for Dragonbox's
  /// digits laid out as std::to_chars lays them out (fixed where shorter).
  void write_row(double t, Inputs u) override {
    char* p = csv::write_number(t, row_start());
    for (std::size_t k = 0; k < u.size(); ++k)
      for (double v : u[k]) {
        *p++ = ',';
        p = csv::write_number(v, p);
      }
    *p++ = '\n';
    end_row(p);
  }
};

/// Rows as the doubles themselves, in NumPy's .npy format (version 1.0, or 2.0 when the names
/// make the header longer than 65 535 bytes): a one-dimensional array of records with a float64
/// field per column, named as the CSV header names them. numpy.load(path)["t"] is the time;
/// numpy.load asks for max_header_size= when the header is over 10 000 bytes (some 400 columns
/// of names like diff.stage2[0]).
class NpySink : public FileSink {
 public:
  explicit NpySink(const Params& p) : FileSink(p, sizeof(double)) {}
  FileFormat file_format() const override { return FileFormat::kNpy; }

 protected:
  /// Besides the file's header and row buffer, the header's text twice (the fields, and the
  /// text up to the row count): each name's byte is at most 4 characters there (\xHH), and a
  /// field adds 16 more.
  double buffer_bytes(double columns, double text) const override {
    return FileSink::buffer_bytes(columns, text) + 2 * (4 * text + 16 * columns);
  }

  void configure_sink(const Configuration& c) override {
    // A record cannot have two fields of one name (numpy.load refuses the file), and the names
    // are text (a header holds them as Python strings).
    std::unordered_set<std::string_view> seen;
    for (const std::string& name : columns_) {
      if (!seen.insert(name).second)
        params_.fail("inputs", "records '" + name +
                                   "' twice: a .npy record cannot have two fields of one name");
      for (std::size_t i = 0; i < name.size(); ++i)
        if (static_cast<unsigned char>(name[i]) >= 0x80) {
          const std::size_t n = utf8_sequence(std::string_view(name).substr(i));
          if (n == 0)
            params_.fail("inputs",
                         "column '" + name + "' is not UTF-8 text, which a .npy header needs");
          i += n - 1;
        }
    }
    // The header's text up to the row count, and the fields' layout: written once.
    std::string fields;
    for (const auto& name : columns_)
      fields += "(" + python_literal(name) + ", '" + kFloat64 + "'), ";
    fields.resize(fields.size() - 2);
    header_start_ = "{'descr': [" + fields + "], 'fortran_order': False, 'shape': (";
    // Every header is padded to the length it takes with the largest row count, rounded up to
    // 64 bytes as numpy writes them. Version 1.0 gives that length in 16 bits, 2.0 in 32.
    const std::size_t dict =
        header_start_.size() + std::to_string(std::numeric_limits<std::int64_t>::max()).size() + 5;
    const auto padded = [&](std::size_t preamble) { return (preamble + dict + 1 + 63) / 64 * 64; };
    version_ = padded(10) - 10 <= 0xffff ? 1 : 2;
    header_bytes_ = padded(preamble());
    FileSink::configure_sink(c);
  }

  std::string file_header() const override {
    std::string h = "\x93NUMPY";
    h += static_cast<char>(version_);
    h += '\0';
    const auto len = static_cast<std::uint32_t>(header_bytes_ - preamble());
    for (std::size_t i = 0; i < preamble() - 8; ++i)
      h += static_cast<char>((len >> (8 * i)) & 0xff);
    h += header_start_;
    std::array<char, kCountBytes> count;
    const CountText c = row_count(0, count);
    return h.append(count.data(), c.size);
  }

  /// "<rows>,), }", spaces to the header's length, and its final '\n'.
  CountText row_count(std::int64_t rows, std::span<char, kCountBytes> out) const noexcept override {
    const CountText c{.offset = preamble() + header_start_.size(),
                      .size = header_bytes_ - preamble() - header_start_.size()};
    BLOCKFLOW_ASSERT(c.size <= out.size());  // 19 digits, ",), }", < 64 of padding, '\n'
    char* p = std::to_chars(out.data(), out.data() + out.size(), rows).ptr;
    p = std::copy_n(",), }", 5, p);
    std::fill(p, out.data() + c.size - 1, ' ');
    out[c.size - 1] = '\n';
    return c;
  }

  void write_row(double t, Inputs u) override {
    char* p = row_start();
    std::memcpy(p, &t, sizeof t);
    p += sizeof t;
    for (std::size_t k = 0; k < u.size(); ++k) {
      std::memcpy(p, u[k].data(), u[k].size_bytes());
      p += u[k].size_bytes();
    }
    end_row(p);
  }

 private:
  static constexpr const char* kFloat64 =
      std::endian::native == std::endian::little ? "<f8" : ">f8";

  /// `s` as a Python string literal in ASCII, as the header's text must be: UTF-8 sequences as
  /// \u or \U escapes of their code points, other bytes outside printable ASCII as \x escapes
  /// (which Python reads as U+0000-U+00FF).
  static std::string python_literal(std::string_view s) {
    std::string out = "'";
    for (std::size_t i = 0; i < s.size();) {
      const auto c = static_cast<unsigned char>(s[i]);
      const std::size_t n = c >= 0x80 ? utf8_sequence(s.substr(i)) : 0;
      const std::uint32_t cp = n > 0 ? utf8_code_point(s.substr(i), n) : c;
      i += n > 0 ? n : 1;
      if (cp == '\\' || cp == '\'') {
        out += '\\';
        out += static_cast<char>(cp);
      } else if (cp >= 0x20 && cp < 0x7f) {
        out += static_cast<char>(cp);
      } else {
        char escape[12];
        std::snprintf(escape, sizeof escape,
                      cp < 0x100     ? "\\x%02x"
                      : cp < 0x10000 ? "\\u%04x"
                                     : "\\U%08x",
                      cp);
        out += escape;
      }
    }
    return out + "'";
  }

  /// The magic, the version and the header's length.
  std::size_t preamble() const { return version_ == 1 ? 10 : 12; }

  std::string header_start_;
  std::size_t header_bytes_ = 0;
  int version_ = 1;
};

class MemorySink : public RecordingSink {
 public:
  explicit MemorySink(const Params& p) : RecordingSink(p) {}

 protected:
  bool keeps_in_memory() const override { return true; }
};

const std::vector<ParamSpec> recording_params = {
    param::integer("every", param::kOptional,
                   "record every N-th major step (default 1: every step; fixed-step solvers only)",
                   1, 1099511627776.0),
    param::number("period", 0.0,
                  "record at t_start + j period, s (0: by `every`); what variable-step solvers "
                  "need",
                  kNonNegative),
    param::strings("inputs", json::array({"u"}),
                   "names of the input ports, one column group each")};

std::vector<ParamSpec> with(std::vector<ParamSpec> extra) {
  extra.insert(extra.end(), recording_params.begin(), recording_params.end());
  return extra;
}

/// A sink's type: its ports are named by its "inputs" parameter.
template <class SinkBlock>
BlockType sink_type(std::string name, std::string doc, std::vector<ParamSpec> params) {
  return {.name = std::move(name),
          .doc = std::move(doc),
          .params = with(std::move(params)),
          .inputs = {{"<inputs>", "inherited", "one port per name in `inputs`"}},
          .outputs = {},
          .factory = [](const Params& p) { return make_block<SinkBlock>(p); },
          .variable_ports = "inputs"};
}

}  // namespace

void register_sinks(Registry& r) {
  r.add(sink_type<CsvSink>(
      "csv_sink",
      "Writes t and its inputs to a CSV file (shortest round-trip numbers, as 1.25E-3), formatted "
      "as they are recorded; written as <path>.partial and renamed into place when the run "
      "completes.",
      {param::string("path", "out.csv", "file, relative to the run's output folder")}));
  r.add(sink_type<NpySink>(
      "npy_sink",
      "Writes t and its inputs to a NumPy .npy file: an array of records with a float64 field per "
      "column, named as csv_sink names its columns (numpy.load(path)[\"t\"]); the numbers "
      "themselves, so recording costs next to nothing (a header over 10 000 bytes, some 400 "
      "columns, needs numpy.load(path, max_header_size=...)); written as <path>.partial, whose "
      "header counts the rows written so far, and renamed into place when the run completes.",
      {param::string("path", "out.npy", "file, relative to the run's output folder")}));
  r.add(sink_type<MemorySink>(
      "memory_sink", "Keeps t and its inputs in memory, for the C++ API (Diagram::recording).",
      {}));
}

}  // namespace blockflow::builtin
