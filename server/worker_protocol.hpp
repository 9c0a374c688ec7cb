#pragma once
// The pipe protocol between qtraj-server and its qtraj-worker processes (no DDS on either end of
// it). Ipopt with Debian's MUMPS is not thread-safe, so every solve runs in a worker process of
// its own; the server talks to each worker over two pipes and one shared-memory page.
//
// Worker file descriptors (set up by the server with posix_spawn file actions):
//   3  jobs, server -> worker          4  results and progress, worker -> server
//   5  shared memory (memfd), one SharedControl, mapped by both
//
// Frame: [u32 type][u32 header bytes][u32 blob bytes][header: JSON text][blob: raw bytes]
// (host byte order: both ends are on one machine). The header carries the fields of a job or a
// result; the blob carries bulk text (a task's JSON, a trajectory's JSON).
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace qtraj::worker {

inline constexpr int kJobFd = 3;
inline constexpr int kResultFd = 4;
inline constexpr int kControlFd = 5;
inline constexpr uint32_t kMaxFrameBytes = 64u << 20;  // larger frames are a protocol error

enum class MsgType : uint32_t {
  kReady = 1,      // worker -> server, once at start: {"pid"}
  kPlan = 2,       // {"job","time_budget_s","max_iterations","feedback","base_dir"}, blob: task
  kMpcOpen = 3,    // {"job","session","time_s","state","base_dir","max_iterations",
                   //  "time_budget_s"}, blob: task
  kMpcUpdate = 4,  // {"job","session","time_s","state","max_iterations","time_budget_s"}
  kMpcClose = 5,   // {"job","session"}
  kProgress = 6,   // worker -> server: {"job","iteration","round","objective","inf_pr",
                   //  "inf_du","elapsed_s"}
  kResult = 7,     // worker -> server: {"job","status","message","iterations",...}, blob:
                   //  trajectory JSON (plans); MPC plans: {"arrays": [a, b, c], ...}, blob: the
                   //  states ((J+1) x nx), controls (J x nu) and feedback gains (J x nu x nx),
                   //  row-major, as a, b and c raw doubles (take_plan_arrays), not as JSON text
};

// Shared between the server and one worker. The server asks to stop job j by storing j in
// cancel_job; the worker's per-iteration callback compares it with the job it runs, so a late
// cancel can never hit the next job. Lock-free 64-bit atomics work across processes.
//
// replies counts the results whose answer the server has finished with (its DDS reply written):
// a worker that has MPC preparations queued waits for it to move past the value it saw before
// writing its result (wait_for_change, a futex: it sleeps, it does not spin), so that its
// CPU-bound preparation does not start on the core to which the scheduler has just woken the
// server's slot thread (a pipe write wakes the reader on the writer's core) and hold the reply
// behind it for a time slice.
struct SharedControl {
  std::atomic<uint64_t> cancel_job;
  std::atomic<uint64_t> running_job;
  std::atomic<uint32_t> replies;
};
static_assert(std::atomic<uint64_t>::is_always_lock_free, "shared-memory atomics need lock-free");
static_assert(std::atomic<uint32_t>::is_always_lock_free && sizeof(std::atomic<uint32_t>) == 4,
              "a futex word is 32 bits");

// Sleeps while *word == seen, at most timeout_us; true when it changed (a futex on the shared
// page: both processes map it, so the wait is not FUTEX_PRIVATE).
bool wait_for_change(std::atomic<uint32_t>* word, uint32_t seen, long timeout_us);
// Advances *word and wakes every waiter on it.
void advance_and_wake(std::atomic<uint32_t>* word);

struct Frame {
  MsgType type = MsgType::kReady;
  nlohmann::json header;
  std::string blob;
};

// Raw doubles in a frame's blob (host byte order, as the frame itself): MPC plans cross the
// pipe about 30x faster than as JSON numbers, and exactly (no decimal round trip).
inline void append_doubles(std::string* blob, const double* v, size_t n) {
  blob->append(reinterpret_cast<const char*>(v), n * sizeof(double));
}
// Takes n doubles at *offset; false (out untouched) when the blob is too short.
bool take_doubles(const std::string& blob, size_t* offset, size_t n, std::vector<double>* out);

struct PlanArrays {
  std::vector<double> states, controls, feedback_gains;  // row-major, as in MpcReply_
};
// An MPC result's plan: header "arrays" [states, controls, gains] (counts) and the blob of their
// doubles. True when the header announces none and the blob is empty, or when the counts match
// nx, nu and J ((J+1) nx, J nu, 0 or J nu nx) and the blob holds exactly them.
bool take_plan_arrays(const nlohmann::json& header, const std::string& blob, long nx, long nu, long J,
                      PlanArrays* out);

// Writes a whole frame (retrying partial writes and EINTR). False when the pipe is closed.
bool write_frame(int fd, MsgType type, const nlohmann::json& header, const std::string& blob = {});

enum class ReadStatus { kFrame, kClosed, kTimeout, kProtocolError };

// Reads frames from a pipe with a timeout per call, keeping partial input between calls.
class FrameReader {
 public:
  explicit FrameReader(int fd) : fd_(fd) {}
  // timeout_ms < 0 waits forever.
  ReadStatus read(Frame* frame, int timeout_ms);
  // Whether input waits: bytes already buffered, or the pipe is readable now (no wait).
  bool has_input() const;
  void reset(int fd) {
    fd_ = fd;
    buffer_.clear();
  }

 private:
  bool try_parse(Frame* frame, bool* error);
  int fd_;
  std::string buffer_;
};

}  // namespace qtraj::worker
