# Plan one task (idl/qtraj.idl, PlanRequest_; topic rt/qtraj/plan_request, reliable, keep-all,
# volatile). Answered by exactly one PlanReply.
RequestId request_id
# ServerStatus.server_id of the server that must handle it.
string<=64 server_id
# The task file's text (JSON, docs/task-format.md); the server's limit is 4 MiB.
string task_json
# Where the task's relative paths start; used only if the server allows client paths.
string<=4096 base_dir
# s; 0: the server's default.
float64 time_budget_s
# 0: the task's.
int32 max_iterations
bool want_feedback
