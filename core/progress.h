// Progress for long jobs (libraries.md §9): on a TTY one redrawn line on stderr (done/total, fps,
// ETA); otherwise a plain log line every `interval_s` seconds and at the end, never carriage
// returns into a log file. Respects NO_COLOR by drawing no bar characters other than ASCII.
//
// Example usage:
//   Progress progress("scan", reader->info().frame_count);
//   for (...) { ...; progress.Update(i + 1); }
//   progress.Finish();
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace holocap {

class Progress {
 public:
  Progress(std::string label, int64_t total, double interval_s = 5.0);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // `done` items finished so far; `note` is appended (e.g. "tracking ok").
  void Update(int64_t done, const std::string& note = "");
  // Ends the bar line (TTY) or logs the final line. Called by the destructor if needed.
  void Finish();

  // The text of the line, without bar or control characters (for tests and logs).
  std::string Line(int64_t done, const std::string& note) const;

 private:
  std::string label_;
  int64_t total_;
  double interval_s_;
  bool tty_;
  bool finished_ = false;
  int64_t last_done_ = 0;
  std::string last_note_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_print_;
};

}  // namespace holocap
