// What `blockflow run` shows while and after it runs: a progress bar on a terminal, and the
// run summary as JSON for scripts (--json).
#include <algorithm>
#include <cmath>
#include <cstring>

#include <sys/ioctl.h>
#include <unistd.h>

#include "commands.hpp"

namespace blockflow::cli {

namespace {

constexpr double kQuietSeconds = 0.3;   // short runs show nothing
constexpr double kRedrawSeconds = 0.2;  // at most 5 redraws a second

std::string duration_text(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const long total = std::lround(s);
  char buf[32];
  if (total >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", total / 3600, total / 60 % 60, total % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld:%02ld", total / 60, total % 60);
  return buf;
}

int terminal_columns(std::FILE* f) {
  winsize ws{};
  if (::ioctl(::fileno(f), TIOCGWINSZ, &ws) == 0 && ws.ws_col > 20) return ws.ws_col;
  return 80;
}

}  // namespace

bool stderr_is_terminal() {
  return ::isatty(STDERR_FILENO) == 1;
}

ProgressBar::ProgressBar(std::FILE* out, const BuildInfo& info)
    : out_(out), info_(info), start_(std::chrono::steady_clock::now()), last_(start_) {}

std::int64_t ProgressBar::every(const BuildInfo& info) {
  // About a thousand calls per run, and at least one every thousand steps, so that slow diagrams
  // still redraw often; each call costs a clock read.
  return std::clamp<std::int64_t>(info.steps / 1000, 1, 1000);
}

void ProgressBar::update(double t, double fraction) {
  const auto now = std::chrono::steady_clock::now();
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  if (elapsed < kQuietSeconds ||
      std::chrono::duration<double>(now - last_).count() < kRedrawSeconds)
    return;
  last_ = now;
  fraction = std::clamp(fraction, 0.0, 1.0);
  const double steps_done = fraction * static_cast<double>(info_.steps);
  const double rate = steps_done / elapsed;
  const double left = fraction > 0 ? elapsed * (1 - fraction) / fraction : NAN;
  char text[160];
  std::snprintf(text, sizeof text, " %3d%%  t = %.4g / %.4g s  %.3g steps/s  %s left",
                static_cast<int>(fraction * 100), t, info_.t_end, rate,
                duration_text(left).c_str());
  const int cols = terminal_columns(out_);
  const int bar = std::clamp(cols - static_cast<int>(std::strlen(text)) - 3, 0, 40);
  std::string line = "\r";
  if (bar > 0) {
    const int filled = static_cast<int>(std::lround(fraction * bar));
    line += "[" + std::string(filled, '#') + std::string(bar - filled, '.') + "]";
  }
  line += text;
  if (static_cast<int>(line.size()) > cols) line.resize(cols);
  line += "\033[K";
  std::fputs(line.c_str(), out_);
  std::fflush(out_);
  drawn_ = true;
}

void ProgressBar::clear() {
  if (!drawn_) return;
  std::fputs("\r\033[K", out_);
  std::fflush(out_);
  drawn_ = false;
}

void print_study_progress(const study::Progress& p) {
  // At most 5 redraws a second: a study of short runs finishes hundreds a second.
  static double last = -1;
  if (p.done != p.total && p.seconds - last < 0.2) return;
  last = p.seconds;
  const double rate = p.seconds > 0 ? static_cast<double>(p.done) / p.seconds : 0;
  const double left = rate > 0 ? static_cast<double>(p.total - p.done) / rate : 0;
  std::fprintf(stderr, "\r\033[K%zu/%zu runs, %zu failed, %.1f runs/s, %.0f s left", p.done,
               p.total, p.failed, rate, left);
  std::fflush(stderr);
}

}  // namespace blockflow::cli
