// The CSV text of a study's files: numbers as csv_sink writes them, RFC 4180 quoting, and the
// fields of a line read back (--resume).
#pragma once

#include <string>
#include <vector>

#include "blockflow/diagram.hpp"

namespace blockflow::study::csv {

/// A number as csv_sink writes it: the shortest digits that read back to the same double; NaN
/// as an empty cell.
std::string number(double v);
/// A CSV field: quoted (RFC 4180) when it holds a comma, a quote or a line break.
std::string field(const std::string& s);
/// A key's value in a CSV cell: numbers as numbers, strings as themselves, the rest as JSON.
std::string value_field(const json& v);
/// The fields joined by commas, with a line break.
std::string line(const std::vector<std::string>& fields);
/// The fields of one CSV line (RFC 4180 quoting; `line` without its line break).
std::vector<std::string> split(const std::string& line);

}  // namespace blockflow::study::csv
