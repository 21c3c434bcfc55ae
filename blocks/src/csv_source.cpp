// csv_source: plays back a recorded signal. The file has a time column followed by one or more
// value columns (comma separated, an optional header line, '#' comment lines and blank lines
// skipped). Time stamps may be non-uniform but must increase strictly; every value must be a
// finite number. Between samples the signal is interpolated linearly or by a natural cubic
// spline; outside [t_first, t_last] it holds the end value or is zero.
#include <cerrno>
#include <cmath>
#include <cstring>
#include <memory>
#include <utility>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "blockflow/block.hpp"
#include "blockflow/csv.hpp"
#include "blockflow/file_descriptor.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

using csv::blank_or_comment;
using csv::parse_number;

/// What a file that is not a regular one is, for messages.
std::string file_kind(mode_t mode) {
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISDIR(mode)) return "a folder";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

/// The lines of a file read through its descriptor, each refused beyond a length given with it.
class LineReader {
 public:
  explicit LineReader(int fd) : fd_(fd), buffer_(new char[kBufferBytes]) {}
  enum class Result { kLine, kEnd, kTooLong, kError };
  /// The next line into `line`, without its '\n' (the last one may have none): kEnd after the
  /// last, kTooLong as soon as the line has more than `longest` bytes, kError (errno) when a
  /// read fails.
  Result next(std::string& line, std::size_t longest) {
    line.clear();
    bool any = false;
    while (true) {
      if (pos_ == end_) {
        ssize_t n;
        do
          n = ::read(fd_, buffer_.get(), kBufferBytes);
        while (n < 0 && errno == EINTR);
        if (n < 0) return Result::kError;
        if (n == 0) return any ? Result::kLine : Result::kEnd;
        pos_ = 0;
        end_ = static_cast<std::size_t>(n);
      }
      any = true;
      const char* from = buffer_.get() + pos_;
      const auto* nl = static_cast<const char*>(std::memchr(from, '\n', end_ - pos_));
      const std::size_t take = nl ? static_cast<std::size_t>(nl - from) : end_ - pos_;
      if (take > longest - line.size()) return Result::kTooLong;
      line.append(from, take);
      pos_ += take;
      if (nl) {
        ++pos_;
        return Result::kLine;
      }
    }
  }

 private:
  static constexpr std::size_t kBufferBytes = std::size_t{1} << 16;
  int fd_;
  std::unique_ptr<char[]> buffer_;
  std::size_t pos_ = 0, end_ = 0;
};

class CsvSource : public Block {
 public:
  explicit CsvSource(const Params& p)
      : params_(p), cubic_(p.is("interpolation", "cubic")), zero_outside_(p.is("outside", "zero")) {
    // Relative paths are taken from the graph's folder (BuildInfo::input_dir); absolute ones and
    // ".." escapes only with --allow-outside-paths.
    const BuildInfo* b = p.build();
    path_ = b ? p.path_inside("path", b->input_dir, b->allow_outside_paths, "the graph's folder")
              : std::filesystem::path(p.string("path"));
    // The whole file is read here, in one pass through the descriptor that open() checked: the
    // width comes from the first data line, and the data are charged to the run's buffers.
    read(b ? *b : BuildInfo{});
    set_output_width("y", static_cast<int>(w_));
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (c.reads_file) c.reads_file(path_, "path");
    cursor_ = 0;
  }

  void do_initialize(double, Vec) override { cursor_ = 0; }

  void do_outputs(double t, ConstVec, Inputs, Outputs y) override {
    double* out = y[0].data();
    const std::size_t n = t_.size();
    if (t <= t_[0] || t >= t_[n - 1]) {
      const double* row = &v_[(t <= t_[0] ? 0 : n - 1) * w_];
      for (std::size_t e = 0; e < w_; ++e)
        out[e] = zero_outside_ && (t < t_[0] || t > t_[n - 1]) ? 0.0 : row[e];
      return;
    }
    const std::size_t i = segment(t);  // t_[i] <= t < t_[i+1]
    const double h = t_[i + 1] - t_[i];
    const double b = (t - t_[i]) / h, a = 1 - b;
    const double* y0 = &v_[i * w_];
    const double* y1 = y0 + w_;
    if (!cubic_) {
      for (std::size_t e = 0; e < w_; ++e)
        out[e] = a * y0[e] + b * y1[e];
      return;
    }
    // Natural cubic spline with second derivatives M at the knots.
    const double* m0 = &m_[i * w_];
    const double* m1 = m0 + w_;
    const double ca = (a * a * a - a) * h * h / 6, cb = (b * b * b - b) * h * h / 6;
    for (std::size_t e = 0; e < w_; ++e)
      out[e] = a * y0[e] + b * y1[e] + ca * m0[e] + cb * m1[e];
  }

 private:
  std::string where(std::size_t line) const {
    return path_.string() + (line ? ":" + std::to_string(line) : "") + ": ";
  }
  [[noreturn]] void fail_line(std::size_t line, const std::string& msg) const {
    params_.fail("path", where(line) + msg);
  }

  /// Reads the file: an optional header, then rows of columns_ numbers, all held to what is
  /// left of the run's buffers (BuildInfo::budget), which they are charged to.
  void read(const BuildInfo& b) {
    const FileDescriptor file = open();
    const std::size_t room = b.budget ? b.budget->remaining() : b.max_buffer_bytes;
    LineReader in(file.get());
    std::string line;
    std::vector<std::string_view> fields;
    std::size_t lineno = 0, prev_line = 0, header_line = 0, header_columns = 0;
    // A row's time and values, and with the spline its second derivatives and the solver's two
    // vectors.
    double per_row = 0;
    const auto data_bytes = [&](std::size_t rows) { return per_row * static_cast<double>(rows); };
    while (read_line(in, line, lineno + 1, room, data_bytes(t_.size()), b)) {
      if (++lineno == 1) csv::drop_byte_order_mark(line);
      if (blank_or_comment(line)) continue;
      // A quoted field may hold line breaks: the record goes on over the lines that follow.
      const std::size_t record_line = lineno;
      for (std::string more; !csv::record_complete(line); line += '\n' + more)
        if (!read_line(in, more, ++lineno, room - std::min(room, line.size() * 17),
                       data_bytes(t_.size()), b))
          break;  // split_fields says that the quote is not closed
      if (const std::string_view wrong = csv::split_fields(line, fields); !wrong.empty())
        fail_line(record_line, std::string(wrong));
      double v;
      if (columns_ == 0) {                                   // before the first data line
        if (!parse_number(fields[0], v) && !header_seen_) {  // a header line
          header_seen_ = true;
          header_line = record_line;
          header_columns = fields.size();
          continue;
        }
        columns_ = fields.size();
        // A header names the columns: one that disagrees with the rows is a mislabelled file.
        if (header_seen_ && header_columns != columns_)
          fail_line(record_line, "has " + std::to_string(columns_) + " columns, the header (line " +
                                     std::to_string(header_line) + ") " +
                                     std::to_string(header_columns));
        if (columns_ < 2)
          params_.fail("path", where(0) +
                                   "needs a time column and at least one value column, "
                                   "got 1 column");
        w_ = columns_ - 1;
        per_row = 8.0 * (1 + static_cast<double>(w_) * (cubic_ ? 2 : 1)) + (cubic_ ? 16.0 : 0.0);
      }
      if (fields.size() != columns_)
        fail_line(record_line, "has " + std::to_string(fields.size()) + " columns, expected " +
                                   std::to_string(columns_) + " (time and " + std::to_string(w_) +
                                   " values)");
      const double need = data_bytes(t_.size() + 1);
      if (const std::string why = b.buffer_refusal(need); !why.empty())
        fail_line(record_line, "the data up to this line need " + mebibytes(need) + ", " + why);
      for (std::size_t k = 0; k < columns_; ++k) {
        const auto col = [k] { return "column " + std::to_string(k + 1); };  // for errors only
        if (!parse_number(fields[k], v))
          fail_line(record_line, col() + ": " + csv::quoted(fields[k]) + " is not a number");
        if (!std::isfinite(v))
          fail_line(record_line, col() + ": non-finite value " + csv::quoted(fields[k]));
        if (k == 0) {
          if (!t_.empty() && !(v > t_.back()))
            fail_line(record_line, "time " + Params::show(v) + " is not after the previous time " +
                                       Params::show(t_.back()) + " (line " +
                                       std::to_string(prev_line) +
                                       "): time stamps must increase strictly");
          t_.push_back(v);
        } else {
          v_.push_back(v);
        }
      }
      prev_line = record_line;
    }
    if (columns_ == 0) params_.fail("path", where(0) + "has no data rows");
    if (t_.size() < 2)
      params_.fail("path",
                   where(0) + "needs at least 2 data rows, got " + std::to_string(t_.size()));
    t_.shrink_to_fit();
    v_.shrink_to_fit();
    b.charge_buffer(data_bytes(t_.size()));
    if (cubic_) spline();
  }

  /// Opens path_ without waiting (a FIFO with no writer would block open() and read()), and
  /// refuses anything but a regular file: a FIFO or a device never ends, and a folder has no
  /// lines. What is read is what was checked: the descriptor, not the name again.
  FileDescriptor open() const {
    const Params& p = params_;
    FileDescriptor file(::open(path_.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC));
    struct stat st {};
    if (file.get() < 0) {
      const int error = errno;
      // A socket cannot be opened at all: say what it is.
      if (::stat(path_.c_str(), &st) == 0 && !S_ISREG(st.st_mode))
        p.fail("path", "'" + path_.string() + "' is " + file_kind(st.st_mode) +
                           ", expected a regular CSV file");
      p.fail("path", "cannot open '" + path_.string() + "': " + std::strerror(error));
    }
    if (::fstat(file.get(), &st) != 0)
      p.fail("path", "cannot open '" + path_.string() + "': " + std::strerror(errno));
    if (!S_ISREG(st.st_mode))
      p.fail("path", "'" + path_.string() + "' is " + file_kind(st.st_mode) +
                         ", expected a regular CSV file");
    return file;
  }

  /// The next line of `in` as line `lineno`, or false at the end of the file. A line takes up
  /// to 17 bytes a character with its fields (each a 16-byte view), and all of that must fit in
  /// what `room`, what was left of the buffer limit, leaves after the `data` read so far: a file
  /// of one endless line is refused after that much, not read whole.
  bool read_line(LineReader& in, std::string& line, std::size_t lineno, std::size_t room,
                 double data, const BuildInfo& b) const {
    const Params& p = params_;
    const std::size_t left = room - std::min(room, static_cast<std::size_t>(data));
    const std::size_t longest = left / 17;
    switch (in.next(line, longest)) {
      case LineReader::Result::kLine:
        return true;
      case LineReader::Result::kEnd:
        return false;
      case LineReader::Result::kTooLong:
        p.fail("path", where(lineno) + "is longer than " + mebibytes(longest) +
                           ", the most a line may take with its fields of the " + mebibytes(left) +
                           " left of the " + mebibytes(b.max_buffer_bytes) + " limit (" +
                           std::string(kBufferLimitOption) + ")" +
                           (data > 0 ? " after the data before it (" + mebibytes(data) + ")" : ""));
      case LineReader::Result::kError:
        break;
    }
    p.fail("path", "cannot read '" + path_.string() + "': " + std::strerror(errno));
  }

  /// Index i with t_[i] <= t < t_[i+1], for t_[0] < t < t_[n-1]; starts from the last answer,
  /// since successive calls are close in time.
  std::size_t segment(double t) {
    std::size_t i = cursor_;
    if (t >= t_[i] && t < t_[i + 1]) return i;
    if (i + 2 < t_.size() && t >= t_[i + 1] && t < t_[i + 2]) return cursor_ = i + 1;
    const auto it = std::upper_bound(t_.begin(), t_.end(), t);
    return cursor_ = static_cast<std::size_t>(it - t_.begin()) - 1;
  }

  /// Second derivatives of the natural cubic spline through every column (M = 0 at both ends),
  /// by the Thomas algorithm on the tridiagonal system
  ///   h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}).
  void spline() {
    const std::size_t n = t_.size();
    m_.assign(n * w_, 0.0);
    if (n < 3) return;
    std::vector<double> cprime(n, 0.0);
    for (std::size_t e = 0; e < w_; ++e) {
      std::vector<double> d(n, 0.0);
      for (std::size_t i = 1; i + 1 < n; ++i) {
        const double h0 = t_[i] - t_[i - 1], h1 = t_[i + 1] - t_[i];
        const double rhs = 6 * ((v_[(i + 1) * w_ + e] - v_[i * w_ + e]) / h1 -
                                (v_[i * w_ + e] - v_[(i - 1) * w_ + e]) / h0);
        const double diag = 2 * (h0 + h1) - (i > 1 ? h0 * cprime[i - 1] : 0.0);
        cprime[i] = h1 / diag;
        d[i] = (rhs - (i > 1 ? h0 * d[i - 1] : 0.0)) / diag;
      }
      for (std::size_t i = n - 2; i >= 1; --i)  // M_{n-1} = 0
        m_[i * w_ + e] = d[i] - cprime[i] * m_[(i + 1) * w_ + e];
    }
  }

  Params params_;
  bool cubic_, zero_outside_;
  std::filesystem::path path_;
  bool header_seen_ = false;
  std::size_t columns_ = 0, w_ = 0, cursor_ = 0;
  std::vector<double> t_, v_, m_;  // times; values row-major (n x w); spline M (n x w)
};

}  // namespace

void register_csv_source(Registry& r) {
  r.add<CsvSource>(
      {.name = "csv_source",
       .doc = "Plays back a recorded signal from a CSV file: a time column then one or more "
              "value columns (optional header line; '#' lines skipped); time stamps may be "
              "non-uniform but must increase strictly; values finite. Interpolated linearly or "
              "by a natural cubic spline.",
       .params = {param::string("path", nullptr,
                                "the CSV file; a relative path is taken from the graph file's "
                                "folder (the working directory for graphs without a folder)"),
                  param::choice("interpolation", "linear", "linear or a natural cubic spline",
                                {"linear", "cubic"}),
                  param::choice("outside", "hold",
                                "before the first / after the last time stamp: hold the end "
                                "value or zero",
                                {"hold", "zero"})},
       .inputs = {},
       .outputs = {{"y", "value columns in the file", "the interpolated values"}}});
}

}  // namespace blockflow::builtin
