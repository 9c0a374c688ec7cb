// Integration tests of the server's confinement and limits over loopback DDS
// (deploy/cyclonedds-loopback.xml), each on its own domain (QTRAJ_TEST_DOMAIN_BASE + 40..49):
// files outside the task folder refused, a reused request id never answered with another task's
// result, one client's flood not starving another, an oversized result refused before solving,
// deep JSON answered with an error, a drain that ends although a worker is stuck, and MPC
// sessions bounded per server and per client, idle ones closed, and a task beyond the worker's
// memory limit failing alone.
// Each test prints its figures ("[ figures ]").
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/stat.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <thread>

#include "client/qtraj_client.hpp"
#include "dds_client_util.hpp"
#include "idl/qtraj_dds.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

using test::ServerProcess;
using test::task_text;
using test::Clock;
using json = nlohmann::json;
namespace fs = std::filesystem;

const std::string kSecret = "TOP-SECRET-CONTENT-4711";

using test::on_domain;
using test::since;

struct TempDir {
  TempDir() {
    char tmpl[] = "/tmp/qtraj_dds_limits_XXXXXX";
    path = mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string path;
};

std::string with_guess(const std::string& path) {
  return test::patched_task("quick.json", {{"initial_guess", {{"type", "trajectory"}, {"path", path}}}});
}

TEST(DdsLimits, RequestsNamingFilesOutsideTheTaskDirAreRefused) {
  const int d = test::domain_for(40);
  TempDir dir;
  fs::create_directories(dir.path + "/tasks");
  fs::create_directories(dir.path + "/private");
  {  // a usable guess inside the task folder, and a secret next to it
    const Task t = parse_task_text(task_text("quick.json"), "");
    Solution s;
    s.x = t.problem.guess.x;
    s.u = t.problem.guess.u;
    s.horizon = t.problem.horizon;
    write_json_file(dir.path + "/tasks/guess.json", trajectory_to_json(t, s));
    std::ofstream(dir.path + "/private/secret.json") << "{\"format\": \"" << kSecret << "\"}";
    fs::create_symlink(dir.path + "/private/secret.json", dir.path + "/tasks/link.json");
  }
  ServerProcess server(d, "confined", {"--workers", "1", "--task-dir", dir.path + "/tasks"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  int refused = 0, asked = 0;
  std::string first_message;
  auto expect_refused = [&](const std::string& path, const std::string& base_dir,
                            const std::string& why = "is not inside the folders") {
    PlanOptions po;
    po.base_dir = base_dir;
    const PlanResult r = client.plan(with_guess(path), po);
    ++asked;
    EXPECT_EQ(r.status, SolveStatus::kInvalidRequest) << path << ": " << r.message;
    EXPECT_EQ(r.message.rfind("initial_guess.path: ", 0), 0u) << r.message;
    EXPECT_NE(r.message.find(why), std::string::npos) << r.message;
    EXPECT_EQ(r.message.find(kSecret), std::string::npos) << r.message;
    EXPECT_EQ(r.message.find("root:"), std::string::npos) << r.message;
    EXPECT_TRUE(r.trajectory_json.empty());
    refused += r.status == SolveStatus::kInvalidRequest;
    return r.message.substr(r.message.find("' "));  // without the name as given
  };
  const std::string exists = expect_refused(dir.path + "/private/secret.json", "");
  const std::string missing = expect_refused(dir.path + "/private/none.json", "");
  EXPECT_EQ(exists, missing);  // "exists" and "does not exist" are one answer
  expect_refused("/etc/passwd", "");
  expect_refused("../private/secret.json", "");
  // A client's base_dir is not honoured: these name files of the task folder (which has none).
  expect_refused("etc/passwd", "/", "no trajectory file");
  expect_refused("secret.json", dir.path + "/private", "no trajectory file");
  expect_refused("link.json", "");                // a symlink out of the folder
  expect_refused("/proc/self/fd/3", "");          // the worker's own job pipe: no hang
  // A file inside the folder is read.
  const PlanResult ok = client.plan(with_guess("guess.json"));
  EXPECT_EQ(ok.status, SolveStatus::kOk) << ok.message;
  std::cout << "[ figures ] outside files: " << asked << " asked, " << refused
            << " refused INVALID_REQUEST, 0 quoted; inside file: " << to_string(ok.status) << "\n";
  EXPECT_EQ(server.log().find(kSecret), std::string::npos);
}

// Raw DDS access, to send two requests with one request id (the client library never does).
// The helpers accept bounded (char array) and unbounded (char*) IDL strings alike.
template <size_t N>
void set_text(char (&dst)[N], const std::string& s) {
  dds::copy_bounded(dst, s);
}
inline void set_text(char*& dst, const std::string& s) { dst = dds_string_dup(s.c_str()); }
template <size_t N>
std::string get_text(const char (&src)[N]) {
  return dds::from_bounded(src);
}
inline std::string get_text(const char* src) { return src ? src : ""; }

struct RawPlanClient {
  explicit RawPlanClient(int domain)
      : participant(dds::make_participant(domain)), topics(participant.get()),
        writer(dds::make_writer(participant.get(), topics.plan_request.get(), dds::QosKind::kRequestReply)),
        reader(dds::make_reader(participant.get(), topics.plan_reply.get(), dds::QosKind::kRequestReply)) {}

  bool wait_matched(double timeout_s) {
    const auto t0 = Clock::now();
    while (since(t0) < timeout_s) {
      dds_publication_matched_status_t pm{};
      dds_subscription_matched_status_t sm{};
      dds_get_publication_matched_status(writer.get(), &pm);
      dds_get_subscription_matched_status(reader.get(), &sm);
      if (pm.current_count > 0 && sm.current_count > 0) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

  void send(const std::string& server, uint64_t client, int64_t seq, const std::string& task) {
    auto* s = qtraj_msg_dds__PlanRequest___alloc();  // zeroed; freed with its strings below
    ASSERT_NE(s, nullptr);
    s->request_id.client_id = client;
    s->request_id.sequence_number = seq;
    set_text(s->server_id, server);
    set_text(s->task_json, task);
    set_text(s->base_dir, "");
    dds::write_checked(writer.get(), s, "dds_write(plan_request)");
    qtraj_msg_dds__PlanRequest__free(s, DDS_FREE_ALL);  // the sample and its strings
  }

  struct Reply {
    int status = -1;
    std::string message;
    size_t trajectory_bytes = 0;
    std::string trajectory;
  };
  // The next reply to (client, seq), or status -1 after the timeout.
  Reply next(uint64_t client, int64_t seq, double timeout_s) {
    const auto t0 = Clock::now();
    while (since(t0) < timeout_s) {
      void* samples[1] = {nullptr};
      dds_sample_info_t info[1];
      const dds_return_t n = dds_take(reader.get(), samples, info, 1, 1);
      if (n > 0) {
        const auto* r = static_cast<const qtraj_msg_dds__PlanReply_*>(samples[0]);
        Reply out;
        const bool mine = info[0].valid_data && r->request_id.client_id == client &&
                          r->request_id.sequence_number == seq;
        if (mine) {
          out.status = r->status;
          out.message = get_text(r->message);
          out.trajectory = get_text(r->trajectory_json);
          out.trajectory_bytes = out.trajectory.size();
        }
        dds_return_loan(reader.get(), samples, n);
        if (mine) return out;
        continue;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return {};
  }

  dds::Entity participant;
  dds::Topics topics;
  dds::Entity writer, reader;
};

TEST(DdsLimits, ARepeatedIdWithAnotherTaskIsNotAnsweredFromTheCache) {
  const int d = test::domain_for(41);
  ServerProcess server(d, "cache", {"--workers", "1"});
  Client probe(on_domain(d));  // waits for the server's heartbeat
  ASSERT_EQ(probe.wait_for_servers(1, 10.0), 1);
  RawPlanClient raw(d);
  ASSERT_TRUE(raw.wait_matched(10.0));
  const uint64_t client = 0x5eed5eed00000001ull;
  const std::string four = task_text("quick.json");
  const std::string two = test::patched_task("quick.json", {{"terminal_state", {{"position", {2, 0, 0}}}}});
  raw.send("cache", client, 1, four);
  const auto first = raw.next(client, 1, 60.0);
  ASSERT_EQ(first.status, static_cast<int>(SolveStatus::kOk)) << first.message;
  // The same id with another task: refused, and not with the first result.
  raw.send("cache", client, 1, two);
  const auto other = raw.next(client, 1, 30.0);
  EXPECT_EQ(other.status, static_cast<int>(SolveStatus::kInvalidRequest)) << other.message;
  EXPECT_EQ(other.message.rfind("request_id: ", 0), 0u) << other.message;
  EXPECT_EQ(other.trajectory_bytes, 0u);
  // The same id with the same task (a retry): the cached result, not solved again.
  raw.send("cache", client, 1, four);
  const auto retry = raw.next(client, 1, 30.0);
  EXPECT_EQ(retry.status, static_cast<int>(SolveStatus::kOk)) << retry.message;
  EXPECT_EQ(retry.trajectory, first.trajectory);
  // A new id with the second task is solved, with its own result.
  raw.send("cache", client, 2, two);
  const auto fresh = raw.next(client, 2, 60.0);
  EXPECT_EQ(fresh.status, static_cast<int>(SolveStatus::kOk)) << fresh.message;
  EXPECT_NE(fresh.trajectory, first.trajectory);
  ASSERT_TRUE(test::log_contains(server, "plan id=5eed5eed00000001:2 task=dds_quick status=OK"));
  const std::string log = server.log();
  const int solved = test::count_occurrences(log, "task=dds_quick status=OK");
  EXPECT_EQ(solved, 2);
  EXPECT_EQ(test::count_occurrences(log, "repeated with a different request: refused"), 1);
  EXPECT_EQ(test::count_occurrences(log, "answered from the reply cache"), 1);
  std::cout << "[ figures ] one id, 3 requests (task A, task B, task A): solved 1, refused 1, from cache 1; "
               "a new id for task B solved; solves in the log: "
            << solved << "\n";
}

long rss_kib(pid_t pid) {
  std::istringstream ss(test::read_file("/proc/" + std::to_string(pid) + "/status"));
  std::string line;
  while (std::getline(ss, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
  return -1;
}

TEST(DdsLimits, TheReplyCacheKeepsItsByteBudget) {
  const int d = test::domain_for(46);
  // A budget below one plan's reply (about 265 kB): replies are sent, not kept.
  ServerProcess server(d, "budget-cache", {"--workers", "1", "--reply-cache-bytes", "100000"});
  Client probe(on_domain(d));
  ASSERT_EQ(probe.wait_for_servers(1, 10.0), 1);
  RawPlanClient raw(d);
  ASSERT_TRUE(raw.wait_matched(10.0));
  const uint64_t client = 0x5eed5eed00000002ull;
  raw.send("budget-cache", client, 1, task_text("quick.json"));
  const auto first = raw.next(client, 1, 60.0);
  ASSERT_EQ(first.status, static_cast<int>(SolveStatus::kOk)) << first.message;
  EXPECT_TRUE(test::log_contains(server, "not cached (reply-cache-bytes 100000)"));
  // A retry of it is solved again (nothing held), and small replies (errors) are still kept.
  raw.send("budget-cache", client, 1, task_text("quick.json"));
  EXPECT_EQ(raw.next(client, 1, 60.0).status, static_cast<int>(SolveStatus::kOk));
  raw.send("budget-cache", client, 2, "{ not json");
  EXPECT_EQ(raw.next(client, 2, 30.0).status, static_cast<int>(SolveStatus::kInvalidRequest));
  raw.send("budget-cache", client, 2, "{ not json");
  EXPECT_EQ(raw.next(client, 2, 30.0).status, static_cast<int>(SolveStatus::kInvalidRequest));
  ASSERT_TRUE(test::log_contains(server, "id=5eed5eed00000002:2 repeated: answered from the reply cache"));
  EXPECT_EQ(test::count_occurrences(server.log(), "task=dds_quick status=OK"), 2);
  // Many requests whose result would exceed the reply bound: refused up front, memory flat.
  const long rss0 = rss_kib(server.pid());
  const std::string big = test::patched_task("quick.json", {{"output", {{"sample_rate", 10000}}},
                                                            {"horizon", {{"T", 60}}}});
  int refused = 0;
  constexpr int kBig = 60;
  for (int k = 0; k < kBig; ++k) {
    raw.send("budget-cache", client, 100 + k, big);
    refused += raw.next(client, 100 + k, 30.0).status == static_cast<int>(SolveStatus::kInvalidRequest);
  }
  const long rss1 = rss_kib(server.pid());
  EXPECT_EQ(refused, kBig);
  EXPECT_LT(rss1 - rss0, 64 * 1024);  // not 60 x 8 MiB of results
  std::cout << "[ figures ] reply cache of 100000 bytes: a 265 kB reply sent, not kept (retry solved again: 2 "
               "solves); "
            << kBig << " requests with oversized results: " << refused << " refused before solving; server RSS "
            << rss0 / 1024 << " -> " << rss1 / 1024 << " MiB\n";
}

TEST(DdsLimits, OneClientsFloodDoesNotStarveAnother) {
  const int d = test::domain_for(42);
  // One worker, a queue of 8: one client may queue 4 (half).
  ServerProcess server(d, "fair", {"--workers", "1", "--queue", "8"});
  Client flooder(on_domain(d)), other(on_domain(d));
  ASSERT_EQ(flooder.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(other.wait_for_servers(1, 10.0), 1);
  PlanOptions slow;
  slow.time_budget_s = 0.5;
  slow.retries = 0;
  constexpr int kFlood = 12;
  std::vector<std::shared_ptr<PlanCall>> flood;
  for (int k = 0; k < kFlood; ++k) flood.push_back(flooder.plan_async(task_text("slow.json"), slow));
  // Wait until the flood is in: the BUSY answers to its excess (at least 12 - 1 - 4) are back.
  auto ready = [&] {
    int n = 0;
    for (auto& c : flood) n += c->future().wait_for(std::chrono::seconds(0)) == std::future_status::ready;
    return n;
  };
  for (const auto t0 = Clock::now(); ready() < kFlood - 5 && since(t0) < 30;)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const int busy_before = ready();
  std::map<SolveStatus, int> count;
  PlanOptions quick;
  quick.retries = 0;
  const PlanResult mine = other.plan(task_text("quick.json"), quick);
  const int flood_done = ready();
  EXPECT_EQ(mine.status, SolveStatus::kOk) << mine.message;
  int busy_share = 0;
  for (auto& c : flood) {
    const PlanResult r = c->future().get();
    ++count[r.status];
    busy_share += r.status == SolveStatus::kBusy && r.message.find("per-client share") != std::string::npos;
  }
  // 1 running + 4 queued (or 4 queued, when the burst came in before the worker took one);
  // the rest BUSY at once, every one of them for the per-client share (the queue had room).
  EXPECT_EQ(count[SolveStatus::kBusy] + count[SolveStatus::kTimeLimit], kFlood);
  EXPECT_GE(count[SolveStatus::kBusy], kFlood - 5);
  EXPECT_LE(count[SolveStatus::kBusy], kFlood - 4);
  EXPECT_EQ(busy_share, count[SolveStatus::kBusy]);
  EXPECT_GE(busy_before, kFlood - 5);
  // Fair order: the second client's plan ran before the flooder's queued ones. The server logs
  // each plan after its reply, in the order its one worker ran them: before the second client's
  // line, at most the flooder's first (running) plan.
  ASSERT_TRUE(test::log_contains(server, "plan id=" + mine.id.str() + " "));
  const std::string log = server.log();
  const std::string before = log.substr(0, log.find("plan id=" + mine.id.str() + " "));
  char flooder_id[24];
  std::snprintf(flooder_id, sizeof flooder_id, "%016llx:", static_cast<unsigned long long>(flooder.client_id()));
  const int flood_solved_before = test::count_occurrences(before, std::string("plan id=") + flooder_id) -
                                  test::count_occurrences(before, "status=BUSY");
  EXPECT_LE(flood_solved_before, 1) << log;
  std::cout << "[ figures ] flood: " << kFlood << " plans from one client -> " << count[SolveStatus::kTimeLimit]
            << " served, " << count[SolveStatus::kBusy] << " BUSY (per-client share); the other client's plan: "
            << to_string(mine.status) << " (queue " << mine.queue_time_s << " s), answered when "
            << flood_done << " of the flood's " << kFlood << " were answered (" << flood_solved_before
            << " of its plans solved before it)\n";
}

// Sessions are bounded per server and per client. No idle timeout here (0), so that slow opens
// (a sanitizer build) cannot expire the ones the bounds count.
TEST(DdsLimits, MpcSessionsAreBoundedPerServerAndPerClient) {
  const int d = test::domain_for(47);
  ServerProcess server(d, "sessions", {"--workers", "1", "--max-sessions", "3", "--client-sessions", "2",
                                       "--session-idle-timeout", "0"});
  Client a(on_domain(d)), b(on_domain(d));
  ASSERT_EQ(a.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(b.wait_for_servers(1, 10.0), 1);
  const std::string task = task_text("mpc_quadrotor.json");
  auto open = [&](Client& c, const std::string& sid) { return c.mpc_open(sid, task, 0.0); };
  ASSERT_TRUE(open(a, "a1").has_plan());
  ASSERT_TRUE(open(a, "a2").has_plan());
  const MpcPlan a3 = open(a, "a3");  // a's share (2) is held
  EXPECT_EQ(a3.status, SolveStatus::kBusy) << a3.message;
  EXPECT_NE(a3.message.find("per-client share"), std::string::npos) << a3.message;
  EXPECT_TRUE(open(a, "a1").has_plan());  // re-opening a held session is always admitted
  ASSERT_TRUE(open(b, "b1").has_plan());
  const MpcPlan b2 = open(b, "b2");  // the server's 3 are held
  EXPECT_EQ(b2.status, SolveStatus::kBusy) << b2.message;
  EXPECT_NE(b2.message.find("most MPC sessions"), std::string::npos) << b2.message;
  ASSERT_EQ(a.mpc_close("a2").status, SolveStatus::kOk);  // a close frees a place
  EXPECT_TRUE(open(b, "b2").has_plan());
  const MpcPlan a4 = open(a, "a4");
  EXPECT_EQ(a4.status, SolveStatus::kBusy) << a4.message;
  std::cout << "[ figures ] sessions: 3 at most, 2 per client: a 3rd open of one client and a 4th in all got BUSY, "
               "a re-open and an open after a close were admitted\n";
}

// A session without requests for --session-idle-timeout is closed: a later update is told so,
// while a session kept busy survives; the closed one's place is free again.
TEST(DdsLimits, IdleMpcSessionsExpire) {
  const int d = test::domain_for(49);
  ServerProcess server(d, "idle", {"--workers", "1", "--max-sessions", "2", "--session-idle-timeout", "3"});
  Client a(on_domain(d)), b(on_domain(d));
  ASSERT_EQ(a.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(b.wait_for_servers(1, 10.0), 1);
  const std::string task = task_text("mpc_quadrotor.json");
  ASSERT_TRUE(a.mpc_open("a1", task, 0.0).has_plan());
  MpcPlan b1 = b.mpc_open("b1", task, 0.0);  // then at once busy: however long opens take here
  ASSERT_TRUE(b1.has_plan()) << b1.message;
  // b1 is updated back to back (0.2 s apart) for 5 s while a1 idles past the 3 s timeout.
  const auto t0 = Clock::now();
  int updates = 0;
  for (int k = 1; since(t0) < 5.0; ++k) {
    std::vector<double> x(16);
    for (int i = 0; i < 16; ++i) x[i] = 0.5 * (b1.states[i] + b1.states[16 + i]);
    b1 = b.mpc_update("b1", 0.2 * k, x, 30.0);
    ASSERT_TRUE(b1.has_plan()) << to_string(b1.status) << ": " << b1.message;
    ++updates;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  const MpcPlan late = a.mpc_update("a1", 0.2, std::vector<double>(16, 0.0), 30.0);
  EXPECT_EQ(late.status, SolveStatus::kInvalidRequest) << late.message;
  EXPECT_NE(late.message.find("without a request"), std::string::npos) << late.message;
  EXPECT_TRUE(test::log_contains(server, "expired after 3 s"));
  const MpcPlan again = a.mpc_open("a2", task, 0.0);  // the server's 2: a1's place is free
  EXPECT_TRUE(again.has_plan()) << again.message;
  std::cout << "[ figures ] idle sessions: " << updates << " updates kept b1 alive for 5 s while a1 expired after 3 s "
            << "idle; its place was taken again\n";
}

// A task that needs more memory than the worker's limit (--worker-memory, RLIMIT_AS) is answered
// INTERNAL_ERROR "out of memory" by its worker, which goes on: no respawn, an MPC session of
// another client on the same worker survives, the next plan is solved.
TEST(DdsLimits, ATaskBeyondTheWorkerMemoryLimitFailsAloneAndTheWorkerGoesOn) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer build: its workers run without an address-space limit (the shadow memory "
                  "needs terabytes), so the big task would only run long";
#endif
  const int d = test::domain_for(48);
  ServerProcess server(d, "memory", {"--workers", "1", "--worker-memory", "64"});
  Client a(on_domain(d)), b(on_domain(d));
  ASSERT_EQ(a.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(b.wait_for_servers(1, 10.0), 1);
  {  // the limit is the worker's (the server's main thread spawned it)
    std::ifstream children("/proc/" + std::to_string(server.pid()) + "/task/" + std::to_string(server.pid()) +
                           "/children");
    long worker = 0;
    ASSERT_TRUE(children >> worker) << "no worker process found";
    std::ifstream limits("/proc/" + std::to_string(worker) + "/limits");
    std::string line, as_line;
    while (std::getline(limits, line))
      if (line.rfind("Max address space", 0) == 0) as_line = line;
    EXPECT_NE(as_line.find(std::to_string(64L << 20)), std::string::npos) << as_line;
  }
  MpcPlan s = b.mpc_open("b1", task_text("mpc_quadrotor.json"), 0.0);
  ASSERT_TRUE(s.has_plan()) << s.message;
  // 400 intervals and 402 obstacles: about 120 MB of address space in the worker (28 MB idle).
  json big = json::parse(task_text("quick.json"));
  big["horizon"]["intervals"] = 400;
  for (int k = 0; k < 400; ++k) big["obstacles"].push_back({{"center", {100.0 + k, 50.0, 0.0}}, {"radius", 0.5}});
  PlanOptions once;
  once.retries = 0;
  const PlanResult r = a.plan(big.dump(), once);
  EXPECT_EQ(r.status, SolveStatus::kInternalError) << r.message;
  EXPECT_NE(r.message.find("out of memory"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("64 MB"), std::string::npos) << r.message;
  const PlanResult q = a.plan(task_text("quick.json"), once);
  EXPECT_EQ(q.status, SolveStatus::kOk) << q.message;
  std::vector<double> x(16);
  for (int i = 0; i < 16; ++i) x[i] = 0.5 * (s.states[i] + s.states[16 + i]);
  s = b.mpc_update("b1", 0.2, x);
  EXPECT_TRUE(s.has_plan()) << to_string(s.status) << ": " << s.message;  // the session survived
  EXPECT_EQ(server.log().find("respawning"), std::string::npos) << server.log();
  std::cout << "[ figures ] worker memory 64 MB: the 400 x 402-obstacle plan got " << to_string(r.status)
            << " in " << r.solve_time_s << " s; the next plan " << to_string(q.status)
            << ", the other client's MPC session updated, no respawn\n";
}

TEST(DdsLimits, AnOversizedResultIsRefusedBeforeSolving) {
  const int d = test::domain_for(43);
  ServerProcess server(d, "oversize", {"--workers", "1", "--max-reply-bytes", "500000"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  // 10 s at 5 kHz: about 50000 samples of 21 numbers, far beyond 500 kB.
  const std::string big = test::patched_task("slow.json", {{"output", {{"sample_rate", 5000}}}});
  const PlanResult r = client.plan(big);
  EXPECT_EQ(r.status, SolveStatus::kInvalidRequest) << r.message;
  EXPECT_EQ(r.message.rfind("output.sample_rate: ", 0), 0u) << r.message;
  EXPECT_NE(r.message.find("500000"), std::string::npos) << r.message;
  EXPECT_EQ(r.iterations, 0);  // not solved: the slow task would run until its budget
  // The default rate fits and is solved.
  const PlanResult ok = client.plan(task_text("quick.json"));
  EXPECT_EQ(ok.status, SolveStatus::kOk) << ok.message;
  EXPECT_LE(ok.trajectory_json.size(), 500000u);
  // Deep JSON: an error, and the worker lives on (no restart).
  const std::string deep = "{\"model\": \"quadrotor\", \"description\": " + std::string(90000, '[') +
                           std::string(90000, ']') + "}";
  const PlanResult dj = client.plan(deep);
  EXPECT_EQ(dj.status, SolveStatus::kInvalidRequest) << dj.message;
  EXPECT_NE(dj.message.find("<json>"), std::string::npos) << dj.message;
  EXPECT_EQ(client.plan(task_text("quick.json")).status, SolveStatus::kOk);
  EXPECT_EQ(server.log().find("respawning"), std::string::npos);
  std::cout << "[ figures ] oversized result (sample_rate 5000 Hz, bound 500000 bytes): "
            << to_string(r.status) << " after " << r.iterations << " iterations, " << r.solve_time_s
            << " s solve; default-rate trajectory " << ok.trajectory_json.size()
            << " bytes; 90000-deep JSON: " << to_string(dj.status) << ", worker restarts 0\n";
}

TEST(DdsLimits, AStuckWorkerIsKilledWithinItsBudgetPlusGraceAndReplaced) {
  const int d = test::domain_for(45);
  ServerProcess server(d, "wedged", {"--workers", "1", "--kill-grace", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.time_budget_s = 1.0;
  po.retries = 0;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(task_text("slow.json"), po);
  const auto start = Clock::now();
  while (!running.load() && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGSTOP);  // blocked: checks no budget, answers nothing
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kTimeLimit) << r.message;
  EXPECT_NE(r.message.find("kill grace"), std::string::npos) << r.message;
  const PlanResult next = client.plan(task_text("quick.json"));  // a new worker answers
  EXPECT_EQ(next.status, SolveStatus::kOk) << next.message;
  EXPECT_TRUE(test::log_contains(server, "killed by signal Killed running plan"));
  EXPECT_TRUE(test::log_contains(server, "respawning"));
  ::kill(workers[0], SIGKILL);  // (already killed by the server; harmless)
  std::cout << "[ figures ] stopped worker, budget 1 s + kill-grace 1 s: answered " << to_string(r.status)
            << " after " << r.solve_time_s << " s in the worker, replaced; next plan " << to_string(next.status)
            << "\n";
}

TEST(DdsLimits, SigtermDrainEndsAlthoughAWorkerIsStuck) {
  const int d = test::domain_for(44);
  ServerProcess server(d, "stuck", {"--workers", "1", "--drain-timeout", "1", "--kill-grace", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.time_budget_s = 500;  // far beyond the drain: only the drain deadline may end it
  po.retries = 0;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(task_text("slow.json"), po);
  const auto start = Clock::now();
  while (!running.load() && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGSTOP);  // stuck: reads no cancel word, answers nothing
  const auto t_term = Clock::now();
  ::kill(server.pid(), SIGTERM);
  const PlanResult r = call->future().get();
  const double answered_s = since(t_term);
  EXPECT_EQ(r.status, SolveStatus::kCanceled) << r.message;
  EXPECT_NE(r.message.find("kill grace"), std::string::npos) << r.message;
  EXPECT_EQ(server.wait_exit(30.0), 0);
  const double exited_s = since(t_term);
  ::kill(workers[0], SIGKILL);  // (already killed by the server; harmless)
  std::cout << "[ figures ] stuck worker, drain-timeout 1 s + kill-grace 1 s: plan answered "
            << to_string(r.status) << " " << answered_s << " s after SIGTERM, server exited " << exited_s
            << " s after SIGTERM\n";
}

}  // namespace
}  // namespace qtraj
