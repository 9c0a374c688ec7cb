#pragma once
// Small RAII owners for SUNDIALS objects and a checked-call helper.
//
// Each integrator owns one SundialsContext (SUNContext is not thread-safe) and declares it as its
// first member, so that it outlives every vector, matrix, solver and integrator memory made from
// it (members are destroyed in reverse order of declaration).
// Nothing here aborts: a failed creation leaves a null handle that the owner checks.
#include <memory>
#include <string>

#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sundials/sundials_linearsolver.h>
#include <sundials/sundials_matrix.h>
#include <sundials/sundials_nonlinearsolver.h>
#include <sundials/sundials_nvector.h>

namespace qtraj::sun {

// Writes "<call> failed (flag <flag>)" to *message and returns false when flag < 0
// (SUNDIALS convention: negative = error, positive = warning or recoverable).
bool check(int flag, const char* call, std::string* message);
// Writes "<call> returned null" to *message when p is null.
bool check_ptr(const void* p, const char* call, std::string* message);

class Context {
 public:
  Context();
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  bool ok() const { return ctx_ != nullptr; }
  SUNContext get() const { return ctx_; }
  operator SUNContext() const { return ctx_; }  // NOLINT: a handle, used as one

 private:
  SUNContext ctx_ = nullptr;
};

struct VectorDeleter {
  void operator()(N_Vector v) const { N_VDestroy(v); }
};
using Vector = std::unique_ptr<std::remove_pointer_t<N_Vector>, VectorDeleter>;
// A serial vector of length n (null on failure).
Vector make_serial_vector(int n, SUNContext ctx);
inline double* data(N_Vector v) { return N_VGetArrayPointer(v); }
inline const double* data(const Vector& v) { return N_VGetArrayPointer(v.get()); }
inline double* data(Vector& v) { return N_VGetArrayPointer(v.get()); }

// Replaces the arithmetic kernels of a serial vector (and of every vector later cloned from it)
// by compiled-in loops; results are identical. The distribution's SUNDIALS is built without
// optimisation, and these kernels are most of CVODES' time on small systems (about 20
// instructions per element and operation instead of 1 to 3). Returns false if v is not serial.
bool use_optimized_serial_ops(N_Vector v);

// An array of `count` vectors cloned from a template (N_VCloneVectorArray).
class VectorArray {
 public:
  VectorArray() = default;
  VectorArray(int count, N_Vector like);
  ~VectorArray();
  VectorArray(const VectorArray&) = delete;
  VectorArray& operator=(const VectorArray&) = delete;
  VectorArray(VectorArray&& o) noexcept { swap(o); }
  VectorArray& operator=(VectorArray&& o) noexcept { swap(o); return *this; }
  bool ok() const { return v_ != nullptr; }
  int size() const { return count_; }
  N_Vector* get() const { return v_; }
  N_Vector operator[](int i) const { return v_[i]; }

 private:
  void swap(VectorArray& o) noexcept { std::swap(v_, o.v_); std::swap(count_, o.count_); }
  N_Vector* v_ = nullptr;
  int count_ = 0;
};

struct MatrixDeleter {
  void operator()(SUNMatrix m) const { SUNMatDestroy(m); }
};
using Matrix = std::unique_ptr<std::remove_pointer_t<SUNMatrix>, MatrixDeleter>;

struct LinearSolverDeleter {
  void operator()(SUNLinearSolver s) const { SUNLinSolFree(s); }
};
using LinearSolver = std::unique_ptr<std::remove_pointer_t<SUNLinearSolver>, LinearSolverDeleter>;

struct NonlinearSolverDeleter {
  void operator()(SUNNonlinearSolver s) const { SUNNonlinSolFree(s); }
};
using NonlinearSolver =
    std::unique_ptr<std::remove_pointer_t<SUNNonlinearSolver>, NonlinearSolverDeleter>;

// CVODE(S) integrator memory (CVodeFree).
class CvodeMemory {
 public:
  CvodeMemory() = default;
  explicit CvodeMemory(void* mem) : mem_(mem) {}
  ~CvodeMemory();
  CvodeMemory(const CvodeMemory&) = delete;
  CvodeMemory& operator=(const CvodeMemory&) = delete;
  void* get() const { return mem_; }
  void reset(void* mem);  // frees the current memory, then owns mem

 private:
  void* mem_ = nullptr;
};

// ARKODE ERKStep integrator memory (ERKStepFree).
class ErkStepMemory {
 public:
  ErkStepMemory() = default;
  explicit ErkStepMemory(void* mem) : mem_(mem) {}
  ~ErkStepMemory();
  ErkStepMemory(const ErkStepMemory&) = delete;
  ErkStepMemory& operator=(const ErkStepMemory&) = delete;
  void* get() const { return mem_; }
  void reset(void* mem);  // frees the current memory, then owns mem

 private:
  void* mem_ = nullptr;
};

}  // namespace qtraj::sun
