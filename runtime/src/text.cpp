// Text for messages (text.hpp).
#include "blockflow/text.hpp"

#include <algorithm>
#include <cstdio>

namespace blockflow {

namespace {
/// The edit distance of `a` and `b` when it is below `bound`, else `bound`: only the diagonal
/// band of the table within `bound` of the corner is filled, and the work stops when a row is
/// all at the bound, so the cost is O(min(|a|, |b|) * bound), not O(|a| * |b|).
std::size_t edit_distance(std::string_view a, std::string_view b, std::size_t bound) {
  if (a.size() > b.size()) std::swap(a, b);
  if (b.size() - a.size() >= bound) return bound;
  std::vector<std::size_t> row(b.size() + 1, bound);
  for (std::size_t j = 0; j <= b.size() && j < bound; ++j)
    row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    const std::size_t lo = i >= bound ? i - bound + 1 : 1;
    const std::size_t hi = std::min(b.size(), i + bound - 1);
    std::size_t diag = row[lo - 1];
    row[lo - 1] = lo == 1 && i < bound ? i : bound;
    std::size_t best = row[lo - 1];
    for (std::size_t j = lo; j <= hi; ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({bound, up + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
      best = std::min(best, row[j]);
      diag = up;
    }
    if (hi < b.size()) row[hi + 1] = bound;
    if (best >= bound) return bound;
  }
  return std::min(row[b.size()], bound);
}

}  // namespace

std::size_t utf8_sequence(std::string_view s) {
  const auto byte = [&](std::size_t i) { return static_cast<unsigned char>(s[i]); };
  const unsigned char b0 = byte(0);
  std::size_t n = 0;
  unsigned char lo = 0x80, hi = 0xbf;  // the range of the second byte
  if (b0 >= 0xc2 && b0 <= 0xdf) {
    n = 2;
  } else if (b0 >= 0xe0 && b0 <= 0xef) {
    n = 3;
    if (b0 == 0xe0) lo = 0xa0;
    if (b0 == 0xed) hi = 0x9f;
  } else if (b0 >= 0xf0 && b0 <= 0xf4) {
    n = 4;
    if (b0 == 0xf0) lo = 0x90;
    if (b0 == 0xf4) hi = 0x8f;
  }
  if (n == 0 || s.size() < n || byte(1) < lo || byte(1) > hi) return 0;
  for (std::size_t i = 2; i < n; ++i)
    if (byte(i) < 0x80 || byte(i) > 0xbf) return 0;
  return n;
}

bool is_invisible(std::uint32_t cp) {
  // Ranges of code points, sorted: Cc (C1), Cf, Zl, Zp and Unicode's Default_Ignorable_Code_Point
  // (DerivedCoreProperties.txt), private use, and the noncharacters FDD0-FDEF.
  static constexpr std::uint32_t kRanges[][2] = {
      {0x80, 0x9f},       {0xad, 0xad},       {0x34f, 0x34f},     {0x600, 0x605},
      {0x61c, 0x61c},     {0x6dd, 0x6dd},     {0x70f, 0x70f},     {0x890, 0x891},
      {0x8e2, 0x8e2},     {0x115f, 0x1160},   {0x17b4, 0x17b5},   {0x180b, 0x180f},
      {0x200b, 0x200f},   {0x2028, 0x202e},   {0x2060, 0x206f},   {0x3164, 0x3164},
      {0xe000, 0xf8ff},   {0xfdd0, 0xfdef},   {0xfe00, 0xfe0f},   {0xfeff, 0xfeff},
      {0xffa0, 0xffa0},   {0xfff0, 0xfffb},   {0x110bd, 0x110bd}, {0x110cd, 0x110cd},
      {0x13430, 0x1343f}, {0x1bca0, 0x1bca3}, {0x1d173, 0x1d17a}, {0xe0000, 0xe0fff},
      {0xf0000, 0x10ffff}};
  if ((cp & 0xfffe) == 0xfffe) return true;  // U+xFFFE and U+xFFFF of every plane
  const auto* it = std::upper_bound(std::begin(kRanges), std::end(kRanges), cp,
                                    [](std::uint32_t c, const auto& r) { return c < r[0]; });
  return it != std::begin(kRanges) && cp <= (*(it - 1))[1];
}

std::string mebibytes(double bytes) {
  const double mib = bytes / 1048576.0;
  char text[48];
  // Two decimals from 1 MiB on (1024, 1024.3: a need and a limit near each other stay apart),
  // 3 digits below, powers of ten far above; no trailing zeros.
  std::snprintf(text, sizeof text, mib >= 1 && mib < 1e15 ? "%.2f" : "%.3g", mib);
  std::string s = text;
  if (s.find('.') != std::string::npos && s.find('e') == std::string::npos) {
    s.erase(s.find_last_not_of('0') + 1);
    if (s.back() == '.') s.pop_back();
  }
  return s + " MiB";
}

std::uint32_t utf8_code_point(std::string_view s, std::size_t n) {
  std::uint32_t cp = static_cast<unsigned char>(s[0]) & (0x7fu >> n);  // the lead byte's bits
  for (std::size_t k = 1; k < n; ++k)
    cp = cp << 6 | (static_cast<unsigned char>(s[k]) & 0x3fu);
  return cp;
}

std::string printable_line(std::string_view text) {
  static constexpr char kHex[] = "0123456789ABCDEF";
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
      ++i;
    } else if (c == '\n' || c == '\r' || c == '\t') {
      out += c == '\n' ? "\\n" : c == '\r' ? "\\r" : "\\t";
      ++i;
    } else if (const std::size_t n = c >= 0x80 ? utf8_sequence(text.substr(i)) : 0;
               n > 0 && !is_invisible(utf8_code_point(text.substr(i), n))) {
      out.append(text.substr(i, n));
      i += n;
    } else {
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
      ++i;
    }
  }
  return out;
}

std::string closest_match(std::string_view word, const std::vector<std::string>& candidates) {
  std::string best;
  // A third of the word's length, 2 at least and 8 at most: a typo, not another word.
  std::size_t best_d = std::clamp<std::size_t>(word.size() / 3, 2, 8) + 1;
  for (const auto& c : candidates) {
    const std::size_t d = edit_distance(word, c, best_d);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

std::string json_pointer_token(std::string_view token) {
  std::string out;
  for (char c : token)
    out += c == '~' ? "~0" : c == '/' ? "~1" : std::string(1, c);
  return out;
}

std::string rename_options(std::string text,
                           std::span<const std::pair<std::string_view, std::string_view>> names) {
  for (const auto& [from, to] : names)
    for (std::size_t at = text.find(from); at != std::string::npos;
         at = text.find(from, at + to.size()))
      text.replace(at, from.size(), to);
  return text;
}

std::string join(const std::vector<std::string>& items, std::string_view sep) {
  std::string s;
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (i) s += sep;
    s += items[i];
  }
  return s;
}

std::vector<std::string> split(std::string_view s, char sep) {
  std::vector<std::string> out;
  std::size_t start = 0;
  for (std::size_t p; (p = s.find(sep, start)) != std::string_view::npos; start = p + 1)
    out.emplace_back(s.substr(start, p - start));
  out.emplace_back(s.substr(start));
  return out;
}

}  // namespace blockflow
