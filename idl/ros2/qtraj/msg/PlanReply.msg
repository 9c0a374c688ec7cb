# The final answer to a PlanRequest (idl/qtraj.idl, PlanReply_; rt/qtraj/plan_reply, reliable,
# keep-all, volatile).
RequestId request_id
string<=64 server_id
# SolveStatus constants
int32 status
string<=4096 message
int32 iterations
float64 objective
float64 constraint_violation
# s
float64 horizon_s
float64 solve_time_s
float64 queue_time_s
# The trajectory file's text (qtraj-trajectory-1); at most 8 MiB; empty without an iterate.
string trajectory_json
# The independent check (all 0 and empty when dense_check_rate_hz is 0). With no obstacles the
# two min fields are 0 and the per-obstacle arrays empty: test the arrays' length first.
float64 max_continuity_defect
float64 min_obstacle_margin_nodes_m
float64 min_obstacle_margin_dense_m
float64[] obstacle_margin_nodes_m
float64[] obstacle_margin_dense_m
# Hz
float64 dense_check_rate_hz
