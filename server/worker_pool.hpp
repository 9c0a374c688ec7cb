#pragma once
// WorkerPool: a fixed pool of qtraj-worker processes, one thread per process slot, a bounded
// plan queue shared by the slots and one MPC queue per slot (a session is pinned to the slot
// whose process holds its previous solution). No DDS types here: the service maps requests to
// Jobs and JobResults to replies.
//
// Processes are started with posix_spawn + exec (never a bare fork of this multi-threaded
// process), talk over pipes, and are respawned when they crash; the job they were running is
// answered INTERNAL_ERROR and the sessions they held are reported lost. A job that overruns its
// time budget by more than the kill grace is killed and answered TIME_LIMIT.
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "server/check_figures.hpp"
#include "solver/status.hpp"
#include "task/file_policy.hpp"

namespace qtraj::server {

using Clock = std::chrono::steady_clock;

struct RequestKey {
  uint64_t client = 0;
  int64_t sequence = 0;
  bool operator<(const RequestKey& o) const {
    return client != o.client ? client < o.client : sequence < o.sequence;
  }
  bool operator==(const RequestKey& o) const { return client == o.client && sequence == o.sequence; }
  std::string str() const;  // "<client hex>:<sequence>"
};

// The time `seconds` after `start` (a job's deadline: its budget plus the kill grace), at most
// kFarSeconds ahead: a budget of 1e300 s or infinity means no deadline to speak of, not an
// overflow of the clock's integer nanoseconds (which wrapped to a deadline in the past).
inline Clock::time_point deadline_after(Clock::time_point start, double seconds) {
  constexpr double kFarSeconds = 1e9;  // about 31 years
  if (!(seconds < kFarSeconds)) seconds = kFarSeconds;  // NaN too
  if (seconds < 0) seconds = 0;
  return start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

enum class JobKind { kPlan, kMpcOpen, kMpcUpdate, kMpcClose };
const char* to_string(JobKind k);

struct Job {
  JobKind kind = JobKind::kPlan;
  uint64_t job_id = 0;         // assigned by the pool
  RequestKey key;
  std::string session;         // MPC: "<client hex>/<session_id>"
  std::string session_id;      // MPC: as the client named it
  std::string task_text;       // plan, open
  std::string base_dir;
  double time_s = 0.0;         // MPC
  std::vector<double> state;   // MPC
  int max_iterations = 0;
  double time_budget_s = 0.0;  // 0: none
  bool want_feedback = false;
  Clock::time_point received;
  Clock::time_point taken{};   // MPC: when the service took the request from DDS (leg figures)
  uint64_t tag = 0;            // opaque to the pool (the service's reply routing)
  uint64_t owner = 0;          // who sent it (participant, else client id): per-client fairness
  // The pool's own close of an idle session (expire_idle_sessions): nobody asked, nobody is
  // answered; the service only logs it.
  bool expiry = false;
};

// Where one job spent its time (the legs of an MPC update): steady-clock stamps, ns since the
// clock's epoch, 0 when not reached. steady_clock is CLOCK_MONOTONIC, common to the server and its
// workers (one machine), so the worker's stamps compare with the pool's.
struct JobLegs {
  int64_t started = 0;         // a slot thread took the job from its queue
  int64_t sent = 0;            // the job frame was written to the worker's pipe
  int64_t worker_read = 0;     // worker: the frame was read
  int64_t worker_parsed = 0;   // worker: its fields were taken out (session found)
  int64_t worker_solved = 0;   // worker: MpcSession::update returned
  int64_t worker_built = 0;    // worker: the result frame was built, about to be written
  int64_t result_read = 0;     // the slot had read the result frame
  int64_t result_parsed = 0;   // and filled the JobResult
  double solve_s = 0.0;        // worker: inside solve() (Solution::solve_time_s)
  // worker: the update ran only its feedback phase; the preparation ran in [begin, end] (after
  // the previous reply; a job sent before `end` waited for it).
  int64_t prepare_begin = 0, prepare_end = 0;
  // and its step: "advanced-step" (the prepared QP moved along its sensitivity) or "qp"
  std::string feedback;
};
inline int64_t steady_ns(Clock::time_point t = Clock::now()) {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

struct JobResult {
  SolveStatus status = SolveStatus::kInternalError;
  std::string message;
  std::string task;            // the task's name, for the log
  int iterations = 0;
  double objective = 0.0;
  double constraint_violation = 0.0;
  double horizon = 0.0;
  double solve_time_s = 0.0;
  double queue_time_s = 0.0;
  std::string trajectory_json;  // plans
  CheckFigures check;           // plans: the trajectory's "check" section (PlanReply_ fields)
  // MPC plans.
  double interval_s = 0.0;
  int nx = 0, nu = 0, intervals = 0;
  std::vector<double> controls, states;
  std::vector<double> feedback_gains;  // J x nu x nx row-major (MpcReply_.feedback_gains)
  int worker = -1;              // slot that ran it, -1 if none
  // The worker was killed from outside (SIGKILL not sent by the pool: an operator, the OOM
  // killer) during this job: a plan is then run once more on the respawned worker.
  bool worker_killed_externally = false;
  int reruns = 0;               // how many times the plan was run again after such a kill
  JobLegs legs;
};

struct Progress {
  int iteration = 0, round = 0;
  double objective = 0.0, inf_pr = 0.0, inf_du = 0.0, elapsed_s = 0.0;
};

struct PoolOptions {
  std::string worker_path;        // the qtraj-worker executable
  int workers = 2;
  int plan_queue_capacity = 16;   // queued plans and session opens beyond running ones
  int reserved_mpc_workers = 0;   // slots 0..n-1 take MPC jobs only (0: every slot takes both)
  double kill_grace_s = 2.0;      // beyond the budget before a stuck worker is killed
  // Queued plans (and session opens) of one owner; beyond it that owner gets BUSY while others
  // still find room. 0: half the queue (at least 1).
  int per_client_queue = 0;
  FilePolicy files = FilePolicy::confined_to({});  // what tasks may read (sent with every job)
  std::size_t max_reply_bytes = 0;  // a plan's trajectory beyond it is refused before solving
  // MPC sessions held at once by the whole pool (each costs its worker memory: about 0.4 MB for
  // the quadrotor's 20-interval SQP session); an open beyond it gets BUSY.
  int max_sessions = 2048;
  // Sessions one owner may hold; beyond it that owner's opens get BUSY while others still find
  // room. 0: half of max_sessions (at least 1).
  int per_client_sessions = 0;
  // A session with no request for this long (and none queued or running) is closed by the pool
  // (expire_idle_sessions); a later update is told it expired. 0: sessions never expire.
  double session_idle_s = 120.0;
  // Address space of each worker process (RLIMIT_AS, MB; 0: unlimited): a task that needs more
  // is answered INTERNAL_ERROR ("out of memory") by its worker, which goes on serving, instead of
  // pushing the host into the OOM killer. Not applied in AddressSanitizer builds.
  int worker_memory_mb = 4096;
};

class WorkerPool {
 public:
  using DoneFn = std::function<void(const Job&, JobResult&&)>;
  using ProgressFn = std::function<void(const Job&, const Progress&)>;
  using LogFn = std::function<void(const std::string&)>;

  // Spawns the worker processes at once (before the caller creates any DDS entity); throws
  // std::runtime_error when a worker cannot be started.
  WorkerPool(PoolOptions options, LogFn log);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // Starts the slot threads; results and progress are delivered on them.
  void start(DoneFn done, ProgressFn progress);

  enum class Admit {
    kQueued, kBusy, kClientBusy, kNoSession, kLostSession,
    kSessionsFull,        // an open of a new session while max_sessions are held (BUSY)
    kClientSessionsFull,  // an open of a new session while its owner holds per_client_sessions (BUSY)
    kExpiredSession       // an update/close of a session the pool closed for idleness
  };
  // Queues a job. kBusy: the plan queue is full (the caller answers BUSY). kClientBusy: this
  // owner already has per_client_queue plans (or opens) queued (BUSY too). kNoSession /
  // kLostSession: an MPC update/close for a session this server does not (any longer) hold.
  Admit submit(Job job);

  // Closes every session idle for longer than session_idle_s (nothing queued or running for it):
  // a close job is queued on its slot and answered to nobody. Returns how many. The caller
  // (the service's loop) calls it now and then; cheap when nothing expires.
  int expire_idle_sessions(Clock::time_point now = Clock::now());

  // Cancels a plan by request key: a queued plan is answered CANCELED at once (through done),
  // a running one is asked to stop at its next iteration. False when unknown.
  bool cancel(const RequestKey& key);
  // Asks every running job to stop, and every job that starts later (the queued ones) to stop at
  // once; a worker that has not answered kill_grace_s later is killed (its job answered
  // CANCELED) and respawned, so that a drain ends whatever the workers do.
  void cancel_running();

  // Waits until no job is queued or running, or the timeout passes. True when idle.
  bool wait_idle(double timeout_s);
  // Stops the threads and the worker processes (jobs still queued are answered BUSY).
  void stop();

  struct Load {
    int workers = 0, busy = 0, queued = 0, sessions = 0, queue_capacity = 0, per_client_queue = 0;
    int max_sessions = 0, per_client_sessions = 0;
    double session_idle_s = 0.0;
    uint64_t expired = 0;  // sessions closed for idleness so far
    uint64_t solved = 0, restarts = 0;
  };
  Load load() const;

 private:
  struct Slot;
  void run_slot(int i);
  bool spawn(Slot& s);
  void kill_process(Slot& s);
  // A job written to its worker: when, and whether the write succeeded.
  struct Sent {
    bool ok = false;
    Clock::time_point start;
    double queue_time_s = 0.0;
    int64_t started_ns = 0, sent_ns = 0;
  };
  Sent send(Slot& s, const Job& job);
  void begin(Slot& s, const Job& job);  // with mu_: the slot runs this job from now on
  // Runs a job on its slot's worker and reads the result; `sent`: the job is already written to
  // the worker (submit() does that for an MPC update whose slot is idle).
  JobResult execute(Slot& s, const Job& job, const Sent* sent = nullptr);
  bool can_take_plans(int i) const;

  PoolOptions opt_;
  LogFn log_;
  DoneFn done_;
  ProgressFn progress_;
  std::vector<std::unique_ptr<Slot>> slots_;
  std::vector<std::thread> threads_;

  mutable std::mutex mu_;
  std::condition_variable idle_cv_;  // a job finished
  std::deque<Job> plans_;
  struct SessionEntry {
    int slot = 0;
    uint64_t owner = 0;
    Clock::time_point last_used;  // the last request's arrival or end
    int pending = 0;              // its jobs queued or running
  };
  void forget_session(std::map<std::string, SessionEntry>::iterator it);  // with mu_ held
  static void remember_bounded(std::set<std::string>& set, const std::string& key);
  std::map<std::string, SessionEntry> sessions_;
  std::map<uint64_t, int> client_sessions_;  // owner -> sessions it holds
  std::set<std::string> lost_sessions_;      // their worker crashed (bounded)
  std::set<std::string> expired_sessions_;   // closed for idleness (bounded)
  uint64_t expired_ = 0;
  uint64_t next_job_ = 1;
  uint64_t solved_ = 0, restarts_ = 0;
  bool stop_ = false;
  bool cancel_all_ = false;  // cancel_running was called: jobs start canceled
  std::map<uint64_t, uint64_t> last_start_;  // owner -> when its last plan started (fairness)
  uint64_t starts_ = 0;
};

}  // namespace qtraj::server
