# Typed result codes (idl/qtraj.idl, SolveStatus_Constants; qtraj::SolveStatus value for value).
# Only OK and ACCEPTABLE are successes.
int32 OK=0
int32 ACCEPTABLE=1
int32 INVALID_REQUEST=2
int32 INFEASIBLE=3
int32 MAX_ITERATIONS=4
int32 TIME_LIMIT=5
int32 CANCELED=6
int32 BUSY=7
int32 SOLVER_FAILURE=8
int32 INTERNAL_ERROR=9
# Converged, but the independent check found the path inside an obstacle between nodes or off
# the dynamics beyond the task's accuracy; the trajectory is for inspection, not to be flown.
int32 UNSAFE_PATH=10
