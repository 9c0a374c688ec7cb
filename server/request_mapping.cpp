#include "server/request_mapping.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>

namespace qtraj::server {
namespace {

using namespace qtraj::dds;

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

bool finite_all(const dds_sequence_double& s) {
  for (uint32_t i = 0; i < s._length; ++i)
    if (!std::isfinite(s._buffer[i])) return false;
  return true;
}

std::string task_too_large(size_t bytes) {
  return "task_json: " + std::to_string(bytes) + " bytes, more than the server's limit of " +
         std::to_string(kMaxTaskBytes) + " bytes (4 MiB)";
}

MappedRequest rejected(std::string message) {
  MappedRequest m;
  m.error = std::move(message);
  return m;
}

// The two limits every solving request carries; "" when they are valid.
std::string limits_error(double time_budget_s, int32_t max_iterations) {
  if (!std::isfinite(time_budget_s) || time_budget_s < 0)
    return "time_budget_s: must be finite and >= 0, got " + fmt("%g", time_budget_s);
  if (max_iterations < 0) return "max_iterations: must be >= 0";
  return {};
}

}  // namespace

double plan_budget(const ServiceOptions& opt, double requested) {
  double b = requested > 0 ? requested : opt.default_time_budget_s;
  if (opt.max_time_budget_s > 0) b = b > 0 ? std::min(b, opt.max_time_budget_s) : opt.max_time_budget_s;
  return b;
}

std::string base_dir_of(const ServiceOptions& opt, const std::string& requested) {
  return opt.allow_client_paths && !requested.empty() ? requested : opt.task_dir;
}

std::string session_key(uint64_t client, const std::string& session_id) {
  char b[24];
  std::snprintf(b, sizeof b, "%016" PRIx64 "/", client);
  return b + session_id;
}

MappedRequest map_plan_request(const qtraj_msg_dds__PlanRequest_& s, const ServiceOptions& opt) {
  const size_t task_bytes = unbounded_length(s.task_json);
  if (task_bytes == 0) return rejected("task_json: empty");
  if (task_bytes > kMaxTaskBytes) return rejected(task_too_large(task_bytes));
  if (auto e = limits_error(s.time_budget_s, s.max_iterations); !e.empty()) return rejected(std::move(e));
  MappedRequest m;
  Job& job = m.job;
  job.kind = JobKind::kPlan;
  job.key = RequestKey{s.request_id.client_id, s.request_id.sequence_number};
  job.task_text = from_unbounded(s.task_json);
  job.base_dir = base_dir_of(opt, from_bounded(s.base_dir));
  job.time_budget_s = plan_budget(opt, s.time_budget_s);
  job.max_iterations = s.max_iterations;
  job.want_feedback = s.want_feedback;
  return m;
}

MappedRequest map_mpc_open_request(const qtraj_msg_dds__MpcOpenRequest_& s, const ServiceOptions& opt) {
  const std::string sid = from_bounded(s.session_id);
  if (sid.empty()) return rejected("session_id: empty");
  const size_t task_bytes = unbounded_length(s.task_json);
  if (task_bytes == 0) return rejected("task_json: empty");
  if (task_bytes > kMaxTaskBytes) return rejected(task_too_large(task_bytes));
  if (!std::isfinite(s.time_s)) return rejected("time_s: must be finite");
  if (!finite_all(s.state)) return rejected("state: must be finite");
  if (auto e = limits_error(s.time_budget_s, s.max_iterations); !e.empty()) return rejected(std::move(e));
  MappedRequest m;
  Job& job = m.job;
  job.kind = JobKind::kMpcOpen;
  job.key = RequestKey{s.request_id.client_id, s.request_id.sequence_number};
  job.session_id = sid;
  job.session = session_key(job.key.client, sid);
  job.task_text = from_unbounded(s.task_json);
  job.base_dir = base_dir_of(opt, from_bounded(s.base_dir));
  job.time_s = s.time_s;
  job.state = from_sequence(s.state);
  job.max_iterations = s.max_iterations;
  job.time_budget_s = plan_budget(opt, s.time_budget_s);
  return m;
}

MappedRequest map_mpc_request(const qtraj_msg_dds__MpcRequest_& s, const ServiceOptions& opt) {
  const bool close = s.kind == qtraj_msg_dds__MpcRequest_Constants_CLOSE;
  if (s.kind != qtraj_msg_dds__MpcRequest_Constants_UPDATE && !close)
    return rejected("kind: must be UPDATE (1) or CLOSE (2) on rt/qtraj/mpc_request, got " +
                    std::to_string(s.kind));
  const std::string sid = from_bounded(s.session_id);
  if (sid.empty()) return rejected("session_id: empty");
  if (!close) {
    if (!std::isfinite(s.time_s)) return rejected("time_s: must be finite");
    if (s.state._length == 0) return rejected("state: empty");
    if (!finite_all(s.state)) return rejected("state: must be finite");
    if (auto e = limits_error(s.time_budget_s, s.max_iterations); !e.empty()) return rejected(std::move(e));
  }
  MappedRequest m;
  Job& job = m.job;
  job.kind = close ? JobKind::kMpcClose : JobKind::kMpcUpdate;
  job.key = RequestKey{s.request_id.client_id, s.request_id.sequence_number};
  job.session_id = sid;
  job.session = session_key(job.key.client, sid);
  job.time_s = s.time_s;
  job.state = from_sequence(s.state);
  job.max_iterations = s.max_iterations;
  // A CLOSE's fields are not checked, so its budget is the server's, never the request's.
  job.time_budget_s = !close && s.time_budget_s > 0 ? s.time_budget_s : opt.mpc_update_budget_s;
  // An update is a real-time step: never longer than the server's cap on any solve.
  if (opt.max_time_budget_s > 0) job.time_budget_s = std::min(job.time_budget_s, opt.max_time_budget_s);
  return m;
}

}  // namespace qtraj::server
