#pragma once
// The one status enum of qtraj, mirrored in the IDL reply (idl/qtraj.idl, SolveStatus).
#include <string>

namespace qtraj {

enum class SolveStatus : int {
  kOk = 0,               // converged to the requested tolerance
  kAcceptable = 1,       // converged to Ipopt's acceptable tolerance only
  kInvalidRequest = 2,   // the task or request is malformed (message names the field)
  kInfeasible = 3,       // the NLP solver found the problem locally infeasible
  kMaxIterations = 4,    // iteration limit reached; best iterate returned
  kTimeLimit = 5,        // time budget reached; best iterate returned
  kCanceled = 6,         // canceled by the user; best iterate returned
  kBusy = 7,             // the server's queue is full (service only)
  kSolverFailure = 8,    // the NLP solver stopped for another numerical reason
  kInternalError = 9,    // a bug or an unexpected exception
  // Converged, but the independent check found the path inside an obstacle between nodes or
  // off the dynamics beyond the task's accuracy; the trajectory is returned for inspection and
  // must not be flown.
  kUnsafePath = 10,
};
inline constexpr int kSolveStatusCount = 11;  // values 0 .. kSolveStatusCount - 1

inline const char* to_string(SolveStatus s) {
  switch (s) {
    case SolveStatus::kOk: return "OK";
    case SolveStatus::kAcceptable: return "ACCEPTABLE";
    case SolveStatus::kInvalidRequest: return "INVALID_REQUEST";
    case SolveStatus::kInfeasible: return "INFEASIBLE";
    case SolveStatus::kMaxIterations: return "MAX_ITERATIONS";
    case SolveStatus::kTimeLimit: return "TIME_LIMIT";
    case SolveStatus::kCanceled: return "CANCELED";
    case SolveStatus::kBusy: return "BUSY";
    case SolveStatus::kSolverFailure: return "SOLVER_FAILURE";
    case SolveStatus::kInternalError: return "INTERNAL_ERROR";
    case SolveStatus::kUnsafePath: return "UNSAFE_PATH";
  }
  return "INTERNAL_ERROR";
}

// UNSAFE_PATH is not a success: a converged solution that must not be flown.
inline bool is_success(SolveStatus s) { return s == SolveStatus::kOk || s == SolveStatus::kAcceptable; }

// A status number from a worker frame or a DDS sample; INTERNAL_ERROR for an unknown value.
inline SolveStatus status_from_int(int v) {
  return v >= 0 && v < kSolveStatusCount ? static_cast<SolveStatus>(v) : SolveStatus::kInternalError;
}

}  // namespace qtraj
