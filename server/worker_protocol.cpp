#include "server/worker_protocol.hpp"

#include <cerrno>
#include <chrono>
#include <climits>
#include <cstdint>
#include <cstring>

#include <linux/futex.h>
#include <poll.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

namespace qtraj::worker {
namespace {

bool write_all(int fd, const char* data, size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, data, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    data += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

uint32_t get_u32(const char* p) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}

long futex(std::atomic<uint32_t>* word, int op, uint32_t value, const timespec* timeout) {
  return ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), op, value, timeout, nullptr, 0);
}

}  // namespace

bool wait_for_change(std::atomic<uint32_t>* word, uint32_t seen, long timeout_us) {
  timespec end{};
  clock_gettime(CLOCK_MONOTONIC, &end);
  end.tv_nsec += timeout_us * 1000;
  end.tv_sec += end.tv_nsec / 1000000000;
  end.tv_nsec %= 1000000000;
  while (word->load(std::memory_order_acquire) == seen) {
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    long left_ns = (end.tv_sec - now.tv_sec) * 1000000000L + (end.tv_nsec - now.tv_nsec);
    if (left_ns <= 0) return false;
    const timespec left{left_ns / 1000000000L, left_ns % 1000000000L};
    // FUTEX_WAIT's timeout is relative; EAGAIN (changed already), EINTR and ETIMEDOUT all loop
    // back to the test.
    futex(word, FUTEX_WAIT, seen, &left);
  }
  return true;
}

void advance_and_wake(std::atomic<uint32_t>* word) {
  word->fetch_add(1, std::memory_order_release);
  futex(word, FUTEX_WAKE, INT32_MAX, nullptr);
}

bool take_doubles(const std::string& blob, size_t* offset, size_t n, std::vector<double>* out) {
  if (*offset > blob.size() || n > (blob.size() - *offset) / sizeof(double)) return false;
  out->resize(n);
  if (n > 0) std::memcpy(out->data(), blob.data() + *offset, n * sizeof(double));
  *offset += n * sizeof(double);
  return true;
}

bool take_plan_arrays(const nlohmann::json& header, const std::string& blob, long nx, long nu, long J,
                      PlanArrays* out) {
  if (!header.contains("arrays")) return blob.empty();
  const auto& a = header["arrays"];
  if (!a.is_array() || a.size() != 3 || nx < 0 || nu < 0 || J < 0) return false;
  for (const auto& n : a)
    if (!n.is_number_integer() || n.get<int64_t>() < 0) return false;
  const size_t ns = a[0].get<size_t>(), nc = a[1].get<size_t>(), ng = a[2].get<size_t>();
  const size_t x = static_cast<size_t>(nx), u = static_cast<size_t>(nu), j = static_cast<size_t>(J);
  if (ns != (j + 1) * x || nc != j * u || (ng != 0 && ng != j * u * x)) return false;
  PlanArrays p;
  size_t at = 0;
  if (!take_doubles(blob, &at, ns, &p.states) || !take_doubles(blob, &at, nc, &p.controls) ||
      !take_doubles(blob, &at, ng, &p.feedback_gains) || at != blob.size())
    return false;
  *out = std::move(p);
  return true;
}

bool write_frame(int fd, MsgType type, const nlohmann::json& header, const std::string& blob) {
  const std::string h = header.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  uint32_t head[3] = {static_cast<uint32_t>(type), static_cast<uint32_t>(h.size()),
                      static_cast<uint32_t>(blob.size())};
  std::string out;
  out.reserve(12 + h.size() + blob.size());
  out.append(reinterpret_cast<const char*>(head), sizeof head);
  out.append(h);
  out.append(blob);
  return write_all(fd, out.data(), out.size());
}

bool FrameReader::try_parse(Frame* frame, bool* error) {
  *error = false;
  if (buffer_.size() < 12) return false;
  const uint32_t type = get_u32(buffer_.data());
  const uint32_t nh = get_u32(buffer_.data() + 4);
  const uint32_t nb = get_u32(buffer_.data() + 8);
  if (nh > kMaxFrameBytes || nb > kMaxFrameBytes) {
    *error = true;
    return false;
  }
  const size_t total = 12 + static_cast<size_t>(nh) + nb;
  if (buffer_.size() < total) return false;
  frame->type = static_cast<MsgType>(type);
  frame->header = nlohmann::json::parse(buffer_.begin() + 12, buffer_.begin() + 12 + nh, nullptr,
                                        false);
  if (frame->header.is_discarded()) {
    *error = true;
    return false;
  }
  frame->blob.assign(buffer_, 12 + nh, nb);
  buffer_.erase(0, total);
  return true;
}

bool FrameReader::has_input() const {
  if (!buffer_.empty()) return true;
  pollfd p{fd_, POLLIN, 0};
  return ::poll(&p, 1, 0) > 0;
}

ReadStatus FrameReader::read(Frame* frame, int timeout_ms) {
  using clock = std::chrono::steady_clock;
  const auto deadline = clock::now() + std::chrono::milliseconds(timeout_ms < 0 ? 0 : timeout_ms);
  char chunk[65536];
  for (;;) {
    bool error = false;
    if (try_parse(frame, &error)) return ReadStatus::kFrame;
    if (error) return ReadStatus::kProtocolError;
    // The wait left, rounded up to whole milliseconds: truncated, a 1 ms timeout became a 0 ms
    // poll and the deadline could report kTimeout before it had passed. A deadline already past
    // still polls once without waiting, so that a frame already in the pipe is read (timeout 0:
    // a non-blocking read).
    int wait_ms = -1;
    if (timeout_ms >= 0) {
      const auto left_us =
          std::chrono::duration_cast<std::chrono::microseconds>(deadline - clock::now()).count();
      wait_ms = left_us <= 0 ? 0 : static_cast<int>((left_us + 999) / 1000);
    }
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, wait_ms);
    if (r < 0) {
      if (errno == EINTR) continue;
      return ReadStatus::kClosed;
    }
    if (r == 0) return ReadStatus::kTimeout;
    const ssize_t n = ::read(fd_, chunk, sizeof chunk);
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      return ReadStatus::kClosed;
    }
    if (n == 0) return ReadStatus::kClosed;
    buffer_.append(chunk, static_cast<size_t>(n));
  }
}

}  // namespace qtraj::worker
