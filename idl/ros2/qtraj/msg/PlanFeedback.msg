# Progress of a running plan (idl/qtraj.idl, PlanFeedback_; rt/qtraj/plan_feedback, reliable,
# keep-last 8, volatile).
RequestId request_id
string<=64 server_id
int32 iteration
int32 round
float64 objective
float64 primal_infeasibility
float64 dual_infeasibility
# s
float64 elapsed_s
