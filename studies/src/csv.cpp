// The CSV text of a study's files (csv.hpp).
#include "csv.hpp"

#include <cmath>

#include <dragonbox/dragonbox_to_chars.h>

namespace blockflow::study::csv {

std::string number(double v) {
  if (!std::isfinite(v)) return std::isnan(v) ? "" : v > 0 ? "inf" : "-inf";
  char buf[jkj::dragonbox::max_output_string_length<jkj::dragonbox::ieee754_binary64> + 1];
  return std::string(buf, jkj::dragonbox::to_chars_n(v, buf));
}

std::string field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (const char c : s)
    out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string value_field(const json& v) {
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

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  return out;
}

}  // namespace blockflow::study::csv
