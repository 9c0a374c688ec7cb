// The client's one mapping module between IDL types and the client API (no IDL type leaks).
#include "client/qtraj_client.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cinttypes>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>

#include "idl/qtraj_dds.hpp"

namespace qtraj {

std::string RequestId::str() const {
  char b[48];
  std::snprintf(b, sizeof b, "%016" PRIx64 ":%" PRId64, client_id, sequence);
  return b;
}

void PlanCall::cancel() {
  if (cancel_) cancel_();
}

namespace {

using namespace qtraj::dds;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

Clock::time_point after(double s) {
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

SolveStatus status_of(int32_t s) { return status_from_int(s); }

// The task as an unbounded IDL string; the server enforces its limit (kMaxTaskBytes) and answers
// INVALID_REQUEST beyond it. Only a task DDS could not carry at all is refused here.
char* task_view(const std::string& task) {
  if (task.size() > kMaxTransportTaskBytes)
    throw std::invalid_argument("the task (" + std::to_string(task.size()) + " bytes) exceeds what DDS carries (" +
                                std::to_string(kMaxTransportTaskBytes) + " bytes; the server's limit is " +
                                std::to_string(kMaxTaskBytes) + ")");
  return view_string(task);
}

uint64_t random_client_id() {
  std::random_device rd;
  uint64_t v = (static_cast<uint64_t>(rd()) << 32) ^ rd();
  v ^= static_cast<uint64_t>(Clock::now().time_since_epoch().count()) * 0x9E3779B97F4A7C15ull;
  v ^= static_cast<uint64_t>(getpid()) << 17;
  return v ? v : 1;
}

enum Route : unsigned { kPlanRoute = 1, kMpcRoute = 2 };

}  // namespace

struct Client::Impl {
  ClientOptions opt;
  uint64_t cid = random_client_id();
  std::atomic<int64_t> next_seq{1};
  std::mt19937_64 rng{cid};

  Entity participant;
  std::unique_ptr<Topics> topics;
  Entity publisher, subscriber;  // in opt.partition (none for the default partition)
  Entity plan_w, cancel_w, open_w, mpc_w;
  Entity plan_r, feedback_r, mpc_r, status_r;
  Entity waitset, guard;
  std::thread rx;
  std::atomic<bool> stopping{false};

  struct Server {
    ServerInfo info;
    dds_guid_t participant{};
    bool have_participant = false;
    bool alive = false;
    Clock::time_point last_seen;
    unsigned routes = 0;  // Route bits known matched
  };

  struct PendingPlan {
    RequestId id;
    std::string task;
    PlanOptions opt;
    std::promise<PlanResult> promise;
    std::function<void(const PlanResult&)> on_done;
    std::string server;
    std::vector<std::string> tried;
    Clock::time_point sent, deadline;
    double timeout = 0.0;
    bool retrying = false;
  };
  struct PendingMpc {
    RequestId id;
    std::promise<MpcPlan> promise;
    std::string server, session;
    Clock::time_point sent, deadline;
    double timeout = 0.0;
  };

  mutable std::mutex mu;
  mutable std::condition_variable servers_cv;
  std::map<std::string, Server> servers;
  std::map<int64_t, std::shared_ptr<PendingPlan>> plans;
  std::map<int64_t, std::shared_ptr<PendingMpc>> mpcs;
  std::map<std::string, std::string> session_server;
  std::map<uint64_t, std::string> key_server;                   // ServerStatus_.server_key -> id
  std::map<dds_instance_handle_t, dds_guid_t> writer_participant;  // reply writers seen
  std::atomic<uint64_t> dropped{0}, foreign{0};

  explicit Impl(ClientOptions o) : opt(std::move(o)) {
    if (!opt.partition.empty())
      if (std::string e = partition_name_error(opt.partition); !e.empty()) throw std::invalid_argument(e);
    participant = make_participant(opt.domain);
    topics = std::make_unique<Topics>(participant.get());
    const dds_entity_t pp = participant.get();
    publisher = make_publisher(pp, opt.partition);
    subscriber = make_subscriber(pp, opt.partition);
    const dds_entity_t pub = publisher ? publisher.get() : pp;
    const dds_entity_t sub = subscriber ? subscriber.get() : pp;
    try {
      // Readers first, so that replies have a matched reader before any request is sent.
      plan_r = make_reader(sub, topics->plan_reply.get(), QosKind::kRequestReply);
      feedback_r = make_reader(sub, topics->plan_feedback.get(), QosKind::kFeedback);
      mpc_r = make_reader(sub, topics->mpc_reply.get(), QosKind::kRequestReply);
      status_r = make_reader(sub, topics->server_status.get(), QosKind::kStatus);
      plan_w = make_writer(pub, topics->plan_request.get(), QosKind::kRequestReply);
      cancel_w = make_writer(pub, topics->plan_cancel.get(), QosKind::kRequestReply);
      open_w = make_writer(pub, topics->mpc_open.get(), QosKind::kRequestReply);
      mpc_w = make_writer(pub, topics->mpc_request.get(), QosKind::kRequestReply);
    } catch (const DdsError& e) {
      if (e.code != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
      throw std::runtime_error(std::string(e.what()) + " (DDS Security: this identity's grant does not allow qtraj's topics " +
                               (opt.partition.empty() ? std::string("in the default partition") : "in partition " + opt.partition) +
                               "; see deploy/security/README.md)");
    }
    waitset = Entity(dds_create_waitset(pp), "dds_create_waitset");
    guard = Entity(dds_create_guardcondition(pp), "dds_create_guardcondition");
    check(dds_waitset_attach(waitset.get(), guard.get(), 0), "dds_waitset_attach");
    for (dds_entity_t r : {plan_r.get(), feedback_r.get(), status_r.get()}) {
      check(dds_set_status_mask(r, DDS_DATA_AVAILABLE_STATUS), "dds_set_status_mask");
      check(dds_waitset_attach(waitset.get(), r, r), "dds_waitset_attach");
    }
    // MPC replies are taken by a listener, on Cyclone's receiving thread: the caller waiting for
    // the reply is woken from there, not through this client's own thread as well (one thread
    // wake-up less on the path the vehicle waits on, about 30-60 us on this machine kind). The
    // work there is a copy into the caller's MpcPlan; deadlines stay with receive_loop.
    dds_listener_t* l = dds_create_listener(this);
    dds_lset_data_available(l, [](dds_entity_t, void* arg) {
      auto* self = static_cast<Impl*>(arg);
      self->take_all<qtraj_msg_dds__MpcReply_>(self->mpc_r.get(), 16,
          [self](const qtraj_msg_dds__MpcReply_& s, const dds_sample_info_t& i) {
            // Nothing may unwind into Cyclone's C thread, nor past the loans' return
            // (on_mpc_reply hands its own failures to the caller).
            try {
              if (i.valid_data) self->on_mpc_reply(s, i);
            } catch (...) {
              self->dropped.fetch_add(1);
            }
          });
    });
    const dds_return_t set = dds_set_listener(mpc_r.get(), l);
    dds_delete_listener(l);  // the reader holds its own copy
    check(set, "dds_set_listener");
    rx = std::thread([this] { receive_loop(); });
  }

  ~Impl() {
    dds_set_listener(mpc_r.get(), nullptr);  // returns once no callback is running any more
    stopping.store(true);
    dds_set_guardcondition(guard.get(), true);
    if (rx.joinable()) rx.join();
    dds_wait_for_acks(cancel_w.get(), DDS_MSECS(500));  // a cancel of a given-up plan reaches its server
    std::lock_guard<std::mutex> lk(mu);
    for (auto& [s, p] : plans)
      p->promise.set_exception(std::make_exception_ptr(std::runtime_error("the client was destroyed")));
    for (auto& [s, p] : mpcs)
      p->promise.set_exception(std::make_exception_ptr(std::runtime_error("the client was destroyed")));
  }

  std::string in_partition() const {
    return opt.partition.empty() ? std::string(" (default partition)") : " in partition " + opt.partition;
  }

  // ---- servers ----

  bool live(const Server& s) const {
    if (!s.alive || !s.info.accepting) return false;
    const double period = s.info.heartbeat_period_s > 0 ? s.info.heartbeat_period_s : 1.0;
    return seconds_since(s.last_seen) < 3.0 * period + 1.0;
  }

  bool dead(const std::string& id) const {  // lock held
    auto it = servers.find(id);
    if (it == servers.end()) return true;
    const Server& s = it->second;
    if (!s.alive) return true;
    const double period = s.info.heartbeat_period_s > 0 ? s.info.heartbeat_period_s : 1.0;
    return seconds_since(s.last_seen) > 3.0 * period + 1.0;
  }

  int outstanding(const std::string& id) const {  // lock held
    int n = 0;
    for (auto& [k, p] : plans) n += p->server == id;
    for (auto& [k, p] : mpcs) n += p->server == id;
    return n;
  }

  ServerInfo info_of(const Server& s) const {
    ServerInfo i = s.info;
    i.age_s = seconds_since(s.last_seen);
    i.outstanding = outstanding(i.server_id);
    return i;
  }

  // Least-loaded live server not in `exclude`; for MPC sessions their count weighs in.
  std::string choose(const std::vector<std::string>& exclude, bool mpc, double wait_s) {
    std::unique_lock<std::mutex> lk(mu);
    const auto end = after(wait_s);
    for (;;) {
      std::string best;
      double best_score = 0.0;
      uint64_t best_tie = 0;
      for (auto& [id, s] : servers) {
        if (!live(s) || std::find(exclude.begin(), exclude.end(), id) != exclude.end()) continue;
        if (s.info.protocol_version != kProtocolVersion || !s.have_participant) continue;
        const int w = std::max(1, s.info.workers);
        // The heartbeat lags; this client's own unanswered requests make a burst spread at once.
        double score = double(std::max(s.info.workers_busy + s.info.queue_length, outstanding(id))) / w;
        if (mpc) score += double(s.info.mpc_sessions) / w;
        const uint64_t tie = rng();  // random among equals, so that many clients spread too
        if (best.empty() || score < best_score - 1e-9 || (std::abs(score - best_score) <= 1e-9 && tie < best_tie)) {
          best = id;
          best_score = score;
          best_tie = tie;
        }
      }
      if (!best.empty()) return best;
      if (Clock::now() >= end) return {};
      servers_cv.wait_until(lk, end);
    }
  }

  void wait_for_participant(const std::string& server, double wait_s) {
    std::unique_lock<std::mutex> lk(mu);
    servers_cv.wait_until(lk, after(wait_s), [&] {
      auto it = servers.find(server);
      return it != servers.end() && it->second.have_participant && it->second.alive;
    });
  }

  // Volatile samples sent before matching are lost: wait until our request writer has matched
  // the server's reader and our reply reader has matched its writer.
  bool ensure_route(const std::string& server, unsigned route) {
    dds_guid_t pp{};
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = servers.find(server);
      if (it == servers.end() || !it->second.have_participant) return false;
      if (it->second.routes & route) return true;
      pp = it->second.participant;
    }
    const auto end = after(opt.match_timeout_s);
    for (;;) {
      bool ok;
      if (route == kPlanRoute)
        ok = writer_matched_participant(plan_w.get(), pp) && writer_matched_participant(cancel_w.get(), pp) &&
             reader_matched_participant(plan_r.get(), pp) && reader_matched_participant(feedback_r.get(), pp);
      else
        ok = writer_matched_participant(open_w.get(), pp) && writer_matched_participant(mpc_w.get(), pp) &&
             reader_matched_participant(mpc_r.get(), pp);
      if (ok) break;
      if (Clock::now() > end) return false;
      dds_sleepfor(DDS_MSECS(5));
    }
    std::lock_guard<std::mutex> lk(mu);
    auto it = servers.find(server);
    if (it != servers.end()) it->second.routes |= route;
    return true;
  }

  // ---- sending ----

  void send_plan(PendingPlan& p) {
    qtraj_msg_dds__PlanRequest_ s{};
    s.request_id.client_id = p.id.client_id;
    s.request_id.sequence_number = p.id.sequence;
    copy_bounded(s.server_id, p.server);
    s.task_json = task_view(p.task);
    copy_bounded(s.base_dir, p.opt.base_dir);
    s.time_budget_s = p.opt.time_budget_s;
    s.max_iterations = p.opt.max_iterations;
    s.want_feedback = static_cast<bool>(p.opt.on_progress);
    write_checked(plan_w.get(), &s, "dds_write(plan_request)");
  }

  void send_cancel(const RequestId& id, const std::string& server) {
    qtraj_msg_dds__CancelRequest_ s{};
    s.request_id.client_id = id.client_id;
    s.request_id.sequence_number = id.sequence;
    copy_bounded(s.server_id, server);
    write_checked(cancel_w.get(), &s, "dds_write(plan_cancel)");
  }

  // Picks a server for attempt k of a plan, waits for matching and sends. Returns an error text
  // (empty on success).
  std::string attempt_plan(const std::shared_ptr<PendingPlan>& p, double discovery_wait) {
    std::string server;
    if (!p->opt.server_id.empty()) {
      if (!p->tried.empty()) return "the requested server did not answer";
      server = p->opt.server_id;
      wait_for_participant(server, discovery_wait);
    } else {
      server = choose(p->tried, false, discovery_wait);
    }
    if (server.empty())
      return p->tried.empty() ? "no live qtraj server on the domain" + in_partition() : "no other live server to retry on";
    if (!ensure_route(server, kPlanRoute)) {
      p->tried.push_back(server);
      return "no DDS match with server " + server + " within " + std::to_string(opt.match_timeout_s) + " s";
    }
    {
      std::lock_guard<std::mutex> lk(mu);
      p->server = server;
      p->tried.push_back(server);
      p->sent = Clock::now();
      p->deadline = after(p->timeout);
      plans[p->id.sequence] = p;
    }
    send_plan(*p);
    return {};
  }

  void fail_plan(const std::shared_ptr<PendingPlan>& p, const std::string& why) {
    std::string servers_tried;
    for (auto& s : p->tried) servers_tried += (servers_tried.empty() ? "" : ", ") + s;
    const std::string msg = "plan " + p->id.str() + ": " + why +
                            (servers_tried.empty() ? "" : " (servers tried: " + servers_tried + ")");
    p->promise.set_exception(std::make_exception_ptr(TimeoutError(msg)));
  }

  // ---- receiving ----

  void on_status(const qtraj_msg_dds__ServerStatus_& s, const dds_sample_info_t& info) {
    dds_guid_t writer{};
    const bool have_writer = participant_of_writer(status_r.get(), info.publication_handle, &writer);
    std::lock_guard<std::mutex> lk(mu);
    if (!info.valid_data || info.instance_state != DDS_IST_ALIVE) {
      // Disposed (clean stop) or no writers (died: lease expired). A key-only sample has only
      // server_key set: the server id comes from earlier heartbeats.
      auto k = key_server.find(s.server_key);
      if (k == key_server.end()) return;
      auto it = servers.find(k->second);
      if (it == servers.end()) return;
      Server& srv = it->second;
      // A dispose counts only from the server's own participant (not from any writer of the key).
      const bool own = info.instance_state == DDS_IST_NOT_ALIVE_NO_WRITERS ||
                       (have_writer && srv.have_participant && same_guid(writer, srv.participant));
      if (info.instance_state != DDS_IST_ALIVE && own) srv.alive = false;
      servers_cv.notify_all();
      return;
    }
    const std::string id = from_bounded(s.server_id);
    if (s.server_key != server_key_of(id)) return;  // not a well-formed heartbeat
    Server& srv = servers[id];
    if (have_writer && srv.have_participant && !same_guid(writer, srv.participant)) {
      // Another participant writes this server id: ignored while the one we know is alive; a
      // restarted server (same id, new participant) takes over once the old one is dead.
      if (!dead(id)) return;
      srv.have_participant = false;
      srv.routes = 0;
    }
    key_server[s.server_key] = id;
    ServerInfo& i = srv.info;
    i.server_id = id;
    i.hostname = from_bounded(s.hostname);
    i.version = from_bounded(s.version);
    i.pid = s.pid;
    i.protocol_version = s.protocol_version;
    i.workers = s.workers;
    i.workers_busy = s.workers_busy;
    i.queue_length = s.queue_length;
    i.queue_capacity = s.queue_capacity;
    i.mpc_sessions = s.mpc_sessions;
    i.accepting = s.accepting;
    i.requests_received = s.requests_received;
    i.requests_solved = s.requests_solved;
    i.worker_restarts = s.worker_restarts;
    i.uptime_s = s.uptime_s;
    i.heartbeat_period_s = s.heartbeat_period_s;
    i.max_time_budget_s = s.max_time_budget_s;
    srv.alive = true;
    srv.last_seen = Clock::now();
    if (!srv.have_participant && have_writer) {
      srv.participant = writer;
      srv.have_participant = true;
    }
    servers_cv.notify_all();
  }

  // The participant of the writer of a sample (cached per writer). Lock not held.
  bool participant_of_writer(dds_entity_t reader, dds_instance_handle_t pub, dds_guid_t* out) {
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = writer_participant.find(pub);
      if (it != writer_participant.end()) {
        *out = it->second;
        return true;
      }
    }
    if (!publisher_participant(reader, pub, out)) return false;
    std::lock_guard<std::mutex> lk(mu);
    if (writer_participant.size() > 1024) writer_participant.clear();
    writer_participant[pub] = *out;
    return true;
  }

  // True when a reply (or feedback) comes from the participant of `server`, the server the
  // request was sent to; otherwise it is counted as foreign and must be dropped. Lock held.
  bool from_server(const std::string& server, bool have_writer, const dds_guid_t& writer) const {
    auto it = servers.find(server);
    return have_writer && it != servers.end() && it->second.have_participant &&
           same_guid(it->second.participant, writer);
  }

  // The pending request a reply answers, removed from `pending`; null (and counted as dropped)
  // for a duplicate or unknown reply.
  // A reply is taken only from the participant of the server its request was last sent to (a
  // late reply of an abandoned attempt, or one written by anybody else, is dropped).
  template <class Map>
  typename Map::mapped_type take_pending(Map& pending, int64_t sequence_number, dds_entity_t reader,
                                         const dds_sample_info_t& info) {
    dds_guid_t writer{};
    const bool have_writer = participant_of_writer(reader, info.publication_handle, &writer);
    std::lock_guard<std::mutex> lk(mu);
    auto it = pending.find(sequence_number);
    if (it == pending.end()) {
      dropped.fetch_add(1);
      return nullptr;
    }
    if (!from_server(it->second->server, have_writer, writer)) {
      foreign.fetch_add(1);
      return nullptr;
    }
    auto p = it->second;
    pending.erase(it);
    return p;
  }

  void on_plan_reply(const qtraj_msg_dds__PlanReply_& s, const dds_sample_info_t& info) {
    if (s.request_id.client_id != cid) return;  // another client's reply
    const std::shared_ptr<PendingPlan> p = take_pending(plans, s.request_id.sequence_number, plan_r.get(), info);
    if (!p) return;
    PlanResult r;
    r.id = p->id;
    r.server_id = from_bounded(s.server_id);
    r.status = status_of(s.status);
    r.message = from_bounded(s.message);
    r.iterations = s.iterations;
    r.objective = s.objective;
    r.constraint_violation = s.constraint_violation;
    r.horizon_s = s.horizon_s;
    r.solve_time_s = s.solve_time_s;
    r.queue_time_s = s.queue_time_s;
    r.round_trip_s = seconds_since(p->sent);
    r.attempts = static_cast<int>(p->tried.size());
    r.trajectory_json = from_unbounded(s.trajectory_json);
    r.max_continuity_defect = s.max_continuity_defect;
    r.min_obstacle_margin_nodes_m = s.min_obstacle_margin_nodes_m;
    r.min_obstacle_margin_dense_m = s.min_obstacle_margin_dense_m;
    r.obstacle_margin_nodes_m = from_sequence(s.obstacle_margin_nodes_m);
    r.obstacle_margin_dense_m = from_sequence(s.obstacle_margin_dense_m);
    r.dense_check_rate_hz = s.dense_check_rate_hz;
    if (p->on_done) {
      try {
        p->on_done(r);
      } catch (...) {
      }
    }
    p->promise.set_value(std::move(r));
  }

  void on_feedback(const qtraj_msg_dds__PlanFeedback_& s, const dds_sample_info_t& info) {
    if (s.request_id.client_id != cid) return;
    dds_guid_t writer{};
    const bool have_writer = participant_of_writer(feedback_r.get(), info.publication_handle, &writer);
    std::shared_ptr<PendingPlan> p;
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = plans.find(s.request_id.sequence_number);
      if (it == plans.end()) return;
      if (!from_server(it->second->server, have_writer, writer)) {
        foreign.fetch_add(1);
        return;
      }
      p = it->second;
    }
    if (!p->opt.on_progress) return;
    PlanProgress g;
    g.id = p->id;
    g.server_id = from_bounded(s.server_id);
    g.iteration = s.iteration;
    g.round = s.round;
    g.objective = s.objective;
    g.primal_infeasibility = s.primal_infeasibility;
    g.dual_infeasibility = s.dual_infeasibility;
    g.elapsed_s = s.elapsed_s;
    try {
      p->opt.on_progress(g);
    } catch (...) {
    }
  }

  void on_mpc_reply(const qtraj_msg_dds__MpcReply_& s, const dds_sample_info_t& info) {
    if (s.request_id.client_id != cid) return;
    const std::shared_ptr<PendingMpc> p = take_pending(mpcs, s.request_id.sequence_number, mpc_r.get(), info);
    if (!p) return;
    try {
      p->promise.set_value(mpc_plan_of(s, *p));
    } catch (...) {  // the copy failed (memory): the caller gets the exception, not a hang
      p->promise.set_exception(std::current_exception());
    }
  }

  static MpcPlan mpc_plan_of(const qtraj_msg_dds__MpcReply_& s, const PendingMpc& pending) {
    MpcPlan m;
    m.id = pending.id;
    m.server_id = from_bounded(s.server_id);
    m.session_id = from_bounded(s.session_id);
    m.status = status_of(s.status);
    m.message = from_bounded(s.message);
    m.iterations = s.iterations;
    m.objective = s.objective;
    m.constraint_violation = s.constraint_violation;
    m.solve_time_s = s.solve_time_s;
    m.round_trip_s = seconds_since(pending.sent);
    m.time_s = s.time_s;
    m.interval_s = s.interval_s;
    m.nx = s.nx;
    m.nu = s.nu;
    m.intervals = s.intervals;
    m.control = from_sequence(s.control);
    m.controls = from_sequence(s.controls);
    m.states = from_sequence(s.states);
    m.feedback_gains = from_sequence(s.feedback_gains);
    return m;
  }

  template <class T, class Fn>
  void take_all(dds_entity_t reader, int batch, Fn fn) {
    void* samples[32] = {nullptr};
    dds_sample_info_t infos[32];
    for (;;) {
      const dds_return_t n = dds_take(reader, samples, infos, static_cast<size_t>(batch),
                                      static_cast<uint32_t>(batch));
      if (n <= 0) return;
      for (dds_return_t i = 0; i < n; ++i) fn(*static_cast<const T*>(samples[i]), infos[i]);
      dds_return_loan(reader, samples, n);
      if (n < batch) return;
    }
  }

  void check_deadlines() {
    std::vector<std::pair<std::shared_ptr<PendingPlan>, std::string>> expired;
    std::vector<std::pair<std::shared_ptr<PendingMpc>, std::string>> expired_mpc;
    {
      std::lock_guard<std::mutex> lk(mu);
      const auto now = Clock::now();
      for (auto it = plans.begin(); it != plans.end();) {
        auto& p = it->second;
        std::string why;
        if (now > p->deadline)
          why = "no reply from server " + p->server + " within " + std::to_string(p->timeout) + " s";
        else if (dead(p->server))
          why = "server " + p->server + " stopped or died (heartbeat lost)";
        if (why.empty()) {
          ++it;
          continue;
        }
        expired.emplace_back(p, why);
        it = plans.erase(it);
      }
      for (auto it = mpcs.begin(); it != mpcs.end();) {
        auto& p = it->second;
        std::string why;
        if (now > p->deadline)
          why = "no reply from server " + p->server + " within " + std::to_string(p->timeout) + " s";
        else if (dead(p->server))
          why = "server " + p->server + " stopped or died (heartbeat lost); the session is gone";
        if (why.empty()) {
          ++it;
          continue;
        }
        expired_mpc.emplace_back(p, why);
        it = mpcs.erase(it);
      }
    }
    for (auto& [p, why] : expired) {
      // Withdraw the request from the server given up on, so that it does not stay queued or
      // keep a worker busy (a dead server's cancel is simply lost).
      try {
        send_cancel(p->id, p->server);
      } catch (const std::exception&) {
      }
      if (static_cast<int>(p->tried.size()) <= p->opt.retries) {
        std::string err;
        try {
          err = attempt_plan(p, 0.0);  // same request id, another server
        } catch (const std::exception& e) {
          err = e.what();
        }
        if (err.empty()) continue;
        fail_plan(p, why + "; retry impossible: " + err);
      } else {
        fail_plan(p, why);
      }
    }
    for (auto& [p, why] : expired_mpc)
      p->promise.set_exception(std::make_exception_ptr(TimeoutError("mpc " + p->session + " " + p->id.str() + ": " + why)));
  }

  void receive_loop() {
    while (!stopping.load()) {
      dds_attach_t triggered[8];
      const dds_return_t n = dds_waitset_wait(waitset.get(), triggered, 8, DDS_MSECS(20));
      if (n < 0) {
        dds_sleepfor(DDS_MSECS(20));
        continue;
      }
      take_all<qtraj_msg_dds__ServerStatus_>(status_r.get(), 16,
          [this](const qtraj_msg_dds__ServerStatus_& s, const dds_sample_info_t& i) { on_status(s, i); });
      take_all<qtraj_msg_dds__PlanFeedback_>(feedback_r.get(), 16,
          [this](const qtraj_msg_dds__PlanFeedback_& s, const dds_sample_info_t& i) {
            if (i.valid_data) on_feedback(s, i);
          });
      take_all<qtraj_msg_dds__PlanReply_>(plan_r.get(), 1,
          [this](const qtraj_msg_dds__PlanReply_& s, const dds_sample_info_t& i) {
            if (i.valid_data) on_plan_reply(s, i);
          });
      check_deadlines();
    }
  }

  // ---- MPC ----

  std::future<MpcPlan> send_mpc(const std::string& server, const std::string& session, double timeout_s,
                                const std::function<void(const RequestId&)>& write) {
    auto p = std::make_shared<PendingMpc>();
    p->id = RequestId{cid, next_seq.fetch_add(1)};
    p->server = server;
    p->session = session;
    p->timeout = timeout_s;
    auto fut = p->promise.get_future();
    {
      std::lock_guard<std::mutex> lk(mu);
      p->sent = Clock::now();
      p->deadline = after(timeout_s);
      mpcs[p->id.sequence] = p;
    }
    try {
      write(p->id);
    } catch (...) {
      std::lock_guard<std::mutex> lk(mu);
      mpcs.erase(p->id.sequence);
      throw;
    }
    return fut;
  }

  std::string session_server_of(const std::string& session) {
    std::lock_guard<std::mutex> lk(mu);
    auto it = session_server.find(session);
    if (it == session_server.end())
      throw std::invalid_argument("mpc session '" + session + "' is not open on this client");
    return it->second;
  }

  std::future<MpcPlan> update_async(const std::string& session, int32_t kind, double time_s,
                                    const std::vector<double>& state, double timeout_s, int max_iterations) {
    const std::string server = session_server_of(session);
    if (!ensure_route(server, kMpcRoute)) throw TimeoutError("no DDS match with server " + server);
    if (state.size() > 64) throw std::invalid_argument("state: more than 64 entries");
    return send_mpc(server, session, timeout_s, [&](const RequestId& id) {
      qtraj_msg_dds__MpcRequest_ s{};
      s.request_id.client_id = id.client_id;
      s.request_id.sequence_number = id.sequence;
      copy_bounded(s.server_id, server);
      copy_bounded(s.session_id, session);
      s.kind = kind;
      s.time_s = time_s;
      s.state = view_sequence(state);
      s.max_iterations = max_iterations;
      s.time_budget_s = 0.0;
      write_checked(mpc_w.get(), &s, "dds_write(mpc_request)");
    });
  }
};

Client::Client(ClientOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}
Client::~Client() = default;

uint64_t Client::client_id() const { return impl_->cid; }

std::vector<ServerInfo> Client::servers() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  std::vector<ServerInfo> v;
  for (auto& [id, s] : impl_->servers)
    if (impl_->live(s)) v.push_back(impl_->info_of(s));
  return v;
}

int Client::wait_for_servers(int n, double timeout_s) const {
  std::unique_lock<std::mutex> lk(impl_->mu);
  auto count = [&] {
    int c = 0;
    for (auto& [id, s] : impl_->servers) c += impl_->live(s) && s.have_participant;
    return c;
  };
  impl_->servers_cv.wait_until(lk, after(timeout_s), [&] { return count() >= n; });
  return count();
}

std::shared_ptr<PlanCall> Client::plan_async(const std::string& task_json, PlanOptions options,
                                             std::function<void(const PlanResult&)> on_done) {
  auto p = std::make_shared<Impl::PendingPlan>();
  p->id = RequestId{impl_->cid, impl_->next_seq.fetch_add(1)};
  p->task = task_json;
  p->opt = std::move(options);
  p->on_done = std::move(on_done);
  p->timeout = p->opt.timeout_s > 0 ? p->opt.timeout_s
               : p->opt.time_budget_s > 0 ? p->opt.time_budget_s + 30.0
                                          : 600.0;
  auto call = std::make_shared<PlanCall>();
  call->id_ = p->id;
  call->future_ = p->promise.get_future();
  const RequestId id = p->id;
  Impl* impl = impl_.get();
  call->cancel_ = [impl, id] {
    // Through the public path so that the server of the current attempt gets it.
    std::string server;
    {
      std::lock_guard<std::mutex> lk(impl->mu);
      auto it = impl->plans.find(id.sequence);
      if (it == impl->plans.end()) return;
      server = it->second->server;
    }
    impl->send_cancel(id, server);
  };
  std::string err;
  try {
    err = impl_->attempt_plan(p, impl_->opt.discovery_timeout_s);
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::exception& e) {
    err = e.what();
  }
  if (!err.empty()) {
    {
      std::lock_guard<std::mutex> lk(impl_->mu);
      impl_->plans.erase(p->id.sequence);
    }
    if (p->tried.empty()) p->promise.set_exception(std::make_exception_ptr(NoServerError(err)));
    else impl_->fail_plan(p, err);
  }
  return call;
}

PlanResult Client::plan(const std::string& task_json, const PlanOptions& options) {
  auto call = plan_async(task_json, options);
  return call->future().get();
}

bool Client::cancel(const RequestId& id) {
  std::string server;
  {
    std::lock_guard<std::mutex> lk(impl_->mu);
    auto it = impl_->plans.find(id.sequence);
    if (id.client_id != impl_->cid || it == impl_->plans.end()) return false;
    server = it->second->server;
  }
  impl_->send_cancel(id, server);
  return true;
}

MpcPlan Client::mpc_open(const std::string& session_id, const std::string& task_json, double time_s,
                         const std::vector<double>& state, const MpcOpenOptions& options) {
  if (session_id.empty() || session_id.size() > 64)
    throw std::invalid_argument("session_id must have 1 to 64 characters");
  if (state.size() > 64) throw std::invalid_argument("state: more than 64 entries");
  std::string server = options.server_id;
  if (server.empty()) server = impl_->choose({}, true, impl_->opt.discovery_timeout_s);
  if (server.empty()) throw NoServerError("no live qtraj server on the domain" + impl_->in_partition());
  if (!options.server_id.empty()) impl_->wait_for_participant(server, impl_->opt.discovery_timeout_s);
  if (!impl_->ensure_route(server, kMpcRoute))
    throw TimeoutError("no DDS match with server " + server);
  auto fut = impl_->send_mpc(server, session_id, options.timeout_s, [&](const RequestId& id) {
    qtraj_msg_dds__MpcOpenRequest_ s{};
    s.request_id.client_id = id.client_id;
    s.request_id.sequence_number = id.sequence;
    copy_bounded(s.server_id, server);
    copy_bounded(s.session_id, session_id);
    s.time_s = time_s;
    s.state = view_sequence(state);
    s.task_json = task_view(task_json);
    copy_bounded(s.base_dir, options.base_dir);
    s.max_iterations = options.max_iterations;
    s.time_budget_s = options.time_budget_s;
    write_checked(impl_->open_w.get(), &s, "dds_write(mpc_open)");
  });
  MpcPlan m = fut.get();
  if (m.has_plan()) {
    std::lock_guard<std::mutex> lk(impl_->mu);
    impl_->session_server[session_id] = server;
  }
  return m;
}

std::future<MpcPlan> Client::mpc_update_async(const std::string& session_id, double time_s,
                                              const std::vector<double>& state, double timeout_s,
                                              int max_iterations) {
  return impl_->update_async(session_id, qtraj_msg_dds__MpcRequest_Constants_UPDATE, time_s, state,
                             timeout_s, max_iterations);
}

MpcPlan Client::mpc_update(const std::string& session_id, double time_s, const std::vector<double>& state,
                           double timeout_s, int max_iterations) {
  return mpc_update_async(session_id, time_s, state, timeout_s, max_iterations).get();
}

MpcPlan Client::mpc_close(const std::string& session_id, double timeout_s) {
  auto fut = impl_->update_async(session_id, qtraj_msg_dds__MpcRequest_Constants_CLOSE, 0.0, {}, timeout_s, 0);
  {
    std::lock_guard<std::mutex> lk(impl_->mu);
    impl_->session_server.erase(session_id);
  }
  return fut.get();
}

uint64_t Client::duplicates_dropped() const { return impl_->dropped.load(); }
uint64_t Client::foreign_replies_dropped() const { return impl_->foreign.load(); }

}  // namespace qtraj
