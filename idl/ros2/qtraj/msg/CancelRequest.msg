# Cancel a plan (idl/qtraj.idl, CancelRequest_; rt/qtraj/plan_cancel, reliable, keep-all,
# volatile). Honoured only from the DDS participant that sent the plan.
RequestId request_id
string<=64 server_id
