# Open an MPC session (idl/qtraj.idl, MpcOpenRequest_; rt/qtraj/mpc_open, reliable, keep-all,
# volatile). Answered by one MpcReply of kind OPEN.
RequestId request_id
string<=64 server_id
string<=64 session_id
# s, on the vehicle's clock
float64 time_s
# Measured state at time_s (model order and units); empty: the task's initial state.
float64[<=64] state
# The task file's text with its "mpc" section; at most 4 MiB.
string task_json
string<=4096 base_dir
int32 max_iterations
float64 time_budget_s
