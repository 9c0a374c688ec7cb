# Update or close an MPC session (idl/qtraj.idl, MpcRequest_ and MpcRequest_Constants;
# rt/qtraj/mpc_request, reliable, keep-all, volatile). Honoured only from the participant that
# opened the session; an implausible UPDATE is answered INVALID_REQUEST and changes nothing.
int32 OPEN=0
int32 UPDATE=1
int32 CLOSE=2
RequestId request_id
string<=64 server_id
string<=64 session_id
# UPDATE or CLOSE
int32 kind
# s, on the vehicle's clock; increasing within a session
float64 time_s
float64[<=64] state
int32 max_iterations
float64 time_budget_s
