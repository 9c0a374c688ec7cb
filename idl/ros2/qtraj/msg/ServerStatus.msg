# Heartbeat of a server (idl/qtraj.idl, ServerStatus_; rt/qtraj/server_status, reliable,
# keep-last 1, transient-local). In DDS the instance key is server_key (a .msg cannot mark it).
# FNV-1a 64 of server_id
uint64 server_key
string<=64 server_id
string<=256 hostname
int32 pid
string<=32 version
int32 protocol_version
int32 workers
int32 workers_busy
int32 queue_length
int32 queue_capacity
int32 mpc_sessions
bool accepting
uint64 requests_received
uint64 requests_solved
uint64 worker_restarts
float64 uptime_s
float64 heartbeat_period_s
float64 max_time_budget_s
