#include "server/service.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <deque>
#include <iostream>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <stdexcept>
#include <string_view>
#include <type_traits>

#include "idl/qtraj_dds.hpp"
#include "server/fleet.hpp"
#include "server/request_mapping.hpp"

namespace qtraj::server {

void log_line(const std::string& text) {
  static std::mutex mu;
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const int ms = static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char stamp[80];
  std::snprintf(stamp, sizeof stamp, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, ms);
  std::lock_guard<std::mutex> lk(mu);
  std::cerr << stamp << " qtraj-server[" << getpid() << "] " << text << std::endl;
}

namespace {

using namespace qtraj::dds;
using PlanRequest = qtraj_msg_dds__PlanRequest_;
using PlanReply = qtraj_msg_dds__PlanReply_;
using PlanFeedback = qtraj_msg_dds__PlanFeedback_;
using CancelRequest = qtraj_msg_dds__CancelRequest_;
using MpcOpenRequest = qtraj_msg_dds__MpcOpenRequest_;
using MpcRequest = qtraj_msg_dds__MpcRequest_;
using MpcReply = qtraj_msg_dds__MpcReply_;
using ServerStatus = qtraj_msg_dds__ServerStatus_;

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string hostname() {
  char b[256] = {0};
  if (gethostname(b, sizeof b - 1) != 0) return "localhost";
  return b;
}

struct Inflight {
  JobKind kind;
  std::string session_id;
  dds_guid_t participant{};
  bool have_participant = false;
  FleetTag fleet;                       // plans and MPC OPENs with a fleet section
  std::vector<std::string> considered;  // the fleet's other vehicles it was planned around
  uint64_t fingerprint = 0;  // of the request's content: a repeated id must repeat the request
  size_t lane = 0;           // the partition it came in; its answers go out there
};

// The readers and writers of one served DDS partition (docs/service.md, "Partitions"). A request
// is answered, and its progress published, in the partition it was read in.
struct Lane {
  std::string partition;  // "": the default partition
  Entity publisher, subscriber;  // none for the default partition (made on the participant)
  Entity plan_request_reader, cancel_reader, mpc_open_reader, mpc_request_reader;
  Entity plan_reply_writer, feedback_writer, mpc_reply_writer, status_writer;
  std::set<std::string> matched_plan, matched_mpc;  // participants matched (under Impl::mu)
};

std::string guid_str(const dds_guid_t& g) {
  char b[40];
  for (int i = 0; i < 16; ++i) std::snprintf(b + 2 * i, 3, "%02x", g.v[i]);
  return b;
}

struct Cached {
  JobKind kind;
  std::string session_id;
  std::shared_ptr<const JobResult> result;
  double time_s = 0.0;
  uint64_t fingerprint = 0;
  size_t bytes = 0;
};

// The bound of an IDL string field (without its NUL); none for an unbounded one.
template <class T>
constexpr size_t bound_of() {
  if constexpr (std::is_array_v<T>) return std::extent_v<T> - 1;
  else return SIZE_MAX;
}
constexpr size_t kTrajectoryBound = bound_of<decltype(PlanReply::trajectory_json)>();

// FNV-1a over the parts, keyed per process so that no client can aim at a collision.
uint64_t fingerprint(std::initializer_list<std::string_view> parts) {
  static const uint64_t seed = [] {
    std::random_device rd;
    return (static_cast<uint64_t>(rd()) << 32) ^ rd();
  }();
  uint64_t h = 1469598103934665603ull ^ seed;
  for (std::string_view p : parts) {
    for (unsigned char c : p) h = (h ^ c) * 1099511628211ull;
    h = (h ^ 0xffu) * 1099511628211ull;  // separator
  }
  return h;
}

template <size_t N>
std::string_view text_of(const char (&a)[N]) {
  return {a, strnlen(a, N)};
}
inline std::string_view text_of(const char* p) { return p ? std::string_view(p) : std::string_view(); }

std::string_view bytes_of(const dds_sequence_double& s) {
  return {reinterpret_cast<const char*>(s._buffer), s._length * sizeof(double)};
}
std::string_view bytes_of(const double& v) { return {reinterpret_cast<const char*>(&v), sizeof v}; }
std::string_view bytes_of(const uint64_t& v) { return {reinterpret_cast<const char*>(&v), sizeof v}; }

size_t result_bytes(const JobResult& r) {
  return sizeof(JobResult) + r.message.size() + r.task.size() + r.trajectory_json.size() +
         sizeof(double) * (r.controls.size() + r.states.size() + r.feedback_gains.size());
}

}  // namespace

struct Service::Impl {
  ServiceOptions opt;
  WorkerPool& pool;
  std::string id;
  Clock::time_point started = Clock::now();

  Entity participant;
  std::unique_ptr<Topics> topics;
  std::vector<std::unique_ptr<Lane>> lanes;  // fixed after construction
  bool partitioned = false;                  // some lane is a named partition
  Entity waitset, guard;

  std::atomic<int> drain_requests{0};
  std::atomic<uint64_t> received{0}, ignored{0};

  std::mutex mu;  // inflight, cache, publication map, matched sets
  std::map<RequestKey, Inflight> inflight;
  std::map<RequestKey, Cached> cache;
  std::deque<RequestKey> cache_order;
  size_t cache_bytes = 0;
  std::map<dds_instance_handle_t, dds_guid_t> publication_participant;
  FleetRegistry fleet;
  std::map<std::string, FleetTag> session_fleet;  // MPC session -> its fleet tag (under mu)
  // Ownership (docs/service.md, "Ownership"): a client id belongs to the DDS participant that
  // first used it; requests (cancels, MPC updates and closes included) carrying it from another
  // participant are ignored and logged. Kept while the client has requests in flight or open
  // sessions (pruned beyond kMaxClientOwners otherwise).
  static constexpr size_t kMaxClientOwners = 65536;
  std::map<uint64_t, dds_guid_t> client_owner;
  std::map<std::string, uint64_t> open_sessions;  // session key -> client id

  Impl(ServiceOptions o, WorkerPool& p) : opt(std::move(o)), pool(p) {
    if (opt.server_id.empty()) {
      std::random_device rd;
      char b[16];
      std::snprintf(b, sizeof b, "%04x", rd() & 0xffffu);
      id = hostname() + ":" + std::to_string(getpid()) + ":" + b;
    } else {
      id = opt.server_id;
    }
    if (id.size() > 64) id.resize(64);
    const std::vector<std::string> served = served_partitions(opt);  // throws on a bad list
    participant = make_participant(opt.domain);
    topics = std::make_unique<Topics>(participant.get());
    const dds_entity_t pp = participant.get();
    waitset = Entity(dds_create_waitset(pp), "dds_create_waitset");
    guard = Entity(dds_create_guardcondition(pp), "dds_create_guardcondition");
    check(dds_waitset_attach(waitset.get(), guard.get(), 0), "dds_waitset_attach");
    for (const std::string& name : served) {
      auto lane = std::make_unique<Lane>();
      Lane& l = *lane;
      l.partition = name;
      partitioned = partitioned || !name.empty();
      l.publisher = make_publisher(pp, name);
      l.subscriber = make_subscriber(pp, name);
      const dds_entity_t pub = l.publisher ? l.publisher.get() : pp;
      const dds_entity_t sub = l.subscriber ? l.subscriber.get() : pp;
      l.plan_request_reader = make_reader(sub, topics->plan_request.get(), QosKind::kRequestReply);
      l.cancel_reader = make_reader(sub, topics->plan_cancel.get(), QosKind::kRequestReply);
      l.mpc_open_reader = make_reader(sub, topics->mpc_open.get(), QosKind::kRequestReply);
      l.mpc_request_reader = make_reader(sub, topics->mpc_request.get(), QosKind::kRequestReply);
      l.plan_reply_writer = make_writer(pub, topics->plan_reply.get(), QosKind::kRequestReply);
      l.feedback_writer = make_writer(pub, topics->plan_feedback.get(), QosKind::kFeedback);
      l.mpc_reply_writer = make_writer(pub, topics->mpc_reply.get(), QosKind::kRequestReply);
      l.status_writer = make_writer(pub, topics->server_status.get(), QosKind::kStatus);
      for (dds_entity_t r : {l.plan_request_reader.get(), l.cancel_reader.get(), l.mpc_open_reader.get(),
                             l.mpc_request_reader.get()}) {
        // Matched writers too: the writer -> participant map is filled at discovery, so a
        // sample whose writer is deleted right after writing (a client that cancels and exits)
        // still has a known participant.
        check(dds_set_status_mask(r, DDS_DATA_AVAILABLE_STATUS | DDS_SUBSCRIPTION_MATCHED_STATUS),
              "dds_set_status_mask");
        check(dds_waitset_attach(waitset.get(), r, r), "dds_waitset_attach");
      }
      lanes.push_back(std::move(lane));
    }
  }

  // " partition=NAME" for log lines of a partitioned server (nothing otherwise: today's lines).
  std::string where(size_t lane) const {
    if (!partitioned) return "";
    const std::string& p = lanes[lane]->partition;
    return " partition=" + (p.empty() ? std::string("(default)") : p);
  }

  // A request's fleet is bound to its partition: in partition P a task's fleet.name must be P
  // (so the fleet a vehicle plans around, and is recorded in, is the one its security grant
  // admits it to); in the default partition of a partitioned server it may not name a served
  // partition. Empty when the tag is fine.
  std::string fleet_partition_error(const FleetTag& tag, size_t lane) const {
    if (!tag.valid || !partitioned) return "";
    const std::string& p = lanes[lane]->partition;
    if (!p.empty() && tag.fleet != p)
      return "fleet.name: '" + tag.fleet + "' is not this request's DDS partition '" + p +
             "'; in partition " + p + " a task plans in fleet '" + p + "' (or has no fleet section)";
    if (p.empty())
      for (const auto& l : lanes)
        if (!l->partition.empty() && tag.fleet == l->partition)
          return "fleet.name: '" + tag.fleet + "' is the fleet of DDS partition '" + tag.fleet +
                 "'; only requests in that partition may plan in it (qtraj --partition " + tag.fleet + ")";
    return "";
  }

  // ---- routing helpers ----

  bool participant_of(dds_entity_t reader, dds_instance_handle_t pub, dds_guid_t* out) {
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = publication_participant.find(pub);
      if (it != publication_participant.end()) {
        *out = it->second;
        return true;
      }
    }
    if (!publisher_participant(reader, pub, out)) return false;
    std::lock_guard<std::mutex> lk(mu);
    if (publication_participant.size() > 4096) publication_participant.clear();
    publication_participant[pub] = *out;
    return true;
  }

  // On a subscription-matched status of a request reader: remember the new writers' participants.
  void learn_publications(dds_entity_t reader) {
    uint32_t st = 0;
    if (dds_take_status(reader, &st, DDS_SUBSCRIPTION_MATCHED_STATUS) < 0 || st == 0) return;
    dds_instance_handle_t handles[256];
    const dds_return_t n = dds_get_matched_publications(reader, handles, 256);
    for (dds_return_t i = 0; i < n && i < 256; ++i) {
      {
        std::lock_guard<std::mutex> lk(mu);
        if (publication_participant.count(handles[i])) continue;
      }
      dds_guid_t g;
      participant_of(reader, handles[i], &g);
    }
  }

  // True when the request's client id belongs to the participant that sent it (binding a new
  // client id to it); false, logged, when the participant is unknown or another one owns the id.
  bool owner_ok(const RequestKey& key, const Inflight& f, const char* what) {
    if (!f.have_participant) {
      log_line(std::string(what) + " id=" + key.str() +
               " ignored: the participant that sent it is unknown (writer gone)");
      return false;
    }
    std::lock_guard<std::mutex> lk(mu);
    auto it = client_owner.find(key.client);
    if (it == client_owner.end()) {
      if (client_owner.size() >= kMaxClientOwners) prune_owners();
      client_owner.emplace(key.client, f.participant);
      return true;
    }
    if (same_guid(it->second, f.participant)) return true;
    log_line(std::string(what) + " id=" + key.str() + " ignored: not the owner (sent by participant " +
             guid_str(f.participant) + ", the client id belongs to " + guid_str(it->second) + ")");
    return false;
  }

  void prune_owners() {  // lock held
    std::set<uint64_t> keep;
    for (auto& [k, f] : inflight) keep.insert(k.client);
    for (auto& [sk, c] : open_sessions) keep.insert(c);
    for (auto it = client_owner.begin(); it != client_owner.end();)
      it = keep.count(it->first) ? std::next(it) : client_owner.erase(it);
  }

  // Volatile replies written before the client's reader has matched are lost: wait for it.
  void await_route(dds_entity_t writer, std::set<std::string>& known, const Inflight& f,
                   double timeout_s) {
    if (!f.have_participant) return;
    const std::string k(reinterpret_cast<const char*>(f.participant.v), sizeof f.participant.v);
    {
      std::lock_guard<std::mutex> lk(mu);
      if (known.count(k)) return;
    }
    const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (!writer_matched_participant(writer, f.participant)) {
      if (Clock::now() > end) return;  // write anyway; the client's retry covers a loss
      dds_sleepfor(DDS_MSECS(5));
    }
    std::lock_guard<std::mutex> lk(mu);
    if (known.size() > 4096) known.clear();
    known.insert(k);
  }

  // ---- replies ----

  void write_plan_reply(const RequestKey& key, const JobResult& r, const Inflight& f) {
    PlanReply s{};
    s.request_id.client_id = key.client;
    s.request_id.sequence_number = key.sequence;
    copy_bounded(s.server_id, id);
    s.status = static_cast<int32_t>(r.status);
    copy_bounded(s.message, r.message);
    s.iterations = r.iterations;
    s.objective = r.objective;
    s.constraint_violation = r.constraint_violation;
    s.horizon_s = r.horizon;
    s.solve_time_s = r.solve_time_s;
    s.queue_time_s = r.queue_time_s;
    static const std::string none;
    s.trajectory_json = view_string(r.trajectory_json);
    if (r.trajectory_json.size() > kMaxTrajectoryBytes) {  // (on_done applies fit_reply first)
      s.status = static_cast<int32_t>(SolveStatus::kInvalidRequest);
      copy_bounded(s.message, too_large_message(r.trajectory_json.size()));
      s.trajectory_json = view_string(none);
    }
    // The trajectory's independent check (CheckFigures: NaN-free, 0 and empty without one).
    const CheckFigures& c = r.check;
    s.max_continuity_defect = c.max_continuity_defect;
    s.min_obstacle_margin_nodes_m = c.min_margin_nodes_m;
    s.min_obstacle_margin_dense_m = c.min_margin_dense_m;
    s.obstacle_margin_nodes_m = view_sequence(c.margin_nodes_m);
    s.obstacle_margin_dense_m = view_sequence(c.margin_dense_m);
    s.dense_check_rate_hz = c.rate_hz;
    Lane& l = *lanes[f.lane];
    await_route(l.plan_reply_writer.get(), l.matched_plan, f, 2.0);
    try {
      write_checked(l.plan_reply_writer.get(), &s, "dds_write(plan_reply)");
    } catch (const DdsError& e) {
      log_line(std::string("reply to ") + key.str() + " lost: " + e.what());
    }
  }

  static std::string too_large_message(size_t bytes) {
    return "output.sample_rate: the trajectory has " + std::to_string(bytes) + " bytes, more than the " +
           std::to_string(kMaxTrajectoryBytes) +
           " bytes a reply carries; lower output.sample_rate or the horizon's intervals";
  }

  // A result whose trajectory exceeds the contract's limit is answered, not dropped: INVALID_REQUEST
  // with the figures kept and the trajectory left out (so reply, log and cache agree).
  static void fit_reply(JobResult& r) {
    if (r.trajectory_json.size() <= kMaxTrajectoryBytes) return;
    r.status = SolveStatus::kInvalidRequest;
    r.message = too_large_message(r.trajectory_json.size());
    std::string().swap(r.trajectory_json);
  }

  void write_mpc_reply(const RequestKey& key, JobKind kind, const std::string& session_id,
                       double time_s, const JobResult& r, const Inflight& f) {
    MpcReply s;
    s.request_id.client_id = key.client;
    s.request_id.sequence_number = key.sequence;
    copy_bounded(s.server_id, id);
    copy_bounded(s.session_id, session_id);
    s.kind = kind == JobKind::kMpcOpen     ? qtraj_msg_dds__MpcRequest_Constants_OPEN
             : kind == JobKind::kMpcClose ? qtraj_msg_dds__MpcRequest_Constants_CLOSE
                                          : qtraj_msg_dds__MpcRequest_Constants_UPDATE;
    s.status = static_cast<int32_t>(r.status);
    copy_bounded(s.message, r.message);
    s.iterations = r.iterations;
    s.objective = r.objective;
    s.constraint_violation = r.constraint_violation;
    s.solve_time_s = r.solve_time_s;
    s.time_s = time_s;
    s.interval_s = r.interval_s;
    s.nx = r.nx;
    s.nu = r.nu;
    s.intervals = r.intervals;
    std::vector<double> u0;
    if (r.nu > 0 && r.controls.size() >= static_cast<size_t>(r.nu))
      u0.assign(r.controls.begin(), r.controls.begin() + r.nu);
    s.control = view_sequence(u0);
    s.controls = view_sequence(r.controls);
    s.states = view_sequence(r.states);
    s.feedback_gains = view_sequence(r.feedback_gains);
    if (r.controls.size() > kMaxMpcControls || r.states.size() > kMaxMpcStates || u0.size() > 64 ||
        r.feedback_gains.size() > kMaxMpcGains) {
      s.status = static_cast<int32_t>(SolveStatus::kInternalError);
      copy_bounded(s.message, "the plan exceeds the reply's sequence bounds");
      static const std::vector<double> none;
      s.control = s.controls = s.states = s.feedback_gains = view_sequence(none);
    }
    Lane& l = *lanes[f.lane];
    await_route(l.mpc_reply_writer.get(), l.matched_mpc, f, kind == JobKind::kMpcUpdate ? 0.5 : 2.0);
    try {
      write_checked(l.mpc_reply_writer.get(), &s, "dds_write(mpc_reply)");
    } catch (const DdsError& e) {
      log_line(std::string("reply to ") + key.str() + " lost: " + e.what());
    }
  }

  void send_reply(const RequestKey& key, JobKind kind, const std::string& session_id, double time_s,
                  const JobResult& r, const Inflight& f) {
    if (kind == JobKind::kPlan) write_plan_reply(key, r, f);
    else write_mpc_reply(key, kind, session_id, time_s, r, f);
  }

  // Bounded by entries and by bytes; holds only what a reply can carry (on_done checks first).
  void remember(const RequestKey& key, JobKind kind, const std::string& session_id, double time_s,
                const JobResult& r, uint64_t fp) {
    if (r.status == SolveStatus::kBusy) return;  // a retry of a BUSY request deserves a new try
    const size_t bytes = result_bytes(r) + session_id.size() + 128;
    std::lock_guard<std::mutex> lk(mu);
    if (cache.count(key) || opt.reply_cache_entries <= 0) return;
    if (bytes > opt.reply_cache_bytes) {
      log_line("id=" + key.str() + ": reply of " + std::to_string(bytes) +
               " bytes not cached (reply-cache-bytes " + std::to_string(opt.reply_cache_bytes) + ")");
      return;
    }
    cache[key] = Cached{kind, session_id, std::make_shared<JobResult>(r), time_s, fp, bytes};
    cache_order.push_back(key);
    cache_bytes += bytes;
    while (static_cast<int>(cache_order.size()) > opt.reply_cache_entries || cache_bytes > opt.reply_cache_bytes) {
      auto it = cache.find(cache_order.front());
      if (it != cache.end()) {
        cache_bytes -= it->second.bytes;
        cache.erase(it);
      }
      cache_order.pop_front();
    }
  }

  // Answers at once, from the receiving thread (rejections, duplicates).
  void answer_now(const RequestKey& key, JobKind kind, const std::string& session_id, double time_s,
                  SolveStatus st, const std::string& message, const Inflight& f,
                  const std::string& what) {
    JobResult r;
    r.status = st;
    r.message = message;
    send_reply(key, kind, session_id, time_s, r, f);
    remember(key, kind, session_id, time_s, r, f.fingerprint);
    log_line(std::string(to_string(kind)) + " id=" + key.str() + where(f.lane) + " " + what + " status=" +
             qtraj::to_string(st) + " (" + message + ")");
  }

  // True when the request was handled as a repeat (cached reply resent, or still in flight).
  // A repeated id whose request differs from the first (another task, base_dir, state) is never
  // answered with the first one's result: refused INVALID_REQUEST, or ignored while in flight
  // (one id has one answer, and the pending reply gives it).
  bool repeat(const RequestKey& key, const Inflight& f) {
    Cached c;
    {
      std::lock_guard<std::mutex> lk(mu);
      if (auto in = inflight.find(key); in != inflight.end()) {
        log_line("id=" + key.str() + (in->second.fingerprint == f.fingerprint
                                          ? " repeated while in flight: the pending reply will answer it"
                                          : " repeated with a different request while in flight: ignored"));
        return true;
      }
      auto it = cache.find(key);
      if (it == cache.end()) return false;
      c = it->second;
    }
    if (c.fingerprint != f.fingerprint) {
      JobResult r;
      r.status = SolveStatus::kInvalidRequest;
      r.message = "request_id: this id was already answered for a different request (another task, "
                  "base_dir or state); a new request needs a new sequence number";
      send_reply(key, f.kind, f.session_id, c.time_s, r, f);
      log_line(std::string(to_string(f.kind)) + " id=" + key.str() +
               " repeated with a different request: refused, not answered from the cache");
      return true;
    }
    send_reply(key, c.kind, c.session_id, c.time_s, *c.result, f);
    log_line(std::string(to_string(c.kind)) + " id=" + key.str() +
             " repeated: answered from the reply cache, not solved again");
    return true;
  }

  // The request's sender and partition. The partition is part of the fingerprint: an id repeated
  // in another partition is another request (never answered there from the cache).
  Inflight route_of(size_t lane, dds_entity_t reader, const dds_sample_info_t& info, JobKind kind,
                    const std::string& session_id, uint64_t fp) {
    if (fp != 0 && !lanes[lane]->partition.empty()) fp = fingerprint({bytes_of(fp), lanes[lane]->partition});
    Inflight f{kind, session_id, {}, false, {}, {}, fp, lane};
    f.have_participant = participant_of(reader, info.publication_handle, &f.participant);
    return f;
  }

  void admit(Job job, const Inflight& f) {
    // Fairness is per participant (a client cannot dodge it by changing its client id), else
    // per client id.
    job.owner = f.have_participant
                    ? fingerprint({std::string_view(reinterpret_cast<const char*>(f.participant.v),
                                                    sizeof f.participant.v)})
                    : job.key.client;
    const RequestKey key = job.key;
    const JobKind kind = job.kind;
    const std::string sid = job.session_id;
    const double t = job.time_s;
    {
      std::lock_guard<std::mutex> lk(mu);
      inflight[key] = f;
    }
    const WorkerPool::Admit a = pool.submit(std::move(job));
    if (a == WorkerPool::Admit::kQueued) return;
    {
      std::lock_guard<std::mutex> lk(mu);
      inflight.erase(key);
    }
    if (a == WorkerPool::Admit::kNoSession || a == WorkerPool::Admit::kLostSession ||
        a == WorkerPool::Admit::kExpiredSession || a == WorkerPool::Admit::kSessionsFull ||
        a == WorkerPool::Admit::kClientSessionsFull || (kind == JobKind::kMpcOpen && a == WorkerPool::Admit::kBusy)) {
      std::lock_guard<std::mutex> lk(mu);
      open_sessions.erase(session_key(key.client, sid, f.lane));
    }
    // Each refusal's status and message; one reply for all.
    const WorkerPool::Load l = pool.load();
    SolveStatus st = SolveStatus::kBusy;
    std::string why;
    switch (a) {
      case WorkerPool::Admit::kBusy:
        why = "the queue is full (" + std::to_string(l.queue_capacity) + " waiting); retry later or on another server";
        break;
      case WorkerPool::Admit::kClientBusy:
        why = "this client already has " + std::to_string(l.per_client_queue) +
              " requests waiting (the per-client share of the queue); retry later or on another server";
        break;
      case WorkerPool::Admit::kNoSession:
        st = SolveStatus::kInvalidRequest;
        why = "session_id: no open session '" + sid + "' of this client on this server";
        break;
      case WorkerPool::Admit::kLostSession:
        st = SolveStatus::kInternalError;
        why = "session_id: the session was lost when its worker process crashed; open it again";
        break;
      case WorkerPool::Admit::kExpiredSession:
        st = SolveStatus::kInvalidRequest;
        why = "session_id: the session was closed after " + fmt("%g", l.session_idle_s) +
              " s without a request (--session-idle-timeout); open it again";
        break;
      case WorkerPool::Admit::kSessionsFull:
        why = "the server holds its most MPC sessions (" + std::to_string(l.max_sessions) +
              ", --max-sessions); close one, retry later or use another server";
        break;
      case WorkerPool::Admit::kClientSessionsFull:
        why = "this client already holds " + std::to_string(l.per_client_sessions) +
              " MPC sessions (the per-client share, --client-sessions); close one first";
        break;
      case WorkerPool::Admit::kQueued: return;
    }
    answer_now(key, kind, sid, t, st, why, f, "rejected");
  }

  // ---- requests ----

  void on_plan(const PlanRequest& s, const dds_sample_info_t& info, size_t lane) {
    if (from_bounded(s.server_id) != id) {
      ++ignored;
      return;
    }
    ++received;
    const RequestKey key{s.request_id.client_id, s.request_id.sequence_number};
    const Inflight f = route_of(lane, lanes[lane]->plan_request_reader.get(), info, JobKind::kPlan, "",
                                fingerprint({"plan", text_of(s.task_json), text_of(s.base_dir)}));
    if (!owner_ok(key, f, "plan")) return;
    if (repeat(key, f)) return;
    auto reject = [&](const std::string& m) {
      answer_now(key, JobKind::kPlan, "", 0, SolveStatus::kInvalidRequest, m, f, "rejected");
    };
    if (drain_requests.load() > 0) {
      answer_now(key, JobKind::kPlan, "", 0, SolveStatus::kBusy,
                 "the server is draining (shutting down); use another server", f, "rejected");
      return;
    }
    MappedRequest m = map_plan_request(s, opt);
    if (!m.ok()) return reject(m.error);
    Job job = std::move(m.job);
    job.received = Clock::now();
    Inflight fi = f;
    const std::string fleet_error =
        fleet.prepare(&job.task_text, fleet_now(), std::nan(""), &fi.fleet, &fi.considered);
    if (!fleet_error.empty()) return reject(fleet_error);
    if (std::string e = fleet_partition_error(fi.fleet, lane); !e.empty()) return reject(e);
    admit(std::move(job), fi);
  }

  void on_cancel(const CancelRequest& s, const dds_sample_info_t& info, size_t lane) {
    if (from_bounded(s.server_id) != id) return;
    const RequestKey key{s.request_id.client_id, s.request_id.sequence_number};
    const Inflight f = route_of(lane, lanes[lane]->cancel_reader.get(), info, JobKind::kPlan, "", 0);
    if (!owner_ok(key, f, "cancel")) return;
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = inflight.find(key);
      if (it != inflight.end() && !(it->second.have_participant && same_guid(it->second.participant, f.participant))) {
        log_line("cancel id=" + key.str() + " ignored: not the owner (not from the participant that sent the plan)");
        return;
      }
      if (it != inflight.end() && it->second.lane != lane) {  // a cancel never crosses partitions
        log_line("cancel id=" + key.str() + where(lane) + " ignored: the plan is in another partition");
        return;
      }
    }
    const bool found = pool.cancel(key);
    log_line("cancel id=" + key.str() + (found ? " delivered" : " for no queued or running plan"));
  }

  // "<client hex>/<session_id>"; in a named partition "<client hex>*<partition>/<session_id>"
  // ('*' is never in a partition name, and the hex part has a fixed length, so the two forms
  // never meet): a session is bound to the partition it was opened in (an update in another
  // one finds none, even with a session id that spells "<partition>/<id>").
  std::string session_key(uint64_t client, const std::string& sid, size_t lane) const {
    char b[24];
    std::snprintf(b, sizeof b, "%016" PRIx64, client);
    const std::string& p = lanes[lane]->partition;
    return std::string(b) + (p.empty() ? "/" + sid : "*" + p + "/" + sid);
  }

  void on_mpc_open(const MpcOpenRequest& s, const dds_sample_info_t& info, size_t lane) {
    if (from_bounded(s.server_id) != id) {
      ++ignored;
      return;
    }
    ++received;
    const RequestKey key{s.request_id.client_id, s.request_id.sequence_number};
    const std::string sid = from_bounded(s.session_id);
    const Inflight f = route_of(lane, lanes[lane]->mpc_open_reader.get(), info, JobKind::kMpcOpen, sid,
                                fingerprint({"open", sid, text_of(s.task_json), text_of(s.base_dir), bytes_of(s.state)}));
    if (!owner_ok(key, f, "mpc-open")) return;
    if (repeat(key, f)) return;
    auto reject = [&](const std::string& m) {
      answer_now(key, JobKind::kMpcOpen, sid, s.time_s, SolveStatus::kInvalidRequest, m, f, "rejected");
    };
    if (drain_requests.load() > 0) {
      answer_now(key, JobKind::kMpcOpen, sid, s.time_s, SolveStatus::kBusy,
                 "the server is draining (shutting down); use another server", f, "rejected");
      return;
    }
    MappedRequest m = map_mpc_open_request(s, opt);
    if (!m.ok()) return reject(m.error);
    Job job = std::move(m.job);
    job.session = session_key(key.client, sid, lane);  // bound to the partition too
    {
      std::lock_guard<std::mutex> lk(mu);
      open_sessions[job.session] = key.client;
    }
    job.received = Clock::now();
    Inflight fi = f;
    const std::string fleet_error =
        fleet.prepare(&job.task_text, fleet_now(), s.time_s, &fi.fleet, &fi.considered);
    if (!fleet_error.empty() || !fleet_partition_error(fi.fleet, lane).empty()) {
      std::lock_guard<std::mutex> lk(mu);
      open_sessions.erase(job.session);
    }
    if (!fleet_error.empty()) return reject(fleet_error);
    if (std::string e = fleet_partition_error(fi.fleet, lane); !e.empty()) return reject(e);
    admit(std::move(job), fi);
  }

  void on_mpc_request(const MpcRequest& s, const dds_sample_info_t& info, size_t lane) {
    const auto taken = Clock::now();
    if (from_bounded(s.server_id) != id) {
      ++ignored;
      return;
    }
    ++received;
    const RequestKey key{s.request_id.client_id, s.request_id.sequence_number};
    const std::string sid = from_bounded(s.session_id);
    const bool close = s.kind == qtraj_msg_dds__MpcRequest_Constants_CLOSE;
    const JobKind kind = close ? JobKind::kMpcClose : JobKind::kMpcUpdate;
    const Inflight f = route_of(lane, lanes[lane]->mpc_request_reader.get(), info, kind, sid,
                                fingerprint({close ? "close" : "update", sid, bytes_of(s.time_s), bytes_of(s.state)}));
    if (!owner_ok(key, f, close ? "mpc-close" : "mpc-update")) return;
    if (repeat(key, f)) return;
    auto reject = [&](const std::string& m) {
      answer_now(key, kind, sid, s.time_s, SolveStatus::kInvalidRequest, m, f, "rejected");
    };
    MappedRequest m = map_mpc_request(s, opt);
    if (!m.ok()) return reject(m.error);
    Job job = std::move(m.job);
    job.session = session_key(key.client, sid, lane);
    job.received = Clock::now();
    job.taken = taken;
    admit(std::move(job), f);
  }

  template <class T, class Fn>
  void take_all(dds_entity_t reader, int batch, Fn fn) {
    void* samples[32] = {nullptr};
    dds_sample_info_t infos[32];
    if (batch > 32) batch = 32;
    for (;;) {
      const dds_return_t n = dds_take(reader, samples, infos, static_cast<size_t>(batch),
                                      static_cast<uint32_t>(batch));
      if (n < 0) {
        log_line(std::string("dds_take: ") + dds_strretcode(n));
        return;
      }
      if (n == 0) return;
      for (dds_return_t i = 0; i < n; ++i) {
        if (!infos[i].valid_data) continue;
        try {
          fn(*static_cast<const T*>(samples[i]), infos[i]);
        } catch (const std::exception& e) {
          log_line(std::string("request handling failed: ") + e.what());
        }
      }
      check(dds_return_loan(reader, samples, n), "dds_return_loan");
      if (n < batch) return;
    }
  }

  // ---- results from the pool (slot threads) ----

  void on_done(const Job& job, JobResult&& r) {
    if (job.expiry) {  // the pool closed an idle session: nobody to answer
      {
        std::lock_guard<std::mutex> lk(mu);
        open_sessions.erase(job.session);
      }
      Inflight none{job.kind, job.session_id, {}, false, {}, {}, 0, 0};
      share_with_fleet(job, none, r);  // the closed session is no longer a fleet obstacle
      log_line("mpc-close session=" + job.session + " expired after " + fmt("%g", pool.load().session_idle_s) +
               " s without a request (status " + qtraj::to_string(r.status) + ")");
      return;
    }
    // What the reply cannot carry is neither sent nor cached: the error that says so is.
    const size_t bound = plan_reply_bound(opt);
    if (job.kind == JobKind::kPlan && r.trajectory_json.size() > bound) {
      r.status = SolveStatus::kInternalError;
      r.message = "the trajectory (" + std::to_string(r.trajectory_json.size()) + " bytes) exceeds the reply's bound (" +
                  std::to_string(bound) + " bytes); lower output.sample_rate";
      std::string().swap(r.trajectory_json);
    }
    Inflight f{job.kind, job.session_id, {}, false, {}, {}, 0, 0};
    bool routed = false;
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = inflight.find(job.key);
      if (it != inflight.end()) {
        f = it->second;
        routed = true;
        inflight.erase(it);
      }
    }
    if (job.kind == JobKind::kPlan) fit_reply(r);
    if ((job.kind == JobKind::kMpcOpen && r.states.empty()) ||
        (job.kind == JobKind::kMpcClose && r.status == SolveStatus::kOk)) {
      std::lock_guard<std::mutex> lk(mu);  // the worker holds no session for it (any more)
      open_sessions.erase(job.session);
    }
    share_with_fleet(job, f, r);
    // Without its request's partition a reply could reach another fleet: kept for a retry only.
    int64_t replied = 0;
    if (routed || !partitioned) {
      send_reply(job.key, job.kind, job.session_id, job.time_s, r, f);
      replied = steady_ns();
      remember(job.key, job.kind, job.session_id, job.time_s, r, f.fingerprint);
    } else {  // not cached either: its fingerprint is unknown, so a retry is solved again
      log_line("id=" + job.key.str() + ": the request's partition is unknown; reply not sent");
    }
    if (job.kind == JobKind::kMpcUpdate && !opt.log_mpc_updates && r.status != SolveStatus::kInternalError)
      return;
    std::string line = std::string(to_string(job.kind)) + " id=" + job.key.str();
    line += where(f.lane);
    if (!job.session_id.empty()) line += " session=" + job.session_id;
    line += " task=" + (r.task.empty() ? std::string("-") : r.task) +
            " status=" + qtraj::to_string(r.status) + " iterations=" + std::to_string(r.iterations) +
            " queue=" + fmt("%.3f", r.queue_time_s) + "s solve=" + fmt("%.3f", r.solve_time_s) +
            "s worker=" + std::to_string(r.worker);
    if (!is_success(r.status) && !r.message.empty()) line += " (" + r.message + ")";
    if (job.kind == JobKind::kMpcUpdate && r.legs.result_parsed != 0 && replied != 0)
      line += legs_text(job, r.legs, replied);
    log_line(line);
  }

  // The legs of an MPC update (docs/service.md, "MPC update latency"): absolute steady-clock
  // stamps of the DDS take and of the reply's write (for a client on this machine to add its own
  // legs), then microseconds per leg.
  static std::string legs_text(const Job& job, const JobLegs& g, int64_t replied) {
    auto us = [](int64_t a, int64_t b) { return a != 0 && b != 0 ? fmt("%.1f", 1e-3 * static_cast<double>(b - a)) : "-"; };
    const int64_t taken = steady_ns(job.taken);
    return " t=" + fmt("%.6f", job.time_s) + " take_ns=" + std::to_string(taken) + " reply_ns=" + std::to_string(replied) +
           " legs_us: to_slot=" + us(taken, g.started) + " to_worker=" + us(g.started, g.worker_read) +
           " worker_parse=" + us(g.worker_read, g.worker_parsed) + " update=" + us(g.worker_parsed, g.worker_solved) +
           " solve=" + fmt("%.1f", 1e6 * g.solve_s) + " build=" + us(g.worker_solved, g.worker_built) +
           " to_server=" + us(g.worker_built, g.result_read) + " result_parse=" + us(g.result_read, g.result_parsed) +
           " reply=" + us(g.result_parsed, replied) +
           // the preparation of a real-time iteration (MpcSession::prepare), and how long the
           // job waited in the pipe for its end
           (g.prepare_end != 0 ? " prepare=" + us(g.prepare_begin, g.prepare_end) + " prepare_wait=" +
                                     us(std::min(g.sent, g.prepare_end), g.prepare_end)
                               : std::string()) +
           (g.feedback.empty() ? std::string() : " feedback=" + g.feedback);
  }

  // Fleet separation: a converged plan or MPC answer of a fleet vehicle becomes an obstacle for
  // the fleet's next plans; the reply names the vehicles this one was planned around.
  void share_with_fleet(const Job& job, const Inflight& f, JobResult& r) {
    FleetTag tag = f.fleet;
    if (job.kind == JobKind::kMpcUpdate || job.kind == JobKind::kMpcClose) {
      std::lock_guard<std::mutex> lk(mu);
      auto it = session_fleet.find(job.session);
      if (it == session_fleet.end()) return;
      tag = it->second;
      if (job.kind == JobKind::kMpcClose) {
        session_fleet.erase(it);
        fleet.forget(tag);
        return;
      }
      tag.start_time = job.time_s;
    }
    if (!tag.valid) return;
    if (job.kind == JobKind::kMpcOpen) {
      std::lock_guard<std::mutex> lk(mu);
      if (session_fleet.size() < 100000) session_fleet[job.session] = tag;
    }
    if (job.kind == JobKind::kPlan || job.kind == JobKind::kMpcOpen) {
      std::string names;
      for (const auto& v : f.considered) names += (names.empty() ? "" : ", ") + v;
      r.message += "; fleet " + tag.fleet + ": planned around " +
                   (names.empty() ? std::string("no other live vehicle") : names);
    }
    if (!is_success(r.status)) return;
    std::vector<double> t, p;
    double horizon = 0.0;
    if (job.kind == JobKind::kPlan) {
      if (!FleetRegistry::positions_of_trajectory(r.trajectory_json, &t, &p, &horizon)) return;
    } else {
      if (r.nx < 3 || r.intervals < 1 || r.states.size() != static_cast<size_t>((r.intervals + 1) * r.nx)) return;
      horizon = r.interval_s * r.intervals;
      for (int k = 0; k <= r.intervals; ++k) {
        t.push_back(k * r.interval_s);
        for (int a = 0; a < 3; ++a) p.push_back(r.states[static_cast<size_t>(k * r.nx + a)]);
      }
    }
    fleet.record(tag, horizon, t, p, fleet_now());
  }

  void on_progress(const Job& job, const Progress& p) {
    if (!job.want_feedback) return;
    PlanFeedback s;
    s.request_id.client_id = job.key.client;
    s.request_id.sequence_number = job.key.sequence;
    copy_bounded(s.server_id, id);
    s.iteration = p.iteration;
    s.round = p.round;
    s.objective = p.objective;
    s.primal_infeasibility = p.inf_pr;
    s.dual_infeasibility = p.inf_du;
    s.elapsed_s = p.elapsed_s;
    size_t lane = 0;
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = inflight.find(job.key);
      if (it == inflight.end()) return;  // answered already
      lane = it->second.lane;
    }
    const dds_return_t rc = dds_write(lanes[lane]->feedback_writer.get(), &s);
    if (rc != DDS_RETCODE_OK) log_line(std::string("feedback for ") + job.key.str() + " dropped: " + dds_strretcode(rc));
  }

  // ---- status ----

  void publish_status(bool accepting) {
    const ServerStatus s = status_sample(accepting);
    for (size_t k = 0; k < lanes.size(); ++k) {  // the same heartbeat in every served partition
      const dds_return_t rc = dds_write(lanes[k]->status_writer.get(), &s);
      if (rc != DDS_RETCODE_OK)
        log_line("status heartbeat not written" + where(k) + ": " + dds_strretcode(rc));
    }
  }

  ServerStatus status_sample(bool accepting) {
    const WorkerPool::Load l = pool.load();
    ServerStatus s{};
    s.server_key = server_key_of(id);
    copy_bounded(s.server_id, id);
    copy_bounded(s.hostname, hostname());
    s.pid = static_cast<int32_t>(getpid());
    copy_bounded(s.version, QTRAJ_VERSION);
    s.protocol_version = kProtocolVersion;
    s.workers = l.workers;
    s.workers_busy = l.busy;
    s.queue_length = l.queued;
    s.queue_capacity = l.queue_capacity;
    s.mpc_sessions = l.sessions;
    s.accepting = accepting;
    s.requests_received = received.load();
    s.requests_solved = l.solved;
    s.worker_restarts = l.restarts;
    s.uptime_s = std::chrono::duration<double>(Clock::now() - started).count();
    s.heartbeat_period_s = opt.heartbeat_period_s;
    s.max_time_budget_s = opt.max_time_budget_s;
    return s;
  }

  int run() {
    pool.start([this](const Job& j, JobResult&& r) { on_done(j, std::move(r)); },
               [this](const Job& j, const Progress& p) { on_progress(j, p); });
    const WorkerPool::Load l0 = pool.load();
    std::string parts;
    for (const auto& l : lanes) parts += (parts.empty() ? "" : ", ") + (l->partition.empty() ? "(default)" : l->partition);
    log_line("server " + id + " serving on domain " +
             (opt.domain < 0 ? std::string("default") : std::to_string(opt.domain)) +
             (partitioned ? " in partitions " + parts : std::string()) + " with " +
             std::to_string(l0.workers) + " worker processes, queue " +
             std::to_string(l0.queue_capacity));
    publish_status(true);
    auto next_beat = Clock::now();
    auto next_expiry = Clock::now();
    auto last_beat = Clock::now();
    WorkerPool::Load last{};
    Clock::time_point drain_started{};
    bool draining = false, canceled = false;
    const auto period = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(opt.heartbeat_period_s));
    for (;;) {
      dds_attach_t triggered[8];
      const dds_return_t n = dds_waitset_wait(waitset.get(), triggered, 8, DDS_MSECS(50));
      if (n < 0) throw DdsError("dds_waitset_wait", n);
      bool trig = false;
      check(dds_read_guardcondition(guard.get(), &trig), "dds_read_guardcondition");
      if (trig) check(dds_take_guardcondition(guard.get(), &trig), "dds_take_guardcondition");
      for (size_t k = 0; k < lanes.size(); ++k) {
        const Lane& l = *lanes[k];
        take_all<PlanRequest>(l.plan_request_reader.get(), 1,
                              [this, k](const PlanRequest& s, const dds_sample_info_t& i) { on_plan(s, i, k); });
        take_all<MpcOpenRequest>(l.mpc_open_reader.get(), 1, [this, k](const MpcOpenRequest& s, const dds_sample_info_t& i) {
          on_mpc_open(s, i, k);
        });
        take_all<MpcRequest>(l.mpc_request_reader.get(), 32,
                             [this, k](const MpcRequest& s, const dds_sample_info_t& i) { on_mpc_request(s, i, k); });
        take_all<CancelRequest>(l.cancel_reader.get(), 32,
                                [this, k](const CancelRequest& s, const dds_sample_info_t& i) { on_cancel(s, i, k); });
        for (dds_entity_t r : {l.plan_request_reader.get(), l.cancel_reader.get(), l.mpc_open_reader.get(),
                               l.mpc_request_reader.get()})
          learn_publications(r);
      }

      const int drains = drain_requests.load();
      if (drains > 0 && !draining) {
        draining = true;
        drain_started = Clock::now();
        const auto l = pool.load();
        log_line("draining: no new work; " + std::to_string(l.busy + l.queued) +
                 " request(s) in flight will be answered");
        publish_status(false);
      }
      const auto now = Clock::now();
      if (now >= next_expiry) {  // idle MPC sessions (their clients left or forgot to close)
        pool.expire_idle_sessions(now);
        next_expiry = now + std::chrono::milliseconds(200);
      }
      const WorkerPool::Load l = pool.load();
      const bool changed = l.busy != last.busy || l.queued != last.queued || l.sessions != last.sessions;
      if (now >= next_beat || (changed && now - last_beat > std::chrono::milliseconds(100))) {
        publish_status(!draining);
        last = l;
        last_beat = now;
        next_beat = now + period;
      }
      if (draining) {
        const bool timed_out =
            std::chrono::duration<double>(now - drain_started).count() > opt.drain_timeout_s;
        if (!canceled && (drains > 1 || timed_out)) {
          canceled = true;
          log_line("drain: canceling the running solves");
          pool.cancel_running();
        }
        if (pool.wait_idle(0.0)) break;
      }
    }
    pool.stop();
    // Let the last replies reach their readers, then leave the status set.
    // One deadline for all partitions' writers (at most 2 s for the replies, 1 s for the status),
    // so that the drain's bound does not grow with the number of partitions.
    auto left_until = [](dds_time_t end) { return std::max<dds_duration_t>(0, end - dds_time()); };
    const dds_time_t replies_end = dds_time() + DDS_SECS(2);
    for (const auto& l : lanes) {
      dds_wait_for_acks(l->plan_reply_writer.get(), left_until(replies_end));
      dds_wait_for_acks(l->mpc_reply_writer.get(), left_until(replies_end));
    }
    // The dispose carries the whole last heartbeat (not accepting), not only the key: Cyclone
    // 0.10 sends a key-only dispose without a key hash, and Fast DDS 2.9 then puts it on an
    // instance of its own instead of this server's (tests/interop/fastdds).
    const ServerStatus final_status = status_sample(false);
    for (const auto& l : lanes) {
      const dds_return_t rc = dds_writedispose(l->status_writer.get(), &final_status);
      if (rc != DDS_RETCODE_OK) log_line(std::string("status dispose: ") + dds_strretcode(rc));
    }
    const dds_time_t status_end = dds_time() + DDS_SECS(1);
    for (const auto& l : lanes) dds_wait_for_acks(l->status_writer.get(), left_until(status_end));
    log_line("server " + id + " drained; " + std::to_string(received.load()) +
             " request(s) received; exiting");
    return 0;
  }
};

std::vector<std::string> served_partitions(const ServiceOptions& opt) {
  if (opt.partitions.empty()) {
    if (opt.default_partition)
      throw std::invalid_argument("default-partition: only with partitions (without them the default partition is served)");
    return {""};
  }
  if (opt.partitions.size() > 64) throw std::invalid_argument("partitions: at most 64");
  std::vector<std::string> out;
  for (const std::string& p : opt.partitions) {
    if (std::string e = partition_name_error(p); !e.empty()) throw std::invalid_argument("partitions: " + e);
    if (std::find(out.begin(), out.end(), p) != out.end())
      throw std::invalid_argument("partitions: '" + p + "' is listed twice");
    out.push_back(p);
  }
  if (opt.default_partition) out.push_back("");
  return out;
}

size_t plan_reply_bound(const ServiceOptions& opt) {
  // 8 MiB unless configured, and never beyond what the IDL field holds.
  const size_t wanted = opt.max_reply_bytes > 0 ? opt.max_reply_bytes : size_t{8} << 20;
  return std::min(wanted, kTrajectoryBound);
}

Service::Service(ServiceOptions options, WorkerPool& pool)
    : impl_(std::make_unique<Impl>(std::move(options), pool)) {}
Service::~Service() {
  impl_->pool.stop();  // no pool thread may call into the service once it is gone
}
const std::string& Service::server_id() const { return impl_->id; }
int Service::run() { return impl_->run(); }
void Service::request_drain() {
  impl_->drain_requests.fetch_add(1);
  dds_set_guardcondition(impl_->guard.get(), true);
}

}  // namespace qtraj::server
