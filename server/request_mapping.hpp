#pragma once
// The mapping of the DDS requests (idl/qtraj.idl) to the pool's Jobs: the checks the server
// answers INVALID_REQUEST for at once, and the Job fields it fills. No DDS entity, no clock, no
// lock: the Service calls these on every sample it takes, and tests/fuzz feeds them arbitrary
// samples. Routing (server_id, ownership, repeated ids, draining) stays in the Service.
#include <cstdint>
#include <string>

#include "idl/qtraj_dds.hpp"
#include "server/service.hpp"

namespace qtraj::server {

// A Job, or the INVALID_REQUEST message ("field: problem") when error is not empty.
struct MappedRequest {
  Job job;
  std::string error;
  bool ok() const { return error.empty(); }
};

// PlanRequest_ -> kPlan job. job.received and job.owner are left to the caller.
MappedRequest map_plan_request(const qtraj_msg_dds__PlanRequest_& s, const ServiceOptions& opt);
// MpcOpenRequest_ -> kMpcOpen job (job.session from the client id and session_id).
MappedRequest map_mpc_open_request(const qtraj_msg_dds__MpcOpenRequest_& s, const ServiceOptions& opt);
// MpcRequest_ -> kMpcUpdate or kMpcClose job.
MappedRequest map_mpc_request(const qtraj_msg_dds__MpcRequest_& s, const ServiceOptions& opt);

// The budget a plan or session open gets: the request's, else the server's default, capped.
double plan_budget(const ServiceOptions& opt, double requested);
// The folder a job's relative paths start from: the request's only with allow_client_paths.
std::string base_dir_of(const ServiceOptions& opt, const std::string& requested);
// "<client id, 16 hex digits>/<session_id>": sessions are per client.
std::string session_key(uint64_t client, const std::string& session_id);

}  // namespace qtraj::server
