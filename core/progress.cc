#include "core/progress.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cstdio>

namespace holocap {

Progress::Progress(std::string label, int64_t total, double interval_s)
    : label_(std::move(label)),
      total_(total),
      interval_s_(interval_s),
      tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_) {}

Progress::~Progress() { Finish(); }

std::string Progress::Line(int64_t done, const std::string& note) const {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double fps = elapsed > 0 ? done / elapsed : 0.0;
  std::string eta = "--";
  if (fps > 0 && total_ > done) eta = fmt::format("{:.0f} s", (total_ - done) / fps);
  if (total_ <= done) eta = "0 s";
  std::string line = fmt::format("{}: {}/{} frames, {:.2f} fps, ETA {}", label_, done, total_, fps, eta);
  if (!note.empty()) line += ", " + note;
  return line;
}

void Progress::Update(int64_t done, const std::string& note) {
  last_done_ = done;
  last_note_ = note;
  const auto now = std::chrono::steady_clock::now();
  if (tty_) {
    const int width = 24;
    const int filled = total_ > 0 ? static_cast<int>(width * std::min<int64_t>(done, total_) / total_) : 0;
    std::fprintf(stderr, "\r[%s%s] %s\033[K", std::string(filled, '#').c_str(),
                 std::string(width - filled, ' ').c_str(), Line(done, note).c_str());
    std::fflush(stderr);
    return;
  }
  if (std::chrono::duration<double>(now - last_print_).count() >= interval_s_) {
    spdlog::info("{}", Line(done, note));
    last_print_ = now;
  }
}

void Progress::Finish() {
  if (finished_) return;
  finished_ = true;
  if (tty_) {
    std::fprintf(stderr, "\n");
  } else {
    spdlog::info("{}", Line(last_done_, last_note_));
  }
}

}  // namespace holocap
