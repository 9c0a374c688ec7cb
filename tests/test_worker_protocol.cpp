// The server <-> worker pipe protocol (server/worker_protocol.hpp): frames through a real pipe,
// and an MPC plan's raw doubles in the result blob, taken only when they match their sizes.
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>

#include <gtest/gtest.h>

#include "server/worker_protocol.hpp"

namespace qtraj::worker {
namespace {

std::string blob_of(const std::vector<double>& v) {
  std::string b;
  append_doubles(&b, v.data(), v.size());
  return b;
}

nlohmann::json arrays(size_t s, size_t c, size_t g) { return {{"arrays", {s, c, g}}}; }

TEST(WorkerProtocol, FrameWithABinaryBlobCrossesAPipeExactly) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const std::vector<double> v{1.0, -0.0, 1e-300, 3.141592653589793, 6.02214076e23};
  ASSERT_TRUE(write_frame(fds[1], MsgType::kResult, {{"job", 7}, {"nx", 2}}, blob_of(v)));
  FrameReader reader(fds[0]);
  Frame f;
  ASSERT_EQ(reader.read(&f, 1000), ReadStatus::kFrame);
  EXPECT_EQ(f.type, MsgType::kResult);
  EXPECT_EQ(f.header.value("job", 0), 7);
  size_t at = 0;
  std::vector<double> back;
  ASSERT_TRUE(take_doubles(f.blob, &at, v.size(), &back));
  EXPECT_EQ(at, f.blob.size());
  for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(std::memcmp(&back[i], &v[i], sizeof(double)), 0) << i;
  close(fds[1]);
  EXPECT_EQ(reader.read(&f, 1000), ReadStatus::kClosed);
  close(fds[0]);
}

// A frame already in the pipe is read with timeout 0 (a non-blocking read), and an empty pipe
// reports kTimeout only once the deadline has passed: before, the wait left was truncated to
// whole milliseconds, so timeout 0 never looked at the pipe and a 1 ms timeout did not wait.
TEST(WorkerProtocol, ShortTimeoutsWaitTheirTimeAndZeroReadsWhatIsThere) {
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  FrameReader reader(fds[0]);
  Frame f;
  ASSERT_TRUE(write_frame(fds[1], MsgType::kResult, {{"job", 1}}, ""));
  EXPECT_EQ(reader.read(&f, 0), ReadStatus::kFrame);
  EXPECT_EQ(f.header.value("job", 0), 1);
  for (int timeout_ms : {1, 2, 5}) {
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(reader.read(&f, timeout_ms), ReadStatus::kTimeout);
    const double waited_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_GE(waited_ms, timeout_ms) << "kTimeout before the deadline";  // a lower bound only
  }
  close(fds[1]);
  close(fds[0]);
}

// The worker waits for the server's reply before preparing (SharedControl::replies): a futex on
// a page both processes map. A waiter in another process is woken by advance_and_wake long before
// its timeout; a wait with nothing advancing ends after its timeout, unchanged; a word that has
// already moved returns at once.
TEST(WorkerProtocol, ReplyCounterWakesAWaiterInAnotherProcessAndTimesOutOtherwise) {
  void* page = mmap(nullptr, sizeof(SharedControl), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  ASSERT_NE(page, MAP_FAILED);
  auto* control = new (page) SharedControl;
  control->replies.store(41);

  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(wait_for_change(&control->replies, 41, 5000));
  const double waited_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(waited_us, 5000.0);  // a lower bound only
  EXPECT_EQ(control->replies.load(), 41u);
  EXPECT_TRUE(wait_for_change(&control->replies, 40, 5'000'000));  // moved already: no wait

  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // waits up to 10 s; exit code 0 only when woken by the change
    const bool changed = wait_for_change(&control->replies, 41, 10'000'000);
    _exit(changed && control->replies.load() == 42u ? 0 : 1);
  }
  usleep(50'000);  // the child is (most likely) asleep in FUTEX_WAIT by now
  const auto t1 = std::chrono::steady_clock::now();
  advance_and_wake(&control->replies);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  const double woken_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  // Unwoken, the child would still exit 0 after its 10 s timeout (the word has moved by then):
  // the bound, far above any wake-up, tells the two apart.
  EXPECT_LT(woken_s, 5.0) << "the waiter was not woken: it ran into its timeout";
  munmap(page, sizeof(SharedControl));
}

TEST(WorkerProtocol, TakeDoublesRefusesMoreThanTheBlobHolds) {
  const std::string b = blob_of({1, 2, 3});
  size_t at = 0;
  std::vector<double> out{9};
  EXPECT_FALSE(take_doubles(b, &at, 4, &out));
  EXPECT_EQ(at, 0u);
  EXPECT_EQ(out, std::vector<double>{9});
  EXPECT_TRUE(take_doubles(b, &at, 2, &out));
  EXPECT_FALSE(take_doubles(b, &at, 2, &out));
  EXPECT_TRUE(take_doubles(b, &at, 1, &out));
  EXPECT_EQ(out, std::vector<double>{3});
  at = b.size() + 8;  // past the end
  EXPECT_FALSE(take_doubles(b, &at, 0, &out));
}

TEST(WorkerProtocol, PlanArraysAreTakenInOrderWhenTheyMatchTheirSizes) {
  const long nx = 2, nu = 1, J = 2;  // states 3 x 2, controls 2 x 1, gains 2 x 1 x 2
  std::vector<double> all;
  for (int i = 0; i < 6 + 2 + 4; ++i) all.push_back(i);
  PlanArrays p;
  ASSERT_TRUE(take_plan_arrays(arrays(6, 2, 4), blob_of(all), nx, nu, J, &p));
  EXPECT_EQ(p.states, std::vector<double>(all.begin(), all.begin() + 6));
  EXPECT_EQ(p.controls, std::vector<double>(all.begin() + 6, all.begin() + 8));
  EXPECT_EQ(p.feedback_gains, std::vector<double>(all.begin() + 8, all.end()));
  // Without gains (a shifted previous plan).
  all.resize(8);
  ASSERT_TRUE(take_plan_arrays(arrays(6, 2, 0), blob_of(all), nx, nu, J, &p));
  EXPECT_TRUE(p.feedback_gains.empty());
  // No plan at all (an error reply): only with an empty blob.
  EXPECT_TRUE(take_plan_arrays({{"job", 1}}, "", nx, nu, J, &p));
  EXPECT_FALSE(take_plan_arrays({{"job", 1}}, blob_of({1}), nx, nu, J, &p));
}

TEST(WorkerProtocol, PlanArraysThatDisagreeWithTheirSizesAreRefused) {
  const long nx = 2, nu = 1, J = 2;
  std::vector<double> all(12, 1.0);
  PlanArrays p;
  p.states = {42};
  EXPECT_FALSE(take_plan_arrays(arrays(6, 2, 4), blob_of(std::vector<double>(11, 1.0)), nx, nu, J, &p));  // short
  EXPECT_FALSE(take_plan_arrays(arrays(6, 2, 4), blob_of(std::vector<double>(13, 1.0)), nx, nu, J, &p));  // long
  EXPECT_FALSE(take_plan_arrays(arrays(4, 2, 6), blob_of(all), nx, nu, J, &p));  // counts not of nx, nu, J
  EXPECT_FALSE(take_plan_arrays(arrays(6, 2, 4), blob_of(all), nx, nu, 3, &p));
  EXPECT_FALSE(take_plan_arrays({{"arrays", {6, 2}}}, blob_of(all), nx, nu, J, &p));
  EXPECT_FALSE(take_plan_arrays({{"arrays", {6, -2, 4}}}, blob_of(all), nx, nu, J, &p));
  EXPECT_FALSE(take_plan_arrays({{"arrays", "6,2,4"}}, blob_of(all), nx, nu, J, &p));
  EXPECT_EQ(p.states, std::vector<double>{42});  // untouched on refusal
}

}  // namespace
}  // namespace qtraj::worker
