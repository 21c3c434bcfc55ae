// blockflow's one CSV dialect, read and written by csv_source and csv_sink, studies' files and
// `blockflow plot`: fields separated by commas, lines ending in '\n' (a '\r' before it is
// dropped on reading); RFC 4180 quoting, a field in double quotes holding commas, line breaks
// and doubled quotes; on reading, the spaces and tabs around a field are trimmed, and blank lines
// and lines that start with '#' are skipped; a UTF-8 byte-order mark before the first line is
// dropped. A number is a whole field that std::from_chars reads, with an optional leading '+';
// numbers are written as the shortest digits that read back to the same double.
#pragma once

#include <charconv>
#include <cstddef>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <nlohmann/json.hpp>

namespace blockflow::csv {

// ---- writing ---------------------------------------------------------------------------------

/// The most characters write_number() writes: -2.2250738585072014E-308.
inline constexpr std::size_t kNumberChars = 24;

/// Writes `v` at `out` (room for kNumberChars) and returns the end: the shortest digits that read
/// back to `v`, in Dragonbox's layout (1.25E-3, -3.5E0, 0E0); NaN as nothing (an empty cell),
/// infinities as inf and -inf.
char* write_number(double v, char* out) noexcept;
/// write_number() as a string.
std::string number(double v);
/// A text field: in double quotes, its quotes doubled (RFC 4180), when reading it back would
/// otherwise change it: when it holds a comma, a quote or a line break, begins or ends with a
/// space or a tab, or begins with '#'.
std::string field(std::string_view text);
/// A JSON value in a cell: integers and other numbers as numbers, strings as text fields, the
/// rest as their JSON text in a field.
std::string value_field(const nlohmann::json& v);
/// The fields, already written as fields, joined by commas, with the line's '\n'.
std::string line(const std::vector<std::string>& fields);

// ---- reading ---------------------------------------------------------------------------------

/// Drops the UTF-8 byte-order mark that some programs (spreadsheets) write before a file's first
/// line: it is not part of the line's first field. Called on the first line only.
inline void drop_byte_order_mark(std::string& first_line) {
  if (first_line.starts_with("\xEF\xBB\xBF")) first_line.erase(0, 3);
}

/// True for a line with nothing but white space, or whose first other character is '#'.
inline bool blank_or_comment(std::string_view line) {
  const auto p = line.find_first_not_of(" \t\r");
  return p == std::string_view::npos || line[p] == '#';
}

/// Follows a record's quoting a character at a time, for a reader that finds where records end
/// in text it reads: a line break ends a record only outside quotes. Only a quote that begins a
/// field (after its blanks) opens a quoted field; in one, a doubled quote is a quote and a single
/// one closes it.
class QuoteState {
 public:
  void add(char c) {
    if (quoted_) {
      if (c == '"') {
        quoted_ = false;
        just_closed_ = true;
      }
      return;
    }
    if (just_closed_ && c == '"') {  // "" in a quoted field
      quoted_ = true;
      just_closed_ = false;
      return;
    }
    just_closed_ = false;
    if (c == ',') {
      field_start_ = true;
    } else if (c != ' ' && c != '\t') {
      quoted_ = field_start_ && c == '"';
      field_start_ = false;
    }
  }
  bool inside_quotes() const { return quoted_; }
  /// At the start of a record.
  void reset() { *this = QuoteState(); }

 private:
  bool quoted_ = false, field_start_ = true, just_closed_ = false;
};

/// False when `text` ends inside a quoted field: the record goes on after the line break, and a
/// reader appends '\n' and the next line before splitting it.
inline bool record_complete(std::string_view text) {
  QuoteState q;
  for (const char c : text)
    q.add(c);
  return !q.inside_quotes();
}

/// Splits a record (one line, or lines joined by record_complete()) into its fields, into `out`
/// (reused): views into `record`, whose quoted fields are unquoted in place. Returns "" or what
/// is wrong with the quoting ("a quoted field ends before the line does", "a field has a quote
/// inside it", "a quoted field is not closed"), for the caller to say with the file and line.
std::string_view split_fields(std::string& record, std::vector<std::string_view>& out);

/// Parses a number; false when `f` is not one in full.
inline bool parse_number(std::string_view f, double& v) {
  if (!f.empty() && f.front() == '+') {
    f.remove_prefix(1);
    if (!f.empty() && (f.front() == '-' || f.front() == '+')) return false;  // one sign
  }
  const auto r = std::from_chars(f.data(), f.data() + f.size(), v);
  return r.ec == std::errc() && r.ptr == f.data() + f.size() && !f.empty();
}

/// A field as messages quote it: in single quotes, bytes that are not printable as \xNN, and
/// cut after 40 characters ("...").
std::string quoted(std::string_view f);

}  // namespace blockflow::csv
