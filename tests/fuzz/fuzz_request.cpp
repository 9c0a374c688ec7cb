// Fuzz target: the DDS request mapping of qtraj-server. The input chooses a request type and
// fills every field of a PlanRequest_, MpcOpenRequest_ or MpcRequest_ sample (as dds_take hands
// it over: bounded strings as char arrays, possibly unterminated; task_json as a C string; the
// state sequence up to its IDL bound of 64; any double, NaN and infinities included). Then what
// the server and its worker do before solving: the mapping to a Job (server/request_mapping),
// the fleet section rewrite (server/fleet, with two vehicles of fleet "f" on record), the
// deadline of the job, the job header as the worker receives it, and the worker's task parse
// under the confined file policy.
//
// The contract: the mapping and the fleet rewrite never throw (an exception in the server's
// take loop leaves a request unanswered); the worker's parse throws TaskError only.
#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "server/fleet.hpp"
#include "server/request_mapping.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"
#include "tests/fuzz/fuzz_support.hpp"

namespace {

using namespace qtraj;
using namespace qtraj::server;
using json = nlohmann::json;

constexpr double kNow = 1.0e9;  // the fleet clock of every run (deterministic)

// Any double; 0 when the input is used up (so that a short seed makes a plain request).
double any_double(FuzzedDataProvider& in) {
  switch (in.ConsumeIntegralInRange<int>(0, 10)) {
    case 0: return 0.0;
    case 1: return std::numeric_limits<double>::quiet_NaN();
    case 2: return std::numeric_limits<double>::infinity();
    case 3: return -std::numeric_limits<double>::infinity();
    case 4: return std::numeric_limits<double>::max();
    case 5: return -0.0;
    case 6: return std::numeric_limits<double>::denorm_min();
    case 7: return static_cast<double>(in.ConsumeIntegralInRange<int>(-2, 700));
    case 8: return in.ConsumeFloatingPointInRange<double>(-10.0, 10.0);
    case 9: return in.ConsumeFloatingPoint<double>();
    default: {
      const uint64_t bits = in.ConsumeIntegral<uint64_t>();
      double d;
      std::memcpy(&d, &bits, sizeof d);
      return d;
    }
  }
}

// A bounded IDL string: usually a short text, sometimes the whole array without a terminator.
template <size_t N>
void fill_bounded(char (&dst)[N], FuzzedDataProvider& in) {
  std::memset(dst, 0, N);
  if (in.ConsumeIntegralInRange<int>(0, 15) == 15) {
    std::memset(dst, 'a' + in.ConsumeIntegralInRange<int>(0, 25), N);
    return;
  }
  const std::string s = in.ConsumeRandomLengthString(N - 1);
  std::memcpy(dst, s.data(), s.size());
}

struct State {
  std::vector<double> values;
  dds_sequence_double seq{};
};
void fill_state(State* st, FuzzedDataProvider& in) {
  const size_t n = in.ConsumeIntegralInRange<size_t>(0, 64);
  st->values.clear();
  for (size_t i = 0; i < n; ++i) st->values.push_back(any_double(in));
  st->seq = dds::view_sequence(st->values);
}

FleetRegistry& fleet() {
  static FleetRegistry* r = [] {
    auto* reg = new FleetRegistry;
    for (const char* vehicle : {"a", "b"}) {
      FleetTag tag;
      tag.fleet = "f";
      tag.vehicle = vehicle;
      tag.radius = 0.5;
      tag.start_time = kNow - 10;
      tag.valid = true;
      std::vector<double> t, p;
      for (int k = 0; k <= 20; ++k) {
        t.push_back(0.5 * k);
        p.insert(p.end(), {0.1 * k, vehicle[0] == 'a' ? 1.0 : -1.0, 2.0});
      }
      reg->record(tag, 1.0e6, t, p, kNow);
    }
    return reg;
  }();
  return *r;
}

void must_not_throw_failed(const char* what, const std::exception& e) {
  std::fprintf(stderr, "fuzz_request: %s threw: %s\n", what, e.what());
  std::abort();
}

// What happens to an admitted job before a worker solves it.
void admitted(Job job) {
  if (job.kind == JobKind::kPlan || job.kind == JobKind::kMpcOpen) {
    FleetTag tag;
    std::vector<std::string> considered;
    std::string error;
    try {
      error = fleet().prepare(&job.task_text, kNow,
                              job.kind == JobKind::kMpcOpen ? job.time_s : std::nan(""), &tag, &considered);
    } catch (const std::exception& e) {
      must_not_throw_failed("FleetRegistry::prepare", e);
    }
    if (fuzz::verbose() && tag.valid)
      std::fprintf(stderr, "  fleet %s vehicle %s, %zu others\n", tag.fleet.c_str(), tag.vehicle.c_str(),
                   considered.size());
    if (!error.empty()) {  // INVALID_REQUEST
      if (fuzz::verbose()) std::fprintf(stderr, "  fleet: %s\n", error.c_str());
      return;
    }
  }
  // The pool's deadline for the job (server/worker_pool.cpp execute).
  if (job.time_budget_s > 0) (void)deadline_after(Clock::now(), job.time_budget_s + 2.0);
  // The header as the pool writes it (server/worker_pool.cpp execute: invalid UTF-8 replaced)
  // and the worker reads it (server/worker_main.cpp).
  json h{{"job", 1}, {"max_iterations", job.max_iterations}, {"time_budget_s", job.time_budget_s}};
  if (job.kind == JobKind::kPlan) {
    h["feedback"] = job.want_feedback;
    h["base_dir"] = job.base_dir;
    h["files"] = to_json(fuzz::server_policy());
  } else {
    h["session"] = job.session;
    if (job.kind != JobKind::kMpcClose) {
      h["time_s"] = job.time_s;
      h["state"] = job.state;
    }
    if (job.kind == JobKind::kMpcOpen) {
      h["base_dir"] = job.base_dir;
      h["files"] = to_json(fuzz::server_policy());
    }
  }
  const json header = json::parse(h.dump(-1, ' ', false, json::error_handler_t::replace));
  (void)header.value("max_iterations", 0);
  (void)header.value("time_budget_s", 0.0);
  if (job.kind != JobKind::kPlan) (void)header.at("session").get<std::string>();
  if (job.kind == JobKind::kMpcOpen || job.kind == JobKind::kMpcUpdate) {
    (void)header.value("time_s", 0.0);
    (void)header.value("state", std::vector<double>{});
  }
  if (job.kind != JobKind::kPlan && job.kind != JobKind::kMpcOpen) return;
  try {
    const Task task = parse_task_text(job.task_text, header.value("base_dir", std::string()),
                                      fuzz::worker_policy(header["files"]));
    const size_t bytes = estimate_trajectory_bytes(task);
    if (fuzz::verbose()) std::fprintf(stderr, "  worker: task %s, %zu bytes estimated\n", task.name.c_str(), bytes);
  } catch (const TaskError& e) {
    // INVALID_REQUEST from the worker
    if (fuzz::verbose()) std::fprintf(stderr, "  worker: TaskError %s\n", e.what());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider in(data, size);
  (void)fuzz::task_dir();
  // The request type from the input's last byte, the task text from its start (up to a
  // backslash and another character, FuzzedDataProvider's end of a string), the other fields
  // after it (tests/fuzz/make_seeds.py encodes requests so).
  const int type = in.ConsumeIntegralInRange<int>(0, 2);
  const std::string task = type < 2 ? in.ConsumeRandomLengthString(size) : std::string();
  ServiceOptions opt;
  opt.task_dir = fuzz::task_dir();
  opt.allow_client_paths = in.ConsumeBool();
  opt.max_time_budget_s = in.ConsumeBool() ? 600.0 : 0.0;  // 0: no cap (--max-time-budget 0)
  opt.default_time_budget_s = in.ConsumeBool() ? 0.0 : 30.0;
  State state;
  MappedRequest m;
  try {
    if (type == 0) {
      qtraj_msg_dds__PlanRequest_ s{};
      s.request_id.client_id = in.ConsumeIntegral<uint64_t>();
      s.request_id.sequence_number = in.ConsumeIntegral<int64_t>();
      fill_bounded(s.server_id, in);
      fill_bounded(s.base_dir, in);
      s.time_budget_s = any_double(in);
      s.max_iterations = in.ConsumeIntegral<int32_t>();
      s.want_feedback = in.ConsumeBool();
      s.task_json = dds::view_string(task);
      m = map_plan_request(s, opt);
    } else if (type == 1) {
      qtraj_msg_dds__MpcOpenRequest_ s{};
      s.request_id.client_id = in.ConsumeIntegral<uint64_t>();
      s.request_id.sequence_number = in.ConsumeIntegral<int64_t>();
      fill_bounded(s.server_id, in);
      fill_bounded(s.session_id, in);
      s.time_s = any_double(in);
      fill_state(&state, in);
      s.state = state.seq;
      fill_bounded(s.base_dir, in);
      s.max_iterations = in.ConsumeIntegral<int32_t>();
      s.time_budget_s = any_double(in);
      s.task_json = dds::view_string(task);
      m = map_mpc_open_request(s, opt);
    } else {
      qtraj_msg_dds__MpcRequest_ s{};
      s.request_id.client_id = in.ConsumeIntegral<uint64_t>();
      s.request_id.sequence_number = in.ConsumeIntegral<int64_t>();
      fill_bounded(s.server_id, in);
      fill_bounded(s.session_id, in);
      s.kind = in.ConsumeIntegralInRange<int>(0, 4) == 4 ? in.ConsumeIntegral<int32_t>()
                                                         : in.ConsumeIntegralInRange<int32_t>(0, 2);
      s.time_s = any_double(in);
      fill_state(&state, in);
      s.state = state.seq;
      s.max_iterations = in.ConsumeIntegral<int32_t>();
      s.time_budget_s = any_double(in);
      m = map_mpc_request(s, opt);
    }
  } catch (const std::exception& e) {
    must_not_throw_failed("the request mapping", e);
  }
  if (fuzz::verbose())
    std::fprintf(stderr, "  request type %d: %s (session '%s', budget %g, state %zu)\n", type,
                 m.ok() ? "admitted" : m.error.c_str(), m.job.session_id.c_str(), m.job.time_budget_s,
                 m.job.state.size());
  if (m.ok()) admitted(std::move(m.job));
  return 0;
}
