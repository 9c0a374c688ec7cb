# The answer to an MpcOpenRequest or MpcRequest (idl/qtraj.idl, MpcReply_; rt/qtraj/mpc_reply,
# reliable, keep-all, volatile).
RequestId request_id
string<=64 server_id
string<=64 session_id
# MpcRequest constants: OPEN, UPDATE or CLOSE
int32 kind
# SolveStatus constants
int32 status
string<=4096 message
int32 iterations
float64 objective
float64 constraint_violation
float64 solve_time_s
# s: start of the window, and one control interval
float64 time_s
float64 interval_s
int32 nx
int32 nu
int32 intervals
# u_0, to apply from time_s
float64[<=64] control
# J x nu row-major (at most 16384 entries)
float64[] controls
# (J+1) x nx row-major (at most 65536 entries)
float64[] states
# feedback gains K_j, J x nu x nx row-major: u = u_j + K_j (x - x_j) on interval j (at most 262144
# entries; empty without a fresh solution)
float64[] feedback_gains
