// blockflow's CSV dialect (blockflow/csv.hpp).
#include "blockflow/csv.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <dragonbox/dragonbox_to_chars.h>

namespace blockflow::csv {

static_assert(jkj::dragonbox::max_output_string_length<jkj::dragonbox::ieee754_binary64> ==
              kNumberChars);

char* write_number(double v, char* out) noexcept {
  if (std::isfinite(v)) [[likely]]
    return jkj::dragonbox::to_chars_n(v, out);
  if (std::isnan(v)) return out;
  if (v < 0) *out++ = '-';
  return std::copy_n("inf", 3, out);
}

std::string number(double v) {
  char buf[kNumberChars];
  return std::string(buf, write_number(v, buf));
}

std::string field(std::string_view text) {
  const auto blank = [](char c) { return c == ' ' || c == '\t'; };
  if (text.find_first_of(",\"\r\n") == std::string_view::npos &&
      (text.empty() || (!blank(text.front()) && !blank(text.back()) && text.front() != '#')))
    return std::string(text);
  std::string out = "\"";
  for (const char c : text) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string value_field(const nlohmann::json& v) {
  if (v.is_number_integer()) return v.dump();
  if (v.is_number()) return number(v.get<double>());
  if (v.is_string()) return field(v.get<std::string>());
  return field(v.dump());
}

std::string line(const std::vector<std::string>& fields) {
  std::string line;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    if (i) line += ',';
    line += fields[i];
  }
  return line + "\n";
}

namespace {

bool blank(char c) {
  return c == ' ' || c == '\t';
}

}  // namespace

std::string_view split_fields(std::string& record, std::vector<std::string_view>& out) {
  out.clear();
  char* d = record.data();
  std::size_t n = record.size();
  if (n > 0 && d[n - 1] == '\r') --n;
  // Read at r, written at w <= r: an unquoted field stays where it is, a quoted one loses its
  // quotes, and each view ends before the next field is written.
  std::size_t r = 0, w = 0;
  while (true) {
    while (r < n && blank(d[r]))
      ++r;
    const std::size_t start = w;
    if (r < n && d[r] == '"') {
      bool closed = false;
      for (++r; r < n;) {
        if (d[r] == '"') {
          if (r + 1 < n && d[r + 1] == '"') {
            d[w++] = '"';
            r += 2;
            continue;
          }
          ++r;
          closed = true;
          break;
        }
        d[w++] = d[r++];
      }
      if (!closed) return "a quoted field is not closed";
      while (r < n && blank(d[r]))
        ++r;
      if (r < n && d[r] != ',') return "a quoted field has more after its closing quote";
    } else {
      while (r < n && d[r] != ',')
        d[w++] = d[r++];
      while (w > start && blank(d[w - 1]))
        --w;
    }
    out.emplace_back(d + start, w - start);
    if (r >= n) return {};
    ++r;  // the comma
  }
}

std::string quoted(std::string_view f) {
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
