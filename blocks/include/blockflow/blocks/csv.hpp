// The one reading of CSV text that csv_source and `blockflow plot` share: fields separated by
// commas, the spaces and tabs around them trimmed, a line's trailing '\r' dropped; blank lines
// and lines that start with '#' are skipped; a number is a whole field that std::from_chars
// reads, with an optional leading '+'.
#pragma once

#include <charconv>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace blockflow::csv {

/// Splits a line at commas into trimmed fields (into `out`, reused).
inline void split_fields(std::string_view line, std::vector<std::string_view>& out) {
  out.clear();
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    std::string_view f =
        line.substr(start, comma == std::string_view::npos ? line.npos : comma - start);
    while (!f.empty() && (f.front() == ' ' || f.front() == '\t'))
      f.remove_prefix(1);
    while (!f.empty() && (f.back() == ' ' || f.back() == '\t'))
      f.remove_suffix(1);
    out.push_back(f);
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
}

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
inline std::string quoted(std::string_view f) {
  constexpr std::size_t kLongest = 40;
  std::string out = "'";
  for (std::size_t i = 0; i < f.size() && i < kLongest; ++i) {
    const auto c = static_cast<unsigned char>(f[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  return out + (f.size() > kLongest ? "...'" : "'");
}

}  // namespace blockflow::csv
