// --resume (resume.hpp).
#include "resume.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <system_error>

#include "blockflow/csv.hpp"

namespace blockflow::study {
namespace {

namespace fs = std::filesystem;

/// --resume: indexes the rows of runs.csv.partial into `earlier` and opens it to append to;
/// nullopt when there is none.
std::optional<RowLog> resume_log(const StudySpec& s, const StudyOptions& o, const fs::path& partial,
                                 const std::string& header, const json& identity,
                                 EarlierRows& earlier) {
  struct stat st {};
  if (::lstat(partial.c_str(), &st) != 0) {
    if (errno == ENOENT) return std::nullopt;
    throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
  }
  const std::string fix = "remove it, or run without " + std::string(kResumeOption);
  auto refuse_kind = [&](mode_t mode) {
    if (S_ISREG(mode)) return;
    const char* kind = S_ISDIR(mode)    ? "a folder"
                       : S_ISLNK(mode)  ? "a symbolic link"
                       : S_ISFIFO(mode) ? "a FIFO"
                       : S_ISSOCK(mode) ? "a socket"
                                        : "a device";
    throw GraphError(
        partial.string(), "",
        std::string("is ") + kind + ", not the regular file of a study's rows: " + fix);
  };
  refuse_kind(st.st_mode);
  const json record = read_record(o.out_dir / kPartialRecord);
  check_same_study(s, record, identity, "the study of '" + partial.string() + "'", fix);
  // O_NOFOLLOW and O_NONBLOCK: what was put there since lstat is not followed or waited for.
  FileDescriptor fd(
      ::open(partial.c_str(), O_RDWR | O_APPEND | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC));
  if (!fd) throw RunError("cannot open '" + partial.string() + "': " + std::strerror(errno));
  if (::fstat(fd.get(), &st) != 0)
    throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
  refuse_kind(st.st_mode);
  FileDescriptor reading(::dup(fd.get()));
  if (!reading) throw RunError("cannot read '" + partial.string() + "': " + std::strerror(errno));
  earlier.open(std::move(reading), partial, header);
  RowLog log(partial, std::move(fd));
  if (earlier.header_missing()) log.append(header);
  return log;
}

}  // namespace

void EarlierRows::open(FileDescriptor fd, const fs::path& file, const std::string& header) {
  fd_ = std::move(fd);
  file_ = file;
  std::uint64_t at = 0, line_start = 0, whole = 0;  // whole: the end of the last whole line
  std::string line;
  bool first = true, too_long = false;
  csv::QuoteState quotes;  // a line break in a quoted field (an error's text) is in the row
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::pread(fd_.get(), buf, sizeof buf, static_cast<off_t>(at));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw RunError("cannot read '" + file.string() + "': " + std::strerror(errno));
    if (n == 0) break;
    for (ssize_t i = 0; i < n; ++i) {
      const char c = buf[i];
      if (c != '\n' || quotes.inside_quotes()) {
        quotes.add(c);
        // A row longer than any this study writes is none of its rows; only its length counts.
        if (line.size() < kLongestRow)
          line += c;
        else
          too_long = true;
        continue;
      }
      const std::uint64_t next = at + static_cast<std::uint64_t>(i) + 1;
      if (first) {
        if (too_long || line + "\n" != header) throw other_study();
        first = false;
      } else if (const auto run = run_of(line); run && !too_long) {
        index_.push_back({*run, line_start});
      }
      line.clear();
      quotes.reset();
      too_long = false;
      line_start = whole = next;
    }
    at += static_cast<std::uint64_t>(n);
  }
  if (first && at > 0 && !header.starts_with(line)) throw other_study();
  if (whole != at && ::ftruncate(fd_.get(), static_cast<off_t>(whole)) != 0)
    throw RunError("cannot cut the row cut short off '" + file.string() +
                   "': " + std::strerror(errno));
  // Every row of a run, in the file's order (a run may have two: one of an earlier study, and
  // the one made again after it).
  std::stable_sort(index_.begin(), index_.end(),
                   [](const At& a, const At& b) { return a.run < b.run; });
  header_missing_ = whole == 0;
}

std::string EarlierRows::read_at(At& at) {
  std::string line;
  csv::QuoteState quotes;
  char buf[4096];
  for (std::uint64_t pos = at.offset;;) {
    const ssize_t n = ::pread(fd_.get(), buf, sizeof buf, static_cast<off_t>(pos));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // cannot be: the index holds whole rows only
    const auto end = static_cast<std::size_t>(n);
    std::size_t i = 0;
    for (; i < end && (buf[i] != '\n' || quotes.inside_quotes()); ++i)
      quotes.add(buf[i]);
    line.append(buf, i);
    if (i < end) break;  // the row's own line break
    pos += end;
  }
  at.offset = kHandedOut;
  return line + "\n";
}

std::optional<std::size_t> EarlierRows::run_of(const std::string& line) {
  std::size_t run = 0;
  const auto [end, ec] = std::from_chars(line.data(), line.data() + line.size(), run);
  if (ec != std::errc() || end == line.data() || end == line.data() + line.size() || *end != ',')
    return std::nullopt;
  return run;
}

RowLog open_runs_log(const StudySpec& s, const StudyOptions& o, const std::string& header,
                     const json& identity, EarlierRows& earlier) {
  const fs::path partial = o.out_dir / kPartial;
  if (o.resume)
    if (std::optional<RowLog> log = resume_log(s, o, partial, header, identity, earlier))
      return std::move(*log);
  // An earlier study's rows go first, then the record of what the new rows are of, then they:
  // never may a record stand beside rows of another study.
  fs::remove(partial);
  write_file(o.out_dir, kPartialRecord, identity.dump() + "\n");
  return RowLog(partial, header);
}

std::optional<RunResult> kept_result(const std::vector<std::string>& rows, const Plan& plan,
                                     const RowSchema& schema) {
  for (const std::string& row : rows)
    if (std::optional<RunResult> kept = schema.parse_row(row.substr(0, row.size() - 1))) {
      kept->over = plan.over;
      if (kept->run == plan.run && kept->point == plan.point && kept->replicate == plan.replicate &&
          schema.row(*kept) == row)
        return kept;
    }
  return std::nullopt;
}

std::optional<StudyResult> completed_before(const StudySpec& s, const StudyOptions& o,
                                            const json& identity) {
  std::error_code ec;
  const fs::path runs = o.out_dir / "runs.csv";
  if (fs::exists(fs::symlink_status(o.out_dir / kPartial, ec)) || !fs::exists(runs, ec))
    return std::nullopt;
  const json report = read_record(o.out_dir / "study.json");
  const json was = report.is_object() ? report.value("identity", json()) : json();
  check_same_study(s, was, identity, "the study of '" + runs.string() + "'",
                   "run without " + std::string(kResumeOption) + " to make it again");
  StudyResult done{.complete_before = true};
  done.done = done.resumed = report.value("runs", std::size_t{0});
  done.failed = report.value("failed", std::size_t{0});
  for (const char* f : {"runs.csv", "summary.csv", "minimize.csv", "study.json"})
    if (fs::exists(o.out_dir / f, ec)) done.files.push_back(o.out_dir / f);
  return done;
}

}  // namespace blockflow::study
