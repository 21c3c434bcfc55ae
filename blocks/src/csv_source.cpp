// csv_source: plays back a recorded signal. The file has a time column followed by one or more
// value columns (comma separated, an optional header line, '#' comment lines and blank lines
// skipped). Time stamps may be non-uniform but must increase strictly; every value must be a
// finite number. Between samples the signal is interpolated linearly or by a natural cubic
// spline; outside [t_first, t_last] it holds the end value or is zero.
#include <cmath>
#include <fstream>

#include "blockflow/block.hpp"
#include "blockflow/blocks/csv.hpp"
#include "blockflow/registry.hpp"
#include "util.hpp"

namespace blockflow::builtin {
namespace {

using csv::blank_or_comment;
using csv::parse_number;
using csv::split_fields;

class CsvSource final : public Batched<CsvSource> {
  friend Batched<CsvSource>;

 public:
  explicit CsvSource(const Params& p)
      : params_(p),
        cubic_(p.choice("interpolation", {"linear", "cubic"}) == "cubic"),
        zero_outside_(p.choice("outside", {"hold", "zero"}) == "zero") {
    // Relative paths are taken from the graph's folder (BuildInfo::input_dir); absolute ones and
    // ".." escapes only with --allow-outside-paths.
    const BuildInfo* b = p.build();
    path_ = b ? p.path_inside("path", b->input_dir, b->allow_outside_paths, "the graph's folder")
              : std::filesystem::path(p.string("path"));
    // The width comes from the first data line; the whole file is read by configure(), once the
    // buffer limit is known.
    if (std::error_code ec; std::filesystem::is_directory(path_, ec))
      p.fail("path", "'" + path_.string() + "' is a folder, expected a file");
    std::ifstream in(path_);
    if (!in) p.fail("path", "cannot open '" + path_.string() + "'");
    std::string line;
    std::vector<std::string_view> fields;
    std::size_t lineno = 0, header_line = 0, header_columns = 0;
    while (std::getline(in, line)) {
      if (++lineno == 1) csv::drop_byte_order_mark(line);
      if (blank_or_comment(line)) continue;
      split_fields(line, fields);
      double v;
      if (!parse_number(fields[0], v) && !header_seen_) {  // a header line
        header_seen_ = true;
        header_line = lineno;
        header_columns = fields.size();
        continue;
      }
      columns_ = fields.size();
      break;
    }
    // A header names the columns: one that disagrees with the rows is a mislabelled file.
    if (header_seen_ && columns_ > 0 && header_columns != columns_)
      p.fail("path", where(lineno) + "has " + std::to_string(columns_) +
                         " columns, the header (line " + std::to_string(header_line) + ") " +
                         std::to_string(header_columns));
    if (columns_ < 2)
      p.fail("path", where(0) + (columns_ == 0 ? "has no data rows"
                                               : "needs a time column and at least one value "
                                                 "column, got 1 column"));
    declare_output("y", static_cast<int>(columns_ - 1));
  }

 protected:
  void do_configure(const Configuration& c) override {
    if (c.reads_file) c.reads_file(path_, "path");
    const std::size_t limit = c.build->max_buffer_bytes;
    w_ = columns_ - 1;
    t_.clear();
    v_.clear();
    std::ifstream in(path_);
    if (!in) params_.fail("path", "cannot open '" + path_.string() + "'");
    std::string line;
    std::vector<std::string_view> fields;
    std::size_t lineno = 0, prev_line = 0;
    bool header_skipped = false;
    const double per_row = 8.0 * (1 + w_ * (cubic_ ? 2 : 1));
    while (std::getline(in, line)) {
      if (++lineno == 1) csv::drop_byte_order_mark(line);
      if (blank_or_comment(line)) continue;
      split_fields(line, fields);
      double v;
      if (t_.empty() && header_seen_ && !header_skipped) {
        header_skipped = true;
        continue;
      }
      if (fields.size() != columns_)
        fail_line(lineno, "has " + std::to_string(fields.size()) + " columns, expected " +
                              std::to_string(columns_) + " (time and " + std::to_string(w_) +
                              " values)");
      if (per_row * static_cast<double>(t_.size() + 1) > static_cast<double>(limit))
        fail_line(lineno, "the data need more than the " + mebibytes(limit) + " buffer limit");
      for (std::size_t k = 0; k < columns_; ++k) {
        const std::string col = "column " + std::to_string(k + 1);
        if (!parse_number(fields[k], v))
          fail_line(lineno, col + ": " + csv::quoted(fields[k]) + " is not a number");
        if (!std::isfinite(v))
          fail_line(lineno, col + ": non-finite value " + csv::quoted(fields[k]));
        if (k == 0) {
          if (!t_.empty() && !(v > t_.back()))
            fail_line(lineno, "time " + Params::show(v) + " is not after the previous time " +
                                  Params::show(t_.back()) + " (line " + std::to_string(prev_line) +
                                  "): time stamps must increase strictly");
          t_.push_back(v);
        } else {
          v_.push_back(v);
        }
      }
      prev_line = lineno;
    }
    if (t_.size() < 2)
      params_.fail("path",
                   where(0) + "needs at least 2 data rows, got " + std::to_string(t_.size()));
    if (cubic_) spline();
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
  r.add({.name = "csv_source",
         .doc = "Plays back a recorded signal from a CSV file: a time column then one or more "
                "value columns (optional header line; '#' lines skipped); time stamps may be "
                "non-uniform but must increase strictly; values finite. Interpolated linearly or "
                "by a natural cubic spline.",
         .params = {{"path", nullptr,
                     "the CSV file; a relative path is taken from the graph file's folder (the "
                     "working directory for graphs without a folder)"},
                    {"interpolation", "linear", "\"linear\" or \"cubic\" (natural spline)"},
                    {"outside", "hold",
                     "before the first / after the last time stamp: \"hold\" the end value or "
                     "\"zero\""}},
         .inputs = {},
         .outputs = {{"y", "value columns in the file", "the interpolated values"}},
         .factory = [](const Params& p) { return make_block<CsvSource>(p); }});
}

}  // namespace blockflow::builtin
