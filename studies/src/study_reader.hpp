// Reading a study document: its errors at JSON pointers of the study file, and its lists of
// values (a JSON array, a linspace or a logspace). Shared by the parts of the study reader
// (study_file.cpp, study_minimize.cpp, study_plots.cpp).
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "blockflow/error.hpp"
#include "blockflow/params.hpp"
#include "blockflow/study.hpp"

namespace blockflow::study {

/// JSON pointer escaping of one reference token (RFC 6901): "~" -> "~0", "/" -> "~1".
inline std::string token(const std::string& key) {
  std::string out;
  for (const char c : key)
    out += c == '~' ? std::string("~0") : c == '/' ? std::string("~1") : std::string(1, c);
  return out;
}

/// A list of values as written: a JSON array, {"linspace": [a, b, n]} or {"logspace": [a, b, n]}
/// (exponents of 10, as numpy's), its shape checked and its values not made yet.
struct List {
  const json* items = nullptr;  ///< the array; nullptr for a linspace or logspace
  double lo = 0, hi = 0;
  std::size_t n = 0;  ///< how many values
  bool log = false;
  std::string at;  ///< the linspace's or logspace's pointer
};

class Reader {
 public:
  explicit Reader(const std::string& file) : file_(file) {}
  [[noreturn]] void fail(const std::string& pointer, const std::string& message) const {
    throw GraphError(file_, pointer, message);
  }

  /// The shape of a list of values at `pointer`: how many there are, without making them.
  List list(const json& v, const std::string& pointer) const {
    if (v.is_array()) {
      if (v.empty()) fail(pointer, "must list at least one value");
      return {.items = &v, .n = v.size()};
    }
    if (v.is_object() && v.size() == 1 && (v.contains("linspace") || v.contains("logspace"))) {
      const bool log = v.contains("logspace");
      const std::string form = log ? "logspace" : "linspace";
      const json& a = v[form];
      const std::string at = pointer + "/" + form;
      if (!a.is_array() || a.size() != 3 || !a[0].is_number() || !a[1].is_number() ||
          !a[2].is_number_integer())
        fail(at, "must be [start, stop, count]: two numbers and a whole count");
      const std::int64_t n = a[2].get<std::int64_t>();
      if (n < 1 || n > 1000000) fail(at + "/2", "must be a count from 1 to 1000000");
      return {.lo = a[0].get<double>(),
              .hi = a[1].get<double>(),
              .n = static_cast<std::size_t>(n),
              .log = log,
              .at = at};
    }
    fail(pointer,
         "must be a list of values, {\"linspace\": [a, b, n]} or {\"logspace\": [a, b, n]}");
  }

  /// The values of `l`.
  std::vector<json> values(const List& l) const {
    if (l.items) return {l.items->begin(), l.items->end()};
    std::vector<json> out;
    out.reserve(l.n);
    for (std::size_t i = 0; i < l.n; ++i) {
      // numpy's: start + i * step, the last exactly stop.
      const double x = l.n == 1       ? l.lo
                       : i == l.n - 1 ? l.hi
                                      : l.lo + static_cast<double>(i) *
                                                   ((l.hi - l.lo) / static_cast<double>(l.n - 1));
      const double value = l.log ? std::pow(10.0, x) : x;
      if (!std::isfinite(value))
        fail(l.at, "gives " + Params::show(value) + " at index " + std::to_string(i));
      out.emplace_back(value);
    }
    return out;
  }

 private:
  std::string file_;
};

/// Marks a key as varied by the study (at `pointer` of the study file): a key varied twice, or
/// also fixed in /set, is refused there.
using ClaimKey = std::function<void(const std::string& key, const std::string& pointer)>;

/// The study's "minimize" object `m`: the metric, the key and its bounds, the scale, the
/// tolerance and the most evaluations. The metric is checked against the graph later.
/// @throws GraphError
Minimize read_minimize(const Reader& r, const json& m, const ClaimKey& claim);

/// The study's "plots" list: each figure's axes against the study's varied keys and metric
/// columns, its scales and its file name. @throws GraphError
std::vector<StudyPlot> read_plots(const Reader& r, const json& plots, const StudySpec& s);

}  // namespace blockflow::study
