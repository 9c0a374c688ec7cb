#pragma once
// The live progress line of `qtraj solve`, `plan` and `mpc`: one line on stderr, rewritten in
// place with \r, only when stderr is a terminal (nothing in pipes, files and logs); erased when
// the work ends so that the summary follows on a clean line.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>

namespace qtraj::cli {

class ProgressLine {
 public:
  // enabled: the command's own switch (not --quiet, not --no-progress).
  explicit ProgressLine(bool enabled) : on_(enabled && isatty(STDERR_FILENO) == 1) {}
  ~ProgressLine() { clear(); }
  ProgressLine(const ProgressLine&) = delete;
  ProgressLine& operator=(const ProgressLine&) = delete;

  bool enabled() const { return on_; }

  // Shows text (cut to the terminal's usual 100 columns); at most 20 redraws a second unless
  // force, so that a fast solver is not slowed by the terminal.
  void show(const std::string& text, bool force = false) {
    if (!on_) return;
    const auto now = std::chrono::steady_clock::now();
    if (!force && shown_ && now - last_ < std::chrono::milliseconds(50)) return;
    last_ = now;
    shown_ = true;
    const std::string t = text.substr(0, 100);
    const size_t pad = width_ > t.size() ? width_ - t.size() : 0;
    std::fprintf(stderr, "\r%s%*s", t.c_str(), static_cast<int>(pad), "");
    if (pad) std::fprintf(stderr, "\r%s", t.c_str());
    std::fflush(stderr);
    width_ = std::max(width_, t.size());
  }

  void clear() {
    if (!on_ || !shown_) return;
    std::fprintf(stderr, "\r%*s\r", static_cast<int>(width_), "");
    std::fflush(stderr);
    shown_ = false;
    width_ = 0;
  }

 private:
  bool on_;
  bool shown_ = false;
  size_t width_ = 0;
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace qtraj::cli
