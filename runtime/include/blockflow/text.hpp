// Text for messages, shared by the runtime, the blocks and the CLI: UTF-8 sequences and code
// points, what a reader would not see, one printable line, the closest match of a misspelt name,
// JSON pointer tokens, lists and sizes.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace blockflow {

/// The length of the well-formed UTF-8 sequence at the start of `s` (RFC 3629: no overlong
/// forms, no surrogates, nothing above U+10FFFF), or 0.
std::size_t utf8_sequence(std::string_view s);
/// `bytes` in MiB for messages, with the unit: "24 MiB", "0.0977 MiB", "1024.3 MiB", "1.72e+298
/// MiB".
std::string mebibytes(double bytes);
inline std::string mebibytes(std::size_t bytes) {
  return mebibytes(static_cast<double>(bytes));
}
/// The code point of the `n`-byte sequence at the start of `s`, n = utf8_sequence(s) > 0.
std::uint32_t utf8_code_point(std::string_view s, std::size_t n);

/// Whether code point `cp` shows nothing of its own where it stands: a C1 control, a format
/// character (the bidirectional controls, U+200B, U+FEFF, the tags U+E0001-U+E007F, ...), a line
/// or paragraph separator, a default-ignorable code point (U+3164, the variation selectors, ...),
/// a private-use code point or a noncharacter.
bool is_invisible(std::uint32_t cp);

/// `text` as one line safe to print: line breaks, tabs and other control characters as
/// \n, \r, \t or \xHH (invisible code points, is_invisible, as the \xHH of their UTF-8 bytes), and
/// bytes that are not UTF-8 as \xHH; other UTF-8 stays as it is. A message may quote a key, a
/// value or a path from the input, which may hold anything.
std::string printable_line(std::string_view text);

/// The candidate closest to `word` by edit distance, or "" when none is reasonably close.
std::string closest_match(std::string_view word, const std::vector<std::string>& candidates);

/// `token` as one reference token of a JSON pointer (RFC 6901: '~' as "~0", '/' as "~1"), e.g.
/// a block id in "/blocks/<id>".
std::string json_pointer_token(std::string_view token);

/// "a, b, c" for error messages.
/// How a lower layer (runtime, blocks, studies) names a build option in a message: the
/// BuildOptions member, in backticks. Each front end gives the options its own names
/// (rename_options): the CLI its flags, the Python module its keywords.
inline constexpr std::string_view kBufferLimitOption = "`max_buffer_bytes`";
inline constexpr std::string_view kOutsidePathsOption = "`allow_outside_paths`";
inline constexpr std::string_view kPluginPathOption = "`plugin_path`";
inline constexpr std::string_view kSetOption = "`set`";        // a KEY=VALUE override of the graph
inline constexpr std::string_view kResumeOption = "`resume`";  // StudyOptions::resume
inline constexpr std::string_view kOutDirOption = "`out_dir`";
inline constexpr std::string_view kJobsOption = "`jobs`";
inline constexpr std::string_view kNoPlotsOption = "`plots = false`";  // a run without figures

/// `text` with each option named as `names` maps it ({kBufferLimitOption, "--max-buffer-mb"}).
std::string rename_options(std::string text,
                           std::span<const std::pair<std::string_view, std::string_view>> names);

std::string join(const std::vector<std::string>& items, std::string_view sep = ", ");
/// The pieces of `s` between the separators: "a,,b" -> {"a", "", "b"}; "" -> {""}.
std::vector<std::string> split(std::string_view s, char sep);

/// " (did you mean 'x'?)" or "".
inline std::string did_you_mean(std::string_view word, const std::vector<std::string>& candidates) {
  std::string m = closest_match(word, candidates);
  return m.empty() ? std::string() : " (did you mean '" + m + "'?)";
}

}  // namespace blockflow
